"""The extended task space J_e = [J_b; J_n] of (14)-(16) and the dynamics (21)-(22) in it."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..exceptions import ModelError
from ..robot import RobotState
from .null_space import NULL_SPACE_METHODS, decompose, dynamically_consistent_jacobian, null_space_basis_rate, solve_spd

__all__ = ["ExtendedTaskSpace", "extended_task_space"]


class ExtendedTaskSpace(NamedTuple):
    """J_e, its inverse and their rates at one (q, dq), all analytic.

    Attributes:
        jacobian: J_e = [J_b; J_n] (n, n) of (14).
        jacobian_rate: dJ_e/dt (n, n).
        inverse: J_e^-1 (n, n) of (15), in closed form [J^#, Z^T].
        inverse_rate: d/dt J_e^-1 = -J_e^-1 J_e_dot J_e^-1 (n, n) of (16).
        basis: Orthonormal null-space basis Z (r, n).
        basis_rate: Z_dot (r, n).
        singular_values: Singular values of J_b (m,).
        m: Number of task axes.
    """

    jacobian: np.ndarray
    jacobian_rate: np.ndarray
    inverse: np.ndarray
    inverse_rate: np.ndarray
    basis: np.ndarray
    basis_rate: np.ndarray
    singular_values: np.ndarray
    m: int

    @property
    def body_jacobian(self) -> np.ndarray:
        """J_b (m, n)."""
        return self.jacobian[: self.m]

    @property
    def null_space_jacobian(self) -> np.ndarray:
        """J_n (r, n)."""
        return self.jacobian[self.m :]

    @property
    def null_space_jacobian_rate(self) -> np.ndarray:
        return self.jacobian_rate[self.m :]

    @property
    def condition_number(self) -> float:
        """sigma_max / sigma_min of J_b: J_e is singular exactly when J_b loses rank."""
        s = self.singular_values
        return float(s[0] / s[-1]) if s[-1] > 0.0 else float("inf")

    def extended_inertia(self, state: RobotState) -> np.ndarray:
        """M_e = J_e^-T M J_e^-1 (n, n) of (22)."""
        Ji = self.inverse
        return Ji.T @ state.M @ Ji

    def extended_coriolis(self, state: RobotState) -> np.ndarray:
        """C_e = J_e^-T (C J_e^-1 + M d/dt(J_e^-1)) (n, n) of (22)."""
        Ji = self.inverse
        return Ji.T @ (state.C @ Ji + state.M @ self.inverse_rate)

    def extended_gravity(self, state: RobotState) -> np.ndarray:
        """N_e = J_e^-T N (n,) of (22)."""
        return self.inverse.T @ state.g


def extended_task_space(
    state: RobotState,
    axes: np.ndarray,
    method: str = "dynamic",
    previous_basis: np.ndarray | None = None,
    condition_limit: float = np.inf,
) -> ExtendedTaskSpace:
    """Build J_e, J_e^-1 and their rates from one robot update (12)-(16).

    Args:
        state: The robot update at (q, dq).
        axes: Indices of the task axes in [vx, vy, vz, wx, wy, wz].
        method: ``"dynamic"`` for J_n = (Z M Z^T)^-1 Z M, or ``"svd"`` for J_n = Z.
        previous_basis: Z of the previous step, to keep the basis continuous.
        condition_limit: Raise SingularityError when cond(J_b) exceeds it.
    """
    J6, J6_dot = state.body_jacobian_6d, state.body_jacobian_6d_rate
    if len(axes) == 6:  # all six axes: the Jacobians as they are, no gather
        J, J_dot = J6, J6_dot
    else:
        J, J_dot = J6[axes], J6_dot[axes]
    dec = decompose(J, previous_basis, condition_limit)
    Z = dec.basis
    Z_dot = null_space_basis_rate(Z, dec.pseudo_inverse, J_dot)
    if method == "svd":
        J_n, J_n_dot = Z, Z_dot
        J_task_inverse = dec.pseudo_inverse
    elif method == "dynamic":
        C = state.C
        J_n, J_n_dot = dynamically_consistent_jacobian(Z, Z_dot, state.M, C + C.T)
        # J^# = M^-1 J^T (J M^-1 J^T)^-1, the inertia-weighted inverse that J_n annihilates.
        MiJt = state.M_inv @ J.T
        J_task_inverse = solve_spd(J @ MiJt, MiJt.T).T
    else:
        raise ModelError(f"null-space method {method!r} is not one of {list(NULL_SPACE_METHODS)}")
    J_e = np.concatenate((J, J_n))
    J_e_dot = np.concatenate((J_dot, J_n_dot))
    J_e_inv = np.concatenate((J_task_inverse, Z.T), axis=1)
    J_e_inv_dot = J_e_inv @ J_e_dot @ J_e_inv
    np.negative(J_e_inv_dot, out=J_e_inv_dot)
    return ExtendedTaskSpace(J_e, J_e_dot, J_e_inv, J_e_inv_dot, Z, Z_dot, dec.singular_values, len(J))
