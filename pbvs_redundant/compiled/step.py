"""The controller step compiled with numba: the maths of the numpy code, in one call.

Optional: ``PassivityController.step`` and ``compute`` use it when numba imports (``pip
install pbvs_redundant[fast]``) and the step is one it covers: a previous null-space basis to
stay continuous with (every step after the first), cond(J_b) inside the limit, a well-posed
alignment. Otherwise, and always with the environment variable ``PBVS_NO_NUMBA=1`` or
``controller.use_kernel = False``, the numpy code runs; both give the same result to
rounding (~1e-13, checked by tests/test_kernel.py).

The step reads Pinocchio's arrays in place (M and M^-1 from their upper triangles, C, N,
the frame Jacobians), evaluates the posture and joint-limit objectives itself (any other
objective is evaluated in Python and handed in), and writes every output into one array the
caller allocates (``output_layout``): returning arrays from numba costs ~1 us each, and
``ControlOutput`` makes views of that array only when an attribute is read. The constants
of the law come in two arrays (``pack_plan``). The SVD of J_b starts from the last step's
left singular vectors, so one or two Jacobi sweeps finish it.

Why: from Python every numpy call costs 1-3 us whatever its size and a step needs about a
hundred of them, against ~15 us for all its Pinocchio calls. Compiled, the small dense
products are plain loops, the SVD of J_b (m <= 6 rows) is a one-sided Jacobi SVD, the basis
is aligned by projecting the previous one onto the new null space and taking its polar factor
(exactly the orthogonal Procrustes solution of the numpy code), and the r x r, m x m systems
are solved by Cholesky. The functions compile on first use and are cached on disk.
"""

from __future__ import annotations

import math
import os

import numpy as np

__all__ = ["AVAILABLE", "controller_step", "disabled", "forward_dynamics", "output_layout", "pack_plan"]


def disabled() -> bool:
    """True when ``PBVS_NO_NUMBA`` is set to a non-empty value other than 0."""
    return os.environ.get("PBVS_NO_NUMBA", "") not in ("", "0")


try:
    if disabled():
        raise ImportError("disabled by PBVS_NO_NUMBA")
    from numba import njit
except ImportError:  # numba is optional: the numpy code is the reference implementation
    AVAILABLE = False
else:
    AVAILABLE = True


def _jit(f):
    return njit(cache=True, nogil=True, fastmath=False)(f) if AVAILABLE else f


#: Products larger than this many multiply-adds go to BLAS; smaller ones are plain loops.
_BLAS_WORK = 1000


@_jit
def _mm(A, B):
    """A @ B."""
    a, b = A.shape
    c = B.shape[1]
    if a * b * c > _BLAS_WORK:
        return np.ascontiguousarray(A) @ np.ascontiguousarray(B)
    out = np.zeros((a, c))
    for i in range(a):
        for k in range(b):
            x = A[i, k]
            for j in range(c):
                out[i, j] += x * B[k, j]
    return out


@_jit
def _mmt(A, B):
    """A @ B.T."""
    a, b = A.shape
    c = B.shape[0]
    if a * b * c > _BLAS_WORK:
        return np.ascontiguousarray(A) @ np.ascontiguousarray(B.T)
    out = np.empty((a, c))
    for i in range(a):
        for j in range(c):
            acc = 0.0
            for k in range(b):
                acc += A[i, k] * B[j, k]
            out[i, j] = acc
    return out


@_jit
def _mtm(A, B):
    """A.T @ B."""
    a, b = A.shape
    c = B.shape[1]
    out = np.zeros((b, c))
    for k in range(a):
        for i in range(b):
            x = A[k, i]
            for j in range(c):
                out[i, j] += x * B[k, j]
    return out


@_jit
def _mv(A, x):
    """A @ x."""
    a, b = A.shape
    out = np.empty(a)
    for i in range(a):
        acc = 0.0
        for k in range(b):
            acc += A[i, k] * x[k]
        out[i] = acc
    return out


@_jit
def _mtv(A, x):
    """A.T @ x."""
    a, b = A.shape
    out = np.zeros(b)
    for k in range(a):
        xk = x[k]
        for j in range(b):
            out[j] += A[k, j] * xk
    return out


