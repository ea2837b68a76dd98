"""Property-based tests (hypothesis) of the SE(3) utilities and the null-space bases."""

import numpy as np
import pinocchio as pin
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from pbvs_redundant.control.null_space import align_basis, decompose, null_space_basis_rate
from pbvs_redundant.se3 import (
    adjoint,
    error_vector,
    error_vector_rate,
    rotation_error,
    rotation_potential,
    skew,
)

finite = st.floats(-3.0, 3.0, allow_nan=False, allow_infinity=False)
twists = arrays(np.float64, 6, elements=finite)


def _hat(V):
    """The 4x4 matrix of the twist [v; w]."""
    out = np.zeros((4, 4))
    out[:3, :3] = skew(V[3:])
    out[:3, 3] = V[:3]
    return out


@settings(max_examples=60, deadline=None)
@given(twists, twists, twists)
def test_adjoint_transforms_twists_and_is_a_homomorphism(a, b, V):
    """(Ad_g V)^ = H V^ H^-1 with the homogeneous matrices multiplied in numpy; Ad_gh = Ad_g Ad_h."""
    g, h = pin.exp6(a), pin.exp6(b)
    H = g.homogeneous
    assert np.allclose(_hat(adjoint(g) @ V), H @ _hat(V) @ np.linalg.inv(H), atol=1e-9 * (1 + np.abs(H).max()) ** 2)
    assert np.allclose(adjoint(g * h), adjoint(g) @ adjoint(h), atol=1e-9)
    assert np.allclose(adjoint(g.inverse()), np.linalg.inv(adjoint(g)), atol=1e-8)


@settings(max_examples=60, deadline=None)
@given(twists)
def test_error_vector_properties(xi):
    g = pin.exp6(xi)
    e = error_vector(g)
    R = g.rotation
    assert np.allclose(e[:3], g.translation)
    assert np.allclose(skew(e[3:]), 0.5 * (R - R.T), atol=1e-12)
    # |e_R| = |sin(theta)| and phi = 1 - cos(theta) for g = exp(xi), a rotation by theta = |w|.
    theta = np.linalg.norm(xi[3:])
    assert np.isclose(np.linalg.norm(rotation_error(R)), abs(np.sin(theta)), atol=1e-9)
    assert np.isclose(rotation_potential(R), 1.0 - np.cos(theta), atol=1e-9)
    assert rotation_potential(R) >= -1e-15


@settings(max_examples=40, deadline=None)
@given(twists, twists)
def test_error_vector_rate_is_the_derivative(xi, V):
    g = pin.exp6(xi)
    eps = 1e-6
    fd = (error_vector(g * pin.exp6(eps * V)) - error_vector(g * pin.exp6(-eps * V))) / (2 * eps)
    assert np.allclose(error_vector_rate(g, V), fd, atol=1e-6 * (1 + np.abs(V).max()) ** 2)


matrices = st.integers(1, 5).flatmap(
    lambda m: st.integers(0, 4).flatmap(
        lambda r: arrays(np.float64, (m, m + r), elements=st.floats(-2, 2, allow_nan=False))
    )
)


@settings(max_examples=80, deadline=None)
@given(matrices)
def test_null_space_basis(J):
    s = np.linalg.svd(J, compute_uv=False)
    assume(s[-1] >= 1e-3 * max(s[0], 1e-12))  # rank deficient: the controller refuses those (condition limit)
    dec = decompose(J)
    r = J.shape[1] - J.shape[0]
    assert dec.basis.shape == (r, J.shape[1])
    assert np.allclose(J @ dec.basis.T, 0.0, atol=1e-10)
    assert np.allclose(dec.basis @ dec.basis.T, np.eye(r), atol=1e-10)


@settings(max_examples=30, deadline=None)
@given(
    st.integers(1, 4),
    st.integers(1, 4),
    st.integers(0, 10_000),
)
def test_null_space_basis_is_continuous_along_smooth_paths(m, r, seed):
    """Along J(t) = J0 + t J1 + t^2 J2 the aligned basis moves by O(dt) per step, and its
    finite-difference rate matches Z_dot = -Z J_dot^T J^+T."""
    rng = np.random.default_rng(seed)
    n = m + r
    J0, J1, J2 = rng.standard_normal((3, m, n))
    dt = 1e-3
    path = [J0 + (k * dt) * J1 + (k * dt) ** 2 * J2 for k in range(60)]
    assume(min(np.linalg.svd(J, compute_uv=False)[-1] for J in path) >= 1e-2)  # well away from singular
    previous = None
    for J in path:
        Z = decompose(J, previous).basis
        if previous is not None:
            assert np.linalg.norm(Z - previous) < 50 * dt * (1 + np.abs(J1).max() + np.abs(J2).max())
            # Aligned: Z previous^T is symmetric positive definite (no spin, no flip).
            overlap = Z @ previous.T
            assert np.allclose(overlap, overlap.T, atol=1e-6) and np.all(np.linalg.eigvalsh(overlap) > 0)
        previous = Z
    J = J0 + 0.03 * J1 + 0.0009 * J2
    J_dot = J1 + 0.06 * J2
    dec = decompose(J)
    eps = 1e-6
    Zp = decompose(J + eps * J_dot, dec.basis).basis
    Zm = decompose(J - eps * J_dot, dec.basis).basis
    assert np.allclose((Zp - Zm) / (2 * eps), null_space_basis_rate(dec.basis, dec.pseudo_inverse, J_dot), atol=1e-5)


@settings(max_examples=40, deadline=None)
@given(st.integers(1, 4), st.integers(0, 10_000))
def test_align_basis_undoes_any_rotation(r, seed):
    rng = np.random.default_rng(seed)
    Z = np.linalg.qr(rng.standard_normal((r + 3, r)))[0].T
    Q = np.linalg.qr(rng.standard_normal((r, r)))[0]
    assert np.allclose(align_basis(Q @ Z, Z), Z, atol=1e-10)
