"""Gains K_xi, K_c, K_e and weights W_c, W_e of (23), (26), (31), checked once."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .exceptions import GainError

__all__ = ["Gains"]


def _positive(value, size: int, name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float).reshape(-1)
    if arr.size == 1:
        arr = np.full(size, float(arr[0]))
    if arr.shape != (size,):
        raise GainError(f"{name}: expected a scalar or {size} numbers, got {arr.size}")
    if not np.all(np.isfinite(arr)):
        raise GainError(f"{name}: non-finite entries {arr.tolist()}")
    if np.any(arr <= 0.0):
        raise GainError(
            f"{name}: every entry must be positive (positive definite gain), got {arr.tolist()}"
        )
    return arr


@dataclass(frozen=True)
class Gains:
    """Diagonal gains of the passivity-based law.

    Attributes:
        velocity: K_xi diagonal (n,) acting on xi_e; with ``inertia_shaped`` the scalar k of
            K_xi(q) = k M_e(q) (stored as (n,) copies of k).
        control: K_c diagonal (6,) on the control-error output.
        estimation: K_e diagonal (6,) on the estimation-error output.
        control_weight: W_c as (w_pc, w_rc).
        estimation_weight: W_e as (w_pe, w_re).
        inertia_shaped: Use K_xi(q) = k M_e(q), equal damping bandwidth k in every direction.
    """

    velocity: np.ndarray
    control: np.ndarray
    estimation: np.ndarray
    control_weight: np.ndarray
    estimation_weight: np.ndarray
    inertia_shaped: bool = False

    @classmethod
    def create(cls, n: int, K_xi=20.0, K_c=100.0, K_e=50.0, W_c=0.1, W_e=1.0, inertia_shaped=False) -> Gains:
        """Gains from scalars or diagonals, validated.

        The defaults are the paper's K_xi = 20 I, K_e = 50 I, W_c = 0.1 I, W_e = I, but not its
        K_c = diag(2, 2, 1, 1, 1, 2) x 10^2: the default K_c = 100 I is uniform over the six
        axes (the shipped paper_*.yaml configs set the paper's K_c).
        """
        if inertia_shaped and np.asarray(K_xi).size != 1:
            raise GainError("K_xi: inertia-shaped damping K_xi = k M_e takes one scalar k")
        return cls(
            velocity=_positive(K_xi, n, "K_xi"),
            control=_positive(K_c, 6, "K_c"),
            estimation=_positive(K_e, 6, "K_e"),
            control_weight=_positive(W_c, 2, "W_c"),
            estimation_weight=_positive(W_e, 2, "W_e"),
            inertia_shaped=bool(inertia_shaped),
        )

    @property
    def W_c(self) -> np.ndarray:
        """diag(W_c) (6,) = [w_pc]*3 + [w_rc]*3."""
        return np.repeat(self.control_weight, 3)

    @property
    def W_e(self) -> np.ndarray:
        """diag(W_e) (6,)."""
        return np.repeat(self.estimation_weight, 3)
