"""The compiled closed loop (simulation/compiled.py, compiled/loop.py) against the Python loop it replaces."""

import numpy as np
import pinocchio as pin
import pytest
from helpers import PANDA_Q0, build_run

import pbvs_redundant as pb
from pbvs_redundant.compiled import step as kernel
from pbvs_redundant.simulation import compiled as compiled_loop

needs_numba = pytest.mark.skipif(not kernel.AVAILABLE, reason="numba is not installed")

PLANAR_Q0 = [0.35, 0.52, 0.35, 0.0]
PLANAR_REF = np.array([0.6, 0.3, -0.2, 0.1])


def _both(build):
    """(compiled-loop result, Python-loop result) of two identical simulations."""
    fast, slow = build(), build()
    assert compiled_loop.applicable(fast)
    slow.compiled_loop = False
    return _run(fast), _run(slow)


def _run(sim):
    try:
        return sim.run()
    except pb.SimulationError as exc:
        return exc.result


def _same(a, b, tol=1e-9):
    assert a.status == b.status and a.message == b.message
    assert a.metadata["warnings"] == b.metadata["warnings"]
    assert set(a.arrays) == set(b.arrays)
    for name in a.arrays:
        x, y = np.asarray(a[name], float), np.asarray(b[name], float)
        assert x.shape == y.shape, name
        nan = np.isnan(x)
        assert np.array_equal(nan, np.isnan(y)), name
        scale = max(1.0, float(np.abs(x[~nan]).max(initial=0.0)))
        assert np.allclose(x[~nan], y[~nan], rtol=0, atol=tol * scale), (name, np.abs(x[~nan] - y[~nan]).max())
    # The run-wide extrema (tracked at every step by each loop) agree too.
    ea, eb = a.run_extrema(), b.run_extrema()
    assert ea.keys() == eb.keys() and ea["evaluations"] == eb["evaluations"]
    for key in ea:
        # The balance residual is a difference of terms ~V(0): compare it on that scale.
        scale = abs(a["V"][0]) if key == "energy_balance_residual" else max(1.0, np.max(np.abs(ea[key])))
        np.testing.assert_allclose(ea[key], eb[key], rtol=0, atol=100 * tol * scale, err_msg=key)


@needs_numba
def test_line_motion_with_an_obstacle_and_the_image_estimate(planar):
    wall = pb.Wall([1.8, 0.9, 0.0], [-1.0, 0.0, 0.0], name="wall", size=(2.2, 0.5))

    def build():
        return build_run(
            planar, PLANAR_Q0, optical_axis="-z", depth=0.6, estimator="image",
            objective=pb.PostureObjective(planar, PLANAR_REF), secondary_gain=2.0, duration=0.4,
            motion=pb.LineMotion([0.0, -0.2, 0.0], [0.0, 0.0, 0.5], duration=0.2), obstacles=[wall],
        )

    fast, slow = _both(build)
    assert fast.status == "complete" and len(fast["t"]) == 401
    _same(fast, slow)
    assert "min_obstacle_distance" in fast.arrays


@needs_numba
def test_panda_circle_joint_limits_and_recording_every_third_step(panda):
    gains = pb.Gains.create(7, K_xi=20.0, K_c=[40, 40, 40, 10, 10, 10], K_e=20.0, W_c=1.0, W_e=1.0,
                            inertia_shaped=True)

    def build():
        return build_run(panda, PANDA_Q0, estimator="image", gains=gains, objective=pb.JointLimitObjective(panda),
                         secondary_gain=1.0, duration=0.3, motion=pb.CircleMotion(0.05, 1.0, spin=[0, 0, 0.3]),
                         record_every=3)

    fast, slow = _both(build)
    assert len(fast["t"]) == 101 and fast["t"][-1] == pytest.approx(0.3)
    _same(fast, slow)


@needs_numba
@pytest.mark.parametrize("null_space", ["dynamic", "svd"])
def test_exact_estimator_with_a_disturbance_keeps_the_energy_balance(planar, null_space):
    def build():
        return build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.6, null_space=null_space,
                         objective=pb.PostureObjective(planar, PLANAR_REF), secondary_gain=1.0, duration=0.3,
                         disturbance=lambda t: 0.5 * np.sin(7.0 * t) * np.ones(4))

    fast, slow = _both(build)
    _same(fast, slow)
    assert fast.metrics()["relative_energy_balance_residual"] < 1e-6


