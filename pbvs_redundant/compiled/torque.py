"""Twin of the torque in ``PassivityController.compute``: x_ed_dot of (17)-(18) (with the
``inertia`` direction), q_d_dot and its rate through (16), the torque of (23) mapped to the
joints by (20), and the dissipation (32)."""

from __future__ import annotations

import numpy as np

from .jit import jit, jit_inline
from .linalg import cho_solve, cholesky, mm, mmt, mv

__all__ = ["desired_velocity", "dissipation", "inertia_direction", "joint_acceleration", "joint_velocities", "torque"]


@jit
def inertia_direction(Z, Z_dot, M, C):
    """Twin of ``control.passivity._inertia_direction``: (D, D_dot) (r, n) of D = A^-1 Z, A = Z M Z^T,
    D_dot = A^-1 (Z_dot - A_dot D), A_dot = Z_dot M Z^T + Z M Z_dot^T + Z M_dot Z^T, M_dot = C + C^T;
    M symmetric (full). Empty arrays when A is not positive definite."""
    r, n = Z.shape
    ZM = mm(Z, M)
    L = cholesky(mmt(ZM, Z))
    if L.shape[0] == 0:
        return np.empty((0, n)), np.empty((0, n))
    M_dot = C + C.T
    A_dot = mmt(Z_dot, ZM)
    for i in range(r):
        for j in range(i, r):
            x = A_dot[i, j] + A_dot[j, i]
            A_dot[i, j] = x
            A_dot[j, i] = x
    A_dot += mmt(mm(Z, M_dot), Z)
    D = cho_solve(L, Z)
    return D, cho_solve(L, Z_dot - mm(A_dot, D))


@jit_inline
def desired_velocity(G, e_c, e_c_dot, D, D_dot, h, h_dot, k2, xed, xed_dot):
    """x_ed_dot = [u_d; xnd_dot] and its rate written into xed, xed_dot (n,): u_d = G e_c on the
    task axes, xnd_dot = K_2nd D h of (18) with D = Z or J_n (r, n); D of no rows: xnd_dot = 0."""
    m = G.shape[0]
    for i in range(m):
        a0 = 0.0
        a1 = 0.0
        for j in range(6):
            a0 += G[i, j] * e_c[j]
            a1 += G[i, j] * e_c_dot[j]
        xed[i] = a0
        xed_dot[i] = a1
    if D.shape[0] > 0:
        for i in range(D.shape[0]):
            a0 = 0.0
            a1 = 0.0
            for j in range(D.shape[1]):
                a0 += D[i, j] * h[j]
                a1 += D_dot[i, j] * h[j] + D[i, j] * h_dot[j]
            xed[m + i] = k2 * a0
            xed_dot[m + i] = k2 * a1
    else:
        for i in range(m, xed.shape[0]):
            xed[i] = 0.0
            xed_dot[i] = 0.0


@jit_inline
def joint_velocities(J_e, J_e_inv, xed, dq, qd_dot, xi):
    """q_d_dot = J_e^-1 x_ed_dot and xi_e = J_e dq - x_ed_dot written into qd_dot, xi (n,)."""
    n = dq.shape[0]
    for i in range(n):
        a0 = 0.0
        a2 = -xed[i]
        for j in range(n):
            a0 += J_e_inv[i, j] * xed[j]
            a2 += J_e[i, j] * dq[j]
        qd_dot[i] = a0
        xi[i] = a2


@jit_inline
def joint_acceleration(J_e_dot, J_e_inv, xed_dot, qd_dot, Jn_dot_qd):
    """q_d_ddot = d/dt (J_e^-1 x_ed_dot) = J_e^-1 (x_ed_ddot - J_e_dot q_d_dot), with (16).

    ``Jn_dot_qd`` (r,) is J_n_dot q_d_dot where the rows of J_n_dot in J_e_dot are left zero
    (the dynamic J_n with r > 1), else empty."""
    n = qd_dot.shape[0]
    w = np.empty(n)
    for i in range(n):
        acc = xed_dot[i]
        for j in range(n):
            acc -= J_e_dot[i, j] * qd_dot[j]
        w[i] = acc
    m = n - Jn_dot_qd.shape[0]
    for i in range(Jn_dot_qd.shape[0]):
        w[m + i] -= Jn_dot_qd[i]
    return mv(J_e_inv, w)


@jit_inline
def torque(M, C, g, J6, J_e, nu_c, dq, qd_dot, qd_ddot, xi, K_xi, inertia_shaped, dq_err, tau):
    """tau = M q_d_ddot + C q_d_dot + N - J_b^T nu_c - (K_xi part) of (23) via (20), into tau;
    dq - q_d_dot into dq_err. With ``inertia_shaped`` the damping is K_xi[0] M (dq - q_d_dot),
    else J_e^T K_xi xi_e.

    Returns (the K_xi part of the dissipation (32), the kinetic storage 1/2 xi_e^T M_e xi_e).
    """
    n = dq.shape[0]
    for i in range(n):
        dq_err[i] = dq[i] - qd_dot[i]
    M_dq_err = np.empty(n)
    for i in range(n):
        a0 = 0.0
        a1 = g[i]
        for j in range(n):
            a0 += M[i, j] * dq_err[j]
            a1 += M[i, j] * qd_ddot[j] + C[i, j] * qd_dot[j]
        for j in range(6):
            a1 -= J6[j, i] * nu_c[j]
        M_dq_err[i] = a0
        tau[i] = a1
    diss = 0.0
    if inertia_shaped:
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
    return diss, 0.5 * np.dot(dq_err, M_dq_err)


@jit_inline
def dissipation(dissipation_xi, nu_c, axes, K_c_task, nu_e, u_e):
    """nu^T K nu of (32): the K_xi part, nu_c^T K_c nu_c on the task axes, and nu_e^T K_e nu_e
    (= -nu_e^T u_e, since u_e = -K_e nu_e exactly)."""
    diss = dissipation_xi
    for i in range(axes.shape[0]):
        nc = nu_c[axes[i]]
        diss += nc * (K_c_task[i] * nc)
    return diss - np.dot(nu_e, u_e)
