"""Benchmark of the controller step, its Pinocchio floor, simulation speed, scaling, memory and sim2real.

Run ``python -m pbvs_redundant.bench [--quick] [--out DIR]`` (``python benchmarks/bench.py``
is the same command) from a source checkout: it reads ``urdf/``, ``configs/`` and the test
oracle ``tests/reference_step.py``. It writes ``results.json``, ``results.md`` and
``scaling.png`` into DIR (default ``benchmarks``, relative to the working folder).

What is measured (issue 5):

* **step**: one full controller step from (q, dq, image features, estimator state g_bar)
  to (tau, u_e): ``PassivityController.step``, i.e. the Pinocchio pass (kinematics,
  dynamics) and the law (extended task space and its rate, the image-based estimate from 4
  points, the secondary objective, the torque of (23)). The null-space basis is committed, as
  in a real loop.
* **floor**: the Pinocchio calls of that step (``Robot.dynamics_pass``: crba, generalized
  gravity, M^-1, the Coriolis pass with its joint Jacobians and rates, the two frame
  Jacobians, the frame placement), alone, timed in the same run.
* **reference**: the same step written plainly with numpy (``reference_step``, from
  tests/reference_step.py: ``inv(M)``, ``np.linalg.pinv``, an SVD null space, ``inv(J_e)``, a
  loop-built image Jacobian, Pinocchio SE3 objects), the way a user would first write it.
* simulated seconds per wall second of a Sim-I-like planar run and a Panda tracking run,
  step cost of generated serial chains, and the peak RSS of a 60 s Panda run at 1 kHz with
  every step recorded (in a subprocess).
* **sim2real** (``--sim2real-only``): the Panda of configs/panda_tracking.yaml in the sampled
  loop at 1 kHz on MuJoCo's plant and on Pinocchio's, with the ideal camera, and with the
  rendered camera (MuJoCo offscreen, the AprilTag found by the marker detector) at 320x240
  and 640x480, 30 Hz; and the time of one render and one detection.

Timings are medians over batches, interleaved (floor, step, reference in turn) so that the
load of other processes on the machine hits all of them alike; quote the ratios.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .camera import PinholeCamera
from .chains import planar_chain_urdf, spatial_chain_urdf
from .compiled import step as kernel
from .control.estimator import ImageEstimator
from .control.passivity import PassivityController, checked_measurement, checked_state
from .exceptions import PbvsError
from .gains import Gains
from .obstacles import Wall
from .robot import Robot
from .se3 import make_pose
from .simulation import compiled as compiled_loop
from .simulation.continuous import Simulation
from .target import CircleMotion, LineMotion
from .tasks import JointLimitObjective, PostureObjective

__all__ = [
    "Case",
    "bench_sim2real",
    "exec_single_threaded",
    "main",
    "make_case",
    "pinocchio_floor",
    "reference_step",
    "run_benchmark",
    "step",
    "step_numpy",
]

#: BLAS reads its thread count when numpy is imported, which importing the package does
#: before this module runs: ``exec_single_threaded`` re-executes the interpreter with these
#: set to 1, and every child process gets them too.
_THREAD_VARS = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")

#: The source checkout (the package is installed editable): urdf/, configs/ and tests/.
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: The command that runs this module, for the child processes it starts (memory, kernel
#: compile, loading) and for ``exec_single_threaded``.
COMMAND = (sys.executable, "-m", "pbvs_redundant.bench")


def _load_oracle():
    """tests/reference_step.py: the plain numpy step is a test oracle, so it lives with the tests."""
    if "reference_step" in sys.modules:  # pytest put tests/ on sys.path and imported it
        return sys.modules["reference_step"]
    path = os.path.join(ROOT, "tests", "reference_step.py")
    if not os.path.isfile(path):
        raise FileNotFoundError(f"{path}: the benchmark runs from a source checkout (it times this oracle)")
    spec = importlib.util.spec_from_file_location("reference_step", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    sys.modules["reference_step"] = module
    return module


reference_step = _load_oracle().reference_step

PLANAR_URDF = os.path.join(ROOT, "urdf", "planar4.urdf")
SQUARE = np.array([[0.05, 0.05, 0.0], [-0.05, 0.05, 0.0], [-0.05, -0.05, 0.0], [0.05, -0.05, 0.0]])
PAPER_K_C = [200.0, 200.0, 100.0, 100.0, 100.0, 200.0]
PANDA_Q0 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
PANDA_FINGERS = ["panda_finger_joint1", "panda_finger_joint2"]
SIM1_Q0 = [0.35, 0.52, 0.35, 0.0]
SIM1_Q_REF = [1.39, -1.57, -0.87, 0.0]
CHAIN_SIZES = (4, 7, 12, 20, 30)


# ---------------------------------------------------------------------------- test cases
@dataclass
class Case:
    """One controller configuration with a state to evaluate it at.

    Attributes:
        name: Label, e.g. ``"panda/dynamic"``.
        robot, controller: The arm and its controller.
        q, dq: The state (nq,), (nv,).
        features: Image features (4, 2) of the target at q.
        estimate: The estimator state g_bar_co.
        task: Description of the task axes.
        numpy_controller: The same controller with the compiled kernel off.
    """

    name: str
    robot: Robot
    controller: PassivityController
    q: np.ndarray
    dq: np.ndarray
    features: np.ndarray
    estimate: pin.SE3
    task: str
    numpy_controller: PassivityController


def _load_robot(kind: str, n: int | None = None) -> tuple[Robot, str, str]:
    """(robot, optical axis, task description) for "planar", "panda", "chain" or "planar_chain"."""
    if kind == "planar":
        return Robot.from_urdf(PLANAR_URDF, "camera", task_axes=["vx", "vy", "wz"]), "-z", "[vx, vy, wz]"
    if kind == "panda":
        robot = Robot.from_example_robot_data("panda", "panda_hand_tcp", locked_joints=PANDA_FINGERS)
        return robot, "+z", "all six axes"
    if kind == "chain":
        return Robot.from_urdf_string(spatial_chain_urdf(n), "camera", name=f"chain{n}"), "+z", "all six axes"
    if kind == "planar_chain":
        robot = Robot.from_urdf_string(
            planar_chain_urdf(n), "camera", task_axes=["vx", "vy", "wz"], name=f"planar{n}"
        )
        return robot, "-z", "[vx, vy, wz]"
    raise ValueError(f"unknown robot kind {kind!r}")


def _default_state(robot: Robot, kind: str) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(7)
    if kind == "planar":
        q = np.array(SIM1_Q0)
    elif kind == "panda":
        q = PANDA_Q0.copy()
    else:  # a generated chain: a bent, well-conditioned posture
        for _ in range(100):
            q = rng.uniform(-1.0, 1.0, robot.nv)
            J = robot.frame_jacobian(q)[robot.axes]
            s = np.linalg.svd(J, compute_uv=False)
            if s[-1] > 1e-2 * s[0]:
                break
    dq = 0.3 * np.sin(np.arange(1, robot.nv + 1))
    return q, dq


def make_case(kind: str, null_space: str = "dynamic", n: int | None = None, robot=None) -> Case:
    """A benchmark case: the arm, paper-like gains, image estimator on 4 points, an objective.

    All use the posture objective (q_ref of Sim. I for the planar arm, q0 + 0.2 rad for the
    Panda, zero for generated chains) with K_2nd = 1, so grad H and its rate enter every step.
    """
    if robot is None:
        robot, axis, task = _load_robot(kind, n)
    else:
        axis = "-z" if robot.m == 3 else "+z"
        task = "[vx, vy, wz]" if robot.m == 3 else "all six axes"
    sign = 1.0 if axis == "+z" else -1.0
    camera = PinholeCamera(0.01, axis)
    depth = 0.81 if kind == "planar" else 0.5
    reference = make_pose([0, 0, sign * depth])
    gains = Gains.create(robot.n, K_xi=20.0, K_c=PAPER_K_C, K_e=50.0, W_c=0.1, W_e=1.0)
    if kind == "planar":
        reference_posture = np.array(SIM1_Q_REF)
    elif kind == "panda":
        reference_posture = PANDA_Q0 + 0.2
    else:
        reference_posture = np.zeros(robot.n)
    objective = PostureObjective(robot, reference_posture)
    estimator = ImageEstimator(camera, SQUARE)
    controller = PassivityController(robot, gains, reference, estimator, null_space, objective, 1.0)
    numpy_controller = PassivityController(robot, gains, reference, estimator, null_space, objective, 1.0)
    numpy_controller.use_kernel = False
    q, dq = _default_state(robot, kind)
    if robot.m == 3:  # keep the errors in the task plane
        g_co = make_pose([0.02, -0.015, sign * depth], [0, 0, 0.15])
        g_bar = make_pose([0.01, 0.01, sign * depth], [0, 0, 0.05])
    else:
        g_co = make_pose([0.02, -0.015, sign * depth + 0.01], [0.05, -0.03, 0.15])
        g_bar = make_pose([0.01, 0.01, sign * depth], [0.0, 0.02, 0.05])
    features = estimator.measure(g_co)
    name = f"{kind}{'' if n is None else n}/{null_space}"
    return Case(name, robot, controller, q, dq, features, g_bar, task, numpy_controller)


# ---------------------------------------------------------------------------- the three timed functions
def step(case: Case):
    """One optimized controller step: (q, dq, features, g_bar) -> ControlOutput (tau, u_e, ...).

    Compiled (compiled/step.py) when numba is installed and ``case.controller.use_kernel`` is True.
    """
    return case.controller.step(case.q, case.dq, case.features, case.estimate)


def step_numpy(case: Case):
    """The same step by the numpy code (the fallback without numba), on a twin controller
    (switching ``use_kernel`` back and forth would re-prepare the constants at every call)."""
    return case.numpy_controller.step(case.q, case.dq, case.features, case.estimate)


def input_checks(case: Case) -> None:
    """The checks of shapes and types that ``step`` makes on every call, alone (the kernel's
    finiteness test on q, dq, the features and g_bar is inside the step's timing)."""
    checked_state(case.robot, case.q, case.dq)
    checked_measurement(case.controller.estimator, case.features, case.estimate)


def pinocchio_floor(case: Case) -> None:
    """The Pinocchio calls of ``Robot.dynamics_pass`` alone (what no Python code can avoid)."""
    robot = case.robot
    model, data, fid, q, dq = robot.model, robot.data, robot.camera_frame_id, case.q, case.dq
    pin.crba(model, data, q)
    pin.computeGeneralizedGravity(model, data, q)
    pin.computeMinverse(model, data, q)
    pin.computeCoriolisMatrix(model, data, q, dq)
    pin.getFrameJacobian(model, data, fid, pin.LOCAL)
    pin.getFrameJacobianTimeVariation(model, data, fid, pin.LOCAL)
    pin.updateFramePlacement(model, data, fid)


# ---------------------------------------------------------------------------- timing
def _time_interleaved(functions: dict, batches: int, per_batch: int, warmup: int = 50) -> dict:
    """Median and min over ``batches`` of the mean time per call [us], interleaved.

    Each function's batch is sized to last about as long as ``per_batch`` calls of the
    slowest one, so that a preemption by another process is as likely in every batch and
    the medians stay comparable on a loaded machine.
    """
    clock = time.perf_counter
    estimate = {}
    for key, f in functions.items():
        for _ in range(warmup):
            f()
        t0 = clock()
        for _ in range(20):
            f()
        estimate[key] = (clock() - t0) / 20
    duration = per_batch * max(estimate.values())
    counts = {k: max(1, int(round(duration / max(v, 1e-9)))) for k, v in estimate.items()}
    samples = {k: [] for k in functions}
    for _ in range(batches):
        for key, f in functions.items():
            count = counts[key]
            t0 = clock()
            for _ in range(count):
                f()
            samples[key].append((clock() - t0) / count * 1e6)
    return {k: {"median_us": statistics.median(v), "min_us": min(v)} for k, v in samples.items()}


def bench_steps(quick: bool) -> list[dict]:
    batches, per_batch = (15, 5) if quick else (101, 10)
    rows = []
    for kind in ("planar", "panda"):
        for null_space in ("dynamic", "svd"):
            case = make_case(kind, null_space)
            step(case)  # commit a basis, as a running loop has one
            basis = case.controller._previous_basis
            functions = {
                "floor": lambda c=case: pinocchio_floor(c),
                "step": lambda c=case: step(c),
                "numpy": lambda c=case: step_numpy(c),
                "reference": lambda c=case, b=basis: reference_step(c, b),
                "checks": lambda c=case: input_checks(c),
            }
            t = _time_interleaved(functions, batches, per_batch)
            rows.append(
                {
                    "case": case.name,
                    "robot": case.robot.name,
                    "n": case.robot.n,
                    "m": case.robot.m,
                    "r": case.robot.r,
                    "task": case.task,
                    "null_space": null_space,
                    "objective": case.controller.objective.name,
                    "compiled": bool(case.controller.use_kernel and kernel.AVAILABLE),
                    "step_us": t["step"]["median_us"],
                    "step_min_us": t["step"]["min_us"],
                    "numpy_step_us": t["numpy"]["median_us"],
                    "floor_us": t["floor"]["median_us"],
                    "floor_min_us": t["floor"]["min_us"],
                    "reference_us": t["reference"]["median_us"],
                    "step_over_floor": t["step"]["median_us"] / t["floor"]["median_us"],
                    "step_over_floor_best_batches": t["step"]["min_us"] / t["floor"]["min_us"],
                    "reference_over_step": t["reference"]["median_us"] / t["step"]["median_us"],
                    "input_checks_us": t["checks"]["median_us"],
                    "input_checks_share": t["checks"]["median_us"] / t["step"]["median_us"],
                }
            )
    return rows


def bench_scaling(quick: bool) -> list[dict]:
    batches, per_batch = (8, 5) if quick else (61, 10)
    rows = []
    for n in CHAIN_SIZES:
        if n < 6:
            # A 3D chain with fewer than 6 joints has r = n - 6 < 0 for the position +
            # orientation task, and it moves the camera along every axis, so no axis can be
            # dropped either: the n = 4 row is the planar 4-link chain with [vx, vy, wz].
            kind, label = "planar_chain", f"planar chain, [vx, vy, wz] (3D task impossible: r = {n - 6})"
        else:
            kind, label = "chain", "3D chain, all six axes"
        case = make_case(kind, "dynamic", n)
        step(case)
        t = _time_interleaved(
            {"floor": lambda c=case: pinocchio_floor(c), "step": lambda c=case: step(c),
             "numpy": lambda c=case: step_numpy(c)},
            batches, per_batch,
        )
        rows.append(
            {
                "n": n,
                "m": case.robot.m,
                "r": case.robot.r,
                "robot": label,
                "step_us": t["step"]["median_us"],
                "numpy_step_us": t["numpy"]["median_us"],
                "floor_us": t["floor"]["median_us"],
                "step_over_floor": t["step"]["median_us"] / t["floor"]["median_us"],
            }
        )
    return rows


# ---------------------------------------------------------------------------- simulations
def sim1_like(duration: float = 10.0) -> Simulation:
    """The planar Sim. I set-up of configs/paper_sim1_obstacle.yaml, built with the core API."""
    robot = Robot.from_urdf(PLANAR_URDF, "camera", task_axes=["vx", "vy", "wz"])
    camera = PinholeCamera(0.01, "-z")
    gains = Gains.create(4, K_xi=20.0, K_c=PAPER_K_C, K_e=50.0, W_c=0.1, W_e=1.0)
    estimator = ImageEstimator(camera, SQUARE)
    controller = PassivityController(
        robot, gains, make_pose([0, 0, -0.81]), estimator, "dynamic",
        PostureObjective(robot, SIM1_Q_REF), 2.0, secondary_direction="paper",
    )
    motion = LineMotion([0.0, -0.2, 0.0], [0.0, 0.0, 0.5], duration=min(5.0, duration))
    wall = Wall([1.8, 0.9, 0.0], [-1.0, 0.0, 0.0], name="wall", size=(2.2, 0.5))
    return Simulation(
        robot, controller, camera, SQUARE, SIM1_Q0, make_pose([0, 0, -0.81]),
        make_pose([0.02, -0.01, -0.81], [0, 0, 0.05]), motion=motion, duration=duration,
        dt=1e-3, obstacles=[wall],
    )


def panda_tracking(duration: float = 5.0, record_every: int = 1) -> Simulation:
    """The Panda following a target on a 5 cm circle at 1 rad/s, controller and plant at 1 kHz.

    Inertia-shaped damping K_xi = 20 M_e keeps the fast wrist modes stable at dt = 1 ms
    (the paper's K_xi = 20 I would need dt = 0.2 ms on this arm, see NOTES).
    """
    robot = Robot.from_example_robot_data("panda", "panda_hand_tcp", locked_joints=PANDA_FINGERS)
    camera = PinholeCamera(0.01, "+z")
    gains = Gains.create(
        7, K_xi=20.0, K_c=[40, 40, 40, 10, 10, 10], K_e=20.0, W_c=1.0, W_e=1.0, inertia_shaped=True
    )
    controller = PassivityController(
        robot, gains, make_pose([0, 0, 0.5]), ImageEstimator(camera, SQUARE), "dynamic",
        JointLimitObjective(robot), 1.0,
    )
    return Simulation(
        robot, controller, camera, SQUARE, PANDA_Q0, make_pose([0.01, -0.01, 0.5], [0, 0, 0.1]),
        make_pose([0.0, 0.01, 0.5]), motion=CircleMotion(0.05, 1.0), duration=duration, dt=1e-3,
        record_every=record_every,
    )


def bench_simulations(quick: bool) -> list[dict]:
    """Each run after a 0.05 s warm-up of the same set-up (it loads the compiled functions
    once per process; their cost is in ``bench_kernel``)."""
    runs = [("sim1_like_planar", sim1_like, 1.0 if quick else 10.0, "compiled"),
            ("panda_tracking", panda_tracking, 0.3 if quick else 5.0, "compiled"),
            ("sim1_like_planar (Python loop, compiled step)", sim1_like, 0.3 if quick else 2.0, "python loop"),
            ("sim1_like_planar (numpy code)", sim1_like, 0.3 if quick else 2.0, "numpy")]
    rows = []
    for name, build, duration, how in runs:
        for length in (0.05, duration):
            sim = build(length)
            sim.controller.use_kernel = sim.controller.use_kernel and how != "numpy"
            sim.compiled_loop = how == "compiled"
            if length != duration:
                sim.run()
        t0 = time.perf_counter()
        result = sim.run()
        wall = time.perf_counter() - t0
        metrics = result.metrics()
        rows.append(
            {
                "name": name,
                "compiled": bool(sim.controller.use_kernel and kernel.AVAILABLE),
                "loop": "compiled" if how == "compiled" and compiled_loop.applicable(sim) else "python",
                "simulated_s": duration,
                "dt": sim.dt,
                "steps": sim.steps,
                "controller_evaluations": 4 * sim.steps + 1,
                "wall_s": wall,
                "sim_s_per_wall_s": duration / wall,
                "wall_us_per_step": wall / sim.steps * 1e6,
                "status": result.status,
                "final_control_error": metrics["final_control_error"],
                "relative_energy_balance_residual": metrics["relative_energy_balance_residual"],
            }
        )
    return rows


def _memory_child(duration: float) -> None:
    """Subprocess body: run the Panda tracking sim recording every step; print RSS [MiB]."""
    import resource

    before = _proc_status_mib("VmHWM")
    sim = panda_tracking(duration, record_every=1)
    t0 = time.perf_counter()
    result = sim.run()
    wall = time.perf_counter() - t0
    recorded = sum(a.nbytes for a in result.arrays.values()) / 2**20
    print(json.dumps({
        "rss_before_run_mib": before,
        # VmHWM: the peak RSS of this process's own address space. ru_maxrss (KiB on Linux)
        # also keeps the parent's peak when the parent forked this child, so it can only
        # overstate; both are reported.
        "peak_rss_mib": _proc_status_mib("VmHWM"),
        "ru_maxrss_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0,
        "recorded_mib": recorded, "samples": len(result), "wall_s": wall, "status": result.status,
    }))


def _proc_status_mib(key: str) -> float:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _kernel_child() -> None:
    """Subprocess body: time importing the package, the first compiled step and the first
    compiled simulation [s]."""
    t0 = time.perf_counter()
    case = make_case("panda", "dynamic")
    step(case)  # the first step (sets the basis) runs the numpy code
    t1 = time.perf_counter()
    step(case)  # imports numba and loads (or compiles) the kernel
    t2 = time.perf_counter()
    sim1_like(0.002).run()  # loads (or compiles) the closed-loop kernel
    t3 = time.perf_counter()
    print(json.dumps({"setup_s": t1 - t0, "first_compiled_step_s": t2 - t1, "first_compiled_loop_s": t3 - t2,
                      "compiled": bool(case.controller.use_kernel)}))


def bench_kernel(quick: bool) -> dict:
    """What the compiled step costs before it pays: numba import + cache load, and a full
    compilation into an empty cache (full mode only: it takes tens of seconds)."""
    out = {"numba": kernel.AVAILABLE}
    if not kernel.AVAILABLE:
        return out
    import numba

    out["numba_version"] = numba.__version__
    cmd = [*COMMAND, "--kernel-child"]
    env = _single_thread_env()
    subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)  # make sure the cache is filled
    row = json.loads(subprocess.run(cmd, capture_output=True, text=True, check=True, env=env).stdout.splitlines()[-1])
    out["import_and_cache_load_s"] = row["first_compiled_step_s"] + row["first_compiled_loop_s"]
    if not quick:
        import tempfile

        with tempfile.TemporaryDirectory() as cache:
            env["NUMBA_CACHE_DIR"] = cache
            proc = subprocess.run(cmd, capture_output=True, text=True, check=True, env=env)
            row = json.loads(proc.stdout.splitlines()[-1])
            out["compile_from_empty_cache_s"] = row["first_compiled_step_s"] + row["first_compiled_loop_s"]
    return out


