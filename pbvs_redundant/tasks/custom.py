"""A user-supplied secondary objective: H(q) and/or grad H(q) as Python callables."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..exceptions import ModelError
from ..robot import Robot, RobotState
from .base import SecondaryObjective


class CustomObjective(SecondaryObjective):
    """A user objective.

    Args:
        robot: The arm.
        gradient: grad H(q) -> (nv,). If omitted, central differences of ``value``.
        value: H(q) -> float (optional when ``gradient`` is given; then recorded as NaN).
        hessian: Optional d grad H / dq (q) -> (nv, nv) for an exact dh/dt; otherwise a central
            difference of the gradient along dq.
    """

    name = "custom"

    def __init__(
        self,
        robot: Robot,
        gradient: Callable | None = None,
        value: Callable | None = None,
        hessian: Callable | None = None,
    ):
        super().__init__(robot)
        if gradient is None and value is None:
            raise ModelError("a custom objective needs value(q) or gradient(q)")
        self._gradient, self._value, self._hessian = gradient, value, hessian

    def value(self, state: RobotState) -> float:
        return float(self._value(state.q)) if self._value is not None else float("nan")

    def gradient(self, state: RobotState) -> np.ndarray:
        return self.gradient_at(state.q)

    def gradient_at(self, q):
        if self._gradient is not None:
            h = np.asarray(self._gradient(q), dtype=float).reshape(-1)
            if h.shape != (self.robot.nv,):
                raise ModelError(f"custom gradient returned {h.size} entries, expected {self.robot.nv}")
            return h
        eps = 1e-6
        h = np.empty(self.robot.nv)
        for i in range(self.robot.nv):
            e = np.zeros(self.robot.nv)
            e[i] = eps
            h[i] = (self._value(self.robot.integrate(q, e)) - self._value(self.robot.integrate(q, -e))) / (2 * eps)
        return h

    def gradient_rate(self, state, gradient):
        if self._hessian is not None:
            return np.asarray(self._hessian(state.q), dtype=float) @ state.dq
        return super().gradient_rate(state, gradient)
