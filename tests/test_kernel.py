"""The compiled step (compiled/step.py) against the numpy code it replaces, and the numpy fallback."""

import numpy as np
import pinocchio as pin
import pytest
from helpers import PANDA_Q0, PAPER_K_C, SQUARE, build_run, random_state

import pbvs_redundant as pb
from pbvs_redundant.compiled import step as kernel

needs_numba = pytest.mark.skipif(not kernel.AVAILABLE, reason="numba is not installed")


def _controller(robot, null_space, estimator, direction, objective, inertia_shaped=False):
    sign = -1.0 if robot.m == 3 else 1.0
    cam = pb.PinholeCamera(0.01, "-z" if sign < 0 else "+z")
    est = pb.ImageEstimator(cam, SQUARE) if estimator == "image" else pb.ExactEstimator()
    if inertia_shaped:
        gains = pb.Gains.create(robot.n, K_xi=20.0, K_c=PAPER_K_C, K_e=50, W_c=0.1, W_e=1.0, inertia_shaped=True)
    else:
        gains = pb.Gains.create(robot.n, K_xi=np.linspace(10, 30, robot.n), K_c=PAPER_K_C, K_e=50, W_c=0.1, W_e=1.0)
    ctrl = pb.PassivityController(
        robot, gains, pb.make_pose([0, 0, sign * 0.6]), est, null_space, objective, 1.5,
        secondary_direction=direction,
    )
    return ctrl, sign


def _outputs_match(a, b, tol=1e-9):
    for field in a._fields:
        x, y = getattr(a, field), getattr(b, field)
        if field == "extended":
            for g in x._fields:
                u, v = np.asarray(getattr(x, g), float), np.asarray(getattr(y, g), float)
                assert u.shape == v.shape, g
                assert np.allclose(u, v, rtol=0, atol=tol * max(1.0, np.abs(u).max(initial=0))), g
            continue
        u, v = np.asarray(x, float), np.asarray(y, float)
        if np.all(np.isnan(u)):
            assert np.all(np.isnan(v)), field
            continue
        assert np.allclose(u, v, rtol=0, atol=tol * max(1.0, np.abs(u).max(initial=0))), field


@needs_numba
@pytest.mark.parametrize("direction", ["projected", "paper"])
@pytest.mark.parametrize("estimator", ["image", "exact"])
@pytest.mark.parametrize("null_space", ["dynamic", "svd"])
@pytest.mark.parametrize("robot_name", ["planar", "panda", "planar6", "chain9"])
def test_compiled_step_equals_numpy_step(robot_name, null_space, estimator, direction, request):
    robot = request.getfixturevalue(robot_name)
    objective = pb.PostureObjective(robot, robot.neutral()) if robot.m == 3 else pb.JointLimitObjective(robot, 0.4)
    ctrl, sign = _controller(robot, null_space, estimator, direction, objective)
    rng = np.random.default_rng(5)
    for trial in range(3):
        q, dq = random_state(robot, 50 + trial)
        g_bar = pb.make_pose([0.02, -0.01, sign * 0.62], [0, 0, 0.1] if robot.m == 3 else [0.05, -0.03, 0.1])
        g_co = pb.make_pose([0.01, 0.02, sign * 0.6], [0, 0, -0.1])
        state = robot.update(q, dq)
        meas = ctrl.estimator.measure(g_co)
        ctrl.use_kernel = False
        ctrl.reset()
        ctrl.compute(state, meas, g_bar)  # the first step sets the basis (numpy code, by design)
        # A nearby state: the basis must be aligned to the previous one.
        q2 = pin.integrate(robot.model, q, 1e-2 * rng.standard_normal(robot.nv))
        state2 = robot.update(q2, dq)
        previous = ctrl._previous_basis
        ref = ctrl.compute(state2, meas, g_bar, commit=False)
        ctrl.use_kernel = True
        out = ctrl._compute_compiled(state2, meas, g_bar, commit=False)
        assert out is not None, "the compiled step declined a regular state"
        assert ctrl._previous_basis is previous
        _outputs_match(ref, out)


@needs_numba
def test_compiled_step_inertia_shaped_and_zero_redundancy(panda):
    ctrl, _ = _controller(panda, "dynamic", "image", "projected", pb.ManipulabilityObjective(panda), True)
    q, dq = random_state(panda, 3)
    state = panda.update(q, dq)
    g_bar, meas = pb.make_pose([0.01, 0, 0.61], [0.02, 0, 0.1]), ctrl.estimator.measure(pb.make_pose([0, 0.01, 0.6]))
    ctrl.use_kernel = False
    ctrl.compute(state, meas, g_bar)
    ref = ctrl.compute(state, meas, g_bar)
    ctrl.use_kernel = True
    _outputs_match(ref, ctrl.compute(state, meas, g_bar))
    ur5 = pb.Robot.from_example_robot_data("ur5", "tool0")
    ctrl, _ = _controller(ur5, "dynamic", "exact", "projected", None)
    state = ur5.update(np.array([0.3, -1.2, 1.4, -1.5, -1.4, 0.2]), np.full(6, 0.1))
    ctrl.use_kernel = False
    ctrl.compute(state, pb.make_pose([0, 0, 0.6]), pb.make_pose([0, 0.01, 0.6]))
    ref = ctrl.compute(state, pb.make_pose([0, 0, 0.6]), pb.make_pose([0, 0.01, 0.6]))
    ctrl.use_kernel = True
    out = ctrl.compute(state, pb.make_pose([0, 0, 0.6]), pb.make_pose([0, 0.01, 0.6]))
    assert out.extended.basis.shape == (0, 6)
    _outputs_match(ref, out)


@needs_numba
def test_compiled_step_leaves_singular_postures_to_the_numpy_code(planar):
    ctrl, _ = _controller(planar, "dynamic", "exact", "projected", None)
    ctrl.compute(planar.update(np.array([0.3, 0.5, 0.4, 0.0]), np.zeros(4)), pb.make_pose([0, 0, -0.6]),
                 pb.make_pose([0, 0, -0.6]))
    ctrl.condition_limit = 1e3
    state = planar.update(np.zeros(4), np.zeros(4))  # stretched arm
    assert ctrl._compute_compiled(state, pb.make_pose([0, 0, -0.6]), pb.make_pose([0, 0, -0.6]), True) is None
    with pytest.raises(pb.SingularityError, match="exceeds the limit"):
        ctrl.compute(state, pb.make_pose([0, 0, -0.6]), pb.make_pose([0, 0, -0.6]))


@pytest.mark.parametrize("use_kernel", [False, True])
def test_simulation_is_the_same_with_and_without_the_kernel(panda, use_kernel):
    """The numpy fallback runs a whole simulation; with numba the compiled one gives the same."""
    gains = pb.Gains.create(7, K_xi=10.0, K_c=[40, 40, 40, 10, 10, 10], K_e=20.0, W_c=1.0, W_e=1.0)

    def run(flag):
        sim = build_run(panda, PANDA_Q0, estimator="image", gains=gains, objective=pb.JointLimitObjective(panda, 0.3),
                        secondary_gain=1.0, duration=0.05, dt=2.5e-4)
        sim.controller.use_kernel = flag
        return sim.run()

    if use_kernel and not kernel.AVAILABLE:
        pytest.skip("numba is not installed")
    a = run(use_kernel)
    b = run(False)
    for key in b.keys():
        assert np.allclose(a[key], b[key], rtol=0, atol=1e-9 * max(1.0, np.nanmax(np.abs(b[key]), initial=0))), key
    assert a.complete and len(a) == 201
