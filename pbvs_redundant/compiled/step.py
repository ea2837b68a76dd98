"""The controller step compiled with numba: the orchestration of the twins, in one call.

``PassivityController`` gets it through ``control.adapter`` (``compiled/__init__`` offers it)
and uses it when the step is one it covers: a previous null-space basis to stay continuous
with (every step after the first), cond(J_b) inside the limit, a well-posed alignment.
Otherwise, and always with ``PBVS_NO_NUMBA=1`` or ``controller.use_kernel = False``, the
numpy code runs; both agree to rounding (tests/test_kernel.py for the whole step,
tests/test_twins.py pair by pair).

The step follows the seams of ``PassivityController.compute``: the extended task space
(``extended_space``, ``null_space``), the visual feedback (``visual_feedback``, ``estimator``),
the objective (``objective``), the torque (``torque``). It reads Pinocchio's arrays in place
(M and M^-1 from their upper triangles), its constants from the plans and writes every
output into one array the caller allocates; every position in those arrays comes from the
directory at the head of the int plan (control/layout.py), none is written here.
"""

from __future__ import annotations

import numpy as np

from ..control.adapter import DECLINED, DONE
from ..control.layout import Direction, FloatSlot, GivenSlot, IntSlot, OutputSlot
from ..tasks.base import OBJECTIVE_JOINT_LIMITS, OBJECTIVE_MANIPULABILITY, OBJECTIVE_POSTURE
from .estimator import estimation_error
from .extended_space import extended_task_space
from .jit import AVAILABLE, jit, jit_inline
from .linalg import finite_matrix, finite_vector, mv, symmetric
from .null_space import null_rate_times
from .objective import joint_limits, manipulability_terms, posture
from .torque import desired_velocity, dissipation, inertia_direction, joint_acceleration, joint_velocities, torque
from .visual_feedback import control_error_rate, control_storage, visual_feedback

__all__ = ["AVAILABLE", "controller_step", "part", "value"]


@jit_inline
def part(array, plan_i, slot, size):
    """The field at ``slot`` of the directory (``plan_i``'s head): ``array[start : start + size]``."""
    start = plan_i[slot]
    return array[start : start + size]


@jit_inline
def value(array, plan_i, slot):
    """The scalar field at ``slot`` of the directory."""
    return array[plan_i[slot]]