@_jit
def _cholesky(A):
    """Lower L with L L^T = A, or an empty array when A is not positive definite."""
    n = A.shape[0]
    L = np.zeros((n, n))
    for j in range(n):
        d = A[j, j]
        for k in range(j):
            d -= L[j, k] * L[j, k]
        if not d > 0.0:
            return np.empty((0, 0))
        d = math.sqrt(d)
        L[j, j] = d
        for i in range(j + 1, n):
            s = A[i, j]
            for k in range(j):
                s -= L[i, k] * L[j, k]
            L[i, j] = s / d
    return L


@_jit
def _cho_solve(L, B):
    """A^-1 B (n, c) from the Cholesky factor L of A (row sweeps, contiguous inner loops)."""
    n, c = B.shape
    X = np.ascontiguousarray(B).copy()
    for i in range(n):  # L Y = B
        for k in range(i):
            lik = L[i, k]
            for j in range(c):
                X[i, j] -= lik * X[k, j]
        inv = 1.0 / L[i, i]
        for j in range(c):
            X[i, j] *= inv
    for i in range(n - 1, -1, -1):  # L^T X = Y
        for k in range(i + 1, n):
            lki = L[k, i]
            for j in range(c):
                X[i, j] -= lki * X[k, j]
        inv = 1.0 / L[i, i]
        for j in range(c):
            X[i, j] *= inv
    return X


@_jit
def _jacobi_svd(J, start):
    """Thin SVD J = L diag(s) R^T (L (m, m), s (m,) descending, R (n, m)) by one-sided Jacobi.

    ``start`` (m, m) is an orthogonal first guess of L: the last step's L makes J^T L nearly
    orthogonal already, so one or two sweeps finish (against about six from the identity).
    The result does not depend on it beyond rounding (signs aside, which no output sees).
    Returns an empty s when it does not converge or J is rank deficient.
    """
    m, n = J.shape
    A = _mtm(J, start)  # J^T start (n, m)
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


@_jit
def _aligned_basis(Zp, R):
    """Polar factor of Zp (I - R R^T): the orthonormal null-space basis closest to Zp.

    This is the orthogonal Procrustes alignment of any null-space basis onto Zp. Returns an
    empty array when the projection is too far from orthonormal to be taken reliably.
    """
    r, n = Zp.shape
    m = R.shape[1]
    W = Zp.copy()
    C = _mm(Zp, R)  # (r, m)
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
        E = _mmt(W, W)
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
        EW = _mm(E, W)
        for i in range(r):
            for j in range(n):
                W[i, j] = 1.5 * W[i, j] - 0.5 * EW[i, j]
    return np.empty((0, 0))


@_jit
def _image_error(features, P_h, minus_skew, lam, sign, H):
    """Linearized image-based e_e: xi = (J_f^T J_f)^-1 J_f^T (f - f_bar), e_e = e(exp(xi^)).

    ``features`` (k, 2) are the measured image points."""
    k = P_h.shape[0]
    N = np.zeros((6, 7))  # [J_f^T J_f | J_f^T residual]
    row = np.empty(7)
    for i in range(k):
        p0, p1, p2, p3 = P_h[i, 0], P_h[i, 1], P_h[i, 2], P_h[i, 3]
        x = p0 * H[0, 0] + p1 * H[0, 1] + p2 * H[0, 2] + p3 * H[0, 3]
        y = p0 * H[1, 0] + p1 * H[1, 1] + p2 * H[1, 2] + p3 * H[1, 3]
        z = p0 * H[2, 0] + p1 * H[2, 1] + p2 * H[2, 2] + p3 * H[2, 3]
        iz = 1.0 / z
        scale = (sign * lam) * iz
        f_scale = lam / (sign * z)
        for j in range(2):
            pj = x if j == 0 else y
            u = pj * iz
            for a in range(3):
                row[a] = (H[j, a] - u * H[2, a]) * scale
            for a in range(3):
                row[3 + a] = row[0] * minus_skew[i, 0, a] + row[1] * minus_skew[i, 1, a] + row[2] * minus_skew[i, 2, a]
            row[6] = features[i, j] - f_scale * pj
            for a in range(6):
                ra = row[a]
                for b in range(7):
                    N[a, b] += ra * row[b]
    L = _cholesky(N[:, :6])
    if L.shape[0] == 0:
        return np.empty(0)
    xi = _cho_solve(L, N[:, 6:7])[:, 0]
    return _exp6_error(xi)


