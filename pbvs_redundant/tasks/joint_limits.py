"""Joint-limit objective: a potential that grows as a joint nears its URDF limits."""

from __future__ import annotations

import numpy as np

from ..exceptions import ModelError
from ..robot import Robot, RobotState
from .base import OBJECTIVE_JOINT_LIMITS, CompiledForm, SecondaryObjective


class JointLimitObjective(SecondaryObjective):
    """H = -sum_i (s_hi,i^3 + s_lo,i^3), zero in the middle of the range.

    s_hi = max(0, (q - (q_max - delta)) / delta), s_lo = max(0, ((q_min + delta) - q) / delta),
    delta = margin (q_max - q_min). The gradient is zero away from the limits and grows
    quadratically inside the margin; its Hessian is continuous and diagonal, so dh/dt is exact.
    Joints without finite limits (continuous joints) are left out.

    Args:
        robot: The arm.
        margin: Fraction of each joint's range where the potential acts, in (0, 0.5].
    """

    name = "joint_limits"

    def __init__(self, robot: Robot, margin: float = 0.1):
        super().__init__(robot)
        margin = float(margin)
        if not 0.0 < margin <= 0.5:
            raise ModelError(f"joint-limit margin must be in (0, 0.5], got {margin}")
        model = robot.model
        iq, iv, lo, hi = [], [], [], []
        for j in range(1, model.njoints):
            jm = model.joints[j]
            if jm.nq != 1 or jm.nv != 1:
                continue
            a, b = model.lowerPositionLimit[jm.idx_q], model.upperPositionLimit[jm.idx_q]
            if abs(a) < 1e6 and abs(b) < 1e6 and b > a:  # unbounded joints store +-1.8e308
                iq.append(jm.idx_q)
                iv.append(jm.idx_v)
                lo.append(a)
                hi.append(b)
        if not iq:
            raise ModelError(f"{robot.name} has no joint with finite limits for the joint_limits objective")
        self.q_index, self.v_index = np.array(iq), np.array(iv)
        self.lower, self.upper = np.array(lo), np.array(hi)
        self.margin = margin
        self.delta = margin * (self.upper - self.lower)
        self._hi_start, self._lo_start = self.upper - self.delta, self.lower + self.delta

    def _activation(self, q):
        x = q[self.q_index]
        s_hi = np.maximum(0.0, (x - (self.upper - self.delta)) / self.delta)
        s_lo = np.maximum(0.0, ((self.lower + self.delta) - x) / self.delta)
        return s_hi, s_lo

    def value(self, state: RobotState) -> float:
        s_hi, s_lo = self._activation(state.q)
        return -float(np.sum(s_hi**3 + s_lo**3))

    def gradient(self, state: RobotState) -> np.ndarray:
        return self.gradient_at(state.q)

    def gradient_at(self, q):
        s_hi, s_lo = self._activation(q)
        h = np.zeros(self.robot.nv)
        h[self.v_index] = -3.0 * (s_hi**2 - s_lo**2) / self.delta
        return h

    def gradient_rate(self, state, gradient):
        s_hi, s_lo = self._activation(state.q)
        hess = -6.0 * (s_hi + s_lo) / self.delta**2
        out = np.zeros(self.robot.nv)
        out[self.v_index] = hess * state.dq[self.v_index]
        return out

    def evaluate(self, state):
        x = state.q[self.q_index]
        # Away from every margin (the usual case) H, h and dh/dt are exact zeros.
        if float(np.maximum(x - self._hi_start, self._lo_start - x).max()) <= 0.0:
            zero = np.zeros(self.robot.nv)
            return -0.0, zero, zero.copy()
        s_hi, s_lo = self._activation(state.q)
        h = np.zeros(self.robot.nv)
        h[self.v_index] = -3.0 * (s_hi**2 - s_lo**2) / self.delta
        h_dot = np.zeros(self.robot.nv)
        h_dot[self.v_index] = (-6.0 * (s_hi + s_lo) / self.delta**2) * state.dq[self.v_index]
        return -float(np.sum(s_hi**3 + s_lo**3)), h, h_dot

    def compiled_form(self):
        data = {"limit_lower": self.lower.copy(), "limit_upper": self.upper.copy(), "limit_margin": self.delta.copy()}
        return CompiledForm(OBJECTIVE_JOINT_LIMITS, data, tuple(self.q_index.tolist()), tuple(self.v_index.tolist()))

    def limit_distance(self, q):
        """Smallest distance of a limited joint to its limits (negative: violated).

        A float for one configuration (nq,), an array (samples,) for a stack (samples, nq).
        """
        q = np.asarray(q)
        x = q[..., self.q_index]
        d = np.min(np.minimum(x - self.lower, self.upper - x), axis=-1)
        return float(d) if q.ndim == 1 else d
