"""The continuous-mode closed loop compiled: one call per RK4 stage, after the Pinocchio pass.

``Simulation.run`` uses it (through ``simulation.compiled.run_compiled``) when the controller's
step is compiled end to end and the plant is the controller's own model on vector-space
joints. A stage then costs the robot's Pinocchio pass and one call of ``stage``, which:
measures the target from the camera (image features or the true g_co), runs the controller
step of ``step.controller_step``, the plant M^-1 (tau + tau_d - C dq - N), the storage and supply
terms of (27), and advances the RK4 / RKMK4 scheme of ``Simulation.run`` (same stages, same
order of operations, exp and dexp^-1 of SE(3) in closed form and by series). A stage the
controller kernel declines is evaluated by ``Simulation.evaluate`` in Python and handed to
``absorb``, the bookkeeping half. tests/test_compiled_loop.py checks both loops agree.
"""

from __future__ import annotations

import math

import numpy as np

from ..control.adapter import DONE
from ..control.layout import FloatSlot, GivenSlot, IntSlot, OutputSlot
from .estimator import measure
from .jit import jit
from .linalg import spd_inverse
from .se3 import dexp_inv, error_vector_of_matrix, exp6, rigid_inverse_times, times
from .step import controller_step, part, value
from .visual_feedback import estimation_storage, estimation_supply

__all__ = ["CODES", "EXTREMA", "SCALARS", "SIM_F", "SIM_I", "absorb", "forward_dynamics", "new_extrema",
           "stage", "track_output", "track_state", "track_walls", "work_layout"]

#: What a stage returns.
OK, DECLINED, LAST, BAD_VALUE, TOO_FAST, RUNAWAY, NON_FINITE = range(7)
CODES = {"ok": OK, "declined": DECLINED, "last": LAST, "bad_value": BAD_VALUE, "too_fast": TOO_FAST,
         "runaway": RUNAWAY, "non_finite": NON_FINITE}

#: Columns of a row of the target table (one row per stage time): the target's pose H_wo
#: (16, row-major), its body velocity V_wo (6), then the joint torque disturbance tau_d (n).
TABLE_POSE, TABLE_VELOCITY, TABLE_DISTURBANCE = 0, 16, 22
#: Float settings of a run (sim_f).
SIM_F = ("h", "w_pe", "w_re", "velocity_limit", "energy_factor", "check_energy", "static", "disturbance",
         "energy_floor")
_H, _W_PE, _W_RE, _VLIM, _EFAC, _CHECK_E, _STATIC, _DIST, _EFLOOR = range(9)
#: Integer settings and counters of a run (sim_i); the recorder offsets follow them.
SIM_I = ("n", "steps", "record_every", "record_index", "row0", "head", "o_t", "o_q", "o_dq", "o_V",
         "o_dissipated", "o_supply", "o_supplied", "o_g_co", "o_g_est", "o_camera", "o_head", "m", "packed",
         "limits", "given")
(_N, _STEPS, _EVERY, _REC, _ROW0, _HEADW, _O_T, _O_Q, _O_DQ, _O_V, _O_DIS, _O_SUP, _O_SUPD, _O_GCO,
 _O_GEST, _O_CAM, _O_HEAD, _M, _P, _NLIM, _G) = range(21)

#: The run-wide extrema every loop tracks at every integration step, whatever it records
#: (``Result.metrics`` reads them): evaluations of the law, the time of the last one [s], then
#: the extrema, then max |tau_i| of each joint (n). NaN until a value has been seen.
EXTREMA = ("evaluations", "time", "max_joint_speed", "max_control_error", "max_estimation_error",
           "min_manipulability", "max_condition_number", "max_V_increase", "energy_balance_residual",
           "min_joint_limit_distance", "max_tracking_error", "max_tracking_rotation_error",
           "min_obstacle_distance", "last_V")
(_X_EVAL, _X_TIME, _X_SPEED, _X_EC, _X_EE, _X_MANIP, _X_COND, _X_DV, _X_RES, _X_LIMIT, _X_TRACK, _X_ROT,
 _X_WALL, _X_LASTV) = range(14)