# ---------------------------------------------------------------------------- robot loading
#: Configs whose ``build_experiment`` is timed: (label, config under ROOT, overrides); the
#: xArm7 run is panda_tracking's set-up on example-robot-data's xArm7.
LOADING_RUNS = (
    ("panda_tracking (Panda, example-robot-data)", "configs/panda_tracking.yaml", ()),
    ("panda_tracking on the xArm7 (example-robot-data)", "configs/panda_tracking.yaml",
     ("robot.example_robot_data=xarm7", "robot.camera_frame=link7", "robot.locked_joints=[]",
      "robot.q0=[0, -0.5, 0, 0.8, 0, 1.3, 0]")),
    ("paper_sim1_obstacle (planar4, URDF file)", "configs/paper_sim1_obstacle.yaml", ()),
)


def _loading_child(repeats: int) -> None:
    """Subprocess body: time ``build_experiment`` of each LOADING_RUNS entry, first call in
    this process and later calls [s]; print them as JSON."""
    from pbvs_redundant.experiments.build import build_experiment

    rows = []
    for label, config, overrides in LOADING_RUNS:
        path = os.path.join(ROOT, config)
        t0 = time.perf_counter()
        build_experiment(path, overrides)
        first = time.perf_counter() - t0
        later = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            build_experiment(path, overrides)
            later.append(time.perf_counter() - t0)
        rows.append({"run": label, "first_s": first, "later_s": statistics.median(later)})
    print(json.dumps(rows))


