"""Twins of ``control/null_space.py``: the SVD of J_b, the aligned basis, Z_dot and the dynamic J_n.

The SVD of J_b (m <= 6 rows) is a one-sided Jacobi SVD started from the last step's left
singular vectors, so one or two sweeps finish it; the basis is aligned by projecting the
previous one onto the new null space and taking its polar factor, which is exactly the
orthogonal Procrustes solution of ``align_basis``; the r x r systems are solved by Cholesky.
"""

from __future__ import annotations

import math

import numpy as np

from .jit import jit, jit_inline
from .linalg import cho_solve, cholesky, mm, mmt, mtm, mtv, mv

__all__ = ["align_basis", "decompose", "dynamic_null_space_factor", "dynamically_consistent_jacobian",
           "null_rate_times", "null_space_basis_rate", "svd"]


@jit
def svd(J, start):
    """Thin SVD J = L diag(s) R^T (L (m, m), s (m,) descending, R (n, m)) by one-sided Jacobi.

    ``start`` (m, m) is an orthogonal first guess of L: the last step's L makes J^T L nearly
    orthogonal already, so one or two sweeps finish (against about six from the identity).
    The result does not depend on it beyond rounding (signs aside, which no output sees).
    Returns an empty s when it does not converge or J is rank deficient.
    """
    m, n = J.shape
    A = mtm(J, start)  # J^T start (n, m)
    V = start.copy()
    converged = False
    for _ in range(60):
        off = 0.0
        for p in range(m - 1):
            for q in range(p + 1, m):
                al = 0.0
                be = 0.0
                ga = 0.0
                for k in range(n):
                    ap, aq = A[k, p], A[k, q]
                    al += ap * ap
                    be += aq * aq
                    ga += ap * aq
                if ga == 0.0:
                    continue
                rel = abs(ga) / math.sqrt(al * be)
                if rel <= 1e-16:
                    continue
                if rel > off:
                    off = rel
                ze = (be - al) / (2.0 * ga)
                t = (1.0 if ze >= 0.0 else -1.0) / (abs(ze) + math.sqrt(1.0 + ze * ze))
                c = 1.0 / math.sqrt(1.0 + t * t)
                s = c * t
                for k in range(n):
                    ap, aq = A[k, p], A[k, q]
                    A[k, p] = c * ap - s * aq
                    A[k, q] = s * ap + c * aq
                for k in range(m):
                    vp, vq = V[k, p], V[k, q]
                    V[k, p] = c * vp - s * vq
                    V[k, q] = s * vp + c * vq
        if off <= 1e-15:
            converged = True
            break
    if not converged:
        return np.empty((0, 0)), np.empty(0), np.empty((0, 0))
    sig = np.empty(m)
    for i in range(m):
        acc = 0.0
        for k in range(n):
            acc += A[k, i] * A[k, i]
        sig[i] = math.sqrt(acc)
    order = np.empty(m, dtype=np.int64)  # indices by descending singular value (insertion sort)
    for i in range(m):
        j = i
        while j > 0 and sig[order[j - 1]] < sig[i]:
            order[j] = order[j - 1]
            j -= 1
        order[j] = i
    s = np.empty(m)
    for i in range(m):
        s[i] = sig[order[i]]
    if not s[m - 1] > 0.0:
        return np.empty((0, 0)), np.empty(0), np.empty((0, 0))
    L = np.empty((m, m))
    R = np.empty((n, m))
    for j in range(m):
        o = order[j]
        for k in range(m):
            L[k, j] = V[k, o]
        inv = 1.0 / s[j]
        for k in range(n):
            R[k, j] = A[k, o] * inv
    return L, s, R


@jit
def align_basis(previous, R):
    """Polar factor of previous (I - R R^T): the orthonormal null-space basis closest to ``previous``.

    R (n, m) spans the row space of J_b; this is the orthogonal Procrustes alignment of any
    null-space basis onto ``previous``. Returns an empty array when the projection is too far
    from orthonormal to be taken reliably.
    """
    r, n = previous.shape
    m = R.shape[1]
    W = previous.copy()
    C = mm(previous, R)  # (r, m)
    for i in range(r):
        for k in range(m):
            c = C[i, k]
            for j in range(n):
                W[i, j] -= c * R[j, k]
    if r == 1:
        nrm = 0.0
        for j in range(n):
            nrm += W[0, j] * W[0, j]
        nrm = math.sqrt(nrm)
        if not nrm > 0.5:  # the null space turned by > 60 deg since the last basis
            return np.empty((0, 0))
        for j in range(n):
            W[0, j] /= nrm
        return W
    # Newton-Schulz: X <- (3 X - X X^T X) / 2 converges quadratically to the polar factor.
    for _ in range(12):
        E = mmt(W, W)
        err = 0.0
        for i in range(r):
            for j in range(r):
                d = abs(E[i, j] - (1.0 if i == j else 0.0))
                if d > err:
                    err = d
        if err > 0.5:
            return np.empty((0, 0))
        if err < 1e-15:
            return W
        EW = mm(E, W)
        for i in range(r):
            for j in range(n):
                W[i, j] = 1.5 * W[i, j] - 0.5 * EW[i, j]
    return np.empty((0, 0))