@jit
def _offsets(n, m, p, gs, nlim):
    """Offsets in the work array: state, stage inputs, stage results, running sums, then the
    controller's scratch (previous basis, SVD start, given of size gs, packed output of size p), the
    run-wide extrema (EXTREMA, then n torques), g_d^-1 (16) and the joint limits (3 nlim:
    index in q, lower, upper)."""
    q = 0
    dq = q + n
    H = dq + n
    qs = H + 16
    dqs = qs + n
    Hs = dqs + n
    a = Hs + 16  # a_1..a_4 (4 n)
    v = a + 4 * n  # dq_1..dq_4 (4 n)
    K = v + 4 * n  # K_1..K_4 (24)
    theta = K + 24  # the stage increment of the last RKMK stage (6)
    sc = theta + 6  # SCALARS
    basis = sc + _N_SCALARS
    svd = basis + (n - m) * n
    given = svd + m * m
    packed = given + gs
    extrema = packed + p
    d_inv = extrema + len(EXTREMA) + n
    limits = d_inv + 16
    size = limits + 3 * nlim
    return q, dq, H, qs, dqs, Hs, a, v, K, theta, sc, basis, svd, given, packed, extrema, d_inv, limits, size


def work_layout(n: int, m: int, p: int, gs: int, nlim: int = 0) -> dict[str, int]:
    """name -> offset in the work array (``size``: its length) for n joints, m task axes, a
    packed controller output of p numbers, a given vector of gs and nlim limited joints."""
    names = ("q", "dq", "H", "qs", "dqs", "Hs", "a", "v", "K", "theta", "scalars", "basis", "svd_start", "given",
             "packed", "extrema", "d_inv", "limits", "size")
    return dict(zip(names, (int(x) for x in _offsets(n, m, p, gs, nlim)), strict=True))


def new_extrema(n: int) -> np.ndarray:
    """The run-wide extrema before the first step: no evaluation, NaN everywhere else."""
    ext = np.full(len(EXTREMA) + n, np.nan)
    ext[_X_EVAL] = 0.0
    return ext


@jit
def _above(ext, i, x):
    """ext[i] = max(ext[i], x), NaN in ext[i] meaning none yet (a NaN x changes nothing)."""
    if ext[i] != ext[i] or x > ext[i]:
        ext[i] = x


@jit
def _below(ext, i, x):
    """ext[i] = min(ext[i], x), NaN in ext[i] meaning none yet."""
    if ext[i] != ext[i] or x < ext[i]:
        ext[i] = x


@jit
def track_state(ext, q, dq, limits):
    """The extrema of the plant's state (q, dq) at one integration step: max |dq_i| and the
    smallest distance of a limited joint to its range (negative: violated). ``limits`` (nlim, 3):
    index in q, lower, upper."""
    speed = 0.0
    for i in range(dq.shape[0]):
        speed = max(speed, abs(dq[i]))
    if dq.shape[0] > 0:
        _above(ext, _X_SPEED, speed)
    for j in range(limits.shape[0]):
        x = q[int(limits[j, 0])]
        _below(ext, _X_LIMIT, min(x - limits[j, 1], limits[j, 2] - x))


@jit
def track_walls(ext, joints, camera_position, normals, offsets):
    """The smallest signed distance of the joint origins (j, 3) and the camera (3,) to the walls
    {x : normals[w] . x = offsets[w]} (positive on the free side)."""
    for w in range(normals.shape[0]):
        nx, ny, nz = normals[w, 0], normals[w, 1], normals[w, 2]
        d = nx * camera_position[0] + ny * camera_position[1] + nz * camera_position[2]
        for i in range(joints.shape[0]):
            d = min(d, nx * joints[i, 0] + ny * joints[i, 1] + nz * joints[i, 2])
        _below(ext, _X_WALL, d - offsets[w])


