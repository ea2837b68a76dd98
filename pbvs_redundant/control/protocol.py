"""What a simulation needs of a controller: the ``Controller`` protocol.

Both controllers of the package follow it (``PassivityController``, the law of (23) + (31),
and ``KinematicController``, the kinematic baseline); a user's own controller that follows it
runs in ``Simulation`` too. The simulation reads these names only, never private attributes.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import numpy as np
import pinocchio as pin

from ..gains import Gains
from ..robot import Robot, RobotState
from .output import ControlOutput

__all__ = ["Controller"]


@runtime_checkable
class Controller(Protocol):
    """A visual feedback controller of one arm.

    Attributes:
        robot: The arm whose model the controller uses.
        gains: K_xi, K_c, K_e, W_c, W_e (the weights also define the storage (27)).
        estimator: What turns a measurement into e_e (``ImageEstimator``, ``ExactEstimator``).
        reference_pose: g_d.
        passive: Whether V of (27) is the law's storage function (then V_dot = -nu^T K nu
            with no disturbance, and a simulation may test it for runaway energy).
    """

    robot: Robot
    gains: Gains
    reference_pose: pin.SE3
    passive: bool

    @property
    def estimator(self): ...

    def step(self, q: np.ndarray, dq: np.ndarray, measurement, object_pose_estimate: pin.SE3,
             commit: bool = True) -> ControlOutput:
        """The whole step at (q, dq); ``measurement`` may be a function of the camera pose g_wc."""

    def compute(self, state: RobotState, measurement, object_pose_estimate: pin.SE3,
                commit: bool = True) -> ControlOutput:
        """The law at one robot update."""

    def reset(self) -> None:
        """Forget what the controller carried from the previous step (a new trajectory)."""

    def estimation_storage(self, estimation_error_pose: pin.SE3) -> float:
        """The estimation term of (27) for a (true) g_ee [J]."""

    def estimation_supply(self, estimation_error_pose: pin.SE3, object_velocity: np.ndarray) -> float:
        """The power a moving target feeds into (27) through (7) [W]."""