def bench_loading(quick: bool) -> dict:
    """``build_experiment`` of example-robot-data arms in a fresh process (first call, then the
    median of later ones), and ``example_robot_data.load``, which every build called before
    the model was parsed directly and geometry loaded only for viewers."""
    import example_robot_data

    repeats = 3 if quick else 10
    cmd = [*COMMAND, "--loading-child", str(repeats)]
    proc = subprocess.run(cmd, capture_output=True, text=True, check=True, env=_single_thread_env())
    builds = json.loads(proc.stdout.splitlines()[-1])
    loads = []
    for name in ("panda", "xarm7"):
        walls = []
        for _ in range(1 if quick else 3):
            t0 = time.perf_counter()
            example_robot_data.load(name)
            walls.append(time.perf_counter() - t0)
        loads.append({"robot": name, "load_s": statistics.median(walls)})
    return {"builds": builds, "example_robot_data_load": loads}


def _loading_lines(loading: dict) -> list[str]:
    lines = [
        "## Building a run (robot loading)",
        "",
        "`build_experiment` in a fresh process: the first call parses the robot's URDF (no meshes:",
        "they are loaded when a viewer or `--html` reads `robot.visual_model`), later calls of the",
        "same robot reuse the parsed model (a copy per run).",
        "",
        "| run | first call [ms] | later calls, median [ms] |",
        "|---|---|---|",
    ]
    for r in loading["builds"]:
        lines.append(f"| {r['run']} | {_fmt(1e3 * r['first_s'])} | {_fmt(1e3 * r['later_s'])} |")
    loads = ", ".join(f"{r['robot']} {_fmt(1e3 * r['load_s'])} ms" for r in loading["example_robot_data_load"])
    lines += [
        "",
        f"Before: every build called `example_robot_data.load` (model, collision and visual "
        f"geometry): {loads} per call, on each build.",
        "",
    ]
    return lines


