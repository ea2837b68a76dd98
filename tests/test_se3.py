import numpy as np
import pinocchio as pin

from pbvs_redundant.se3 import (
    adjoint,
    error_vector,
    error_vector_of_matrix,
    error_vector_rate,
    make_pose,
    rotation_error,
    rotation_potential,
    skew,
)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _hat(V):
    """The 4x4 matrix of the twist [v; w], written out by hand."""
    out = np.zeros((4, 4))
    out[:3, :3] = [[0.0, -V[5], V[4]], [V[5], 0.0, -V[3]], [-V[4], V[3], 0.0]]
    out[:3, 3] = V[:3]
    return out


def test_skew_is_the_cross_product():
    a, b = np.array([0.3, -1.2, 2.0]), np.array([-0.7, 0.4, 1.1])
    assert np.allclose(skew(a) @ b, np.cross(a, b))
    assert np.allclose(skew(a), -skew(a).T)


def test_adjoint_of_a_hand_computed_pose():
    """A quarter turn about z with p = (1, 0, 0): R = [[0, -1, 0], [1, 0, 0], [0, 0, 1]], p^ R by hand."""
    A = adjoint(pin.SE3(_rz(np.pi / 2), np.array([1.0, 0.0, 0.0])))
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    p_hat_R = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]) @ R
    expected = np.block([[R, p_hat_R], [np.zeros((3, 3)), R]])
    assert np.allclose(A, expected, atol=1e-15)


def test_adjoint_maps_a_twist_as_conjugation_does():
    """(Ad_g V)^ = H V^ H^-1 with the 4x4 matrices multiplied out in numpy."""
    rng = np.random.default_rng(3)
    for _ in range(5):
        H = np.eye(4)
        H[:3, :3] = _rz(rng.uniform(-3, 3)) @ _ry(rng.uniform(-1.5, 1.5)) @ _rx(rng.uniform(-3, 3))
        H[:3, 3] = rng.standard_normal(3)
        V = rng.standard_normal(6)
        assert np.allclose(_hat(adjoint(pin.SE3(H)) @ V), H @ _hat(V) @ np.linalg.inv(H), atol=1e-12)


def test_adjoint_layout_matches_paper():
    g = pin.SE3.Random()
    A = adjoint(g)
    assert np.allclose(A[:3, :3], g.rotation)
    assert np.allclose(A[:3, 3:], skew(g.translation) @ g.rotation)
    assert np.allclose(A[3:, :3], 0.0)
    assert np.allclose(A[3:, 3:], g.rotation)


def test_error_vector_of_a_rotation_about_z():
    """R = Rz(theta), p given: e = [p; 0, 0, sin(theta)] and phi = 1 - cos(theta)."""
    theta = 0.7
    g = pin.SE3(_rz(theta), np.array([0.1, -0.2, 0.3]))
    assert np.allclose(error_vector(g), [0.1, -0.2, 0.3, 0.0, 0.0, np.sin(theta)])
    assert np.isclose(rotation_potential(g.rotation), 1.0 - np.cos(theta))
    # The same from the homogeneous matrix, also from a non-contiguous (Fortran-order) copy.
    assert np.array_equal(error_vector_of_matrix(g.homogeneous), error_vector(g))
    assert np.array_equal(error_vector_of_matrix(np.asfortranarray(g.homogeneous)), error_vector(g))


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


def test_make_pose_is_roll_then_pitch_then_yaw_about_fixed_axes():
    """rpy = (r, p, y) is R = Rz(y) Ry(p) Rx(r), the matrices written out by hand."""
    g = make_pose([1, 2, 3], [0.1, 0.2, 0.3])
    assert np.allclose(g.rotation, _rz(0.3) @ _ry(0.2) @ _rx(0.1), atol=1e-15)
    assert np.allclose(g.translation, [1, 2, 3])
    assert np.allclose(make_pose(rpy=[0, 0, np.pi / 2]).rotation @ [1, 0, 0], [0, 1, 0])  # yaw: x to y
    assert np.allclose(make_pose(rpy=[np.pi / 2, 0, 0]).rotation @ [0, 1, 0], [0, 0, 1])  # roll: y to z
    identity = make_pose()
    assert np.array_equal(identity.homogeneous, np.eye(4))