@_jit
def _exp_coefficients(t2):
    """(sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3) for t^2 = |w|^2: exp(w^) = I + a w^ +
    b w^ w^ and the translation map I + b w^ + c w^ w^ of exp on SE(3)."""
    t = math.sqrt(t2)
    if t < 1e-4:  # Taylor series, exact to rounding below this angle
        a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0)
        b = 0.5 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0))
        c = (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0)) / 6.0
    else:
        st, ct = math.sin(t), math.cos(t)
        a = st / t
        b = (1.0 - ct) / t2
        c = (t - st) / (t2 * t)
    return a, b, c


@_jit
def _exp6_error(xi):
    """e(exp(xi^)) = [p; e_R(R)] (6,) of the SE(3) exponential, in closed form."""
    vx, vy, vz, wx, wy, wz = xi[0], xi[1], xi[2], xi[3], xi[4], xi[5]
    a, b, c = _exp_coefficients(wx * wx + wy * wy + wz * wz)
    # p = (I + b w^ + c w^ w^) v;  R - R^T = 2 a w^ since w^ w^ is symmetric: e_R = a w.
    cx, cy, cz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx  # w x v
    ccx, ccy, ccz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx  # w x (w x v)
    out = np.empty(6)
    out[0] = vx + b * cx + c * ccx
    out[1] = vy + b * cy + c * ccy
    out[2] = vz + b * cz + c * ccz
    out[3] = a * wx
    out[4] = a * wy
    out[5] = a * wz
    return out


@_jit
def _null_rate_times(LA, Z, Z_dot, ZM, M, M_dot, v, Jn_v):
    """J_n_dot v for the dynamic J_n = A^-1 Z M (A = Z M Z^T = L L^T) by products with vectors:
    A^-1 (Y v - A_dot J_n v), Y = Z_dot M + Z M_dot, A_dot = Y Z^T + Z M Z_dot^T, as in
    null_space.dynamically_consistent_jacobian; ``Jn_v`` is J_n v."""
    Yv = _mv(Z_dot, _mv(M, v)) + _mv(Z, _mv(M_dot, v))
    w = _mtv(Z, Jn_v)  # Z^T J_n v
    A_dot_u = _mv(Z_dot, _mv(M, w)) + _mv(Z, _mv(M_dot, w)) + _mv(ZM, _mtv(Z_dot, Jn_v))
    rhs = Yv - A_dot_u
    return _cho_solve(LA, rhs.reshape((rhs.shape[0], 1)))[:, 0]


#: Positions in the integer plan of ``_step`` (see ``pack_plan``).
_I_N, _I_M, _I_K, _I_DYNAMIC, _I_SHAPED, _I_IMAGE, _I_PROJECTED, _I_ACTIVE, _I_OBJECTIVE, _I_LIMITED = range(10)
_I_HEAD = 10
#: Positions in the float plan (the gains and the other constants of the law).
_F_W_PC, _F_W_RC, _F_LAMBDA, _F_SIGN, _F_CONDITION, _F_K2 = range(6)
_F_HEAD = 8
#: Objectives the kernel evaluates itself; any other is evaluated in Python and handed in.
OBJECTIVE_GIVEN, OBJECTIVE_POSTURE, OBJECTIVE_JOINT_LIMITS = 0, 2, 3


@_jit
def _finite_vector(x):
    for i in range(x.shape[0]):
        if not np.isfinite(x[i]):
            return False
    return True


@_jit
def _finite_matrix(A):
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            if not np.isfinite(A[i, j]):
                return False
    return True