@jit
def track_output(ext, t, packed, index, n, H_co, H_bar, D_inv, V, residual):
    """The extrema of one evaluation of the law at time t (the recorded series' quantities).

    ``packed`` is the controller's packed output, ``index`` a directory of its layout
    (control.layout.directory: the int plan's head, or the recorder's), H_co the true g_co,
    H_bar the estimate g_bar_co, D_inv = g_d^-1, V the storage and ``residual`` the energy
    balance V(t) - V(0) + dissipated - supplied. The true estimation error is e(g_bar^-1 g_co)
    and the tracking error g_d^-1 g_co, as Result.tracking_errors.
    """
    x0 = len(EXTREMA)
    tau = part(packed, index, OutputSlot.torque, n)
    for i in range(n):
        _above(ext, x0 + i, abs(tau[i]))
    e_c = part(packed, index, OutputSlot.control_error, 6)
    acc = 0.0
    for i in range(6):
        acc += e_c[i] * e_c[i]
    _above(ext, _X_EC, math.sqrt(acc))
    _below(ext, _X_MANIP, value(packed, index, OutputSlot.manipulability))
    _above(ext, _X_COND, value(packed, index, OutputSlot.condition_number))
    H_ee = rigid_inverse_times(H_bar, H_co)
    acc = H_ee[0, 3] * H_ee[0, 3] + H_ee[1, 3] * H_ee[1, 3] + H_ee[2, 3] * H_ee[2, 3]
    wx, wy, wz = H_ee[2, 1] - H_ee[1, 2], H_ee[0, 2] - H_ee[2, 0], H_ee[1, 0] - H_ee[0, 1]
    acc += 0.25 * (wx * wx + wy * wy + wz * wz)
    _above(ext, _X_EE, math.sqrt(acc))
    E = np.empty((4, 4))
    times(D_inv, H_co, E)
    _above(ext, _X_TRACK, math.sqrt(E[0, 3] * E[0, 3] + E[1, 3] * E[1, 3] + E[2, 3] * E[2, 3]))
    # The rotation angle as atan2(sin, cos): exact near 0, where acos of the trace loses half the digits.
    sx, sy, sz = E[2, 1] - E[1, 2], E[0, 2] - E[2, 0], E[1, 0] - E[0, 1]
    sin = 0.5 * math.sqrt(sx * sx + sy * sy + sz * sz)
    _above(ext, _X_ROT, math.atan2(sin, 0.5 * (E[0, 0] + E[1, 1] + E[2, 2] - 1.0)))
    if ext[_X_EVAL] == 0.0:
        ext[_X_DV] = 0.0
    else:
        _above(ext, _X_DV, V - ext[_X_LASTV])
    ext[_X_LASTV] = V
    # NaN here means undefined (a law without a dissipation rate), and stays so, as in numpy.
    res = abs(residual)
    if ext[_X_EVAL] == 0.0 or res != res:
        ext[_X_RES] = res
    elif res > ext[_X_RES]:
        ext[_X_RES] = res
    ext[_X_EVAL] += 1.0
    ext[_X_TIME] = t


#: The scalars of a run in the work array (work_layout()["scalars"]): the dissipation rate and
#: the supply of each of the four stages, then the running sums, V(0), V and max |dq_i|.
SCALARS = ("dissipation_1", "dissipation_2", "dissipation_3", "dissipation_4", "supply_1", "supply_2", "supply_3",
           "supply_4", "dissipated", "supplied", "supplied_abs", "V0", "V", "speed")
_S_DISS, _S_SUPPLY = 0, 4  # the first stage's (stage i at + i)
_S_DISSIPATED, _S_SUPPLIED, _S_SUPPLIED_ABS, _S_V0, _S_V, _S_SPEED = range(8, 14)
_N_SCALARS = len(SCALARS)


