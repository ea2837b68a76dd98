"""The classical baseline: kinematic (resolved-rate) PBVS tracked by a joint velocity servo.

It uses the same visual feedback system as the passivity-based law, (5)-(9) and (26),
with the same e_c, e_e and estimator input u_e = -K_e nu_e of (31), and the same task
command u_d = -K_c nu_c on the task axes, but it ignores the arm's dynamics:

    q_dot_d = J_b^+ u_d + (I - J_b^+ J_b) K_2nd grad H          (resolved rate)
    tau     = N(q) + K_d (q_dot_d - dq)                           (velocity servo)

with J_b^+ the pseudo-inverse of the task rows of the body Jacobian, so the null-space
term is the orthogonal projection Z^T Z h (``secondary.direction`` does not apply), and
K_d = k diag(M(q0)): every joint servo tuned to the same bandwidth k [1/s] with its own
inertia at the start posture, which is what tuning each joint by hand gives. The only
model terms used are the gravity torque N(q) and that constant diagonal.

Why a velocity servo and not a joint PD on an integrated q_d: it needs no state beyond
the plant's and the estimator's, so the one ``Simulation`` loop runs both controllers
unchanged (evaluated at every RK4 stage in continuous mode, at the control period with
zero-order hold in sampled mode), and the visual loop already closes the position.

``compute`` returns the same ``ControlOutput`` as ``PassivityController``; fields without
a meaning here are filled so that the recorded arrays keep their shapes: x_ed_dot holds
[u_d; K_2nd Z h], xi_e = [J_b; Z] dq - x_ed_dot, and the storage terms are those of (27)
with J_e = [J_b; Z]. ``dissipation`` is NaN: the law is not passive, so there is no
energy balance to check (the simulation's runaway-energy test is off for it).
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from ..exceptions import ModelError
from ..gains import Gains
from ..robot import Robot, RobotState
from ..tasks import SecondaryObjective
from .estimator import ExactEstimator, ImageEstimator
from .extended_space import ExtendedTaskSpace
from .null_space import decompose
from .passivity import ControlOutput, check_finite, checked_measurement, step_by_update
from .visual_feedback import control_storage, estimation_storage, estimation_supply, visual_feedback

__all__ = ["KinematicController"]

#: Default ceiling on cond(J_b), as for the passivity-based law.
DEFAULT_CONDITION_LIMIT = 1e6


class KinematicController:
    """Resolved-rate PBVS with a gravity-compensated joint velocity servo (module docstring).

    Args:
        robot: The arm (camera frame and task axes chosen).
        gains: K_c, K_e, W_c, W_e as for the passivity-based law (K_xi is not used).
        reference_pose: g_d, the desired pose of the object in the camera frame.
        estimator: An ``ImageEstimator`` (features) or ``ExactEstimator`` (true pose).
        servo_gain: k of K_d = k diag(M(q0)), one number or n numbers [1/s].
        q0: The posture whose inertia diagonal scales the servo gains.
        objective: Secondary objective H(q), or None.
        secondary_gain: K_2nd.
        condition_limit: Stop with SingularityError once cond(J_b) exceeds this.
    """

    null_space = "svd"
    #: Not a passivity-based law: the simulation does not test its storage for runaway.
    passive = False

    def __init__(
        self,
        robot: Robot,
        gains: Gains,
        reference_pose: pin.SE3,
        estimator: ImageEstimator | ExactEstimator,
        servo_gain,
        q0,
        objective: SecondaryObjective | None = None,
        secondary_gain: float = 0.0,
        condition_limit: float = DEFAULT_CONDITION_LIMIT,
    ):
        try:
            k = np.broadcast_to(np.asarray(servo_gain, dtype=float).reshape(-1), (robot.n,))
        except (TypeError, ValueError):  # not numbers, or neither 1 nor n of them
            k = np.full(robot.n, np.nan)
        if not np.all(np.isfinite(k)) or np.any(k <= 0):
            raise ModelError(
                f"servo gain K_d must be a positive number or {robot.n} positive numbers [1/s], "
                f"got {np.asarray(servo_gain).tolist()}"
            )
        secondary_gain = float(secondary_gain)
        if not np.isfinite(secondary_gain) or secondary_gain < 0:
            raise ModelError(
                f"secondary gain K_2nd must be a finite number >= 0, got {secondary_gain}"
            )
        q0 = robot.check_configuration(q0, "q0")
        self.robot = robot
        self.gains = gains
        self.reference_pose = pin.SE3(reference_pose)
        self.estimator = estimator
        self.objective = objective
        self.secondary_gain = secondary_gain
        self.condition_limit = float(condition_limit)
        self.servo_bandwidth = k.copy()
        inertia = robot.update(q0, np.zeros(robot.nv)).M
        #: K_d (n,) [N m s/rad]: the bandwidth times the joint's own inertia at q0.
        self.servo_gain = self.servo_bandwidth * np.diag(inertia)
        self._previous_basis: np.ndarray | None = None
        d_inv = self.reference_pose.inverse()
        self._H_d_inv = d_inv.homogeneous
        self._W_c, self._W_e, self._minus_K_e = gains.W_c, gains.W_e, -gains.estimation
        axes = robot.axes
        # u_d = -K_c nu_c on the task axes, as one map of e_c: G e_c.
        self._G = (gains.control[:, None] * d_inv.action.T * gains.W_c[None, :])[axes]

    def reset(self) -> None:
        """Forget the previous null-space basis (start of a new trajectory)."""
        self._previous_basis = None

    def step(self, q, dq, measurement, object_pose_estimate: pin.SE3, commit: bool = True) -> ControlOutput:
        """``compute(robot.update(q, dq), ...)``; ``measurement`` may be a function of the camera
        pose g_wc, as for ``PassivityController.step``."""
        return step_by_update(self, q, dq, measurement, object_pose_estimate, commit)

    def compute(
        self,
        state: RobotState,
        measurement,
        object_pose_estimate: pin.SE3,
        commit: bool = True,
    ) -> ControlOutput:
        """Evaluate the resolved-rate law and the velocity servo at one robot update.

        Args: as ``PassivityController.compute``.
        """
        measurement = checked_measurement(self.estimator, measurement, object_pose_estimate)
        check_finite(state.q, state.dq, measurement, object_pose_estimate)
        robot, gains = self.robot, self.gains
        m, axes = robot.m, robot.axes
        dq, J6 = state.dq, state.body_jacobian_6d

        # The visual feedback system, exactly as in the passivity-based law.
        H_ec, e_c, e_e, _, _, u_e, V_bar = visual_feedback(
            self._H_d_inv, self._W_c, self._W_e, self._minus_K_e, self.estimator, measurement,
            object_pose_estimate, J6, dq,
        )
        u_d = self._G @ e_c

        # Resolved rate: q_dot_d = J^+ u_d + Z^T (K_2nd Z h), with Z^T Z = I - J^+ J.
        J = J6 if len(axes) == 6 else J6[axes]
        dec = decompose(J, self._previous_basis, self.condition_limit)
        if commit:
            self._previous_basis = dec.basis
        Z = dec.basis
        objective = self.objective
        if objective is not None and self.secondary_gain != 0.0 and robot.r > 0:
            objective_value = objective.value(state)
            xnd = self.secondary_gain * (Z @ objective.gradient(state))
        else:
            objective_value = objective.value(state) if objective is not None else float("nan")
            xnd = np.zeros(robot.r)
        qd_dot = dec.pseudo_inverse @ u_d + Z.T @ xnd
        dq_err = dq - qd_dot

        # Joint velocity servo with gravity compensation: no inertia, no Coriolis terms.
        tau = state.g - self.servo_gain * dq_err

        J_e = np.concatenate((J, Z))
        xed = np.concatenate((u_d, xnd))
        xi = J_e @ dq - xed
        trace = float(H_ec[0, 0] + H_ec[1, 1] + H_ec[2, 2])
        s = dec.singular_values
        J_e_inv = np.concatenate((dec.pseudo_inverse, Z.T), axis=1)
        zero = np.zeros_like(J_e)
        nan = np.full(robot.n, np.nan)
        return ControlOutput.from_fields(
            torque=tau,
            estimator_input=u_e,
            estimate_velocity=V_bar,
            control_error=e_c,
            estimation_error=e_e,
            velocity_error=xi,
            desired_velocity=xed,
            desired_acceleration=nan,
            desired_joint_velocity=qd_dot,
            desired_joint_acceleration=nan,
            joint_velocity_error=dq_err,
            dissipation=float("nan"),
            kinetic_storage=0.5 * float(dq_err @ (state.M @ dq_err)),
            control_storage=control_storage(gains, e_c, trace),
            objective_value=objective_value,
            extended=ExtendedTaskSpace(J_e, zero, J_e_inv, zero, Z, np.zeros_like(Z), s, m),
        )

    def estimation_storage(self, estimation_error_pose: pin.SE3) -> float:
        """1/2 w_pe |p_ee|^2 + w_re phi(R_ee) of (27) for a (true) g_ee (recorded in V)."""
        return estimation_storage(self.gains, estimation_error_pose)

    def estimation_supply(self, estimation_error_pose: pin.SE3, object_velocity: np.ndarray) -> float:
        """e_e^T W_e Ad(R_ee) V_wo^b, as for the passivity-based law (recorded only)."""
        return estimation_supply(self.gains, estimation_error_pose, object_velocity)