@_jit
def _step(M, M_inv, C, g, J6, J6_dot, q, dq, Zp, svd_start, H_bar, features, given, plan_f, plan_i, out):
    """One controller evaluation written into ``out`` (layout ``output_layout``); 1 if done.

    ``svd_start`` (m, m) is the first guess of J_b's left singular vectors; the step
    overwrites it with this step's (see ``_jacobi_svd``).

    0 (nothing written that counts) leaves the step to the numpy code: NaN or inf in q, dq,
    the features or g_bar (the numpy code names it), cond(J_b) past the guard, a basis
    turned too far to align, or a factorisation that failed.

    M and M_inv are read from their upper triangles only (Pinocchio fills only the upper
    triangle of M^-1), so Pinocchio's own arrays can be passed as they are. ``given`` is
    [e_e (6) when the estimate is not the linearized image one, h (n), dh/dt (n), H] for an
    objective evaluated in Python. ``plan_f`` and ``plan_i`` are the constants ``pack_plan``
    lays out: gains, g_d^-1, the feature points, the task axes, the objective's data.
    """
    if not (_finite_vector(q) and _finite_vector(dq) and _finite_matrix(features) and _finite_matrix(H_bar)):
        return 0
    n, m, k = plan_i[_I_N], plan_i[_I_M], plan_i[_I_K]
    r = n - m
    dynamic, shaped, image = plan_i[_I_DYNAMIC] != 0, plan_i[_I_SHAPED] != 0, plan_i[_I_IMAGE] != 0
    projected, active = plan_i[_I_PROJECTED] != 0, plan_i[_I_ACTIVE] != 0
    kind, n_lim = plan_i[_I_OBJECTIVE], plan_i[_I_LIMITED]
    axes = plan_i[_I_HEAD : _I_HEAD + m]
    q_index = plan_i[_I_HEAD + m : _I_HEAD + m + n_lim]
    v_index = plan_i[_I_HEAD + m + n_lim : _I_HEAD + m + 2 * n_lim]
    w_pc, w_rc, lam, sign = plan_f[_F_W_PC], plan_f[_F_W_RC], plan_f[_F_LAMBDA], plan_f[_F_SIGN]
    cond_guard, k2 = plan_f[_F_CONDITION], plan_f[_F_K2]
    o = _F_HEAD
    H_d_inv = plan_f[o : o + 16].reshape((4, 4))
    o += 16
    minus_AdT = plan_f[o : o + 36].reshape((6, 6))
    o += 36
    G = plan_f[o : o + 6 * m].reshape((m, 6))
    o += 6 * m
    W_c, W_e, minus_K_e = plan_f[o : o + 6], plan_f[o + 6 : o + 12], plan_f[o + 12 : o + 18]
    o += 18
    K_c_task = plan_f[o : o + m]
    o += m
    K_xi = plan_f[o : o + n]
    o += n
    P_h = plan_f[o : o + 4 * k].reshape((k, 4))
    o += 4 * k
    minus_skew = plan_f[o : o + 9 * k].reshape((k, 3, 3))
    o += 9 * k

    # Symmetric M and M^-1 from their upper triangles.
    Ms = np.empty((n, n))
    Mi = np.empty((n, n))
    for i in range(n):
        for j in range(i, n):
            Ms[i, j] = M[i, j]
            Ms[j, i] = M[i, j]
            Mi[i, j] = M_inv[i, j]
            Mi[j, i] = M_inv[i, j]

    # Body Jacobian on the task axes, its SVD and the aligned null-space basis.
    J = np.empty((m, n))
    J_dot = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            J[i, j] = J6[axes[i], j]
            J_dot[i, j] = J6_dot[axes[i], j]
    Lsv, s, R = _jacobi_svd(J, svd_start)
    if s.shape[0] == 0 or not s[0] <= cond_guard * s[m - 1]:
        return 0
    svd_start[:, :] = Lsv
    if r > 0:
        Z = _aligned_basis(Zp, R)
        if Z.shape[0] == 0:
            return 0
    else:
        Z = np.empty((0, n))
    J_pinv = np.empty((n, m))  # R diag(1/s) L^T
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for kk in range(m):
                acc += R[i, kk] / s[kk] * Lsv[j, kk]
            J_pinv[i, j] = acc
    Z_dot = _mmt(_mmt(Z, J_dot), J_pinv)
    for i in range(r):
        for j in range(n):
            Z_dot[i, j] = -Z_dot[i, j]

    # J_n and J_e^-1 = [J^#, Z^T] (15).
    if dynamic and r == 1:  # A = Z M Z^T is a number: J_n = Z M / A
        J_n = np.empty((1, n))
        J_n_dot = np.empty((1, n))
        a = 0.0
        a_dot = 0.0
        for j in range(n):
            zm = 0.0
            y = 0.0
            for i in range(n):
                zm += Z[0, i] * Ms[i, j]
                y += Z_dot[0, i] * Ms[i, j] + Z[0, i] * (C[i, j] + C[j, i])
            J_n[0, j] = zm
            J_n_dot[0, j] = y
            a += zm * Z[0, j]
            a_dot += y * Z[0, j] + zm * Z_dot[0, j]
        for j in range(n):
            J_n[0, j] /= a
            J_n_dot[0, j] = (J_n_dot[0, j] - a_dot * J_n[0, j]) / a
    # With r > 1 the matrix J_n_dot would cost O(r n^2) four times over; the step needs it
    # only times q_d_dot (and grad H for the paper's direction), which _null_rate_times gives
    # in O(n^2 + r n). Its rows of J_e_dot are then formed by ControlOutput on demand, from M
    # and C stored with the output ("rate_pending").
    lazy_rate = dynamic and r > 1
    ZM = np.empty((0, n))
    LA = np.empty((0, 0))
    M_dot = np.empty((0, 0))
    if dynamic and r == 0:
        J_n, J_n_dot = np.empty((0, n)), np.empty((0, n))
    if lazy_rate:
        ZM = _mm(Z, Ms)
        LA = _cholesky(_mmt(ZM, Z))  # A = Z M Z^T
        if LA.shape[0] == 0:
            return 0
        M_dot = C + C.T
        J_n = _cho_solve(LA, ZM)
        J_n_dot = np.zeros((r, n))  # not formed (see above)
    if dynamic:
        MiJt = _mmt(Mi, J)  # (n, m)
        LJ = _cholesky(_mm(J, MiJt))
        if LJ.shape[0] == 0:
            return 0
        J_task_inv = np.ascontiguousarray(_cho_solve(LJ, np.ascontiguousarray(MiJt.T)).T)
    else:
        J_n, J_n_dot, J_task_inv = Z, Z_dot, J_pinv

    # The output array: vectors, scalars, then the extended task space (output_layout).
    o_tau, o_ue, o_vbar, o_ec, o_ee = 0, n, n + 6, n + 12, n + 18
    o_xi, o_xed, o_xed_dot, o_qd, o_dqe = n + 24, 2 * n + 24, 3 * n + 24, 4 * n + 24, 5 * n + 24
    o_sc = 6 * n + 24
    o_s = o_sc + 6
    o_je = o_s + m
    J_e = out[o_je : o_je + n * n].reshape((n, n))
    J_e_dot = out[o_je + n * n : o_je + 2 * n * n].reshape((n, n))
    J_e_inv = out[o_je + 2 * n * n : o_je + 3 * n * n].reshape((n, n))
    o_z = o_je + 3 * n * n  # d/dt J_e^-1 (2 n^3 multiply-adds) is left to ControlOutput, on demand
    J_e[:m] = J
    J_e[m:] = J_n
    J_e_dot[:m] = J_dot
    J_e_dot[m:] = J_n_dot
    J_e_inv[:, :m] = J_task_inv
    J_e_inv[:, m:] = Z.T
    for i in range(r):
        for j in range(n):
            out[o_z + i * n + j] = Z[i, j]
            out[o_z + r * n + i * n + j] = Z_dot[i, j]
    for i in range(m):
        out[o_s + i] = s[i]
    o_pending = o_z + 2 * r * n + 2 * n * n
    out[o_pending] = 1.0 if lazy_rate else 0.0
    if lazy_rate:
        o_M = o_z + 2 * r * n
        for i in range(n):
            for j in range(n):
                out[o_M + i * n + j] = Ms[i, j]
                out[o_M + n * n + i * n + j] = C[i, j]

    # Visual errors and the outputs nu (26): g_ec = g_d^-1 g_bar.
    H_ec = _mm(H_d_inv, H_bar)
    e_c = out[o_ec : o_ec + 6]
    e_c[0], e_c[1], e_c[2] = H_ec[0, 3], H_ec[1, 3], H_ec[2, 3]
    e_c[3] = 0.5 * H_ec[2, 1] - 0.5 * H_ec[1, 2]
    e_c[4] = 0.5 * H_ec[0, 2] - 0.5 * H_ec[2, 0]
    e_c[5] = 0.5 * H_ec[1, 0] - 0.5 * H_ec[0, 1]
    e_e = out[o_ee : o_ee + 6]
    if image:
        err = _image_error(features, P_h, minus_skew, lam, sign, H_bar)
        if err.shape[0] == 0:
            return 0
        e_e[:] = err
    else:
        e_e[:] = given[:6]
    We = W_c * e_c
    nu_c = _mv(minus_AdT, We)
    nu_e = np.empty(6)
    u_e = out[o_ue : o_ue + 6]
    for i in range(3):
        nu_e[i] = We[0] * H_ec[0, i] + We[1] * H_ec[1, i] + We[2] * H_ec[2, i] - W_e[i] * e_e[i]
        nu_e[3 + i] = We[3] * H_ec[0, i] + We[4] * H_ec[1, i] + We[5] * H_ec[2, i] - W_e[3 + i] * e_e[3 + i]
    for i in range(6):
        u_e[i] = minus_K_e[i] * nu_e[i]

    # Estimator dynamics (5): V_bar = u_e - Ad(g_bar^-1) J_b dq, and e_c_dot.
    V = _mv(J6, dq)
    px, py, pz = H_bar[0, 3], H_bar[1, 3], H_bar[2, 3]
    l0 = V[0] - (py * V[5] - pz * V[4])
    l1 = V[1] - (pz * V[3] - px * V[5])
    l2 = V[2] - (px * V[4] - py * V[3])
    V_bar = out[o_vbar : o_vbar + 6]
    for i in range(3):
        V_bar[i] = u_e[i] - (H_bar[0, i] * l0 + H_bar[1, i] * l1 + H_bar[2, i] * l2)
        V_bar[3 + i] = u_e[3 + i] - (H_bar[0, i] * V[3] + H_bar[1, i] * V[4] + H_bar[2, i] * V[5])
    trace = H_ec[0, 0] + H_ec[1, 1] + H_ec[2, 2]
    e_c_dot = np.empty(6)
    for i in range(3):
        e_c_dot[i] = H_ec[i, 0] * V_bar[0] + H_ec[i, 1] * V_bar[1] + H_ec[i, 2] * V_bar[2]
        e_c_dot[3 + i] = 0.5 * (
            trace * V_bar[3 + i] - (V_bar[3] * H_ec[0, i] + V_bar[4] * H_ec[1, i] + V_bar[5] * H_ec[2, i])
        )

    # The secondary objective H, h = grad H and dh/dt.
    h = np.zeros(n)
    h_dot = np.zeros(n)
    if kind == OBJECTIVE_POSTURE:  # H = -1/2 |q_ref - q|^2 on vector-space joints
        value = 0.0
        for i in range(n):
            d = plan_f[o + i] - q[i]
            h[i] = d
            h_dot[i] = -dq[i]
            value += d * d
        value = -0.5 * value
    elif kind == OBJECTIVE_JOINT_LIMITS:  # cubic potentials inside the margins
        lower, upper = plan_f[o : o + n_lim], plan_f[o + n_lim : o + 2 * n_lim]
        delta = plan_f[o + 2 * n_lim : o + 3 * n_lim]
        value = 0.0
        for i in range(n_lim):
            x = q[q_index[i]]
            s_hi = max(0.0, (x - (upper[i] - delta[i])) / delta[i])
            s_lo = max(0.0, ((lower[i] + delta[i]) - x) / delta[i])
            h[v_index[i]] = -3.0 * (s_hi * s_hi - s_lo * s_lo) / delta[i]
            h_dot[v_index[i]] = (-6.0 * (s_hi + s_lo) / (delta[i] * delta[i])) * dq[v_index[i]]
            value += s_hi * s_hi * s_hi + s_lo * s_lo * s_lo
        value = -value
    else:
        value = given[6 + 2 * n]
        h[:] = given[6 : 6 + n]
        h_dot[:] = given[6 + n : 6 + 2 * n]

    # x_ed_dot, its rate and the torque of (23) through (20), written straight into out.
    xed = out[o_xed : o_xed + n]
    xed_dot = out[o_xed_dot : o_xed_dot + n]
    for i in range(m):
        a0 = 0.0
        a1 = 0.0
        for j in range(6):
            a0 += G[i, j] * e_c[j]
            a1 += G[i, j] * e_c_dot[j]
        xed[i] = a0
        xed_dot[i] = a1
    if active and r > 0:
        D, D_dot = (Z, Z_dot) if projected else (J_n, J_n_dot)
        for i in range(r):
            a0 = 0.0
            a1 = 0.0
            for j in range(n):
                a0 += D[i, j] * h[j]
                a1 += D_dot[i, j] * h[j] + D[i, j] * h_dot[j]
            xed[m + i] = k2 * a0
            xed_dot[m + i] = k2 * a1
        if lazy_rate and not projected:  # add J_n_dot h, not in the zero rows of J_n_dot
            Jn_dot_h = _null_rate_times(LA, Z, Z_dot, ZM, Ms, M_dot, h, _mv(J_n, h))
            for i in range(r):
                xed_dot[m + i] += k2 * Jn_dot_h[i]
    else:
        for i in range(m, n):
            xed[i] = 0.0
            xed_dot[i] = 0.0
    qd_dot = out[o_qd : o_qd + n]
    xi = out[o_xi : o_xi + n]
    dq_err = out[o_dqe : o_dqe + n]
    for i in range(n):
        a0 = 0.0
        a2 = -xed[i]
        for j in range(n):
            a0 += J_e_inv[i, j] * xed[j]
            a2 += J_e[i, j] * dq[j]
        qd_dot[i] = a0
        xi[i] = a2
    # q_d_ddot = d/dt (J_e^-1 x_ed_dot) = J_e^-1 (x_ed_ddot - J_e_dot q_d_dot), with (16).
    w = np.empty(n)
    for i in range(n):
        acc = xed_dot[i]
        for j in range(n):
            acc -= J_e_dot[i, j] * qd_dot[j]
        w[i] = acc
    if lazy_rate:  # the rows of J_n_dot, as products
        Jn_dot_qd = _null_rate_times(LA, Z, Z_dot, ZM, Ms, M_dot, qd_dot, _mv(J_n, qd_dot))
        for i in range(r):
            w[m + i] -= Jn_dot_qd[i]
    qd_ddot = _mv(J_e_inv, w)
    for i in range(n):
        dq_err[i] = dq[i] - qd_dot[i]
    M_dq_err = np.empty(n)
    tau = out[o_tau : o_tau + n]
    for i in range(n):
        a0 = 0.0
        a1 = g[i]
        for j in range(n):
            a0 += Ms[i, j] * dq_err[j]
            a1 += Ms[i, j] * qd_ddot[j] + C[i, j] * qd_dot[j]
        for j in range(6):
            a1 -= J6[j, i] * nu_c[j]
        M_dq_err[i] = a0
        tau[i] = a1
    diss = 0.0
    if shaped:
        k_xi = K_xi[0]
        for i in range(n):
            tau[i] -= k_xi * M_dq_err[i]
            diss += dq_err[i] * M_dq_err[i]
        diss *= k_xi
    else:
        for j in range(n):
            kx = K_xi[j] * xi[j]
            diss += xi[j] * kx
            for i in range(n):
                tau[i] -= J_e[j, i] * kx
    for i in range(m):
        nc = nu_c[axes[i]]
        diss += nc * (K_c_task[i] * nc)
    diss -= np.dot(nu_e, u_e)
    pp = e_c[0] * e_c[0] + e_c[1] * e_c[1] + e_c[2] * e_c[2]
    manipulability = 1.0
    for i in range(m):
        manipulability *= s[i]
    out[o_sc] = diss
    out[o_sc + 1] = 0.5 * np.dot(dq_err, M_dq_err)
    out[o_sc + 2] = 0.5 * w_pc * pp + w_rc * (0.5 * (3.0 - trace))
    out[o_sc + 3] = value
    out[o_sc + 4] = manipulability
    out[o_sc + 5] = s[0] / s[m - 1]
    return 1


