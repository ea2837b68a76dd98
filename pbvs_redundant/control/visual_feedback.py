"""The visual feedback system (5)-(11) and its terms of the storage function (27).

One home for every controller of the package (the passivity-based law and the kinematic
baseline): the control error e_c of (8), the estimation error e_e of (6) from the
estimator's measurement, the estimator input u_e of (31), the estimate's velocity (5), and
the visual terms of V (27) with the power a moving target supplies through (7). The
compiled twins are in ``compiled/`` (tested pair by pair).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..gains import Gains
from ..se3 import error_vector_of_matrix, rotation_potential

__all__ = [
    "VisualFeedback",
    "control_storage",
    "disturbance_supply",
    "estimation_storage",
    "estimation_supply",
    "storage",
    "visual_feedback",
]


class VisualFeedback(NamedTuple):
    """The visual feedback system at one instant, shared by every controller of the package.

    Attributes:
        H_ec: g_ec = g_d^-1 g_bar_co of (8) as a 4x4 matrix.
        e_c: Control error (6,).
        e_e: Estimation error (6,) from the estimator's measurement.
        We_c: W_c e_c (6,).
        nu_e: Ad(e^-xi theta_ec) W_c e_c - W_e e_e (6,), the last output of (26).
        u_e: Estimator input -K_e nu_e of (31) (6,).
        V_bar: Body velocity of g_bar_co by (5) (6,).
    """

    H_ec: np.ndarray
    e_c: np.ndarray
    e_e: np.ndarray
    We_c: np.ndarray
    nu_e: np.ndarray
    u_e: np.ndarray
    V_bar: np.ndarray


def visual_feedback(H_d_inv, W_c, W_e, minus_K_e, estimator, measurement, g_bar: pin.SE3, J6, dq) -> VisualFeedback:
    """e_c, e_e, u_e and the estimator velocity of (5)-(9), (26), (31) on 4x4 matrices.

    ``H_d_inv`` is g_d^-1 (4, 4); ``W_c``, ``W_e`` the weight diagonals (6,); ``minus_K_e`` is -K_e (6,).
    """
    H_ec = H_d_inv @ g_bar.homogeneous
    e_c = error_vector_of_matrix(H_ec)
    e_e = estimator.estimation_error(measurement, g_bar)
    We_c = W_c * e_c
    nu_e = (We_c.reshape(2, 3) @ H_ec[:3, :3]).reshape(6)  # [R_ec^T We_p; R_ec^T We_R]
    nu_e -= W_e * e_e
    u_e = minus_K_e * nu_e
    V_bar = u_e - g_bar.inverse().action @ (J6 @ dq)
    return VisualFeedback(H_ec, e_c, e_e, We_c, nu_e, u_e, V_bar)


def control_storage(gains: Gains, e_c: np.ndarray, trace: float) -> float:
    """1/2 w_pc |p_ec|^2 + w_rc phi(R_ec) of (27), with trace = tr(R_ec)."""
    w_pc, w_rc = gains.control_weight
    p_ec = e_c[:3]
    return 0.5 * w_pc * float(p_ec @ p_ec) + w_rc * (0.5 * (3.0 - trace))


def estimation_storage(gains: Gains, estimation_error_pose: pin.SE3) -> float:
    """1/2 w_pe |p_ee|^2 + w_re phi(R_ee) of (27) for a (true) g_ee [J]."""
    w_pe, w_re = gains.estimation_weight
    H = estimation_error_pose.homogeneous
    p = H[:3, 3]
    return 0.5 * w_pe * float(p @ p) + w_re * rotation_potential(H[:3, :3])


def estimation_supply(gains: Gains, estimation_error_pose: pin.SE3, object_velocity: np.ndarray) -> float:
    """e_e^T W_e Ad(R_ee) V_wo^b [W]: the power the moving target feeds into (27) through (7).

    With e_e = [p_ee; e_R(R_ee)], the translational part is w_pe p_ee^T R_ee v_wo and the
    rotational w_re e_R(R_ee)^T w_wo (R_ee^T e_R = e_R).
    """
    # Plain floats: a dozen products are cheaper than the numpy calls that would do them.
    (r00, r01, r02, px), (r10, r11, r12, py), (r20, r21, r22, pz), _ = estimation_error_pose.homogeneous.tolist()
    vx, vy, vz, wx, wy, wz = np.asarray(object_velocity, dtype=float).tolist()
    w_pe, w_re = gains.estimation_weight
    linear = px * (r00 * vx + r01 * vy + r02 * vz) + py * (r10 * vx + r11 * vy + r12 * vz) + pz * (
        r20 * vx + r21 * vy + r22 * vz
    )
    angular = 0.5 * ((r21 - r12) * wx + (r02 - r20) * wy + (r10 - r01) * wz)
    return float(w_pe * linear + w_re * angular)


def storage(gains: Gains, output, estimation_error_pose: pin.SE3) -> float:
    """V of (27) [J]: 1/2 xi_e^T M_e xi_e and the control term from the controller's
    ``ControlOutput``, the estimation term from the true g_ee (known in simulation)."""
    return output.kinetic_storage + output.control_storage + estimation_storage(gains, estimation_error_pose)


def disturbance_supply(output, disturbance: np.ndarray) -> float:
    """(q_dot - q_d_dot)^T tau_d [W]: the power a joint torque disturbance feeds into (27),
    through the first row of (24) (xi_e^T J_e^-T tau_d)."""
    return float(output.joint_velocity_error @ disturbance)
