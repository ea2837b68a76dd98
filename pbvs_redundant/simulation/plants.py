"""The plants of the sampled loop: what moves the arm between two control instants.

Two twins with the same seams, so the sampled loop reads the same either way:

- ``PinocchioPlant``: the dynamics (19) of a Pinocchio model (the controller's, or one with
  scaled inertias), integrated by RK4 with the torque held over the step and the
  disturbance tau_d(t) evaluated at every stage.
- ``MujocoPlant``: MuJoCo integrates the arm compiled from the same URDF
  (``physics.mujoco_model``): RK4 at the same step, the torque held, tau_d(t) held over
  each step, joint limits and contact with the walls included.

Both take the commanded torque through ``TorqueLimits`` first (saturation), expose the
state as Pinocchio's (q, dq), and report the contact force (always 0 for Pinocchio: it has
no contact).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from ..exceptions import ModelError

__all__ = ["PLANT_ENGINES", "MujocoPlant", "PinocchioPlant", "TorqueLimits"]

#: ``plant.engine``: what integrates the arm's motion (the controller always uses Pinocchio).
PLANT_ENGINES = ("pinocchio", "mujoco")


class TorqueLimits:
    """Saturation of the commanded torque: |tau_i| <= limit_i [N m] (inf: no limit).

    Args:
        limits: (n,) positive numbers, or None for no saturation.
    """

    def __init__(self, limits, n: int):
        if limits is None:
            self.limits = None
            return
        limits = np.broadcast_to(np.asarray(limits, dtype=float), (n,)).copy()
        if np.any(~(limits > 0)):
            raise ModelError(f"torque limits must be positive [N m], got {limits.tolist()}")
        self.limits = limits

    def apply(self, tau: np.ndarray) -> tuple[np.ndarray, bool]:
        """(the applied torque, whether any joint was saturated)."""
        if self.limits is None:
            return tau, False
        applied = np.clip(tau, -self.limits, self.limits)
        return applied, bool(np.any(applied != tau))


class PinocchioPlant:
    """RK4 of (19) on ``robot`` (the plant model), the torque held over each step.

    Args:
        robot: The plant's Pinocchio model (the controller's own, or a heavier one).
        disturbance: tau_d(t) -> (n,) [N m], or None; evaluated at every RK4 stage.
    """

    engine = "pinocchio"

    def __init__(self, robot, disturbance: Callable[[float], np.ndarray] | None = None):
        self.robot = robot
        self.model = robot.model
        self.disturbance = disturbance
        self.q = self.dq = None

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        self.q, self.dq = np.array(q, dtype=float), np.array(dq, dtype=float)

    def _acceleration(self, t, q, dq, tau):
        if self.disturbance is not None:
            tau = tau + np.asarray(self.disturbance(t), float)
        return self.robot.forward_dynamics(q, dq, tau)

    def step(self, t: float, tau: np.ndarray, h: float) -> None:
        """Advance (q, dq) from t to t + h under the held torque tau (n,)."""
        model, q, dq = self.model, self.q, self.dq
        a1 = self._acceleration(t, q, dq, tau)
        dq2 = dq + 0.5 * h * a1
        a2 = self._acceleration(t + 0.5 * h, pin.integrate(model, q, 0.5 * h * dq), dq2, tau)
        dq3 = dq + 0.5 * h * a2
        a3 = self._acceleration(t + 0.5 * h, pin.integrate(model, q, 0.5 * h * dq2), dq3, tau)
        dq4 = dq + h * a3
        a4 = self._acceleration(t + h, pin.integrate(model, q, h * dq3), dq4, tau)
        self.q = pin.integrate(model, q, (h / 6.0) * (dq + 2.0 * dq2 + 2.0 * dq3 + dq4))
        self.dq = dq + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)

    def contact_force(self) -> float:
        """No contact in this plant [N]."""
        return 0.0


class MujocoPlant:
    """MuJoCo's integration of the arm (``physics.plant.MujocoPlant``), as the loop sees a plant.

    Args:
        arm: The compiled arm (``physics.mujoco_model.build_mujoco_arm``); its timestep is
            the loop's dt.
        disturbance: tau_d(t) -> (n,) [N m], or None; held over each step (MuJoCo's RK4
            holds its applied forces).
    """

    engine = "mujoco"

    def __init__(self, arm, disturbance: Callable[[float], np.ndarray] | None = None):
        from ..physics.plant import MujocoPlant as Engine

        self.arm = arm
        self.engine_plant = Engine(arm)
        self.disturbance = disturbance
        self.q = self.dq = None

    def reset(self, q: np.ndarray, dq: np.ndarray) -> None:
        self.engine_plant.reset(q, dq)
        self.q, self.dq = self.engine_plant.state()

    def step(self, t: float, tau: np.ndarray, h: float) -> None:
        """Advance from t to t + h (one MuJoCo step of the arm's timestep h) under tau (n,)."""
        if self.disturbance is not None:
            tau = tau + np.asarray(self.disturbance(t), float)
        self.engine_plant.step(tau, 1)
        self.q, self.dq = self.engine_plant.state()

    def contact_force(self) -> float:
        """|total contact force| between the arm and the walls now [N]."""
        return self.engine_plant.contact_force()

    @property
    def data(self):
        """MuJoCo's state of the arm (the renderer draws it)."""
        return self.engine_plant.data
