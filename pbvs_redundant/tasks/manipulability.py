"""Manipulability objective H = sqrt(det(J_b J_b^T)) (the paper's singularity avoidance)."""

from __future__ import annotations

import numpy as np

from ..robot import Robot, RobotState
from .base import OBJECTIVE_MANIPULABILITY, CompiledForm, SecondaryObjective


def manipulability(J: np.ndarray) -> float:
    """w = sqrt(det(J J^T)) for J (m, n)."""
    return float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0)))


_NEXT, _AFTER = [1, 2, 0], [2, 0, 1]


def _cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products (k, 3) of a, b (k, 3); numpy.cross costs ~30 us a call here."""
    return a[:, _NEXT] * b[:, _AFTER] - a[:, _AFTER] * b[:, _NEXT]


def manipulability_gradient(J6: np.ndarray, axes: np.ndarray, same_joint: np.ndarray | None = None) -> np.ndarray:
    """grad w (n,) for the LOCAL frame Jacobian J6 (6, n) restricted to ``axes``.

    Uses dw/dq_k = w tr(dJ/dq_k J^+) and, for a chain, the derivative of the body Jacobian
    d J_j / d q_k = J_j x J_k (motion cross product) for j before k, zero otherwise.
    ``same_joint`` (n, n) marks column pairs of one multi-dof joint, whose derivative is zero.
    """
    J = J6[axes]
    JJt = J @ J.T
    w = float(np.sqrt(max(np.linalg.det(JJt), 0.0)))
    if w == 0.0:
        return np.zeros(J6.shape[1])
    J_pinv = J.T @ np.linalg.inv(JJt)
    Q = np.zeros((J6.shape[1], 6))
    Q[:, axes] = J_pinv
    V, W = J6[:3], J6[3:]
    Qv, Qw = Q[:, :3].T, Q[:, 3:].T
    # (J_j x J_k) . Q_j = A_j . v_k + B_j . w_k with A = Qv x w_j, B = Qv x v_j + Qw x w_j
    A = _cross_rows(Qv.T, W.T)
    B = _cross_rows(Qv.T, V.T) + _cross_rows(Qw.T, W.T)
    T = A @ V + B @ W
    T = np.triu(T, 1)
    if same_joint is not None:
        T[same_joint] = 0.0
    return w * T.sum(axis=0)


def manipulability_terms(
    J6: np.ndarray, J6_dot: np.ndarray, axes: np.ndarray, zero_pairs: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray]:
    """(w, grad w (n,), d/dt grad w (n,)) from the LOCAL frame Jacobian J6 (6, n) and its rate.

    With J = J6[axes], P = J^+ = J^T (J J^T)^-1 and d J_j / d q_k = J_j x J_k for j before k
    (as in ``manipulability_gradient``): h_k = w sum_j (J_j x J_k) . P_j. Its rate along the
    motion takes d/dt of that identity, J_dot_j x J_k + J_j x J_dot_k (the kinematic Hessian
    contracted with dq, here from dJ/dt, which every robot update holds), and the rates of w
    and P:

        dh_k/dt = tr(J_dot P) h_k + w sum_j [(J_dot_j x J_k + J_j x J_dot_k) . P_j + (J_j x J_k) . P_dot_j],
        P_dot = J_dot^T (J J^T)^-1 - P (J_dot J^T + J J_dot^T) (J J^T)^-1.

    (X_j x Y_k) . R_j = a_j . v_k + b_j . w_k with a_j = R_v,j x w_j, b_j = R_v,j x v_j + R_w,j x w_j
    for the columns [v; w] of X and Y, so each sum over j is one (n, 6) @ (6, n) product.

    Args:
        J6, J6_dot: J_b (6, n) and dJ_b/dt (6, n), all six rows.
        axes: The task rows.
        zero_pairs: (n, n) True where d J_j / d q_k = 0 (j >= k, or two columns of one joint).
    """
    n = J6.shape[1]
    J, J_dot = J6[axes], J6_dot[axes]
    JJt = J @ J.T
    w = float(np.sqrt(max(np.linalg.det(JJt), 0.0)))
    if w == 0.0:
        return 0.0, np.zeros(n), np.zeros(n)
    JJt_inv = np.linalg.inv(JJt)
    P = J.T @ JJt_inv
    A_dot = J_dot @ J.T
    A_dot += A_dot.T
    Q = np.zeros((2, n, 6))  # [P; P_dot] on all six axes
    Q[0][:, axes] = P
    Q[1][:, axes] = J_dot.T @ JJt_inv - P @ (A_dot @ JJt_inv)
    Qv, Qw, Qv_dot, Qw_dot = Q[0, :, :3], Q[0, :, 3:], Q[1, :, :3], Q[1, :, 3:]
    V, W, V_dot, W_dot = J6[:3].T, J6[3:].T, J6_dot[:3].T, J6_dot[3:].T
    # Every cross product in one call: a, b of (P, J) and of their rates.
    c = _cross_rows(
        np.concatenate((Qv, Qv, Qw, Qv, Qv_dot, Qv, Qv_dot, Qw, Qw_dot)),
        np.concatenate((W, V, W, W_dot, W, V_dot, V, W_dot, W)),
    ).reshape(9, n, 3)
    ab = np.concatenate((c[0], c[1] + c[2]), axis=1)  # [a, b] (n, 6) of (J, P)
    ab_dot = np.concatenate((c[3] + c[4], c[5] + c[6] + c[7] + c[8]), axis=1)
    T = ab @ J6
    T[zero_pairs] = 0.0
    T_dot = ab_dot @ J6 + ab @ J6_dot
    T_dot[zero_pairs] = 0.0
    h = w * T.sum(axis=0)
    w_rate = float(np.sum(J_dot * P.T))  # (dw/dt) / w = tr(J_dot J^+)
    return w, h, w_rate * h + w * T_dot.sum(axis=0)


class ManipulabilityObjective(SecondaryObjective):
    """H = w(q) = sqrt(det(J_b J_b^T)), with grad w and d/dt grad w analytic (``manipulability_terms``)."""

    name = "manipulability"

    def __init__(self, robot: Robot):
        super().__init__(robot)
        n = robot.nv
        owner = np.empty(n, dtype=int)
        for j in range(1, robot.model.njoints):
            jm = robot.model.joints[j]
            owner[jm.idx_v : jm.idx_v + jm.nv] = j
        same = owner[:, None] == owner[None, :]
        self._same_joint = same & ~np.eye(n, dtype=bool)
        self._zero_pairs = ~np.triu(np.ones((n, n), dtype=bool), 1) | self._same_joint

    def value(self, state: RobotState) -> float:
        return manipulability(state.body_jacobian_6d[self.robot.axes])

    def gradient(self, state: RobotState) -> np.ndarray:
        return manipulability_gradient(state.body_jacobian_6d, self.robot.axes, self._same_joint)

    def gradient_at(self, q):
        return manipulability_gradient(self.robot.frame_jacobian(q), self.robot.axes, self._same_joint)

    def gradient_rate(self, state: RobotState, gradient: np.ndarray) -> np.ndarray:
        return self.evaluate(state)[2]

    def evaluate(self, state: RobotState) -> tuple[float, np.ndarray, np.ndarray]:
        return manipulability_terms(
            state.body_jacobian_6d, state.body_jacobian_6d_rate, self.robot.axes, self._zero_pairs
        )

    def compiled_form(self):
        """The compiled step evaluates ``manipulability_terms`` itself (compiled/objective.py)."""
        return CompiledForm(OBJECTIVE_MANIPULABILITY, {"zero_pairs": self._zero_pairs.astype(np.int64)})
