"""Manipulability objective H = sqrt(det(J_b J_b^T)) (the paper's singularity avoidance)."""

from __future__ import annotations

import numpy as np

from ..robot import Robot, RobotState
from .base import SecondaryObjective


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


class ManipulabilityObjective(SecondaryObjective):
    """H = w(q) = sqrt(det(J_b J_b^T)) with its analytic gradient; dh/dt by central difference."""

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

    def value(self, state: RobotState) -> float:
        return manipulability(state.body_jacobian_6d[self.robot.axes])

    def gradient(self, state: RobotState) -> np.ndarray:
        return manipulability_gradient(state.body_jacobian_6d, self.robot.axes, self._same_joint)

    def gradient_at(self, q):
        return manipulability_gradient(self.robot.frame_jacobian(q), self.robot.axes, self._same_joint)
