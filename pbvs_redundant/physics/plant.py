"""The arm as a MuJoCo plant: joint torques in, (q, dq) out, in Pinocchio's coordinates.

M(q) ddq + C(q, dq) dq + N(q) = tau + (contact and joint-limit forces) (19), integrated by
MuJoCo's RK4 with tau held over each step.
"""

from __future__ import annotations

import mujoco
import numpy as np

from ..exceptions import DivergenceError, NonFiniteError, StateError
from .mujoco_model import MujocoArm

__all__ = ["MujocoPlant"]

#: MuJoCo's warnings of a state it gave up on: it resets qpos, qvel to the model's defaults
#: and carries on, so the plant checks their counters after each step.
BAD_STATE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
)


class MujocoPlant:
    """A ``MujocoArm`` and its ``mujoco.MjData``, stepped under joint torques.

    Args:
        arm: The compiled model (``build_mujoco_arm``).

    Attributes:
        arm: That model.
        model: ``arm.model``.
        data: The ``mujoco.MjData`` (its qpos, qvel are MuJoCo's coordinates).

    ``step`` raises ``DivergenceError`` when MuJoCo meets a non-finite or huge state (it
    would otherwise reset the arm to its default pose and go on).
    """

    def __init__(self, arm: MujocoArm):
        self.arm = arm
        self.model = arm.model
        self.data = mujoco.MjData(arm.model)
        # Which geoms are the arm's and the walls', for contact_force.
        self._is_arm = np.zeros(arm.model.ngeom, dtype=bool)
        self._is_arm[arm.arm_geom_ids] = True
        self._is_wall = np.zeros(arm.model.ngeom, dtype=bool)
        self._is_wall[arm.wall_geom_ids] = True
        self._wrench = np.zeros(6)
        # Live views of MuJoCo's counters of a state it gave up on (reading them through
        # data.warning each step costs five times more).
        self._bad_state = [self.data.warning[kind] for kind in BAD_STATE_WARNINGS]

    def reset(self, q, dq) -> None:
        """Start over at Pinocchio's (q (nq,), dq (nv,) [rad/s or m/s]), time 0, no force applied."""
        qpos, qvel = self.arm.q_to_qpos(q), self.arm.v_to_qvel(dq)
        if not (np.all(np.isfinite(qpos)) and np.all(np.isfinite(qvel))):
            raise NonFiniteError(f"the plant's start state has non-finite entries: q = {q}, dq = {dq}")
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = qpos
        self.data.qvel[:] = qvel
        mujoco.mj_forward(self.model, self.data)

    def step(self, tau, substeps: int = 1) -> None:
        """Apply the joint torques tau (nv,) [N m or N], Pinocchio's joint order, held over
        ``substeps`` calls of ``mj_step`` (each ``model.opt.timestep`` long)."""
        tau = np.asarray(tau, dtype=float).reshape(-1)
        if tau.shape != (self.arm.robot_nv,):
            raise StateError(f"tau must have {self.arm.robot_nv} entries for {self.arm.robot_name}, got {tau.size}")
        if not np.all(np.isfinite(tau)):
            raise NonFiniteError(f"tau has non-finite entries: {tau}")
        if int(substeps) != substeps or substeps < 1:
            raise StateError(f"substeps must be a whole number >= 1, got {substeps!r}")
        before = [counter.number for counter in self._bad_state]
        self.data.qfrc_applied[self.arm.dof_address] = tau
        for _ in range(int(substeps)):
            mujoco.mj_step(self.model, self.data)
        if [counter.number for counter in self._bad_state] != before:
            raise DivergenceError(
                f"MuJoCo's state of {self.arm.robot_name} became non-finite or huge before "
                f"t = {self.data.time:.6g} s (MuJoCo then resets the arm to its default pose)"
            )

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """(q (nq,), dq (nv,)) in Pinocchio's coordinates: continuous joints as (cos, sin)."""
        return self.arm.qpos_to_q(self.data.qpos), self.arm.qvel_to_v(self.data.qvel)

    @property
    def time(self) -> float:
        """Simulated time since ``reset`` [s]."""
        return float(self.data.time)

    def contact_force(self) -> float:
        """Norm [N] of the sum of the contact forces the walls exert on the arm at the current state.

        The contacts and their forces are recomputed at the current (q, dq) first (after
        ``mj_step`` MuJoCo's arrays hold the last RK4 stage's); ``mj_forward`` changes no state,
        and the next ``mj_step`` recomputes it anyway.
        """
        if len(self.arm.wall_geom_ids) == 0:  # no wall, no contact: skip the recomputation
            return 0.0
        mujoco.mj_forward(self.model, self.data)
        total = np.zeros(3)
        for i in range(self.data.ncon):
            contact = self.data.contact[i]
            first, second = contact.geom1, contact.geom2
            if self._is_arm[second] and self._is_wall[first]:
                sign = 1.0  # the force on geom2, along the normal from geom1 to geom2
            elif self._is_arm[first] and self._is_wall[second]:
                sign = -1.0
            else:
                continue
            mujoco.mj_contactForce(self.model, self.data, i, self._wrench)
            # The contact frame's rows are its axes (normal first) in the world frame.
            total += sign * contact.frame.reshape(3, 3).T @ self._wrench[:3]
        return float(np.linalg.norm(total))
