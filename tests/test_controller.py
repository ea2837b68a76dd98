"""The control law: exact x_ed_ddot, torque of (23), and bad input."""

import numpy as np
import pinocchio as pin
import pytest
from helpers import PANDA_Q0, PAPER_K_C, SQUARE, random_state

import pbvs_redundant as pb


def _controller(robot, null_space, objective, gain, estimator="exact", optical="+z", direction="projected"):
    s = 1.0 if optical == "+z" else -1.0
    cam = pb.PinholeCamera(0.01, optical)
    est = pb.ExactEstimator() if estimator == "exact" else pb.ImageEstimator(cam, SQUARE)
    gains = pb.Gains.create(robot.n, K_xi=20, K_c=PAPER_K_C, K_e=50, W_c=0.1, W_e=1.0)
    ctrl = pb.PassivityController(
        robot, gains, pb.make_pose([0, 0, s * 0.6]), est, null_space, objective, gain, secondary_direction=direction
    )
    return ctrl, cam


def _objectives(robot):
    return {
        "posture": pb.PostureObjective(robot, robot.neutral()),
        "manipulability": pb.ManipulabilityObjective(robot),
        "joint_limits": pb.JointLimitObjective(robot, margin=0.4),
    }


@pytest.mark.parametrize("estimator,direction", [("exact", "projected"), ("image", "projected"), ("exact", "paper")])
@pytest.mark.parametrize("null_space", ["dynamic", "svd"])
@pytest.mark.parametrize("objective", ["posture", "manipulability", "joint_limits"])
@pytest.mark.parametrize("robot_name", ["planar", "panda", "chain9"])
def test_desired_acceleration_matches_finite_difference(
    robot_name, objective, null_space, estimator, direction, request
):
    """x_ed_ddot is the exact time derivative of x_ed_dot along the closed loop."""
    robot = request.getfixturevalue(robot_name)
    optical = "-z" if robot.m == 3 else "+z"
    ctrl, cam = _controller(robot, null_space, _objectives(robot)[objective], 2.0, estimator, optical, direction)
    q, dq = random_state(robot, 40)
    s = 1.0 if optical == "+z" else -1.0
    g_bar = pb.make_pose([0.02, -0.01, s * 0.62], [0, 0, 0.1] if robot.m == 3 else [0.05, -0.03, 0.1])
    g_wo = robot.camera_pose(q) * pb.make_pose([0.01, 0.02, s * 0.6], [0, 0, -0.1])

    def evaluate(q, dq, g_bar, commit):
        state = robot.update(q, dq)
        g_co = state.camera_pose.inverse() * g_wo
        return ctrl.compute(state, ctrl.estimator.measure(g_co), g_bar, commit=commit)

    out = evaluate(q, dq, g_bar, True)
    ddq = pin.aba(robot.model, robot.model.createData(), q, dq, out.torque)
    eps = 1e-6

    def shifted(sign):
        qq = pin.integrate(robot.model, q, sign * eps * dq + 0.5 * eps**2 * ddq)
        gg = g_bar * pin.exp6(sign * eps * out.estimate_velocity)
        return evaluate(qq, dq + sign * eps * ddq, gg, False)

    fd = (shifted(1).desired_velocity - shifted(-1).desired_velocity) / (2 * eps)
    # The manipulability objective differentiates its gradient numerically (error ~1e-8).
    tol = 1e-5 * max(1.0, np.abs(fd).max())
    assert np.allclose(fd, out.desired_acceleration, atol=tol)


def test_torque_equals_extended_space_law(panda):
    """tau = J_e^T F_e with F_e of (23) written with M_e, C_e, N_e explicitly."""
    ctrl, _ = _controller(panda, "dynamic", pb.JointLimitObjective(panda, margin=0.4), 1.5)
    q, dq = random_state(panda, 41)
    state = panda.update(q, dq)
    g_bar = pb.make_pose([0.02, -0.01, 0.62], [0.05, -0.03, 0.1])
    g_co = state.camera_pose.inverse() * (panda.camera_pose(q) * pb.make_pose([0, 0.01, 0.6]))
    out = ctrl.compute(state, g_co, g_bar)
    ext = out.extended
    Me, Ce, Ne = ext.extended_inertia(state), ext.extended_coriolis(state), ext.extended_gravity(state)
    g_d_inv = ctrl.reference_pose.inverse()
    visual = ext.inverse.T @ state.body_jacobian_6d.T @ g_d_inv.action.T @ (ctrl.gains.W_c * out.control_error)
    u_xi = -ctrl.gains.velocity * out.velocity_error
    F_e = Me @ out.desired_acceleration + Ce @ out.desired_velocity + Ne + visual + u_xi
    assert np.allclose(ext.jacobian.T @ F_e, out.torque, atol=1e-8)