# ---------------------------------------------------------------------------- adaptation
#: The target of the adaptation issue: the adaptive step at most this times the step without.
ADAPTIVE_STEP_LIMIT = 1.5


def bench_adaptive(quick: bool) -> dict:
    """The Panda step with adaptive dynamics (control/adaptation.py) against the step without.

    The adaptive step is the compiled step and then the regressor term on Pinocchio
    (``PassivityController._adapt``); it is compared with the compiled and the numpy step
    without adaptation; ``regressor`` is the three Pinocchio regressor calls of
    ``Robot.mixed_regressor`` alone.
    """
    from .control.adaptation import ParameterAdaptation

    batches, per_batch = (10, 5) if quick else (61, 10)
    base = make_case("panda", "dynamic")
    robot = base.robot
    payload_joint = robot.model.frames[robot.camera_frame_id].parentJoint
    cases = {}
    for label, joints in (("payload", [payload_joint]), ("all", range(1, robot.model.njoints))):
        case = make_case("panda", "dynamic", robot=robot)
        case.controller.adaptation = ParameterAdaptation(robot, joints, 1.0)
        step(case)
        cases[label] = case
    step(base)
    qd_dot, qd_ddot = 0.3 * base.dq, 0.1 * base.dq
    functions = {
        "step": lambda: step(base),
        "numpy": lambda: step_numpy(base),
        "adaptive_payload": lambda: step(cases["payload"]),
        "adaptive_all": lambda: step(cases["all"]),
        "regressor": lambda: robot.mixed_regressor(base.q, base.dq, qd_dot, qd_ddot),
    }
    t = _time_interleaved(functions, batches, per_batch)
    us = {k: v["median_us"] for k, v in t.items()}
    return {
        "case": "panda/dynamic",
        "step_us": us["step"],
        "numpy_step_us": us["numpy"],
        "adaptive_payload_us": us["adaptive_payload"],
        "adaptive_all_us": us["adaptive_all"],
        "regressor_us": us["regressor"],
        "payload_over_step": us["adaptive_payload"] / us["step"],
        "payload_over_numpy_step": us["adaptive_payload"] / us["numpy"],
        "targets": [
            {
                "target": f"adaptive step (links: payload) <= {ADAPTIVE_STEP_LIMIT:g} x the step without",
                "value": f"{us['adaptive_payload'] / us['step']:.2f} x (numpy code: "
                f"{us['adaptive_payload'] / us['numpy']:.2f} x the numpy step)",
                "met": us["adaptive_payload"] / us["step"] <= ADAPTIVE_STEP_LIMIT,
            }
        ],
    }