@_jit
def _forward_dynamics(M_inv, C, g, dq, tau, out):
    """out = M^-1 (tau - C dq - N) of (19), M^-1 read from its upper triangle."""
    n = dq.shape[0]
    b = np.empty(n)
    for i in range(n):
        acc = tau[i] - g[i]
        for j in range(n):
            acc -= C[i, j] * dq[j]
        b[i] = acc
    for i in range(n):
        acc = 0.0
        for j in range(n):
            acc += (M_inv[i, j] if i <= j else M_inv[j, i]) * b[j]
        out[i] = acc


def output_layout(n: int, m: int) -> dict[str, tuple[int, int, tuple[int, ...] | None]]:
    """name -> (start, stop, shape) in the packed output of one step; shape None for a float.

    The vectors and scalars come first (a recorder copies that head in one go), then the
    extended task space (without d/dt J_e^-1, which ``ControlOutput.extended`` forms on demand).
    ``null_space_velocity`` and its error are the tails of x_ed_dot, xi_e.
    """
    r = n - m
    items = [("torque", (n,)), ("estimator_input", (6,)), ("estimate_velocity", (6,)), ("control_error", (6,)),
             ("estimation_error", (6,)), ("velocity_error", (n,)), ("desired_velocity", (n,)),
             ("desired_acceleration", (n,)), ("desired_joint_velocity", (n,)), ("joint_velocity_error", (n,)),
             ("dissipation", None), ("kinetic_storage", None), ("control_storage", None),
             ("objective_value", None), ("manipulability", None), ("condition_number", None),
             ("singular_values", (m,)), ("jacobian", (n, n)), ("jacobian_rate", (n, n)), ("inverse", (n, n)),
             ("basis", (r, n)), ("basis_rate", (r, n)), ("inertia", (n, n)), ("coriolis", (n, n)),
             ("rate_pending", None)]
    out, o = {}, 0
    for name, shape in items:
        size = 1 if shape is None else int(np.prod(shape))
        out[name] = (o, o + size, shape)
        o += size
    a = out["desired_velocity"][0]
    out["null_space_velocity"] = (a + m, a + n, (r,))
    a = out["velocity_error"][0]
    out["null_space_velocity_error"] = (a + m, a + n, (r,))
    out["size"] = (0, o, None)
    out["head"] = (0, out["singular_values"][0], None)
    return out


