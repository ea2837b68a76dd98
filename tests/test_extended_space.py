import numpy as np
import pinocchio as pin
import pytest
from helpers import random_state

from pbvs_redundant.control.extended_space import extended_task_space

ROBOTS = ["planar", "panda", "planar6", "chain9"]


def _ext(robot, q, dq, method, previous=None):
    return extended_task_space(robot.update(q, dq), robot.axes, method, previous)


@pytest.mark.parametrize("method", ["dynamic", "svd"])
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_inverse_is_exact(robot_name, method, request):
    robot = request.getfixturevalue(robot_name)
    q, dq = random_state(robot, 11)
    ext = _ext(robot, q, dq, method)
    assert np.allclose(ext.jacobian @ ext.inverse, np.eye(robot.n), atol=1e-10)
    assert np.allclose(ext.inverse @ ext.jacobian, np.eye(robot.n), atol=1e-10)


@pytest.mark.parametrize("method", ["dynamic", "svd"])
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_inverse_rate_matches_finite_difference(robot_name, method, request):
    robot = request.getfixturevalue(robot_name)
    q, dq = random_state(robot, 12)
    ext = _ext(robot, q, dq, method)
    eps = 1e-6
    ep = _ext(robot, pin.integrate(robot.model, q, eps * dq), dq, method, ext.basis)
    em = _ext(robot, pin.integrate(robot.model, q, -eps * dq), dq, method, ext.basis)
    fd_inv = (ep.inverse - em.inverse) / (2 * eps)
    fd_jac = (ep.jacobian - em.jacobian) / (2 * eps)
    scale = max(1.0, np.abs(fd_inv).max())
    assert np.allclose(fd_inv, ext.inverse_rate, atol=1e-6 * scale)
    assert np.allclose(fd_jac, ext.jacobian_rate, atol=1e-6 * max(1.0, np.abs(fd_jac).max()))


@pytest.mark.parametrize("robot_name", ROBOTS)
def test_dynamic_null_space_decouples_extended_inertia(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    q, dq = random_state(robot, 13)
    m = robot.m
    Me = _ext(robot, q, dq, "dynamic").extended_inertia(robot.update(q, dq))
    off = np.abs(Me[:m, m:]).max()
    assert off <= 1e-10 * np.abs(Me).max()
    Me_svd = _ext(robot, q, dq, "svd").extended_inertia(robot.update(q, dq))
    assert np.abs(Me_svd[:m, m:]).max() > 1e-6 * np.abs(Me_svd).max()  # the SVD basis couples


@pytest.mark.parametrize("method", ["dynamic", "svd"])
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_extended_inertia_rate_minus_twice_coriolis_is_skew(robot_name, method, request):
    robot = request.getfixturevalue(robot_name)
    q, dq = random_state(robot, 14)
    s = robot.update(q, dq)
    ext = extended_task_space(s, robot.axes, method)
    eps = 1e-6

    def Me(sign):
        qq = pin.integrate(robot.model, q, sign * eps * dq)
        ss = robot.update(qq, dq)
        return extended_task_space(ss, robot.axes, method, ext.basis).extended_inertia(ss)

    Me_dot = (Me(1) - Me(-1)) / (2 * eps)
    S = Me_dot - 2 * ext.extended_coriolis(s)
    scale = np.abs(Me_dot).max() + np.abs(ext.extended_coriolis(s)).max()
    rng = np.random.default_rng(0)
    for _ in range(5):
        z = rng.standard_normal(robot.n)
        assert abs(z @ S @ z) <= 1e-6 * scale * (z @ z)
    assert np.allclose(S + S.T, 0.0, atol=1e-6 * scale)


def test_extended_dynamics_reproduce_joint_dynamics(panda):
    """M_e x_e_ddot + C_e x_e_dot + N_e = J_e^-T tau, (21), for a random torque."""
    q, dq = random_state(panda, 15)
    s = panda.update(q, dq)
    ext = extended_task_space(s, panda.axes, "dynamic")
    tau = np.random.default_rng(1).standard_normal(7)
    ddq = pin.aba(panda.model, panda.model.createData(), q, dq, tau)
    xe_dot = ext.jacobian @ dq
    xe_ddot = ext.jacobian @ ddq + ext.jacobian_rate @ dq
    lhs = ext.extended_inertia(s) @ xe_ddot + ext.extended_coriolis(s) @ xe_dot + ext.extended_gravity(s)
    assert np.allclose(lhs, ext.inverse.T @ tau, atol=1e-8)