def _adaptive_lines(section: dict) -> list[str]:
    return [
        "## Adaptive dynamics (Panda, dynamic null space)",
        "",
        "Median [us] of one controller step; the adaptive one is the compiled step, then the regressor term.",
        "",
        "| step (compiled) | numpy step | adaptive, payload link | adaptive, all links | regressor (3 calls) |",
        "|---|---|---|---|---|",
        f"| {_fmt(section['step_us'])} | {_fmt(section['numpy_step_us'])} | {_fmt(section['adaptive_payload_us'])} | "
        f"{_fmt(section['adaptive_all_us'])} | {_fmt(section['regressor_us'])} |",
        "",
        f"Adaptive (payload) over the compiled step: {section['payload_over_step']:.2f} x; over the numpy "
        f"step: {section['payload_over_numpy_step']:.2f} x.",
    ]


# ---------------------------------------------------------------------------- sim2real
#: The set-up of every sim2real run, and its simulated time [s] (full, quick).
SIM2REAL_CONFIG = "configs/panda_tracking.yaml"
SIM2REAL_DURATION = {"full": 2.0, "quick": 0.3}
#: The rendered camera: MuJoCo draws the eye's image, the detector finds the AprilTag.
_RENDERED = ("plant.engine=mujoco", "camera.model=rendered", "camera.rate=30")
_MARKER = ("target.points=null", "target.marker={family: tag36h11, id: 0, size: 0.1}")
#: (label, overrides of SIM2REAL_CONFIG, rendered resolution or None). The MuJoCo engine runs
#: the sampled loop with control_period = dt = 1 ms, the ideal camera at the control rate.
SIM2REAL_RUNS = (
    ("MuJoCo plant, ideal camera", ("plant.engine=mujoco",), None),
    ("Pinocchio plant, ideal camera", ("plant.engine=pinocchio", "simulation.mode=sampled"), None),
    ("MuJoCo plant, rendered 320x240 at 30 Hz",
     (*_RENDERED, "camera.resolution=[320,240]", "camera.pixel_size=2.75e-5", *_MARKER), "320x240"),
    ("MuJoCo plant, rendered 640x480 at 30 Hz",
     (*_RENDERED, "camera.resolution=[640,480]", "camera.pixel_size=1.375e-5", *_MARKER), "640x480"),
)
#: Targets of the sim2real issue: (run label, x real time at least).
SIM2REAL_TARGETS = (("MuJoCo plant, ideal camera", 5.0), ("MuJoCo plant, rendered 320x240 at 30 Hz", 1.0))


def _sim2real_build(overrides, duration: float):
    from .experiments.build import build_experiment

    return build_experiment(os.path.join(ROOT, SIM2REAL_CONFIG), [*overrides, f"simulation.duration={duration}"])


def _close_view(experiment) -> None:
    if experiment.simulation.view is not None:  # it holds a GL context
        experiment.simulation.view.close()


def _time_frames(experiment, frames: int) -> dict:
    """Median time of one ``RenderedView.render`` and one ``detector.detect`` [ms] at q0, the
    target where it starts (the same image each time)."""
    sim, view = experiment.simulation, experiment.simulation.view
    q0 = sim.q0
    camera_pose = experiment.robot.camera_pose(q0)
    object_pose = sim.world_object_pose
    clock = time.perf_counter
    for _ in range(2):  # the first frames allocate the GL buffers
        view.detector.detect(view.render(0.0, q0, camera_pose, object_pose))
    render, detect, found = [], [], 0
    for _ in range(frames):
        t0 = clock()
        image = view.render(0.0, q0, camera_pose, object_pose)
        t1 = clock()
        detection = view.detector.detect(image)
        t2 = clock()
        render.append(t1 - t0)
        detect.append(t2 - t1)
        found += bool(detection.found)
    totals = [a + b for a, b in zip(render, detect, strict=True)]
    return {"frames": frames, "render_ms": 1e3 * statistics.median(render),
            "detect_ms": 1e3 * statistics.median(detect), "frame_ms": 1e3 * statistics.median(totals),
            "detected": found / frames}


