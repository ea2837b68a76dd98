"""Posture objective: stay near a reference configuration (the paper's obstacle avoidance)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..robot import Robot, RobotState
from .base import SecondaryObjective


class PostureObjective(SecondaryObjective):
    """H = -1/2 |q (-) q_ref|^2, so grad H = q_ref - q and dh/dt = -dq (Sim. I).

    Args:
        robot: The arm.
        reference: q_ref (nq,), or joint angles (nv,).
    """

    name = "posture"

    def __init__(self, robot: Robot, reference):
        super().__init__(robot)
        self.reference = robot.check_configuration(reference, "secondary.q_ref")

    def value(self, state: RobotState) -> float:
        d = self.gradient(state)
        return -0.5 * float(d @ d)

    def gradient(self, state: RobotState) -> np.ndarray:
        return self.gradient_at(state.q)

    def gradient_at(self, q):
        return pin.difference(self.robot.model, q, self.reference)

    def gradient_rate(self, state, gradient):
        return -state.dq

    def evaluate(self, state):
        d = pin.difference(self.robot.model, state.q, self.reference)
        return -0.5 * float(d @ d), d, -state.dq

    def compiled_form(self):
        """q_ref - q is q_ref (-) q only on vector-space joints (not on continuous ones)."""
        if not self.robot.vector_space:
            return None
        from ..compiled.step import OBJECTIVE_POSTURE

        return OBJECTIVE_POSTURE, (self.reference.copy(),), (), ()