@jit_inline
def decompose(J, previous, svd_start, condition_limit):
    """(Z (r, n) aligned with ``previous``, J^+ (n, m), s (m,)) of J (m, n); an empty s where the
    numpy ``decompose`` must decide (cond(J) past the limit, no convergence, a basis turned
    too far to align). ``svd_start`` becomes this step's left singular vectors."""
    m, n = J.shape
    r = n - m
    Lsv, s, R = svd(J, svd_start)
    if s.shape[0] == 0 or not s[0] <= condition_limit * s[m - 1]:
        return np.empty((0, n)), np.empty((n, 0)), np.empty(0)
    svd_start[:, :] = Lsv
    if r > 0:
        Z = align_basis(previous, R)
        if Z.shape[0] == 0:
            return np.empty((0, n)), np.empty((n, 0)), np.empty(0)
    else:
        Z = np.empty((0, n))
    J_pinv = np.empty((n, m))  # R diag(1/s) L^T
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for kk in range(m):
                acc += R[i, kk] / s[kk] * Lsv[j, kk]
            J_pinv[i, j] = acc
    return Z, J_pinv, s


@jit_inline
def null_space_basis_rate(Z, J_pinv, J_dot):
    """Z_dot = -Z J_dot^T (J^+)^T (r, n)."""
    Z_dot = mmt(mmt(Z, J_dot), J_pinv)
    for i in range(Z_dot.shape[0]):
        for j in range(Z_dot.shape[1]):
            Z_dot[i, j] = -Z_dot[i, j]
    return Z_dot


@jit_inline
def dynamically_consistent_jacobian(Z, Z_dot, M, C):
    """(J_n, J_n_dot) (1, n) of J_n = A^-1 Z M, A = Z M Z^T, for r = 1 (A is a number), with
    M_dot = C + C^T; M symmetric (full)."""
    n = Z.shape[1]
    J_n = np.empty((1, n))
    J_n_dot = np.empty((1, n))
    a = 0.0
    a_dot = 0.0
    for j in range(n):
        zm = 0.0
        y = 0.0
        for i in range(n):
            zm += Z[0, i] * M[i, j]
            y += Z_dot[0, i] * M[i, j] + Z[0, i] * (C[i, j] + C[j, i])
        J_n[0, j] = zm
        J_n_dot[0, j] = y
        a += zm * Z[0, j]
        a_dot += y * Z[0, j] + zm * Z_dot[0, j]
    for j in range(n):
        J_n[0, j] /= a
        J_n_dot[0, j] = (J_n_dot[0, j] - a_dot * J_n[0, j]) / a
    return J_n, J_n_dot


@jit
def dynamic_null_space_factor(Z, M):
    """(J_n (r, n), L (r, r) with L L^T = A = Z M Z^T, Z M) for r > 1; an empty L when A is not
    positive definite. J_n_dot, which would cost O(r n^2) four times over, is left to
    ``null_rate_times`` (its products with vectors)."""
    ZM = mm(Z, M)
    LA = cholesky(mmt(ZM, Z))
    if LA.shape[0] == 0:
        return np.empty((0, Z.shape[1])), LA, ZM
    return cho_solve(LA, ZM), LA, ZM


@jit
def null_rate_times(LA, Z, Z_dot, ZM, M, M_dot, v, Jn_v):
    """J_n_dot v for the dynamic J_n = A^-1 Z M (A = Z M Z^T = L L^T) by products with vectors:
    A^-1 (Y v - A_dot J_n v), Y = Z_dot M + Z M_dot, A_dot = Y Z^T + Z M Z_dot^T, as in
    null_space.dynamically_consistent_jacobian; ``Jn_v`` is J_n v."""
    Yv = mv(Z_dot, mv(M, v)) + mv(Z, mv(M_dot, v))
    w = mtv(Z, Jn_v)  # Z^T J_n v
    A_dot_u = mv(Z_dot, mv(M, w)) + mv(Z, mv(M_dot, w)) + mv(ZM, mtv(Z_dot, Jn_v))
    rhs = Yv - A_dot_u
    return cho_solve(LA, rhs.reshape((rhs.shape[0], 1)))[:, 0]