@jit
def stage(which, step, M, C, g, J6, J6_dot, R_wc, p_wc, table, floats, ints, work, rows):
    """Evaluate RK4 stage ``which`` (0-3) of step ``step`` and advance the scheme; a code.

    M (upper triangle read), C, N, J_b, dJ_b/dt and the camera pose (R_wc, p_wc) are the
    robot's pass at this stage; M^-1 is taken here from the Cholesky factor of M (the pass
    skips computeMinverse).

    ``table`` rows hold the target at the stage times (2 per step: k h and (k + 1/2) h,
    from row sim_i[row0]): H_wo (16), V_wo (6), tau_d (n). The stage's (q, dq, g_bar) are
    read from the work array, where ``absorb`` left them. ``floats`` is sim_f then the
    controller's plan_f, ``ints`` sim_i then plan_i (control/layout.py; its directory names
    every position in the plans and in the packed output).
    """
    sim_f, plan_f = floats[: len(SIM_F)], floats[len(SIM_F) :]
    sim_i, plan_i = ints[: len(SIM_I)], ints[len(SIM_I) :]
    n, m = sim_i[_N], sim_i[_M]
    r = n - m
    (_, _, _, o_qs, o_dqs, o_Hs, _, _, _, _, _, o_b, o_svd, o_g, o_p, _, _, _,
     _) = _offsets(n, m, sim_i[_P], sim_i[_G], sim_i[_NLIM])
    Zp = work[o_b : o_b + r * n].reshape((r, n))
    svd_start = work[o_svd : o_svd + m * m].reshape((m, m))
    given = work[o_g : o_g + sim_i[_G]]
    packed = work[o_p : o_p + sim_i[_P]]
    row = 2 * step + (0 if which == 0 else (2 if which == 3 else 1)) - sim_i[_ROW0]
    H_wo = table[row, TABLE_POSE : TABLE_POSE + 16].reshape((4, 4))
    V_wo = table[row, TABLE_VELOCITY : TABLE_VELOCITY + 6]
    tau_d = table[row, TABLE_DISTURBANCE : TABLE_DISTURBANCE + n]
    H_wc = np.empty((4, 4))
    for i in range(3):
        for j in range(3):
            H_wc[i, j] = R_wc[i, j]
        H_wc[i, 3] = p_wc[i]
        H_wc[3, i] = 0.0
    H_wc[3, 3] = 1.0
    M_inv = spd_inverse(M)
    if M_inv.shape[0] == 0:
        return DECLINED
    H_co = rigid_inverse_times(H_wc, H_wo)
    H_s = work[o_Hs : o_Hs + 16].reshape((4, 4))
    q_s = work[o_qs : o_qs + n]
    dq_s = work[o_dqs : o_dqs + n]
    H_ee = rigid_inverse_times(H_s, H_co)
    if value(plan_i, plan_i, IntSlot.image) != 0:  # the features the camera sees
        k = value(plan_i, plan_i, IntSlot.k)
        features = measure(part(plan_f, plan_i, FloatSlot.points, 4 * k).reshape((k, 4)),
                           value(plan_f, plan_i, FloatSlot.focal_length), value(plan_f, plan_i, FloatSlot.sign), H_co)
    else:  # the exact estimator: e_e = e(g_bar^-1 g_co)
        features = np.zeros((0, 2))
        error_vector_of_matrix(H_ee, part(given, plan_i, GivenSlot.estimation_error, 6))
    code = controller_step(M, M_inv, C, g, J6, J6_dot, q_s, dq_s, Zp, svd_start, H_s, features, given, plan_f, plan_i,
                           packed)
    if code != DONE:  # declined: the numpy code takes the stage
        return DECLINED
    if which == 0:  # commit the basis, as the controller does at a recorded step
        Zp[:, :] = part(packed, plan_i, OutputSlot.basis, r * n).reshape((r, n))
    # The plant: M^-1 (tau + tau_d - C dq - N), and the supply of the disturbance.
    tau = part(packed, plan_i, OutputSlot.torque, n).copy()
    supply = 0.0
    if sim_f[_DIST] != 0.0:
        dq_err = part(packed, plan_i, OutputSlot.joint_velocity_error, n)
        for i in range(n):
            tau[i] += tau_d[i]
            supply += dq_err[i] * tau_d[i]  # visual_feedback.disturbance_supply
    ddq = np.empty(n)
    forward_dynamics(M_inv, C, g, dq_s, tau, ddq)
    w_pe, w_re = sim_f[_W_PE], sim_f[_W_RE]
    if sim_f[_STATIC] == 0.0:
        supply += estimation_supply(w_pe, w_re, H_ee, V_wo)
    V = math.nan
    if which == 0:  # visual_feedback.storage
        V = (value(packed, plan_i, OutputSlot.kinetic_storage) + value(packed, plan_i, OutputSlot.control_storage)
             + estimation_storage(w_pe, w_re, H_ee))
    return absorb(which, step, ddq, V, supply, H_co, H_wc, floats, ints, work, rows)