def bench_sim2real(quick: bool) -> dict:
    """The Panda of configs/panda_tracking.yaml on MuJoCo's plant and on Pinocchio's in the
    sampled loop at 1 kHz, ideal camera, and with the rendered camera at two resolutions:
    simulated seconds per wall second, and the time of one render and one detection.

    Each timed run is built afresh (the build is not timed) after a 0.05 s warm-up of the same
    set-up in this process (it loads the compiled functions and starts the GL context); the
    runs are interleaved ``repeats`` times and the median wall time is kept. When no OpenGL
    context can start (``RenderingError``), the rendered runs are left out and the reason kept.
    """
    mode = "quick" if quick else "full"
    duration, repeats, frames = SIM2REAL_DURATION[mode], 1 if quick else 3, 5 if quick else 20
    out = {"config": SIM2REAL_CONFIG, "simulated_s": duration, "repeats": repeats,
           "gl_backend": None, "rendering_error": None, "versions": _sim2real_versions()}
    try:
        # Importing the vision package already raises RenderingError for an unusable MUJOCO_GL.
        from .vision.gl import check_gl

        out["gl_backend"] = check_gl()
    except PbvsError as exc:  # RenderingError, which the vision package defines
        out["rendering_error"] = str(exc)
    runs = [r for r in SIM2REAL_RUNS if r[2] is None or out["rendering_error"] is None]
    walls = {label: [] for label, _, _ in runs}
    rows, frame_rows = {}, []
    for _, overrides, _ in runs:
        warm = _sim2real_build(overrides, 0.05)
        warm.run()
        _close_view(warm)
    for _ in range(repeats):
        for label, overrides, resolution in runs:
            experiment = _sim2real_build(overrides, duration)
            sim = experiment.simulation
            t0 = time.perf_counter()
            result = experiment.run()
            walls[label].append(time.perf_counter() - t0)
            cam = experiment.config.camera
            rows[label] = {
                "name": label,
                "plant": experiment.config.plant.engine,
                "camera": cam.model,
                "resolution": resolution,
                "camera_rate_hz": cam.rate if cam.rate is not None else 1.0 / sim.control_period,
                "mode": sim.mode,
                "dt": sim.dt,
                "control_period": sim.control_period,
                "steps": sim.steps,
                "simulated_s": duration,
                "status": result.status,
                "images": len(sim.view.times) if sim.view is not None else None,
                "detection_rate": result.metadata.get("detection_rate"),
                "median_feature_error_px": result.metadata.get("median_feature_error_px"),
            }
            if resolution is not None and len(walls[label]) == repeats:
                frame_rows.append({"resolution": resolution, **_time_frames(experiment, frames)})
            _close_view(experiment)
    for label, row in rows.items():
        wall = statistics.median(walls[label])
        row.update({"wall_s": wall, "wall_min_s": min(walls[label]), "sim_s_per_wall_s": duration / wall,
                    "wall_us_per_step": wall / row["steps"] * 1e6})
        # Share of the wall time the images take, from the per-frame time measured apart.
        frame = next((f for f in frame_rows if f["resolution"] == row["resolution"]), None)
        row["vision_share"] = (frame["frame_ms"] * 1e-3 * row["camera_rate_hz"] * duration / wall
                               if frame is not None else None)
    out["runs"] = [rows[label] for label, _, _ in runs]
    out["frames"] = frame_rows
    by_name = {r["name"]: r for r in out["runs"]}
    if "MuJoCo plant, ideal camera" in by_name and "Pinocchio plant, ideal camera" in by_name:
        out["mujoco_over_pinocchio_wall"] = (by_name["MuJoCo plant, ideal camera"]["wall_s"]
                                             / by_name["Pinocchio plant, ideal camera"]["wall_s"])
    out["targets"] = _sim2real_targets(out)
    return out


def _sim2real_versions() -> dict:
    import cv2
    import mujoco

    return {"mujoco": mujoco.__version__, "opencv": cv2.__version__}


def _sim2real_targets(section: dict) -> list[dict]:
    by_name = {r["name"]: r for r in section["runs"]}
    out = []
    for label, factor in SIM2REAL_TARGETS:
        target = f"{label}, 1 kHz control: >= {factor:g} x real time"
        if label in by_name:
            value = by_name[label]["sim_s_per_wall_s"]
            out.append({"target": target, "value": f"{value:.2f} x", "met": value >= factor})
        else:
            out.append({"target": target, "value": "not measured (no OpenGL context)", "met": False})
    return out


def _sim2real_lines(section: dict, targets: bool = True) -> list[str]:
    """The section in markdown; its targets too unless they go into the table of every target."""
    lines = [
        "## sim2real (MuJoCo plant, rendered camera)",
        "",
        f"`{section['config']}`, {section['simulated_s']:g} s simulated, the sampled loop with the "
        "controller at 1 kHz (zero-order hold); median wall time of "
        f"{section['repeats']} interleaved run(s), each after a 0.05 s warm-up of the same set-up. "
        f"MuJoCo {section['versions']['mujoco']}, OpenCV {section['versions']['opencv']}, GL backend "
        f"{section['gl_backend'] or 'none'}. vision share: the time of the images (render + detect, "
        "timed apart below) over the run's wall time.",
        "",
        "| run | camera [Hz] | wall [s] | simulated s / wall s | wall per control step [us] | images "
        "| detected | corner error, median [px] | vision share | status |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]

    def opt(x, fmt):
        return "-" if x is None or (isinstance(x, float) and not np.isfinite(x)) else fmt.format(x)

    for r in section["runs"]:
        lines.append(
            f"| {r['name']} | {r['camera_rate_hz']:g} | {_fmt(r['wall_s'], 2)} | {_fmt(r['sim_s_per_wall_s'], 2)} | "
            f"{_fmt(r['wall_us_per_step'])} | {opt(r['images'], '{:d}')} | {opt(r['detection_rate'], '{:.0%}')} | "
            f"{opt(r['median_feature_error_px'], '{:.2f}')} | {opt(r['vision_share'], '{:.0%}')} | {r['status']} |"
        )
    if "mujoco_over_pinocchio_wall" in section:
        lines += ["", f"MuJoCo plant / Pinocchio plant, wall time: {_fmt(section['mujoco_over_pinocchio_wall'], 2)}."]
    if section["rendering_error"] is not None:
        lines += ["", f"Rendered camera not measured: {section['rendering_error']}"]
    if section["frames"]:
        lines += [
            "",
            "One image at q0, median of "
            f"{section['frames'][0]['frames']} (`RenderedView.render`, then `detector.detect`):",
            "",
            "| resolution | render [ms] | detect [ms] | render + detect [ms] | images per second | detected |",
            "|---|---|---|---|---|---|",
        ]
        for f in section["frames"]:
            lines.append(
                f"| {f['resolution']} | {_fmt(f['render_ms'], 2)} | {_fmt(f['detect_ms'], 2)} | "
                f"{_fmt(f['frame_ms'], 2)} | {_fmt(1e3 / f['frame_ms'], 0)} | {f['detected']:.0%} |"
            )
    if targets:
        lines += ["", "| target | value | met |", "|---|---|---|"]
        for t in section["targets"]:
            lines.append(f"| {t['target']} | {t['value']} | {'yes' if t['met'] else 'no'} |")
    lines.append("")
    return lines


def bench_memory(quick: bool) -> dict:
    duration = 1.0 if quick else 60.0
    cmd = [*COMMAND, "--memory-child", str(duration)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True, env=_single_thread_env())
    row = json.loads(out.stdout.strip().splitlines()[-1])
    row.update({"simulated_s": duration, "dt": 1e-3, "record_every": 1})
    return row


# ---------------------------------------------------------------------------- machine and output
def machine() -> dict:
    cpu = platform.processor() or "unknown"
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        load = os.getloadavg()
    except OSError:
        load = (float("nan"),) * 3
    import scipy

    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "load_average_at_start": [round(x, 2) for x in load],
        "python": platform.python_version(),
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pinocchio": pin.__version__,
        "platform": platform.platform(),
        "threads": {v: os.environ.get(v) for v in _THREAD_VARS},
    }


