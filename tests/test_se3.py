import numpy as np
import pinocchio as pin

from pbvs_redundant.se3 import (
    adjoint,
    error_vector,
    error_vector_rate,
    make_pose,
    rotation_error,
    rotation_potential,
    skew,
)


def test_adjoint_layout_matches_paper():
    g = pin.SE3.Random()
    A = adjoint(g)
    assert np.allclose(A[:3, :3], g.rotation)
    assert np.allclose(A[:3, 3:], skew(g.translation) @ g.rotation)
    assert np.allclose(A[3:, :3], 0.0)
    assert np.allclose(A[3:, 3:], g.rotation)


def test_rotation_error_is_vee_of_skew_part():
    R = pin.exp3(np.array([0.3, -0.2, 0.5]))
    e = rotation_error(R)
    assert np.allclose(skew(e), 0.5 * (R - R.T))
    assert np.isclose(rotation_potential(np.eye(3)), 0.0)
    assert np.allclose(R.T @ e, e)  # R^T e_R(R) = e_R(R), used by the storage argument


def test_error_vector_rate_matches_finite_difference():
    rng = np.random.default_rng(1)
    for _ in range(5):
        g = pin.SE3.Random()
        V = rng.standard_normal(6)
        eps = 1e-6
        fd = (error_vector(g * pin.exp6(eps * V)) - error_vector(g * pin.exp6(-eps * V))) / (2 * eps)
        assert np.allclose(error_vector_rate(g, V), fd, atol=1e-8)


def test_rotation_potential_rate_is_e_R_dot_w():
    rng = np.random.default_rng(2)
    R = pin.exp3(rng.standard_normal(3))
    w = rng.standard_normal(3)
    eps = 1e-6
    fd = (rotation_potential(R @ pin.exp3(eps * w)) - rotation_potential(R @ pin.exp3(-eps * w))) / (2 * eps)
    assert np.isclose(fd, rotation_error(R) @ w, atol=1e-9)


def test_make_pose_uses_pinocchio_rpy():
    g = make_pose([1, 2, 3], [0.1, 0.2, 0.3])
    assert np.allclose(g.rotation, pin.rpy.rpyToMatrix(0.1, 0.2, 0.3))
    assert np.allclose(g.translation, [1, 2, 3])
