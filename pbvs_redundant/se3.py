"""Rigid-body motion on SE(3) as the paper uses it, on top of Pinocchio's ``SE3``.

Twists are ordered [v; w] (linear, then angular), as in the paper and in Pinocchio.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

__all__ = [
    "adjoint",
    "error_vector",
    "error_vector_of_matrix",
    "error_vector_rate",
    "make_pose",
    "rotation_error",
    "rotation_error_rate",
    "rotation_potential",
    "skew",
]


def skew(v: np.ndarray) -> np.ndarray:
    """The wedge of a 3-vector: ``skew(a) @ b == cross(a, b)``."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


# e(g) = [p; e_R(R)] is linear in the entries of the homogeneous matrix: e = E vec(H).
# The 0.5 weights are powers of two, so E @ vec(H) rounds exactly like the direct formula.
_ERROR_MAP = np.zeros((6, 16))
_ERROR_MAP[[0, 1, 2], [3, 7, 11]] = 1.0
for _row, (_a, _b) in enumerate([(9, 6), (2, 8), (4, 1)], start=3):  # R21-R12, R02-R20, R10-R01
    _ERROR_MAP[_row, _a], _ERROR_MAP[_row, _b] = 0.5, -0.5


def error_vector_of_matrix(H: np.ndarray) -> np.ndarray:
    """e(g) (6,) from the 4x4 homogeneous matrix of g (C-contiguous or not)."""
    return _ERROR_MAP @ H.reshape(16)


def rotation_error(R: np.ndarray) -> np.ndarray:
    """e_R(R) = vee(1/2 (R - R^T)), the rotation part of the error vector (Section II-B)."""
    return 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])


def rotation_potential(R: np.ndarray) -> float:
    """phi(R) = 1/2 tr(I - R), the rotation error function of (27)."""
    return 0.5 * (3.0 - float(R[0, 0] + R[1, 1] + R[2, 2]))


def error_vector(g: pin.SE3) -> np.ndarray:
    """e(g) = [p; e_R(R)] (6,), the error vector of (6) and (8)."""
    return _ERROR_MAP @ g.homogeneous.reshape(16)


def rotation_error_rate(R: np.ndarray, w: np.ndarray) -> np.ndarray:
    """d/dt e_R(R) = 1/2 (tr(R) I - R^T) w for dR/dt = R skew(w)."""
    return 0.5 * (float(R[0, 0] + R[1, 1] + R[2, 2]) * w - w @ R)


def error_vector_rate(g: pin.SE3, body_velocity: np.ndarray) -> np.ndarray:
    """d/dt e(g) (6,) for dg/dt = g body_velocity^ (body velocity [v; w])."""
    R = g.rotation
    out = np.empty(6)
    out[:3] = R @ body_velocity[:3]
    out[3:] = rotation_error_rate(R, body_velocity[3:])
    return out


def adjoint(g: pin.SE3) -> np.ndarray:
    """Ad_g (6, 6) = [[R, p^ R], [0, R]] of (2)."""
    return g.action


def make_pose(position=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0)) -> pin.SE3:
    """The pose with this translation [m] and roll-pitch-yaw [rad] (``pinocchio.rpy`` order)."""
    R = pin.rpy.rpyToMatrix(*[float(a) for a in rpy])
    return pin.SE3(R, np.asarray(position, dtype=float).reshape(3))
