"""The interface of a secondary objective: H(q), h = grad H and dh/dt."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from ..robot import Robot, RobotState

#: Kinds of objective the compiled step evaluates itself; any other is evaluated in Python and
#: handed in (``OBJECTIVE_GIVEN``).
OBJECTIVE_GIVEN, OBJECTIVE_POSTURE, OBJECTIVE_JOINT_LIMITS, OBJECTIVE_MANIPULABILITY = 0, 2, 3, 4


class CompiledForm(NamedTuple):
    """What the compiled step needs to evaluate an objective itself.

    Attributes:
        kind: ``OBJECTIVE_POSTURE``, ``OBJECTIVE_JOINT_LIMITS`` or ``OBJECTIVE_MANIPULABILITY``.
        data: Its constants by name, fields of the float or the int plan (control/layout.py):
            ``posture`` (q_ref), or ``limit_lower``, ``limit_upper``, ``limit_margin``, or
            ``zero_pairs`` (n, n).
        q_index: Entries of q it reads (limited joints) (l,).
        v_index: The same joints' entries of dq and h (l,).
    """

    kind: int
    data: dict
    q_index: tuple = ()
    v_index: tuple = ()


class SecondaryObjective:
    """A performance index H(q) that the null-space motion climbs: xnd_dot = K_2nd J_n grad H.

    Subclasses implement ``value`` and ``gradient``; ``gradient_rate`` defaults to a central
    difference of the analytic gradient along dq (error ~1e-8), and subclasses with a closed
    form Hessian override it.
    """

    name = "objective"

    def __init__(self, robot: Robot):
        self.robot = robot

    def value(self, state: RobotState) -> float:  # pragma: no cover - interface
        """H(q)."""
        raise NotImplementedError

    def gradient(self, state: RobotState) -> np.ndarray:  # pragma: no cover - interface
        """h = grad H (nv,), in the tangent space of the configuration."""
        raise NotImplementedError

    def gradient_at(self, q: np.ndarray) -> np.ndarray:
        """grad H at an arbitrary q (off the hot path: used for differences)."""
        raise NotImplementedError

    def evaluate(self, state: RobotState) -> tuple[float, np.ndarray, np.ndarray]:
        """(H, h, dh/dt) at one update, as ``value``, ``gradient`` and ``gradient_rate`` give
        them; subclasses override it where the three share work."""
        h = self.gradient(state)
        return self.value(state), h, self.gradient_rate(state, h)

    def gradient_rate(self, state: RobotState, gradient: np.ndarray) -> np.ndarray:
        """dh/dt = (d grad H / dq) dq (nv,)."""
        dq = state.dq
        speed = float(np.max(np.abs(dq)))
        if speed == 0.0:
            return np.zeros_like(dq)
        eps = 1e-5 / speed
        qp = self.robot.integrate(state.q, eps * dq)
        qm = self.robot.integrate(state.q, -eps * dq)
        return (self.gradient_at(qp) - self.gradient_at(qm)) / (2.0 * eps)

    def compiled_form(self) -> CompiledForm | None:
        """The ``CompiledForm`` for the compiled step to evaluate H, h and dh/dt itself, or None
        to have ``evaluate`` called at every step (the default).

        The data is copied when the controller prepares its constants: after changing the
        objective's parameters in place, assign the objective to the controller again.
        """
        return None