@jit
def _stop_code(V, tau, dq, sc, sim_f, n):
    """The checks of Simulation.stop_reason at a step's first stage: OK or the stop's code."""
    finite = math.isfinite(V)
    for i in range(n):
        finite = finite and math.isfinite(tau[i])
    if not finite:
        return BAD_VALUE
    speed = 0.0
    for i in range(n):
        speed = max(speed, abs(dq[i]))
    sc[_S_SPEED] = speed
    if speed > sim_f[_VLIM]:
        return TOO_FAST
    if sim_f[_CHECK_E] != 0.0 and V > sim_f[_EFAC] * (sc[_S_V0] + sc[_S_SUPPLIED_ABS]) + sim_f[_EFLOOR]:
        return RUNAWAY
    return OK


@jit
def absorb(which, step, ddq, V, supply, H_co, H_wc, floats, ints, work, rows):
    """The bookkeeping of stage ``which``: record and checks at stage 0, the RK4 / RKMK4 update,
    and the next stage's (q, dq, g_bar) in the work array. A code (OK, LAST or a stop).

    The stage's controller output is the packed array in the work array."""
    sim_f, sim_i, plan_i = floats[: len(SIM_F)], ints[: len(SIM_I)], ints[len(SIM_I) :]
    n = sim_i[_N]
    nlim = sim_i[_NLIM]
    (o_q, o_dq, o_H, o_qs, o_dqs, o_Hs, o_a, o_v, o_K, o_th, o_sc, o_b, o_svd, o_g, o_p, o_x, o_d, o_l,
     size) = _offsets(n, sim_i[_M], sim_i[_P], sim_i[_G], nlim)
    packed = work[o_p : o_p + sim_i[_P]]
    h = sim_f[_H]
    q = work[o_q : o_q + n]
    dq = work[o_dq : o_dq + n]
    H = work[o_H : o_H + 16].reshape((4, 4))
    qs = work[o_qs : o_qs + n]
    dqs = work[o_dqs : o_dqs + n]
    Hs = work[o_Hs : o_Hs + 16].reshape((4, 4))
    K = work[o_K : o_K + 24].reshape((4, 6))
    A = work[o_a : o_a + 4 * n].reshape((4, n))
    Vs = work[o_v : o_v + 4 * n].reshape((4, n))
    theta = work[o_th : o_th + 6]
    sc = work[o_sc : o_sc + _N_SCALARS]
    V_bar = part(packed, plan_i, OutputSlot.estimate_velocity, 6)
    sc[_S_DISS + which] = value(packed, plan_i, OutputSlot.dissipation)
    sc[_S_SUPPLY + which] = supply
    for i in range(n):
        A[which, i] = ddq[i]
        Vs[which, i] = dqs[i]
    if which == 0:
        for i in range(6):
            K[0, i] = V_bar[i]
    else:
        dexp_inv(theta, V_bar, K[which])
    E = np.empty((4, 4))
    if which == 0:
        if step == 0:
            sc[_S_V0] = V
        sc[_S_V] = V
        ext = work[o_x : o_x + len(EXTREMA) + n]
        track_state(ext, q, dq, work[o_l : o_l + 3 * nlim].reshape((nlim, 3)))
        track_output(ext, step * h, packed, plan_i, n, H_co, H, work[o_d : o_d + 16].reshape((4, 4)), V,
                     V - sc[_S_V0] + sc[_S_DISSIPATED] - sc[_S_SUPPLIED])
        # The checks of Simulation.stop_reason; a stop is recorded whatever record_every says.
        code = _stop_code(V, part(packed, plan_i, OutputSlot.torque, n), dq, sc, sim_f, n)
        every = sim_i[_EVERY]
        if step % every == 0 or step == sim_i[_STEPS] or code != OK:
            i = sim_i[_REC]
            row = rows[i]
            row[sim_i[_O_T]] = step * h
            for j in range(n):
                row[sim_i[_O_Q] + j] = q[j]
                row[sim_i[_O_DQ] + j] = dq[j]
            row[sim_i[_O_V]] = V
            row[sim_i[_O_DIS]] = sc[_S_DISSIPATED]
            row[sim_i[_O_SUP]] = supply
            row[sim_i[_O_SUPD]] = sc[_S_SUPPLIED]
            for a in range(4):
                for b in range(4):
                    row[sim_i[_O_GCO] + 4 * a + b] = H_co[a, b]
                    row[sim_i[_O_GEST] + 4 * a + b] = H[a, b]
            for a in range(3):
                row[sim_i[_O_CAM] + a] = H_wc[a, 3]
            o = sim_i[_O_HEAD]
            for j in range(sim_i[_HEADW]):  # the recorded head of the layout starts at 0
                row[o + j] = packed[j]
            sim_i[_REC] = i + 1
        if code != OK:
            return code
        if step == sim_i[_STEPS]:
            return LAST
    if which < 3:  # the next stage: q (+) c dq_i, dq + c a_i, g_bar exp(c K_i)
        c = h if which == 2 else 0.5 * h
        for i in range(n):  # dqs still holds this stage's dq_i (dq_1 = dq)
            qs[i] = q[i] + c * dqs[i]
            dqs[i] = dq[i] + c * A[which, i]
        for i in range(6):
            theta[i] = c * K[which, i]
        exp6(theta, E)
        times(H, E, Hs)
        return OK
    # The step: RK4 on (q, dq), RKMK4 on g_bar, and the energy integrals.
    h6 = h / 6.0
    for i in range(n):
        q[i] = q[i] + h6 * (Vs[0, i] + 2.0 * Vs[1, i] + 2.0 * Vs[2, i] + Vs[3, i])
        dq[i] = dq[i] + h6 * (A[0, i] + 2.0 * A[1, i] + 2.0 * A[2, i] + A[3, i])
    xi = np.empty(6)
    for i in range(6):
        xi[i] = h6 * (K[0, i] + 2.0 * K[1, i] + 2.0 * K[2, i] + K[3, i])
    exp6(xi, E)
    Hn = np.empty((4, 4))
    times(H, E, Hn)
    total = 0.0
    for a in range(4):
        for b in range(4):
            H[a, b] = Hn[a, b]
            total += Hn[a, b]
    d, u = _S_DISS, _S_SUPPLY
    sc[_S_DISSIPATED] += h6 * (sc[d] + 2.0 * sc[d + 1] + 2.0 * sc[d + 2] + sc[d + 3])
    sc[_S_SUPPLIED] += h6 * (sc[u] + 2.0 * sc[u + 1] + 2.0 * sc[u + 2] + sc[u + 3])
    sc[_S_SUPPLIED_ABS] += h6 * (abs(sc[u]) + 2.0 * abs(sc[u + 1]) + 2.0 * abs(sc[u + 2]) + abs(sc[u + 3]))
    for i in range(n):
        total += q[i] + dq[i]
        qs[i] = q[i]
        dqs[i] = dq[i]
    for a in range(4):
        for b in range(4):
            Hs[a, b] = H[a, b]
    if not math.isfinite(total):
        return NON_FINITE
    return OK


@jit
def forward_dynamics(M_inv, C, g, dq, tau, out):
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

