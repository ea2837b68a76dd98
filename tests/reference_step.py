"""The controller step written plainly with numpy, the way one would first write it: a test oracle.

``reference_step(case)`` reads the controller's gains and options (a benchmark ``Case``: robot,
controller, q, dq, features, estimate) but none of its code: ``inv(M)``, ``np.linalg.pinv``, an
SVD null space, ``inv(J_e)``, a loop-built image Jacobian, Pinocchio SE3 objects. The package's
step equals it to 1e-9 (tests/test_bench.py); the benchmark times it as "plain numpy".
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from pbvs_redundant.robot import RobotState
from pbvs_redundant.se3 import error_vector


def _symmetric(upper: np.ndarray) -> np.ndarray:
    U = np.triu(upper)
    return U + np.triu(U, 1).T


def reference_step(case, previous_basis: np.ndarray | None = None) -> dict:
    """The same step written plainly with numpy, as a user would first write it.

    Returns a dict with torque, estimator_input and the intermediate quantities, and
    ``basis`` for the next call. It reads the controller's gains and options but none of
    its code.
    """
    robot, ctrl = case.robot, case.controller
    model, data, fid = robot.model, robot._scratch, robot.camera_frame_id
    q, dq = case.q, case.dq
    gains = ctrl.gains
    axes, m = robot.axes, robot.m

    # Kinematics and dynamics.
    pin.computeAllTerms(model, data, q, dq)
    pin.computeCoriolisMatrix(model, data, q, dq)
    pin.computeJointJacobiansTimeVariation(model, data, q, dq)
    pin.updateFramePlacements(model, data)
    M = _symmetric(data.M)
    M_inv = np.linalg.inv(M)
    C = data.C.copy()
    g = pin.computeGeneralizedGravity(model, data, q).copy()
    J6 = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
    J6_dot = pin.getFrameJacobianTimeVariation(model, data, fid, pin.LOCAL)
    g_wc = pin.SE3(data.oMf[fid])

    # Image-based estimate of [4]: f = lambda / d [x, y], image Jacobian built point by point.
    cam = ctrl.estimator.camera
    g_bar = case.estimate
    points = ctrl.estimator.points
    f_bar = []
    Jf = np.zeros((2 * len(points), 6))
    for i, P in enumerate(points):
        p = g_bar.rotation @ P + g_bar.translation
        x, y, z = p
        depth = cam.sign * z
        f_bar += [cam.focal_length * x / depth, cam.focal_length * y / depth]
        dfdp = cam.focal_length / depth * np.array([[1.0, 0.0, -x / z], [0.0, 1.0, -y / z]])
        skew_P = np.array([[0.0, -P[2], P[1]], [P[2], 0.0, -P[0]], [-P[1], P[0], 0.0]])
        Jf[2 * i : 2 * i + 2, :3] = dfdp @ g_bar.rotation
        Jf[2 * i : 2 * i + 2, 3:] = -dfdp @ g_bar.rotation @ skew_P
    xi_e = np.linalg.pinv(Jf) @ (case.features.reshape(-1) - np.array(f_bar))
    e_e = error_vector(pin.exp6(xi_e))

    # Visual errors and passivity outputs (26).
    g_d = ctrl.reference_pose
    g_ec = g_d.inverse() * g_bar
    e_c = error_vector(g_ec)
    W_c = np.diag(gains.W_c)
    W_e = np.diag(gains.W_e)
    Ad_d_inv = g_d.inverse().action
    nu_c = -Ad_d_inv.T @ W_c @ e_c
    R_ec = g_ec.rotation
    Ad_R = np.block([[R_ec, np.zeros((3, 3))], [np.zeros((3, 3)), R_ec]])
    nu_e = Ad_R.T @ W_c @ e_c - W_e @ e_e
    u_d6 = -np.diag(gains.control) @ nu_c
    u_e = -np.diag(gains.estimation) @ nu_e
    V_bar = -(g_bar.inverse().action @ (J6 @ dq)) + u_e
    v, w = V_bar[:3], V_bar[3:]
    e_c_dot = np.concatenate([R_ec @ v, 0.5 * (np.trace(R_ec) * np.eye(3) - R_ec.T) @ w])
    u_d6_dot = -np.diag(gains.control) @ (-Ad_d_inv.T @ W_c @ e_c_dot)

    # Null space by SVD, kept continuous, and the extended task space.
    S = np.eye(6)[axes]
    J, J_dot = S @ J6, S @ J6_dot
    _, s, Vt = np.linalg.svd(J)
    Z = Vt[m:]
    if previous_basis is not None and len(Z):
        U_, _, Vt_ = np.linalg.svd(previous_basis @ Z.T)
        Z = U_ @ Vt_ @ Z
    J_pinv = np.linalg.pinv(J)
    Z_dot = -Z @ J_dot.T @ J_pinv.T
    if ctrl.null_space == "dynamic":
        M_dot = C + C.T
        A = Z @ M @ Z.T
        A_dot = Z_dot @ M @ Z.T + Z @ M_dot @ Z.T + Z @ M @ Z_dot.T
        J_n = np.linalg.inv(A) @ Z @ M
        J_n_dot = np.linalg.inv(A) @ (Z_dot @ M + Z @ M_dot - A_dot @ J_n)
    else:
        J_n, J_n_dot = Z, Z_dot
    J_e = np.vstack([J, J_n])
    J_e_dot = np.vstack([J_dot, J_n_dot])
    J_e_inv = np.linalg.inv(J_e)
    J_e_inv_dot = -J_e_inv @ J_e_dot @ J_e_inv

    # Secondary objective (18).
    state = RobotState(q, dq, M, M_inv, C, g, J6, J6_dot, g_wc)
    h = ctrl.objective.gradient(state)
    h_dot = ctrl.objective.gradient_rate(state, h)
    D, D_dot = (Z, Z_dot) if ctrl.secondary_direction == "projected" else (J_n, J_n_dot)
    xnd = ctrl.secondary_gain * D @ h
    xnd_dot = ctrl.secondary_gain * (D_dot @ h + D @ h_dot)

    # Torque (23) through (20).
    xed = np.concatenate([S @ u_d6, xnd])
    xed_dot = np.concatenate([S @ u_d6_dot, xnd_dot])
    qd_dot = J_e_inv @ xed
    qd_ddot = J_e_inv @ xed_dot + J_e_inv_dot @ xed
    xi = J_e @ dq - xed
    if gains.inertia_shaped:
        damping = -gains.velocity[0] * M @ (dq - qd_dot)
    else:
        damping = -J_e.T @ np.diag(gains.velocity) @ xi
    tau = M @ qd_ddot + C @ qd_dot + g - J6.T @ nu_c + damping
    return {
        "torque": tau,
        "estimator_input": u_e,
        "estimate_velocity": V_bar,
        "control_error": e_c,
        "estimation_error": e_e,
        "velocity_error": xi,
        "desired_velocity": xed,
        "desired_acceleration": xed_dot,
        "inverse": J_e_inv,
        "inverse_rate": J_e_inv_dot,
        "singular_values": s,
        "M_inv": M_inv,
        "basis": Z,
    }
