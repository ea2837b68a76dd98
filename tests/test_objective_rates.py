"""Exact h = grad H and dh/dt of the secondary objectives on Lie-group bases, and the three
null-space directions of (18), against central differences on the configuration manifold."""

import os

import numpy as np
import pinocchio as pin
import pytest
from helpers import PANDA_FINGERS, PAPER_K_C, PLANAR_URDF, ROOT

import pbvs_redundant as pb
from pbvs_redundant.chains import spatial_chain_urdf
from pbvs_redundant.compiled import step as kernel
from pbvs_redundant.tasks.manipulability import manipulability, manipulability_gradient, manipulability_terms


@pytest.fixture(scope="module")
def planar_base():
    return pb.Robot.from_urdf(PLANAR_URDF, "camera", task_axes=["vx", "vy", "wz"], base_joint="planar")


@pytest.fixture(scope="module")
def free_flyer_base():
    return pb.Robot.from_urdf_string(spatial_chain_urdf(7), "camera", base_joint="free_flyer", name="ff7")


@pytest.fixture(scope="module")
def panda_arm():
    return pb.Robot.from_example_robot_data("panda", "panda_hand_tcp", locked_joints=PANDA_FINGERS)


@pytest.fixture(scope="module")
def chain8():
    return pb.Robot.from_urdf_string(spatial_chain_urdf(8), "camera", name="chain8")


ROBOTS = ["planar_base", "free_flyer_base", "panda_arm", "chain8"]


def _state(robot, seed, spread=2.0):
    """A random q (the base far from its origin, turned by up to 2 rad) and dq."""
    rng = np.random.default_rng(seed)
    q = pin.integrate(robot.model, pin.neutral(robot.model), rng.uniform(-spread, spread, robot.nv))
    return q, rng.standard_normal(robot.nv)


def _gradient_by_difference(robot, H, q, eps=1e-6):
    """dH along q (+) eps e_i: the gradient in the tangent space at q."""
    g = np.empty(robot.nv)
    for i, e in enumerate(np.eye(robot.nv)):
        g[i] = (H(pin.integrate(robot.model, q, eps * e)) - H(pin.integrate(robot.model, q, -eps * e))) / (2 * eps)
    return g


def _rate_by_difference(robot, gradient_at, q, dq, eps=1e-6):
    """d/dt h(q (+) t dq) at t = 0."""
    return (
        gradient_at(pin.integrate(robot.model, q, eps * dq)) - gradient_at(pin.integrate(robot.model, q, -eps * dq))
    ) / (2 * eps)


def _close(a, b, rel):
    return np.allclose(a, b, rtol=0, atol=rel * max(1.0, np.abs(b).max()))


