import numpy as np
import pinocchio as pin
import pytest
from helpers import random_state

from pbvs_redundant.control.extended_space import extended_task_space
from pbvs_redundant.control.null_space import align_basis, decompose, null_space_basis_rate


def _path(robot, seed, steps=200, dt=1e-3):
    """A smooth joint path q(t) with its velocity."""
    rng = np.random.default_rng(seed)
    q0, _ = random_state(robot, seed)
    a, w, p = rng.uniform(0.2, 0.6, robot.nv), rng.uniform(1, 3, robot.nv), rng.uniform(0, 6, robot.nv)
    for k in range(steps):
        t = k * dt
        yield t, pin.integrate(robot.model, q0, a * np.sin(w * t + p)), a * w * np.cos(w * t + p)


@pytest.mark.parametrize("robot_name", ["planar", "panda", "planar6", "chain9"])
def test_basis_is_orthonormal_and_annihilated(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    q, dq = random_state(robot, 1)
    J = robot.update(q, dq).body_jacobian_6d[robot.axes]
    dec = decompose(J)
    assert np.allclose(J @ dec.basis.T, 0.0, atol=1e-12)
    assert np.allclose(dec.basis @ dec.basis.T, np.eye(robot.r), atol=1e-12)
    assert np.allclose(J @ dec.pseudo_inverse, np.eye(robot.m), atol=1e-12)


@pytest.mark.parametrize("robot_name", ["planar", "panda", "planar6", "chain9"])
def test_basis_stays_continuous_along_a_path(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    previous = None
    for _, q, _ in _path(robot, 2, steps=150):
        J = robot.frame_jacobian(q)[robot.axes]
        Z = decompose(J, previous).basis
        if previous is not None:
            assert np.linalg.norm(Z - previous) < 1e-2  # steps of 1 ms move the basis by ~1e-3
        previous = Z


@pytest.mark.parametrize("robot_name", ["planar", "panda", "planar6", "chain9"])
def test_basis_rate_matches_finite_difference_of_aligned_basis(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    q, dq = random_state(robot, 6)
    s = robot.update(q, dq)
    J, J_dot = s.body_jacobian_6d[robot.axes], s.body_jacobian_6d_rate[robot.axes]
    dec = decompose(J)
    Z_dot = null_space_basis_rate(dec.basis, dec.pseudo_inverse, J_dot)
    eps = 1e-6
    Zp = decompose(robot.frame_jacobian(pin.integrate(robot.model, q, eps * dq))[robot.axes], dec.basis).basis
    Zm = decompose(robot.frame_jacobian(pin.integrate(robot.model, q, -eps * dq))[robot.axes], dec.basis).basis
    assert np.allclose((Zp - Zm) / (2 * eps), Z_dot, atol=1e-6)


def test_align_basis_fixes_sign_and_rotation():
    rng = np.random.default_rng(0)
    Z = np.linalg.qr(rng.standard_normal((7, 3)))[0].T
    R = np.linalg.qr(rng.standard_normal((3, 3)))[0]
    assert np.allclose(align_basis(R @ Z, Z), Z)
    assert np.allclose(align_basis(-Z[:1], Z[:1]), Z[:1])


@pytest.mark.parametrize("robot_name", ["planar", "panda", "chain9"])
def test_dynamic_null_space_jacobian_rate(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    q, dq = random_state(robot, 7)
    ext = extended_task_space(robot.update(q, dq), robot.axes, "dynamic")
    eps = 1e-6
    ep = extended_task_space(
        robot.update(pin.integrate(robot.model, q, eps * dq), dq), robot.axes, "dynamic", ext.basis
    )
    em = extended_task_space(
        robot.update(pin.integrate(robot.model, q, -eps * dq), dq), robot.axes, "dynamic", ext.basis
    )
    fd = (ep.null_space_jacobian - em.null_space_jacobian) / (2 * eps)
    assert np.allclose(fd, ext.null_space_jacobian_rate, atol=1e-6 * max(1.0, np.abs(fd).max()))
