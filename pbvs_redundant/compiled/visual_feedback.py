"""Twins of ``control/visual_feedback.py``: e_c, u_e, the estimate's velocity (5)-(9), (26), (31),
the rate of e_c, and the visual terms of the storage (27) with the supply of a moving target."""

from __future__ import annotations

import numpy as np

from .jit import jit, jit_inline
from .linalg import mm, mv
from .se3 import error_vector_of_matrix

__all__ = ["control_error_rate", "control_storage", "estimation_storage", "estimation_supply", "visual_feedback"]


@jit_inline
def visual_feedback(H_d_inv, W_c, W_e, minus_K_e, H_bar, e_e, J6, dq, e_c, u_e, V_bar):
    """e_c (8), u_e = -K_e nu_e (31) and V_bar (5) written into the arrays given, for the
    estimate H_bar = g_bar_co (4, 4) and the estimation error e_e (6,).

    Returns (H_ec = g_d^-1 g_bar (4, 4), W_c e_c (6,), nu_e (6,) of (26)).
    """
    H_ec = mm(H_d_inv, H_bar)
    error_vector_of_matrix(H_ec, e_c)
    We = W_c * e_c
    nu_e = np.empty(6)
    for i in range(3):
        nu_e[i] = We[0] * H_ec[0, i] + We[1] * H_ec[1, i] + We[2] * H_ec[2, i] - W_e[i] * e_e[i]
        nu_e[3 + i] = We[3] * H_ec[0, i] + We[4] * H_ec[1, i] + We[5] * H_ec[2, i] - W_e[3 + i] * e_e[3 + i]
    for i in range(6):
        u_e[i] = minus_K_e[i] * nu_e[i]
    # (5): V_bar = u_e - Ad(g_bar^-1) J_b dq.
    V = mv(J6, dq)
    px, py, pz = H_bar[0, 3], H_bar[1, 3], H_bar[2, 3]
    l0 = V[0] - (py * V[5] - pz * V[4])
    l1 = V[1] - (pz * V[3] - px * V[5])
    l2 = V[2] - (px * V[4] - py * V[3])
    for i in range(3):
        V_bar[i] = u_e[i] - (H_bar[0, i] * l0 + H_bar[1, i] * l1 + H_bar[2, i] * l2)
        V_bar[3 + i] = u_e[3 + i] - (H_bar[0, i] * V[3] + H_bar[1, i] * V[4] + H_bar[2, i] * V[5])
    return H_ec, We, nu_e


@jit_inline
def control_error_rate(H_ec, V_bar):
    """(e_c_dot, tr R_ec): e_c_dot = [R_ec v; (tr R_ec I - R_ec^T) w / 2] for V_bar = [v; w]."""
    trace = H_ec[0, 0] + H_ec[1, 1] + H_ec[2, 2]
    e_c_dot = np.empty(6)
    for i in range(3):
        e_c_dot[i] = H_ec[i, 0] * V_bar[0] + H_ec[i, 1] * V_bar[1] + H_ec[i, 2] * V_bar[2]
        e_c_dot[3 + i] = 0.5 * (
            trace * V_bar[3 + i] - (V_bar[3] * H_ec[0, i] + V_bar[4] * H_ec[1, i] + V_bar[5] * H_ec[2, i])
        )
    return e_c_dot, trace


@jit_inline
def control_storage(w_pc, w_rc, e_c, trace):
    """1/2 w_pc |p_ec|^2 + w_rc phi(R_ec) of (27), with trace = tr(R_ec)."""
    pp = e_c[0] * e_c[0] + e_c[1] * e_c[1] + e_c[2] * e_c[2]
    return 0.5 * w_pc * pp + w_rc * (0.5 * (3.0 - trace))


@jit
def estimation_storage(w_pe, w_re, H_ee):
    """1/2 w_pe |p_ee|^2 + w_re phi(R_ee) of (27) for a (true) g_ee (4, 4)."""
    pp = H_ee[0, 3] * H_ee[0, 3] + H_ee[1, 3] * H_ee[1, 3] + H_ee[2, 3] * H_ee[2, 3]
    return 0.5 * w_pe * pp + w_re * (0.5 * (3.0 - (H_ee[0, 0] + H_ee[1, 1] + H_ee[2, 2])))


@jit
def estimation_supply(w_pe, w_re, H_ee, V_wo):
    """e_e^T W_e Ad(R_ee) V_wo^b: the power a moving target feeds into (27) through (7)."""
    lin = 0.0
    for i in range(3):
        lin += H_ee[i, 3] * (H_ee[i, 0] * V_wo[0] + H_ee[i, 1] * V_wo[1] + H_ee[i, 2] * V_wo[2])
    ang = 0.5 * ((H_ee[2, 1] - H_ee[1, 2]) * V_wo[3] + (H_ee[0, 2] - H_ee[2, 0]) * V_wo[4]
                 + (H_ee[1, 0] - H_ee[0, 1]) * V_wo[5])
    return w_pe * lin + w_re * ang