# ---------------------------------------------------------------------------- posture
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_posture_gradient_and_rate_on_the_manifold(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    for seed in range(3):
        q, dq = _state(robot, seed)
        reference, _ = _state(robot, 100 + seed)
        obj = pb.PostureObjective(robot, reference)
        H, h, h_dot = obj.evaluate(robot.update(q, dq))
        assert H == pytest.approx(-0.5 * np.sum(pin.difference(robot.model, q, reference) ** 2), rel=1e-14)
        fd = _gradient_by_difference(
            robot, lambda x, ref=reference: -0.5 * np.sum(pin.difference(robot.model, x, ref) ** 2), q
        )
        assert _close(h, fd, 1e-7)
        assert _close(h_dot, _rate_by_difference(robot, obj.gradient_at, q, dq), 1e-7)
        assert np.array_equal(obj.gradient_rate(robot.update(q, dq), h), h_dot)


def test_posture_on_a_lie_group_base_is_not_q_ref_minus_q(planar_base):
    """The old h = q_ref (-) q, dh/dt = -dq is wrong there by O(1) (the test above would catch it)."""
    q, dq = _state(planar_base, 0)
    reference, _ = _state(planar_base, 100)
    obj = pb.PostureObjective(planar_base, reference)
    _, h, h_dot = obj.evaluate(planar_base.update(q, dq))
    d = pin.difference(planar_base.model, q, reference)
    assert np.abs(h[:3] - d[:3]).max() > 1e-2 and np.abs(h_dot[:3] + dq[:3]).max() > 1e-2
    assert np.allclose(h[3:], d[3:], rtol=0, atol=1e-15) and np.allclose(h_dot[3:], -dq[3:], rtol=0, atol=1e-15)


# ---------------------------------------------------------------------------- manipulability
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_manipulability_rate_is_the_rate_of_its_gradient(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    obj = pb.ManipulabilityObjective(robot)
    for seed in range(3):
        q, dq = _state(robot, 10 + seed, spread=1.5)
        state = robot.update(q, dq)
        w, h, h_dot = obj.evaluate(state)
        assert w == pytest.approx(manipulability(state.body_jacobian_6d[robot.axes]), rel=1e-12)
        assert _close(h, manipulability_gradient(state.body_jacobian_6d, robot.axes, obj._same_joint), 1e-12)
        fd = _gradient_by_difference(robot, lambda x: manipulability(robot.frame_jacobian(x)[robot.axes]), q)
        assert _close(h, fd, 1e-7)
        assert _close(h_dot, _rate_by_difference(robot, obj.gradient_at, q, dq, eps=1e-5), 1e-7)
        assert np.array_equal(obj.gradient_rate(state, h), h_dot)


def test_manipulability_terms_at_a_singular_jacobian(planar_base):
    J6 = np.zeros((6, planar_base.nv))
    w, h, h_dot = manipulability_terms(J6, J6, planar_base.axes, np.ones((planar_base.nv,) * 2, dtype=bool))
    assert w == 0.0 and not h.any() and not h_dot.any()


# ---------------------------------------------------------------------------- the three directions
def _controller(robot, null_space, direction, objective, gain=1.5):
    gains = pb.Gains.create(robot.n, K_xi=20.0, K_c=PAPER_K_C, K_e=50.0, W_c=0.1, W_e=1.0)
    sign = -1.0 if robot.m == 3 else 1.0
    reference = pb.make_pose([0, 0, sign * 0.6])
    ctrl = pb.PassivityController(
        robot, gains, reference, pb.ExactEstimator(), null_space, objective, gain, secondary_direction=direction
    )
    return ctrl, sign


def _objective(robot):
    if robot.m == 3:
        return pb.PostureObjective(robot, _state(robot, 7)[0])
    return pb.ManipulabilityObjective(robot)


@pytest.mark.parametrize("null_space", ["dynamic", "svd"])
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_inertia_direction_climbs_h_in_the_null_space(robot_name, null_space, request):
    """h^T Z^T xnd_dot = K_2nd (Z h)^T (Z M Z^T)^-1 (Z h) >= 0: Z^T is the null block of J_e^-1."""
    robot = request.getfixturevalue(robot_name)
    objective = _objective(robot)
    ctrl, sign = _controller(robot, null_space, "inertia", objective)
    for seed in range(3):
        q, dq = _state(robot, 20 + seed, spread=1.5)
        state = robot.update(q, dq)
        ctrl.reset()
        out = ctrl.compute(state, pb.make_pose([0.01, 0.02, sign * 0.6]), pb.make_pose([0, 0, sign * 0.61]))
        ext, m = out.extended, robot.m
        Z, h = ext.basis, objective.gradient(state)
        assert np.allclose(ext.inverse[:, m:], Z.T, rtol=0, atol=1e-10)
        Zh = Z @ h
        A = Z @ state.M @ Z.T
        expected = 1.5 * Zh @ np.linalg.solve(A, Zh)
        contribution = h @ (ext.inverse[:, m:] @ out.desired_velocity[m:])
        assert contribution == pytest.approx(expected, rel=1e-9) and expected > 0.0
        assert _close(out.desired_velocity[m:], 1.5 * np.linalg.solve(A, Zh), 1e-10)


@pytest.mark.parametrize("direction", ["projected", "paper", "inertia"])
@pytest.mark.parametrize("robot_name", ["planar_base", "panda_arm"])
def test_null_space_acceleration_is_the_rate_of_the_null_space_velocity(robot_name, direction, request):
    """xed_dot[m:] against a central difference of xed[m:] along q (+) t dq (the basis kept continuous)."""
    robot = request.getfixturevalue(robot_name)
    objective = _objective(robot)
    ctrl, sign = _controller(robot, "dynamic", direction, objective)
    ctrl.use_kernel = False
    g_co, g_bar = pb.make_pose([0.01, 0.02, sign * 0.6]), pb.make_pose([0, 0, sign * 0.61])
    q, dq = _state(robot, 30, spread=1.5)
    ctrl.reset()
    out = ctrl.compute(robot.update(q, dq), g_co, g_bar)
    m, eps = robot.m, 1e-5  # Z M Z^T is ill-conditioned on the planar base: rounding grows below 1e-5

    def xnd(t):
        return ctrl.compute(robot.update(pin.integrate(robot.model, q, t * dq), dq), g_co, g_bar, commit=False)

    fd = (xnd(eps).desired_velocity[m:] - xnd(-eps).desired_velocity[m:]) / (2 * eps)
    assert _close(out.desired_acceleration[m:], fd, 1e-6)


@pytest.mark.skipif(not kernel.AVAILABLE, reason="numba is not installed")
@pytest.mark.parametrize("robot_name", ["planar_base", "panda_arm", "chain8"])
def test_compiled_step_agrees_with_the_numpy_code_in_the_inertia_direction(robot_name, request):
    """With 'inertia' the compiled step takes the step (compute and step) and agrees with the numpy one."""
    robot = request.getfixturevalue(robot_name)
    if robot.m == 3:
        objective = pb.PostureObjective(robot, pin.neutral(robot.model)) if robot.vector_space else _objective(robot)
    else:
        objective = pb.ManipulabilityObjective(robot)  # one the kernel evaluates itself
    ctrl, sign = _controller(robot, "dynamic", "inertia", objective)
    g_co, g_bar = pb.make_pose([0.01, 0.02, sign * 0.6]), pb.make_pose([0, 0, sign * 0.61])
    q, dq = _state(robot, 40, spread=1.5)
    q2 = pin.integrate(robot.model, q, 1e-2 * dq)
    outputs = []
    for use_kernel in (False, True):
        ctrl.use_kernel = use_kernel
        ctrl.reset()
        ctrl.compute(robot.update(q, dq), g_co, g_bar)
        by_compute = ctrl.compute(robot.update(q2, dq), g_co, g_bar, commit=False)
        by_step = ctrl.step(q2, dq, g_co, g_bar, commit=False)
        outputs += [by_compute, by_step]
    assert ctrl.compiled_plan is not None  # the guard that sent 'inertia' to the numpy code is gone
    assert (ctrl._fast is not None) == (objective.compiled_form() is not None)  # else Python hands h in
    lay = outputs[0]._layout
    for out in outputs[1:]:
        for name in lay:
            if name in ("inertia", "coriolis", "rate_pending", "jacobian_rate"):
                continue  # stored (or left out) by the compiled step only: ``extended`` below
            assert _close(lay.view(out.packed, name), lay.view(outputs[0].packed, name), 1e-9), name
        assert _close(out.extended.inverse_rate, outputs[0].extended.inverse_rate, 1e-9)
    assert not np.array_equal(outputs[2].packed, outputs[0].packed)  # the compiled step took it
    ctrl.secondary_direction = "paper"  # another direction, another step
    ctrl.compute(robot.update(q, dq), g_co, g_bar)
    assert not np.allclose(ctrl.compute(robot.update(q2, dq), g_co, g_bar).packed, outputs[0].packed)


def test_inertia_direction_from_a_yaml_config():
    result = pb.simulate(
        os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml"),
        ["secondary.direction=inertia", "simulation.duration=0.05"],
    )
    assert result.status == "complete"
    assert result.metadata["config"]["secondary"]["direction"] == "inertia"
    assert np.abs(np.asarray(result["xnd_dot"])).max() > 0.0