def _fmt(x, digits=1):
    return f"{x:.{digits}f}"


def markdown(results: dict) -> str:
    mach = results["machine"]
    lines = [
        "# Benchmark results",
        "",
        f"Measured on {mach['cpu']}, {mach['cores']} cores (load average at start "
        f"{mach['load_average_at_start']}: other processes share the machine, so compare the "
        f"ratios, taken in one run), Python {mach['python']}, numpy {mach['numpy']}, "
        f"Pinocchio {mach['pinocchio']}, single-threaded BLAS. Mode: {results['mode']}. "
        "Produced by `python -m pbvs_redundant.bench`.",
        "",
        "## One controller step (q, dq, features, g_bar) -> (tau, u_e)",
        "",
        "Median over batches [us] (best batches: the ratio of the fastest batches, the least "
        "disturbed by other processes). step: `PassivityController.step` (compiled kernel when numba "
        "is installed); numpy code: the same step with the kernel off (the fallback: "
        "`Robot.update` and `compute`); floor: the Pinocchio calls of `Robot.dynamics_pass` alone; "
        "plain numpy: the same step written "
        "plainly (`bench.reference_step`: inv, pinv, SVD null space, inv(J_e), loop-built image "
        "Jacobian), which equals the package's step to 1e-9 (tests/test_bench.py).",
        "",
        "| case | n | m | r | step | numpy code | floor | step / floor | (best batches) | plain numpy | plain / step |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in results["steps"]:
        lines.append(
            f"| {r['case']} | {r['n']} | {r['m']} | {r['r']} | {_fmt(r['step_us'])} | "
            f"{_fmt(r['numpy_step_us'])} | {_fmt(r['floor_us'])} | {_fmt(r['step_over_floor'], 2)} | "
            f"{_fmt(r['step_over_floor_best_batches'], 2)} | {_fmt(r['reference_us'])} | "
            f"{_fmt(r['reference_over_step'], 2)} |"
        )
    lines.append("")
    lines.append(f"Compiled kernel used: {all(r['compiled'] for r in results['steps'])}. Objective: "
                 f"{results['steps'][0]['objective']} (K_2nd = 1); estimator: linearized image estimate "
                 "from 4 points; the basis is committed at every step as in a running loop.")
    checks = results["steps"]
    lines.append("")
    lines.append(
        "Input checks inside the step (shapes and types of q, dq, the features and g_bar, timed alone): "
        + ", ".join(f"{r['case']} {_fmt(r['input_checks_us'], 2)} us ({100 * r['input_checks_share']:.1f} %)"
                    for r in checks)
        + " of the step; the finiteness test runs inside the compiled call."
    )
    lines += [
        "",
        "## Simulation speed (RK4, controller at every stage, every step recorded)",
        "",
        "loop: `compiled` is the closed loop of `simulation/compiled.py` and `compiled/loop.py` "
        "(per RK4 stage the Pinocchio pass "
        "and one compiled call); `python` is the reference loop of `Simulation.run`, with the "
        "compiled controller step or with the numpy code. Each run follows a 0.05 s warm-up of the "
        "same set-up in the same process.",
        "",
        "| run | loop | simulated [s] | dt [s] | wall [s] | simulated s / wall s | wall per step [us] | status |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results["simulations"]:
        lines.append(
            f"| {r['name']} | {r.get('loop', 'python')} | {r['simulated_s']:g} | {r['dt']:g} | "
            f"{_fmt(r['wall_s'], 2)} | {_fmt(r['sim_s_per_wall_s'], 2)} | {_fmt(r['wall_us_per_step'])} | "
            f"{r['status']} |"
        )
    lines += [
        "",
        "## Scaling with the number of joints (dynamic null space, joint-limit or posture objective)",
        "",
        "| n | m | r | arm | step [us] | numpy code [us] | floor [us] | step / floor |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results["scaling"]:
        lines.append(
            f"| {r['n']} | {r['m']} | {r['r']} | {r['robot']} | {_fmt(r['step_us'])} | "
            f"{_fmt(r['numpy_step_us'])} | {_fmt(r['floor_us'])} | {_fmt(r['step_over_floor'], 2)} |"
        )
    sc = results["scaling_ratio_n30_over_n7"]
    lines += ["", f"Step at n = 30 / step at n = 7: {_fmt(sc, 2)}.", ""]
    mem = results["memory"]
    lines += [
        "## Memory",
        "",
        f"Panda tracking, {mem['simulated_s']:g} s at dt = {mem['dt']:g} s, every step recorded "
        f"({mem['samples']} samples, {_fmt(mem['recorded_mib'])} MiB of arrays): peak RSS "
        f"{_fmt(mem['peak_rss_mib'])} MiB ({_fmt(mem['rss_before_run_mib'])} MiB after imports and "
        f"model loading), wall {_fmt(mem['wall_s'], 1)} s, status {mem['status']}.",
        "",
        "## Cost of the compiled kernel",
        "",
        _kernel_line(results["kernel"]),
        "",
        *(_loading_lines(results["loading"]) if "loading" in results else []),
        *(_sim2real_lines(results["sim2real"], targets=False) if "sim2real" in results else []),
        *(["", *_adaptive_lines(results["adaptive"]), ""] if "adaptive" in results else []),
        "## Targets (issue 5)",
        "",
        "| target | value | met |",
        "|---|---|---|",
    ]
    for t in results["targets"]:
        lines.append(f"| {t['target']} | {t['value']} | {'yes' if t['met'] else 'no'} |")
    lines.append("")
    return "\n".join(lines)


def _kernel_line(k: dict) -> str:
    if not k.get("numba"):
        return "numba is not installed: every number above is the numpy code."
    text = (f"numba {k['numba_version']}: importing numba and loading the cached kernels (the "
            f"controller step and the closed loop) costs {_fmt(k['import_and_cache_load_s'], 2)} s once per process")
    if "compile_from_empty_cache_s" in k:
        text += (f"; compiling them into an empty cache (once per install) "
                 f"{_fmt(k['compile_from_empty_cache_s'], 1)} s")
    return text + "."


def targets(results: dict) -> list[dict]:
    steps = {r["case"]: r for r in results["steps"]}
    sims = {r["name"]: r for r in results["simulations"]}
    panda = max(steps["panda/dynamic"]["step_over_floor"], steps["panda/svd"]["step_over_floor"])
    planar = max(steps["planar/dynamic"]["step_us"], steps["planar/svd"]["step_us"])
    out = [
        {"target": "Panda step <= 3 x floor", "value": f"{panda:.2f} x", "met": panda <= 3.0},
        {"target": "planar step <= 30 us", "value": f"{planar:.1f} us", "met": planar <= 30.0},
        {"target": "Sim I >= 10 x real time",
         "value": f"{sims['sim1_like_planar']['sim_s_per_wall_s']:.2f} x",
         "met": sims["sim1_like_planar"]["sim_s_per_wall_s"] >= 10.0},
        {"target": "Panda tracking >= real time",
         "value": f"{sims['panda_tracking']['sim_s_per_wall_s']:.2f} x",
         "met": sims["panda_tracking"]["sim_s_per_wall_s"] >= 1.0},
        {"target": "step(n = 30) <= 4 x step(n = 7)", "value": f"{results['scaling_ratio_n30_over_n7']:.2f} x",
         "met": results["scaling_ratio_n30_over_n7"] <= 4.0},
        {"target": "60 s Panda recording < 500 MB", "value": f"{results['memory']['peak_rss_mib']:.0f} MiB",
         "met": results["memory"]["peak_rss_mib"] < 500.0},
    ]
    if results["mode"] == "quick":
        out[-1]["target"] = f"{results['memory']['simulated_s']:g} s Panda recording (quick) < 500 MB"
    if "loading" in results:  # issue 11: an example-robot-data arm, after the first call
        later = max(r["later_s"] for r in results["loading"]["builds"] if "example-robot-data" in r["run"])
        out.append({"target": "build_experiment of an example-robot-data arm <= 20 ms (later calls)",
                    "value": f"{1e3 * later:.1f} ms", "met": later <= 0.020})
    if "sim2real" in results:
        out += results["sim2real"]["targets"]
    if "adaptive" in results:
        out += results["adaptive"]["targets"]
    return out


def plot_scaling(rows: list[dict], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import matplotlib.ticker

    n = np.array([r["n"] for r in rows], float)
    fig, ax = plt.subplots(figsize=(5.0, 3.6))
    ax.loglog(n, [r["step_us"] for r in rows], "o-", label="controller step")
    if all("numpy_step_us" in r for r in rows):
        ax.loglog(n, [r["numpy_step_us"] for r in rows], "^-", label="numpy code (no numba)")
    ax.loglog(n, [r["floor_us"] for r in rows], "s--", label="Pinocchio floor")
    ax.loglog(n, [r["step_us"] for r in rows if r["n"] == 7] * (n / 7.0), ":", color="gray", label="~ n")
    ax.set_xlabel("joints n")
    ax.set_ylabel("time per step [us]")
    ax.set_xticks(n, [str(int(x)) for x in n])
    ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
    ax.legend()
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title("Step cost of generated serial chains")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def run_benchmark(quick: bool = False, out: str = "benchmarks") -> dict:
    """Run every part, write results.json, results.md and scaling.png into ``out``."""
    os.makedirs(out, exist_ok=True)
    results = {"mode": "quick" if quick else "full", "machine": machine()}
    results["steps"] = bench_steps(quick)
    results["scaling"] = bench_scaling(quick)
    by_n = {r["n"]: r["step_us"] for r in results["scaling"]}
    results["scaling_ratio_n30_over_n7"] = by_n[30] / by_n[7]
    results["simulations"] = bench_simulations(quick)
    results["memory"] = bench_memory(quick)
    results["kernel"] = bench_kernel(quick)
    results["loading"] = bench_loading(quick)
    results["sim2real"] = bench_sim2real(quick)
    results["adaptive"] = bench_adaptive(quick)
    results["targets"] = targets(results)
    with open(os.path.join(out, "results.json"), "w") as fh:
        json.dump(results, fh, indent=2)
    with open(os.path.join(out, "results.md"), "w") as fh:
        fh.write(markdown(results))
    plot_scaling(results["scaling"], os.path.join(out, "scaling.png"))
    return results


def _single_thread_env() -> dict:
    env = dict(os.environ)
    env.update({v: "1" for v in _THREAD_VARS})
    env["PBVS_BENCH_CHILD"] = "1"
    return env


def exec_single_threaded(argv) -> None:
    """Re-execute this process as ``python -m pbvs_redundant.bench argv`` with single-threaded
    BLAS, unless it is that process already (the package imported numpy before any code here
    could set the thread variables)."""
    if all(os.environ.get(v) == "1" for v in _THREAD_VARS) and os.environ.get("PBVS_BENCH_CHILD"):
        return
    os.execve(sys.executable, [*COMMAND, *argv], _single_thread_env())


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m pbvs_redundant.bench", description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="few repetitions and short runs (a smoke test)")
    parser.add_argument("--out", default=None, help="output folder (default: benchmarks)")
    parser.add_argument("--memory-child", type=float, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--kernel-child", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--loading-child", type=int, default=None, help=argparse.SUPPRESS)
    parser.add_argument("--loading-only", action="store_true",
                        help="only time building runs (robot loading); print it, write nothing")
    parser.add_argument("--sim2real-only", action="store_true",
                        help="only the sim2real section; print it, and write sim2real.json into --out if "
                        "given (never results.md)")
    parser.add_argument("--adaptive-only", action="store_true",
                        help="only the adaptive-dynamics step timing; print it, write nothing")
    args = parser.parse_args(argv)
    if args.adaptive_only:
        section = bench_adaptive(args.quick)
        print("\n".join(_adaptive_lines(section)))
        for target in section["targets"]:
            print(f"target: {target['target']}: {target['value']} ({'met' if target['met'] else 'not met'})")
        return 0
    if args.kernel_child:
        _kernel_child()
        return 0
    if args.loading_child is not None:
        _loading_child(args.loading_child)
        return 0
    if args.loading_only:
        print("\n".join(_loading_lines(bench_loading(args.quick))))
        return 0
    if args.sim2real_only:
        section = bench_sim2real(args.quick)
        if args.out is not None:
            os.makedirs(args.out, exist_ok=True)
            with open(os.path.join(args.out, "sim2real.json"), "w") as fh:
                json.dump({"mode": "quick" if args.quick else "full", "machine": machine(), "sim2real": section},
                          fh, indent=2)
        print("\n".join(_sim2real_lines(section)))
        return 0
    if args.memory_child is not None:
        _memory_child(args.memory_child)
        return 0
    results = run_benchmark(args.quick, args.out if args.out is not None else "benchmarks")
    print(markdown(results))
    return 0


if __name__ == "__main__":
    exec_single_threaded(sys.argv[1:])
    sys.exit(main())