@jit
def controller_step(M, M_inv, C, g, J6, J6_dot, q, dq, previous, svd_start, H_bar, features, given, plan_f, plan_i,
                    out):
    """One evaluation of (23) + (31) written into ``out``: DONE or DECLINED (control.adapter).

    DECLINED (nothing written that counts) leaves the step to the numpy code: NaN or inf in q,
    dq, the features or g_bar (the numpy code names it), cond(J_b) past the guard, a basis
    turned too far to align, or a factorisation that failed.

    ``previous`` is the last basis Z (r, n), ``svd_start`` (m, m) the first guess of J_b's
    left singular vectors (overwritten with this step's), ``given`` what Python evaluated
    (GIVEN_FIELDS), ``plan_f`` and ``plan_i`` the constants (PLAN_FLOAT_FIELDS, PLAN_INT_FIELDS).
    """
    if not (finite_vector(q) and finite_vector(dq) and finite_matrix(features) and finite_matrix(H_bar)):
        return DECLINED
    n, m, k = value(plan_i, plan_i, IntSlot.n), value(plan_i, plan_i, IntSlot.m), value(plan_i, plan_i, IntSlot.k)
    r = n - m
    dynamic = value(plan_i, plan_i, IntSlot.dynamic) != 0
    shaped = value(plan_i, plan_i, IntSlot.inertia_shaped) != 0
    image = value(plan_i, plan_i, IntSlot.image) != 0
    direction = value(plan_i, plan_i, IntSlot.direction)
    active = value(plan_i, plan_i, IntSlot.active) != 0
    kind, limited = value(plan_i, plan_i, IntSlot.objective), value(plan_i, plan_i, IntSlot.limited)
    axes = part(plan_i, plan_i, IntSlot.axes, m)

    # The extended task space (12)-(16).
    Ms = symmetric(M)
    Mi = symmetric(M_inv)
    J_e = part(out, plan_i, OutputSlot.jacobian, n * n).reshape((n, n))
    J_e_dot = part(out, plan_i, OutputSlot.jacobian_rate, n * n).reshape((n, n))
    J_e_inv = part(out, plan_i, OutputSlot.inverse, n * n).reshape((n, n))
    basis = part(out, plan_i, OutputSlot.basis, r * n).reshape((r, n))
    basis_rate = part(out, plan_i, OutputSlot.basis_rate, r * n).reshape((r, n))
    s = part(out, plan_i, OutputSlot.singular_values, m)
    done, Z, Z_dot, J_n, J_n_dot, lazy, LA, ZM = extended_task_space(
        J6, J6_dot, axes, Ms, Mi, C, previous, svd_start, value(plan_f, plan_i, FloatSlot.condition_limit), dynamic,
        J_e, J_e_dot, J_e_inv, basis, basis_rate, s,
    )
    if not done:
        return DECLINED
    # With r > 1 the dynamic J_n_dot rows stay out of J_e_dot; ControlOutput forms them on
    # demand from M and C, stored with the output.
    out[plan_i[OutputSlot.rate_pending]] = 1.0 if lazy else 0.0
    M_dot = np.empty((0, 0))
    if lazy:
        M_dot = C + C.T
        part(out, plan_i, OutputSlot.inertia, n * n).reshape((n, n))[:, :] = Ms
        part(out, plan_i, OutputSlot.coriolis, n * n).reshape((n, n))[:, :] = C

    # The visual feedback system (5)-(9) and the outputs nu of (26).
    e_e = part(out, plan_i, OutputSlot.estimation_error, 6)
    if image:
        err = estimation_error(
            features, part(plan_f, plan_i, FloatSlot.points, 4 * k).reshape((k, 4)),
            part(plan_f, plan_i, FloatSlot.minus_skew, 9 * k).reshape((k, 3, 3)),
            value(plan_f, plan_i, FloatSlot.focal_length), value(plan_f, plan_i, FloatSlot.sign), H_bar,
        )
        if err.shape[0] == 0:
            return DECLINED
        e_e[:] = err
    else:
        e_e[:] = part(given, plan_i, GivenSlot.estimation_error, 6)
    e_c = part(out, plan_i, OutputSlot.control_error, 6)
    u_e = part(out, plan_i, OutputSlot.estimator_input, 6)
    V_bar = part(out, plan_i, OutputSlot.estimate_velocity, 6)
    H_ec, We, nu_e = visual_feedback(
        part(plan_f, plan_i, FloatSlot.reference_inverse, 16).reshape((4, 4)),
        part(plan_f, plan_i, FloatSlot.control_weight, 6), part(plan_f, plan_i, FloatSlot.estimation_weight, 6),
        part(plan_f, plan_i, FloatSlot.minus_estimation_gain, 6), H_bar, e_e, J6, dq, e_c, u_e, V_bar,
    )
    nu_c = mv(part(plan_f, plan_i, FloatSlot.minus_adjoint_transpose, 36).reshape((6, 6)), We)
    e_c_dot, trace = control_error_rate(H_ec, V_bar)

    # The secondary objective H, h = grad H and dh/dt.
    h = np.zeros(n)
    h_dot = np.zeros(n)
    if kind == OBJECTIVE_POSTURE:
        objective = posture(part(plan_f, plan_i, FloatSlot.posture, n), q, dq, h, h_dot)
    elif kind == OBJECTIVE_JOINT_LIMITS:
        objective = joint_limits(
            part(plan_f, plan_i, FloatSlot.limit_lower, limited), part(plan_f, plan_i, FloatSlot.limit_upper, limited),
            part(plan_f, plan_i, FloatSlot.limit_margin, limited), part(plan_i, plan_i, IntSlot.q_index, limited),
            part(plan_i, plan_i, IntSlot.v_index, limited), q, dq, h, h_dot,
        )
    elif kind == OBJECTIVE_MANIPULABILITY:
        objective = manipulability_terms(
            J6, J6_dot, axes, part(plan_i, plan_i, IntSlot.zero_pairs, n * n).reshape((n, n)), h, h_dot
        )
    else:
        objective = value(given, plan_i, GivenSlot.objective_value)
        h[:] = part(given, plan_i, GivenSlot.gradient, n)
        h_dot[:] = part(given, plan_i, GivenSlot.gradient_rate, n)

    # x_ed_dot (17)-(18), q_d_dot, its rate and the torque of (23) through (20).
    k2 = value(plan_f, plan_i, FloatSlot.secondary_gain)
    xed = part(out, plan_i, OutputSlot.desired_velocity, n)
    xed_dot = part(out, plan_i, OutputSlot.desired_acceleration, n)
    secondary = active and r > 0
    if not secondary:
        D, D_dot = np.empty((0, n)), np.empty((0, n))
    elif direction == Direction.projected:
        D, D_dot = Z, Z_dot
    elif direction == Direction.inertia:
        D, D_dot = inertia_direction(Z, Z_dot, Ms, C)
        if D.shape[0] == 0:
            return DECLINED
    else:
        D, D_dot = J_n, J_n_dot
    desired_velocity(part(plan_f, plan_i, FloatSlot.control_map, 6 * m).reshape((m, 6)), e_c, e_c_dot, D, D_dot,
                     h, h_dot, k2, xed, xed_dot)
    if secondary and lazy and direction == Direction.paper:  # add J_n_dot h, not in the zero rows of J_n_dot
        Jn_dot_h = null_rate_times(LA, Z, Z_dot, ZM, Ms, M_dot, h, mv(J_n, h))
        for i in range(r):
            xed_dot[m + i] += k2 * Jn_dot_h[i]
    qd_dot = part(out, plan_i, OutputSlot.desired_joint_velocity, n)
    xi = part(out, plan_i, OutputSlot.velocity_error, n)
    joint_velocities(J_e, J_e_inv, xed, dq, qd_dot, xi)
    if lazy:  # the rows of J_n_dot, as products
        Jn_dot_qd = null_rate_times(LA, Z, Z_dot, ZM, Ms, M_dot, qd_dot, mv(J_n, qd_dot))
    else:
        Jn_dot_qd = np.empty(0)
    qd_ddot = joint_acceleration(J_e_dot, J_e_inv, xed_dot, qd_dot, Jn_dot_qd)
    part(out, plan_i, OutputSlot.desired_joint_acceleration, n)[:] = qd_ddot
    dissipation_xi, kinetic = torque(
        Ms, C, g, J6, J_e, nu_c, dq, qd_dot, qd_ddot, xi, part(plan_f, plan_i, FloatSlot.velocity_gain, n), shaped,
        part(out, plan_i, OutputSlot.joint_velocity_error, n), part(out, plan_i, OutputSlot.torque, n),
    )
    out[plan_i[OutputSlot.dissipation]] = dissipation(
        dissipation_xi, nu_c, axes, part(plan_f, plan_i, FloatSlot.task_control_gain, m), nu_e, u_e
    )
    out[plan_i[OutputSlot.kinetic_storage]] = kinetic
    out[plan_i[OutputSlot.control_storage]] = control_storage(
        value(plan_f, plan_i, FloatSlot.w_pc), value(plan_f, plan_i, FloatSlot.w_rc), e_c, trace
    )
    out[plan_i[OutputSlot.objective_value]] = objective
    manipulability = 1.0
    for i in range(m):
        manipulability *= s[i]
    out[plan_i[OutputSlot.manipulability]] = manipulability
    out[plan_i[OutputSlot.condition_number]] = s[0] / s[m - 1]
    return DONE

