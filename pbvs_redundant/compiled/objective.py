"""Twins of the objectives' ``evaluate`` (tasks/): H, h = grad H and dh/dt of the posture,
joint-limit and manipulability objectives, written into h and h_dot (n,), H returned."""

from __future__ import annotations

import numpy as np

from .jit import jit, jit_inline
from .linalg import cho_solve, cholesky, mm, mmt

__all__ = ["joint_limits", "manipulability_terms", "posture"]


@jit_inline
def posture(q_ref, q, dq, h, h_dot):
    """H = -1/2 |q_ref - q|^2, h = q_ref - q, dh/dt = -dq (vector-space joints: PostureObjective)."""
    value = 0.0
    for i in range(q.shape[0]):
        d = q_ref[i] - q[i]
        h[i] = d
        h_dot[i] = -dq[i]
        value += d * d
    return -0.5 * value


@jit_inline
def joint_limits(lower, upper, delta, q_index, v_index, q, dq, h, h_dot):
    """The cubic potentials of JointLimitObjective inside the margins ``delta`` of the limited
    joints (their entries ``q_index`` in q, ``v_index`` in dq and h); h, h_dot zero elsewhere."""
    for i in range(h.shape[0]):
        h[i] = 0.0
        h_dot[i] = 0.0
    value = 0.0
    for i in range(q_index.shape[0]):
        x = q[q_index[i]]
        s_hi = max(0.0, (x - (upper[i] - delta[i])) / delta[i])
        s_lo = max(0.0, ((lower[i] + delta[i]) - x) / delta[i])
        h[v_index[i]] = -3.0 * (s_hi * s_hi - s_lo * s_lo) / delta[i]
        h_dot[v_index[i]] = (-6.0 * (s_hi + s_lo) / (delta[i] * delta[i])) * dq[v_index[i]]
        value += s_hi * s_hi * s_hi + s_lo * s_lo * s_lo
    return -value


@jit
def manipulability_terms(J6, J6_dot, axes, zero_pairs, h, h_dot):
    """Twin of ``tasks.manipulability.manipulability_terms``: w = sqrt(det(J J^T)) returned,
    grad w and its rate written into h, h_dot (zero where w = 0), J = J6[axes].

    With P = J^+ and its rate P_dot, a_j, b_j of (P, J) and their rates per column j, then
    T_jk = a_j . v_k + b_j . w_k and its rate summed over j where ``zero_pairs`` (n, n) is 0.
    det(J J^T) is the squared product of the diagonal of its Cholesky factor (no factor: w = 0).
    """
    m = axes.shape[0]
    n = J6.shape[1]
    J = np.empty((m, n))
    J_dot = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            J[i, j] = J6[axes[i], j]
            J_dot[i, j] = J6_dot[axes[i], j]
    for k in range(n):
        h[k] = 0.0
        h_dot[k] = 0.0
    L = cholesky(mmt(J, J))
    if L.shape[0] == 0:
        return 0.0
    w = 1.0
    for i in range(m):
        w *= L[i, i]
    JJt_inv = cho_solve(L, np.eye(m))
    P = np.ascontiguousarray(mm(JJt_inv, J).T)  # J^T (J J^T)^-1 (n, m)
    A_dot = mmt(J_dot, J)
    for i in range(m):
        for j in range(i, m):
            x = A_dot[i, j] + A_dot[j, i]
            A_dot[i, j] = x
            A_dot[j, i] = x
    B = mm(A_dot, JJt_inv)  # (m, m)
    P_dot = np.ascontiguousarray(mm(JJt_inv, J_dot).T)  # J_dot^T (J J^T)^-1 ...
    w_rate = 0.0  # (dw/dt) / w = tr(J_dot J^+)
    for i in range(n):
        for j in range(m):
            w_rate += J_dot[j, i] * P[i, j]
            acc = 0.0
            for kk in range(m):
                acc += P[i, kk] * B[kk, j]
            P_dot[i, j] -= acc  # ... - P (J_dot J^T + J J_dot^T) (J J^T)^-1
    Q = np.zeros((n, 6))
    Q_dot = np.zeros((n, 6))
    for i in range(n):
        for j in range(m):
            Q[i, axes[j]] = P[i, j]
            Q_dot[i, axes[j]] = P_dot[i, j]
    ab = np.empty((n, 6))  # [a, b] of (P, J) per column
    ab_dot = np.empty((n, 6))
    for j in range(n):
        for c in range(3):
            c1 = (c + 1) % 3
            c2 = (c + 2) % 3
            qv1, qv2, qw1, qw2 = Q[j, c1], Q[j, c2], Q[j, 3 + c1], Q[j, 3 + c2]
            dv1, dv2, dw1, dw2 = Q_dot[j, c1], Q_dot[j, c2], Q_dot[j, 3 + c1], Q_dot[j, 3 + c2]
            v1, v2, w1, w2 = J6[c1, j], J6[c2, j], J6[3 + c1, j], J6[3 + c2, j]
            vd1, vd2, wd1, wd2 = J6_dot[c1, j], J6_dot[c2, j], J6_dot[3 + c1, j], J6_dot[3 + c2, j]
            ab[j, c] = qv1 * w2 - qv2 * w1
            ab[j, 3 + c] = (qv1 * v2 - qv2 * v1) + (qw1 * w2 - qw2 * w1)
            ab_dot[j, c] = (qv1 * wd2 - qv2 * wd1) + (dv1 * w2 - dv2 * w1)
            ab_dot[j, 3 + c] = ((qv1 * vd2 - qv2 * vd1) + (dv1 * v2 - dv2 * v1)
                                + (qw1 * wd2 - qw2 * wd1) + (dw1 * w2 - dw2 * w1))
    for k in range(n):
        t = 0.0
        t_dot = 0.0
        for j in range(n):
            if zero_pairs[j, k] != 0:
                continue
            for c in range(6):
                t += ab[j, c] * J6[c, k]
                t_dot += ab_dot[j, c] * J6[c, k] + ab[j, c] * J6_dot[c, k]
        h[k] = w * t
        h_dot[k] = w * t_dot
    for k in range(n):
        h_dot[k] += w_rate * h[k]
    return w
