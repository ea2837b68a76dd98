"""Bases of the null space of the body Jacobian and their time derivatives (13), (18).

J = J_b (m, n); Z (r, n) is an orthonormal basis of its null space (J Z^T = 0, Z Z^T = I).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import lapack

from ..exceptions import SingularityError

__all__ = [
    "NULL_SPACE_METHODS",
    "JacobianDecomposition",
    "align_basis",
    "decompose",
    "dynamically_consistent_jacobian",
    "null_space_basis_rate",
    "solve_spd",
    "svd",
]

_gesdd, _posv, _potrf, _potrs = lapack.dgesdd, lapack.dposv, lapack.dpotrf, lapack.dpotrs

#: The two null-space Jacobians J_n: ``svd`` (J_n = Z) and ``dynamic`` ((Z M Z^T)^-1 Z M).
NULL_SPACE_METHODS = ("dynamic", "svd")


class JacobianDecomposition(NamedTuple):
    """The SVD of the body Jacobian J (m, n) and what follows from it.

    Attributes:
        basis: Orthonormal null-space basis Z (r, n), aligned with the previous one.
        pseudo_inverse: Moore-Penrose inverse J^+ (n, m).
        singular_values: Singular values of J (m,), descending.
    """

    basis: np.ndarray
    pseudo_inverse: np.ndarray
    singular_values: np.ndarray


def align_basis(Z: np.ndarray, previous: np.ndarray | None) -> np.ndarray:
    """Rotate Z inside the null space onto the closest match of ``previous`` (Procrustes).

    For r = 1 this fixes the sign; for r > 1 it also removes the free rotation an SVD
    basis has from one step to the next, so the basis moves continuously.
    """
    if previous is None or Z.shape[0] == 0:
        return Z
    if Z.shape[0] == 1:
        return Z if float(previous[0] @ Z[0]) >= 0.0 else -Z
    U, _, Vt = svd(previous @ Z.T)
    return (U @ Vt) @ Z


def svd(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Full SVD A = U diag(s) Vt by LAPACK gesdd, as ``numpy.linalg.svd`` (same routine and
    result) without its Python overhead, which costs more than the factorisation here.

    Raises numpy.linalg.LinAlgError when it does not converge or A is not finite.
    """
    U, s, Vt, info = _gesdd(A, compute_uv=1, full_matrices=1)
    if info != 0 or not (s.size == 0 or math.isfinite(s[0])):
        raise np.linalg.LinAlgError("SVD did not converge")
    return U, s, Vt


def solve_spd(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """X = A^-1 B for a symmetric positive definite A by one Cholesky factorisation (posv).

    Raises numpy.linalg.LinAlgError when A is not positive definite.
    """
    _, X, info = _posv(A, B)
    if info != 0:
        raise np.linalg.LinAlgError("matrix is not positive definite")
    return X


def decompose(
    J: np.ndarray, previous_basis: np.ndarray | None = None, condition_limit: float = np.inf
) -> JacobianDecomposition:
    """SVD of J giving Z (kept continuous with ``previous_basis``), J^+ and the singular values.

    Raises SingularityError when cond(J) = s_max / s_min exceeds ``condition_limit``.
    """
    m = J.shape[0]
    U, s, Vt = svd(J)
    if not s[0] <= condition_limit * s[-1]:
        cond = s[0] / s[-1] if s[-1] > 0 else np.inf
        raise SingularityError(
            f"cond(J_b) = {cond:.3g} exceeds the limit {condition_limit:.3g}: the arm is at a "
            "singular posture where J_e^-1 would give huge torques (use a manipulability "
            "objective, another start posture, or raise controller.condition_limit)"
        )
    Z = align_basis(Vt[m:], previous_basis)
    J_pinv = Vt[:m].T @ (U.T / s[:, None])
    return JacobianDecomposition(Z, J_pinv, s)


def null_space_basis_rate(Z: np.ndarray, J_pinv: np.ndarray, J_dot: np.ndarray) -> np.ndarray:
    """Z_dot = -Z J_dot^T (J^+)^T (r, n), the rate of a basis that does not spin in the null space."""
    return -(Z @ J_dot.T) @ J_pinv.T


def dynamically_consistent_jacobian(
    Z: np.ndarray, Z_dot: np.ndarray, M: np.ndarray, M_dot: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """J_n = (Z M Z^T)^-1 Z M and its rate (the decoupled form after (22)).

    Returns (J_n (r, n), J_n_dot (r, n)) with
    J_n_dot = A^-1 (Z_dot M + Z M_dot - A_dot J_n), A = Z M Z^T,
    A_dot = (Z_dot M + Z M_dot) Z^T + Z M Z_dot^T. A is factored once for both solves.
    """
    ZM = Z @ M
    A = ZM @ Z.T
    Y = Z_dot @ M + Z @ M_dot
    A_dot = Y @ Z.T + ZM @ Z_dot.T
    r = Z.shape[0]
    if r == 0:
        return ZM, Y
    if r == 1:
        a = A[0, 0]
        J_n = ZM / a
        return J_n, (Y - A_dot[0, 0] * J_n) / a
    c, info = _potrf(A)
    if info != 0:
        raise np.linalg.LinAlgError("Z M Z^T is not positive definite")
    J_n, _ = _potrs(c, ZM)
    J_n_dot, _ = _potrs(c, Y - A_dot @ J_n)
    return J_n, J_n_dot