@needs_numba
def test_a_divergence_stops_both_loops_at_the_same_step(planar):
    gains = pb.Gains.create(4, K_xi=5e4, K_c=[200, 200, 100, 100, 100, 200], K_e=50.0, W_c=0.1, W_e=1.0)

    def build():
        return build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.6, gains=gains, duration=0.2, dt=5e-3)

    fast, slow = _both(build)
    assert fast.status == slow.status == "diverged"
    assert fast.message == slow.message and len(fast["t"]) == len(slow["t"]) >= 2
    # The sample where the run blew up amplifies rounding without bound: compare the ones before.
    for name in ("q", "dq", "tau", "V", "e_c"):
        assert np.allclose(fast[name][:-1], slow[name][:-1], rtol=1e-9, atol=1e-12), name


@needs_numba
def test_a_singular_stop_and_the_warning_match(planar):
    probe = build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.81, duration=0.05).run()
    middle = float(np.median(probe.condition_number))

    def build():
        sim = build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.81, duration=0.05,
                        condition_warning=float(np.min(probe.condition_number)) * 0.999)
        sim.controller.condition_limit = middle
        return sim

    with pytest.warns(pb.SingularityWarning):
        fast, slow = _both(build)
    assert fast.status == "singular" and 1 < len(fast["t"]) < 51
    assert fast.metadata["warnings"]
    _same(fast, slow)


def test_where_the_compiled_loop_applies(planar, panda):
    from helpers import PLANAR_URDF

    sim = build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.6)
    assert compiled_loop.applicable(sim) == kernel.AVAILABLE
    sim.controller.use_kernel = False
    assert not compiled_loop.applicable(sim)
    other_plant = build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.6,
                            plant=pb.Robot.from_urdf(PLANAR_URDF, "camera", task_axes=["vx", "vy", "wz"]))
    assert not compiled_loop.applicable(other_plant)
    python_objective = build_run(panda, PANDA_Q0, objective=pb.CustomObjective(panda, lambda q: -q), secondary_gain=1.0)
    assert not compiled_loop.applicable(python_objective)
    manipulability = build_run(panda, PANDA_Q0, objective=pb.ManipulabilityObjective(panda), secondary_gain=1.0)
    assert compiled_loop.applicable(manipulability) == kernel.AVAILABLE  # the compiled step evaluates it
    refined = build_run(panda, PANDA_Q0, estimator="image", iterations=2)
    assert not compiled_loop.applicable(refined)


@needs_numba
def test_se3_exponential_and_inverse_jacobian():
    """exp against pin.exp6; dexp^-1 against d/ds log(exp(xi) exp(s x)) by central differences,
    and against pin.Jlog6 (whose small-angle branch is ~2e-10 off near |xi| = 1e-3)."""
    from pbvs_redundant.compiled import se3

    rng = np.random.default_rng(3)
    for scale in (1e-9, 1e-5, 1e-3, 0.05, 0.3):
        xi = scale * rng.standard_normal(6)
        H = np.empty((4, 4))
        se3.exp6(xi, H)
        assert np.allclose(H, pin.exp6(xi).homogeneous, rtol=0, atol=1e-15)
        x = rng.standard_normal(6)
        out = np.empty(6)
        se3.dexp_inv(xi, x, out)
        s = 1e-6
        E = pin.exp6(xi)
        fd = (pin.log6(E * pin.exp6(s * x)).vector - pin.log6(E * pin.exp6(-s * x)).vector) / (2 * s)
        assert np.allclose(out, fd, rtol=0, atol=1e-9), scale
        assert np.allclose(out, pin.Jlog6(E) @ x, rtol=0, atol=1e-9), scale


@pytest.mark.parametrize(
    "motion",
    [
        pb.StaticMotion(),
        pb.LineMotion([0, -0.2, 0], [0, 0, 0], 5.0),
        pb.LineMotion([0, -0.2, 0.1], [0.1, 0, 0.5], 5.0),
        pb.CircleMotion(0.05, 1.0),
        pb.CircleMotion(0.05, 1.0, duration=2.0, spin=[0.1, 0.2, 0.3]),
        pb.CallableMotion(lambda t: pin.SE3(pin.exp3(np.array([0, 0, 0.2 * t])), np.array([0.1 * t, 0, 0]))),
    ],
)
def test_motion_tables_equal_the_pose_and_velocity_at_each_time(motion):
    initial = pb.make_pose([0.3, 0.1, 0.5], [0.1, 0.2, 0.3])
    times = np.array([0.0, 0.37, 2.0, 2.5, 5.0, 7.0])
    H, V = motion.poses_and_velocities(times, initial)
    for i, t in enumerate(times):
        pose, velocity = motion.pose_and_velocity(t, initial)
        assert np.allclose(H[i], motion.pose(t, initial).homogeneous, rtol=0, atol=1e-14)
        assert np.allclose(pose.homogeneous, H[i], rtol=0, atol=1e-14)
        assert np.allclose(V[i], motion.body_velocity(t, initial), rtol=0, atol=1e-9)
        assert np.allclose(velocity, V[i], rtol=0, atol=1e-14)