def pack_plan(n, m, axes, flags, scalars, H_d_inv, minus_AdT, G, W_c, W_e, minus_K_e, K_c_task, K_xi,
              P_h, minus_skew, objective_kind, objective_data=(), q_index=(), v_index=()):
    """The float and integer plans ``_step`` reads its constants from (one array each).

    flags = (dynamic, inertia_shaped, image, projected, active); scalars = (w_pc, w_rc,
    lambda, sign, condition guard, K_2nd). ``objective_data`` is q_ref for the posture
    objective, [lower, upper, delta] of the limited joints for the joint-limit one.
    """
    k = P_h.shape[0]
    ints = [n, m, k, *(int(bool(f)) for f in flags), int(objective_kind), len(q_index)]
    plan_i = np.array(ints + list(axes) + list(q_index) + list(v_index), dtype=np.int64)
    head = np.zeros(_F_HEAD)
    head[: len(scalars)] = scalars
    parts = [head, H_d_inv, minus_AdT, G, W_c, W_e, minus_K_e, K_c_task, K_xi, P_h, minus_skew, *objective_data]
    plan_f = np.concatenate([np.asarray(p, dtype=float).reshape(-1) for p in parts])
    return plan_f, plan_i


controller_step = _step
forward_dynamics = _forward_dynamics
