"""From a validated experiment config to the objects of one run, and ``simulate``.

Data flows one way: config -> robot, camera, target, estimator -> controller ->
``Simulation`` -> ``Result`` (with the resolved config in ``result.metadata["config"]``).
Errors raised by the core while building are re-raised as ``ConfigError`` under the key
path of the section that caused them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .camera import PinholeCamera
from .config import ExperimentConfig, as_config, build_robot, wrap_errors
from .controller import PassivityController
from .estimator import ExactEstimator, ImageEstimator
from .exceptions import SimulationError
from .gains import Gains
from .obstacles import Wall
from .result import Result
from .robot import Robot
from .se3 import error_vector, make_pose
from .simulation import Simulation
from .target import CircleMotion, LineMotion, Motion, StaticMotion, check_feature_points
from .tasks import (
    JointLimitObjective,
    ManipulabilityObjective,
    PostureObjective,
    SecondaryObjective,
)

__all__ = ["Experiment", "build_experiment", "build_robot", "pose", "simulate"]


@dataclass
class Experiment:
    """Everything one configured run needs, built and checked, not yet run.

    Attributes:
        config: The validated config it was built from.
        robot, camera, estimator, gains, controller, motion: The core objects.
        objective: The secondary objective H(q), or None.
        obstacles: Walls whose distance to the arm is recorded.
        disturbance: tau_d(t) -> (n,) [N m], or None.
        simulation: The ``Simulation``, ready to ``run``.
    """

    config: ExperimentConfig
    robot: Robot
    camera: PinholeCamera
    estimator: ImageEstimator | ExactEstimator
    gains: Gains
    objective: SecondaryObjective | None
    controller: PassivityController
    motion: Motion
    obstacles: list[Wall]
    disturbance: Callable[[float], np.ndarray] | None
    simulation: Simulation

    def run(self, progress=False) -> Result:
        """Run the simulation; the config goes into ``result.metadata["config"]``.

        A run that stops early raises the core's ``SimulationError`` with ``.result`` set
        (that result carries the config too).
        """
        try:
            result = self.simulation.run(progress=progress)
        except SimulationError as exc:
            if exc.result is not None:
                _annotate(exc.result, self.config)
            raise
        return _annotate(result, self.config)


def _annotate(result: Result, config: ExperimentConfig) -> Result:
    result.metadata["name"] = config["name"]
    result.metadata["config"] = config
    return result


def pose(spec: dict) -> pin.SE3:
    """The SE3 of a config pose ``{position, rpy}`` (rpy as ``pinocchio.rpy.rpyToMatrix``)."""
    return make_pose(spec["position"], spec.get("rpy", (0.0, 0.0, 0.0)))


def build_motion(spec: dict) -> Motion:
    """The target motion of ``target.motion``."""
    duration = math.inf if spec.get("duration") is None else spec["duration"]
    if spec["type"] == "line":
        return LineMotion(spec["velocity"], spec["angular_velocity"], duration)
    if spec["type"] == "circle":
        return CircleMotion(
            spec["radius"],
            spec["angular_rate"],
            spec["axis"],
            spec["start_direction"],
            spec["spin"],
            duration,
        )
    return StaticMotion()


def build_disturbance(spec: dict, n: int) -> Callable[[float], np.ndarray] | None:
    """tau_d(t) (n,) [N m] of ``disturbance``: constant or step on [start, end), or a sinusoid."""
    if spec["type"] == "none":
        return None
    amplitude = np.broadcast_to(np.asarray(spec["amplitude"], dtype=float), (n,)).copy()
    start = spec["start"]
    end = math.inf if spec.get("end") is None else spec["end"]
    zero = np.zeros(n)
    if spec["type"] == "sinusoid":
        omega, phase = 2.0 * math.pi * spec["frequency"], spec["phase"]

        def sinusoid(t: float) -> np.ndarray:
            return amplitude * math.sin(omega * (t - start) + phase) if start <= t < end else zero

        return sinusoid

    def constant(t: float) -> np.ndarray:
        return amplitude if start <= t < end else zero

    return constant


def build_objective(spec: dict, robot: Robot) -> SecondaryObjective | None:
    """The secondary objective H(q) of ``secondary``."""
    with wrap_errors("secondary"):
        if spec["type"] == "posture":
            return PostureObjective(robot, spec["q_ref"])
        if spec["type"] == "manipulability":
            return ManipulabilityObjective(robot)
        if spec["type"] == "joint_limits":
            return JointLimitObjective(robot, spec["margin"])
    return None


def build_experiment(config, overrides: Iterable[str] | None = None) -> Experiment:
    """Validate ``config`` (a path, a mapping, or a loaded config) and build every object."""
    cfg = as_config(config, overrides)
    robot = build_robot(cfg)
    cam = cfg["camera"]
    with wrap_errors("camera"):
        camera = PinholeCamera(cam["focal_length"], cam["optical_axis"], cam["image_size"])
    with wrap_errors("target.points"):
        points = check_feature_points(cfg["target"]["points"])
    est = cfg["estimator"]
    with wrap_errors("estimator"):
        if est["type"] == "image":
            estimator = ImageEstimator(camera, points, iterations=est["iterations"])
        else:
            estimator = ExactEstimator(camera, points)
    ctrl = cfg["controller"]
    with wrap_errors("controller"):
        gains = Gains.create(
            robot.n,
            K_xi=ctrl["K_xi"],
            K_c=ctrl["K_c"],
            K_e=ctrl["K_e"],
            W_c=ctrl["W_c"],
            W_e=ctrl["W_e"],
            inertia_shaped=ctrl["inertia_shaped_damping"],
        )
    objective = build_objective(cfg["secondary"], robot)
    reference = pose(cfg["reference"])
    with wrap_errors("secondary.gain"):
        controller = PassivityController(
            robot,
            gains,
            reference,
            estimator,
            ctrl["nullspace"],
            objective,
            cfg["secondary"]["gain"],
            ctrl["condition_limit"],
            secondary_direction=cfg["secondary"].get("direction", "projected"),
        )
    with wrap_errors("target.motion"):
        motion = build_motion(cfg["target"]["motion"])
    with wrap_errors("obstacles"):
        obstacles = [Wall(o["point"], o["normal"], o["name"], o["size"]) for o in cfg["obstacles"]]
    disturbance = build_disturbance(cfg["disturbance"], robot.nv)
    object_pose = pose(cfg["target"]["initial_pose"])
    estimate_pose = pose(est["initial_pose"])
    d_inv = reference.inverse()
    for key, g, what in (
        ("target.initial_pose", object_pose, "the target at t = 0"),
        ("estimator.initial_pose", estimate_pose, "the initial estimate"),
    ):
        with wrap_errors(key):
            camera.check_view(g, points, what)
            robot.check_task_plane(error_vector(d_inv * g), f"{what} (relative to the reference)")
    sim_cfg = cfg["simulation"]
    with wrap_errors("robot.q0"):
        q0 = robot.check_configuration(cfg["robot"]["q0"], "q0")
    with wrap_errors("simulation"):
        simulation = Simulation(
            robot,
            controller,
            camera,
            points,
            q0,
            object_pose,
            estimate_pose,
            motion,
            duration=sim_cfg["duration"],
            dt=sim_cfg["dt"],
            dq0=cfg["robot"]["dq0"],
            disturbance=disturbance,
            obstacles=obstacles,
            record_every=sim_cfg["record_every"],
        )
    return Experiment(
        cfg,
        robot,
        camera,
        estimator,
        gains,
        objective,
        controller,
        motion,
        obstacles,
        disturbance,
        simulation,
    )


def simulate(config, overrides: Iterable[str] | None = None, progress=False) -> Result:
    """Run one experiment: ``config`` is a YAML path, a mapping, or a loaded config.

    Relative paths in a mapping (``robot.urdf``) are taken relative to the working folder;
    in a file, relative to the file's folder.

    Args:
        config: The experiment.
        overrides: ``"key.path=value"`` strings applied before validation.
        progress: True for a progress bar on stderr (runs longer than a second).

    Returns:
        The ``Result``; ``result.metadata["config"]`` holds the resolved config.
    """
    return build_experiment(config, overrides).run(progress=progress)