def test_zero_redundancy_has_no_null_space():
    robot = pb.Robot.from_example_robot_data("ur5", "tool0")
    ctrl, _ = _controller(robot, "dynamic", None, 0.0)
    q = np.array([0.3, -1.2, 1.4, -1.5, -1.4, 0.2])
    state = robot.update(q, np.zeros(6))
    out = ctrl.compute(state, pb.make_pose([0, 0, 0.6]), pb.make_pose([0, 0.01, 0.6]))
    assert out.null_space_velocity.shape == (0,) and out.extended.jacobian.shape == (6, 6)


def test_bad_gains_and_options(planar):
    with pytest.raises(pb.GainError, match=r"K_c: expected a scalar or 6 numbers, got 5"):
        pb.Gains.create(4, K_c=[1, 2, 3, 4, 5])
    with pytest.raises(pb.GainError, match="K_xi: every entry must be positive"):
        pb.Gains.create(4, K_xi=[1, 0, 1, 1])
    with pytest.raises(pb.GainError, match="W_e: non-finite"):
        pb.Gains.create(4, W_e=[1.0, np.inf])
    gains = pb.Gains.create(4)
    with pytest.raises(pb.ModelError, match="null_space 'qr' is not one of"):
        pb.PassivityController(planar, gains, pb.make_pose(), pb.ExactEstimator(), "qr")
    with pytest.raises(pb.ModelError, match="K_xi has 7 entries"):
        pb.PassivityController(planar, pb.Gains.create(7), pb.make_pose(), pb.ExactEstimator())


def test_singular_posture_stops_with_clear_error(planar):
    ctrl, _ = _controller(planar, "dynamic", None, 0.0, optical="-z")
    ctrl.condition_limit = 1e3
    q = np.zeros(4)  # stretched arm: vx cannot be produced
    state = planar.update(q, np.zeros(4))
    with pytest.raises(pb.SingularityError, match=r"cond\(J_b\) = .* exceeds the limit"):
        ctrl.compute(state, pb.make_pose([0, 0, -0.6]), pb.make_pose([0, 0, -0.6]))
    assert PANDA_Q0.shape == (7,)


@pytest.mark.parametrize("robot_name", ["planar", "planar6", "panda", "chain9"])
def test_projected_null_space_motion_climbs_the_objective(robot_name, request):
    """With xnd_dot = K_2nd Z h the joint motion Z^T xnd_dot has h^T Z^T xnd_dot >= 0 for both bases."""
    robot = request.getfixturevalue(robot_name)
    for seed in range(5):
        q, dq = random_state(robot, 50 + seed)
        ref, _ = random_state(robot, 80 + seed)
        objective = pb.PostureObjective(robot, ref)
        for null_space in ["dynamic", "svd"]:
            ctrl, _ = _controller(robot, null_space, objective, 1.0)
            state = robot.update(q, dq)
            out = ctrl.compute(state, pb.make_pose([0, 0, 0.6]), pb.make_pose([0, 0, 0.6]))
            h = objective.gradient(state)
            Z = out.extended.basis
            assert h @ (Z.T @ out.null_space_velocity) >= 0.0
            assert np.allclose(out.null_space_velocity, Z @ h)


def test_paper_direction_uses_the_null_space_jacobian(planar):
    objective = pb.PostureObjective(planar, [1.39, -1.57, -0.87, 0.0])
    ctrl, _ = _controller(planar, "dynamic", objective, 2.0, optical="-z", direction="paper")
    state = planar.update(np.array([0.35, 0.52, 0.35, 0.0]), np.zeros(4))
    out = ctrl.compute(state, pb.make_pose([0, 0, -0.6]), pb.make_pose([0, 0, -0.6]))
    J_n = out.extended.null_space_jacobian
    assert np.allclose(out.null_space_velocity, 2.0 * J_n @ objective.gradient(state))
    # On the paper's Sim. I start this inertia-weighted direction lowers H = -|q - q_ref|^2 / 2.
    h = objective.gradient(state)
    assert h @ (out.extended.basis.T @ out.null_space_velocity) < 0.0
    with pytest.raises(pb.ModelError, match="secondary_direction 'x' is not one of"):
        pb.PassivityController(planar, ctrl.gains, ctrl.reference_pose, ctrl.estimator, secondary_direction="x")
