"""The controller step compiled with numba: the maths of the numpy code, in one call.

Optional: ``PassivityController.compute`` uses it when numba imports (``pip install
pbvs_redundant[fast]``) and the step is one it covers: a previous null-space basis to stay
continuous with (every step after the first), cond(J_b) inside the limit, a well-posed
alignment. Otherwise, and always with the environment variable ``PBVS_NO_NUMBA=1`` or
``controller.use_kernel = False``, the numpy code runs; both give the same result to
rounding (~1e-13, checked by tests/test_kernel.py).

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

__all__ = ["AVAILABLE", "controller_step", "disabled", "packed_layout"]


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
def _jacobi_svd(J):
    """Thin SVD J = L diag(s) R^T (L (m, m), s (m,) descending, R (n, m)) by one-sided Jacobi.

    Returns an empty s when it does not converge or J is rank deficient.
    """
    m, n = J.shape
    A = np.ascontiguousarray(J.T)
    V = np.eye(m)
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
    order = np.argsort(-sig)
    s = sig[order]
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
    """Linearized image-based e_e: xi = (J_f^T J_f)^-1 J_f^T (f - f_bar), e_e = e(exp(xi^))."""
    k = P_h.shape[0]
    N = np.zeros((6, 7))  # [J_f^T J_f | J_f^T residual]
    row = np.empty(7)
    for i in range(k):
        pc = np.empty(3)
        for a in range(3):
            pc[a] = P_h[i, 0] * H[a, 0] + P_h[i, 1] * H[a, 1] + P_h[i, 2] * H[a, 2] + P_h[i, 3] * H[a, 3]
        iz = 1.0 / pc[2]
        scale = (sign * lam) * iz
        f_scale = lam / (sign * pc[2])
        for j in range(2):
            u = pc[j] * iz
            for a in range(3):
                row[a] = (H[j, a] - u * H[2, a]) * scale
            for a in range(3):
                row[3 + a] = row[0] * minus_skew[i, 0, a] + row[1] * minus_skew[i, 1, a] + row[2] * minus_skew[i, 2, a]
            row[6] = features[2 * i + j] - f_scale * pc[j]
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
def _exp6_error(xi):
    """e(exp(xi^)) = [p; e_R(R)] (6,) of the SE(3) exponential, in closed form."""
    vx, vy, vz, wx, wy, wz = xi[0], xi[1], xi[2], xi[3], xi[4], xi[5]
    t2 = wx * wx + wy * wy + wz * wz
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
def _step(
    M, M_inv, C, g, J6, J6_dot, dq, Zp, H_bar, features, e_e_given, h, h_dot, k2, active,
    axes, flags, scalars, H_d_inv, minus_AdT, G, vec6, K_c_task, K_xi, P_h, minus_skew,
):
    """One controller evaluation: (ok, packed outputs, dissipation, kinetic, control storage).

    ok False (nothing computed) asks for the numpy code. The packed layout is ``packed_layout``.

    flags = [dynamic, inertia_shaped, image, projected]; scalars = [w_pc, w_rc, lambda,
    sign, condition guard]; vec6 = [W_c; W_e; -K_e].
    """
    n = M.shape[0]
    m = axes.shape[0]
    r = n - m
    dynamic, shaped, image, projected = flags[0] != 0, flags[1] != 0, flags[2] != 0, flags[3] != 0
    w_pc, w_rc, lam, sign, cond_guard = scalars[0], scalars[1], scalars[2], scalars[3], scalars[4]
    fail = (False, np.empty(0), 0.0, 0.0, 0.0)

    # Body Jacobian on the task axes, its SVD and the aligned null-space basis.
    J = np.empty((m, n))
    J_dot = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            J[i, j] = J6[axes[i], j]
            J_dot[i, j] = J6_dot[axes[i], j]
    Lsv, s, R = _jacobi_svd(J)
    if s.shape[0] == 0 or not s[0] <= cond_guard * s[m - 1]:
        return fail
    if r > 0:
        Z = _aligned_basis(Zp, R)
        if Z.shape[0] == 0:
            return fail
    else:
        Z = np.empty((0, n))
    J_pinv = np.empty((n, m))  # R diag(1/s) L^T
    for i in range(n):
        for j in range(m):
            acc = 0.0
            for k in range(m):
                acc += R[i, k] / s[k] * Lsv[j, k]
            J_pinv[i, j] = acc
    Z_dot = _mmt(_mmt(Z, J_dot), J_pinv)
    for i in range(r):
        for j in range(n):
            Z_dot[i, j] = -Z_dot[i, j]

    # J_n and J_e^-1 = [J^#, Z^T] (15).
    if dynamic:
        ZM = _mm(Z, M)
        A = _mmt(ZM, Z)
        M_dot = C + C.T
        Y = _mm(Z_dot, M) + _mm(Z, M_dot)
        A_dot = _mmt(Y, Z) + _mmt(ZM, Z_dot)
        if r == 1:
            a = A[0, 0]
            J_n = ZM / a
            J_n_dot = (Y - A_dot[0, 0] * J_n) / a
        elif r > 1:
            LA = _cholesky(A)
            if LA.shape[0] == 0:
                return fail
            J_n = _cho_solve(LA, ZM)
            J_n_dot = _cho_solve(LA, Y - _mm(A_dot, J_n))
        else:
            J_n, J_n_dot = ZM, Y
        MiJt = _mmt(M_inv, J)  # (n, m)
        LJ = _cholesky(_mm(J, MiJt))
        if LJ.shape[0] == 0:
            return fail
        J_task_inv = np.ascontiguousarray(_cho_solve(LJ, np.ascontiguousarray(MiJt.T)).T)
    else:
        J_n, J_n_dot, J_task_inv = Z, Z_dot, J_pinv
    J_e = np.empty((n, n))
    J_e_dot = np.empty((n, n))
    J_e_inv = np.empty((n, n))
    J_e[:m] = J
    J_e[m:] = J_n
    J_e_dot[:m] = J_dot
    J_e_dot[m:] = J_n_dot
    J_e_inv[:, :m] = J_task_inv
    J_e_inv[:, m:] = Z.T
    J_e_inv_dot = _mm(_mm(J_e_inv, J_e_dot), J_e_inv)
    for i in range(n):
        for j in range(n):
            J_e_inv_dot[i, j] = -J_e_inv_dot[i, j]

    # Visual errors and the outputs nu (26): g_ec = g_d^-1 g_bar.
    H_ec = _mm(H_d_inv, H_bar)
    e_c = np.empty(6)
    e_c[0], e_c[1], e_c[2] = H_ec[0, 3], H_ec[1, 3], H_ec[2, 3]
    e_c[3] = 0.5 * H_ec[2, 1] - 0.5 * H_ec[1, 2]
    e_c[4] = 0.5 * H_ec[0, 2] - 0.5 * H_ec[2, 0]
    e_c[5] = 0.5 * H_ec[1, 0] - 0.5 * H_ec[0, 1]
    if image:
        e_e = _image_error(features, P_h, minus_skew, lam, sign, H_bar)
        if e_e.shape[0] == 0:
            return fail
    else:
        e_e = e_e_given.copy()
    We = vec6[0] * e_c
    nu_c = _mv(minus_AdT, We)
    nu_e = np.empty(6)
    u_e = np.empty(6)
    for i in range(3):
        nu_e[i] = We[0] * H_ec[0, i] + We[1] * H_ec[1, i] + We[2] * H_ec[2, i] - vec6[1, i] * e_e[i]
        nu_e[3 + i] = We[3] * H_ec[0, i] + We[4] * H_ec[1, i] + We[5] * H_ec[2, i] - vec6[1, 3 + i] * e_e[3 + i]
    for i in range(6):
        u_e[i] = vec6[2, i] * nu_e[i]

    # Estimator dynamics (5): V_bar = u_e - Ad(g_bar^-1) J_b dq, and e_c_dot.
    V = _mv(J6, dq)
    px, py, pz = H_bar[0, 3], H_bar[1, 3], H_bar[2, 3]
    l0 = V[0] - (py * V[5] - pz * V[4])
    l1 = V[1] - (pz * V[3] - px * V[5])
    l2 = V[2] - (px * V[4] - py * V[3])
    V_bar = np.empty(6)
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

    # x_ed_dot, its rate and the torque of (23) through (20).
    xed = np.empty(n)
    xed_dot = np.empty(n)
    xed[:m] = _mv(G, e_c)
    xed_dot[:m] = _mv(G, e_c_dot)
    if active and r > 0:
        if projected:
            D, D_dot = Z, Z_dot
        else:
            D, D_dot = J_n, J_n_dot
        xed[m:] = k2 * _mv(D, h)
        xed_dot[m:] = k2 * (_mv(D_dot, h) + _mv(D, h_dot))
    else:
        xed[m:] = 0.0
        xed_dot[m:] = 0.0
    qd_dot = _mv(J_e_inv, xed)
    qd_ddot = _mv(J_e_inv, xed_dot) + _mv(J_e_inv_dot, xed)
    xi = _mv(J_e, dq) - xed
    dq_err = dq - qd_dot
    M_dq_err = _mv(M, dq_err)
    tau = _mv(M, qd_ddot) + _mv(C, qd_dot) + g - _mtv(J6, nu_c)
    if shaped:
        k = K_xi[0]
        tau -= k * M_dq_err
        diss = k * np.dot(dq_err, M_dq_err)
    else:
        Kx = K_xi * xi
        tau -= _mtv(J_e, Kx)
        diss = np.dot(xi, Kx)
    for i in range(m):
        nc = nu_c[axes[i]]
        diss += nc * (K_c_task[i] * nc)
    diss -= np.dot(nu_e, u_e)
    pp = e_c[0] * e_c[0] + e_c[1] * e_c[1] + e_c[2] * e_c[2]
    control_storage = 0.5 * w_pc * pp + w_rc * (0.5 * (3.0 - trace))
    kinetic = 0.5 * np.dot(dq_err, M_dq_err)
    # One packed array: returning many arrays costs ~1 us each in boxing (see PACKED_LAYOUT).
    out = np.empty(6 * n + 24 + 4 * n * n + 2 * r * n + m)
    o = 0
    for v in (tau, u_e, V_bar, e_c, e_e, xi, xed, xed_dot, qd_dot, dq_err):
        out[o : o + v.shape[0]] = v
        o += v.shape[0]
    for A2 in (J_e, J_e_dot, J_e_inv, J_e_inv_dot, Z, Z_dot):
        rows, cols = A2.shape
        for i in range(rows):
            out[o : o + cols] = A2[i]
            o += cols
    out[o : o + m] = s
    return (True, out, diss, kinetic, control_storage)


def packed_layout(n: int, m: int) -> list[tuple[str, int, int, tuple[int, ...]]]:
    """(name, start, stop, shape) of each output in the packed array of ``controller_step``."""
    r = n - m
    items = [("tau", (n,)), ("u_e", (6,)), ("V_bar", (6,)), ("e_c", (6,)), ("e_e", (6,)), ("xi", (n,)),
             ("xed", (n,)), ("xed_dot", (n,)), ("qd_dot", (n,)), ("dq_err", (n,)), ("J_e", (n, n)),
             ("J_e_dot", (n, n)), ("J_e_inv", (n, n)), ("J_e_inv_dot", (n, n)), ("Z", (r, n)),
             ("Z_dot", (r, n)), ("s", (m,))]
    out, o = [], 0
    for name, shape in items:
        size = int(np.prod(shape))
        out.append((name, o, o + size, shape))
        o += size
    return out


controller_step = _step
