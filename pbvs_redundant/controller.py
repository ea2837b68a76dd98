"""The passivity-based dynamic visual feedback law (23) + (31) in the extended task space."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import pinocchio as pin

from .estimator import ExactEstimator, ImageEstimator
from .exceptions import ModelError
from .extended_space import ExtendedTaskSpace, extended_task_space
from .gains import Gains
from .null_space import NULL_SPACE_METHODS
from .robot import Robot, RobotState
from .se3 import error_vector, error_vector_rate, rotation_potential
from .tasks import SecondaryObjective

__all__ = ["ControlOutput", "PassivityController"]

#: How grad H enters xnd_dot: through the orthonormal basis Z, or through J_n as printed in (18).
SECONDARY_DIRECTIONS = ("projected", "paper")

#: Default ceiling on cond(J_b); past it J_e^-1 would turn small errors into huge torques.
DEFAULT_CONDITION_LIMIT = 1e6


class ControlOutput(NamedTuple):
    """One evaluation of the control law.

    Attributes:
        torque: tau = J_e^T F_e of (20), (23) (n,) [N m].
        estimator_input: u_e of (31) (6,).
        estimate_velocity: Body velocity of g_bar_co from (5) (6,).
        control_error: e_c of (8) (6,).
        estimation_error: e_e of (6) as the controller sees it (6,).
        velocity_error: xi_e = x_e_dot - x_ed_dot (n,).
        desired_velocity: x_ed_dot = [u_d; xnd_dot] of (17) (n,).
        desired_acceleration: x_ed_ddot, its exact time derivative (n,).
        desired_joint_velocity: q_d_dot = J_e^-1 x_ed_dot (n,).
        joint_velocity_error: J_e^-1 xi_e = dq - q_d_dot (n,).
        null_space_velocity: xnd_dot of (18) (r,).
        null_space_velocity_error: xi_n = x_n_dot - xnd_dot (r,).
        dissipation: nu^T K nu of (32), counting only the applied task axes of u_d.
        kinetic_storage: 1/2 xi_e^T M_e xi_e, the first term of (27).
        control_storage: 1/2 w_pc |p_ec|^2 + w_rc phi(R_ec) of (27).
        objective_value: H(q) of the secondary objective (NaN without one).
        manipulability: sqrt(det(J_b J_b^T)).
        condition_number: cond(J_b), which bounds how close J_e is to singular.
        extended: The extended task space of this step.
    """

    torque: np.ndarray
    estimator_input: np.ndarray
    estimate_velocity: np.ndarray
    control_error: np.ndarray
    estimation_error: np.ndarray
    velocity_error: np.ndarray
    desired_velocity: np.ndarray
    desired_acceleration: np.ndarray
    desired_joint_velocity: np.ndarray
    joint_velocity_error: np.ndarray
    null_space_velocity: np.ndarray
    null_space_velocity_error: np.ndarray
    dissipation: float
    kinetic_storage: float
    control_storage: float
    objective_value: float
    manipulability: float
    condition_number: float
    extended: ExtendedTaskSpace


class PassivityController:
    """u = -K N chi of (31) with the torque of (23), for any arm the ``Robot`` describes.

    Args:
        robot: The arm (camera frame and task axes chosen).
        gains: K_xi, K_c, K_e, W_c, W_e.
        reference_pose: g_d, the desired pose of the object in the camera frame.
        estimator: An ``ImageEstimator`` (features) or ``ExactEstimator`` (true pose).
        null_space: ``"dynamic"`` (decoupled, the paper's choice) or ``"svd"``.
        objective: Secondary objective H(q), or None.
        secondary_gain: K_2nd of (18).
        secondary_direction: How the gradient h enters the null-space velocity.
            ``"projected"`` (default): xnd_dot = K_2nd Z h with the orthonormal basis Z, so the
            null-space motion Z^T Z h always climbs H (dH/dt = K_2nd |Z h|^2 >= 0). With the
            ``svd`` null space this is exactly (18). ``"paper"``: xnd_dot = K_2nd J_n h literally;
            with the ``dynamic`` J_n = (Z M Z^T)^-1 Z M the joint motion is the inertia-weighted
            projection of h, which need not climb H (on the paper's Sim. I start it descends).
        condition_limit: Stop with SingularityError once cond(J_b) exceeds this.
    """

    def __init__(
        self,
        robot: Robot,
        gains: Gains,
        reference_pose: pin.SE3,
        estimator: ImageEstimator | ExactEstimator,
        null_space: str = "dynamic",
        objective: SecondaryObjective | None = None,
        secondary_gain: float = 0.0,
        condition_limit: float = DEFAULT_CONDITION_LIMIT,
        secondary_direction: str = "projected",
    ):
        if null_space not in NULL_SPACE_METHODS:
            raise ModelError(f"null_space {null_space!r} is not one of {list(NULL_SPACE_METHODS)}")
        if gains.velocity.shape != (robot.n,):
            raise ModelError(f"K_xi has {gains.velocity.size} entries for an arm with {robot.n} joints")
        if secondary_direction not in SECONDARY_DIRECTIONS:
            raise ModelError(
                f"secondary_direction {secondary_direction!r} is not one of {list(SECONDARY_DIRECTIONS)}"
            )
        self.secondary_direction = secondary_direction
        secondary_gain = float(secondary_gain)
        if not np.isfinite(secondary_gain) or secondary_gain < 0:
            raise ModelError(f"secondary gain K_2nd must be a finite number >= 0, got {secondary_gain}")
        self.robot = robot
        self.gains = gains
        self.reference_pose = pin.SE3(reference_pose)
        self.estimator = estimator
        self.null_space = null_space
        self.objective = objective
        self.secondary_gain = secondary_gain
        self.condition_limit = float(condition_limit)
        d_inv = self.reference_pose.inverse()
        self._Ad_d_inv_T = d_inv.action.T
        self._W_c = gains.W_c
        self._W_e = gains.W_e
        self._K_c_task = gains.control[robot.axes]
        self._previous_basis: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the previous null-space basis (start of a new trajectory)."""
        self._previous_basis = None

    def compute(
        self,
        state: RobotState,
        measurement,
        object_pose_estimate: pin.SE3,
        commit: bool = True,
    ) -> ControlOutput:
        """Evaluate (23) + (31) at one robot update.

        Args:
            state: ``Robot.update(q, dq)``.
            measurement: Image features (k, 2) for the image estimator, or the true g_co.
            object_pose_estimate: The estimator state g_bar_co.
            commit: Keep this step's null-space basis as the reference for continuity
                (False for intermediate integrator stages).
        """
        robot, gains = self.robot, self.gains
        axes, m = robot.axes, robot.m
        M = state.M
        J6, J6_dot = state.body_jacobian_6d, state.body_jacobian_6d_rate

        # Visual feedback system, (5)-(9) and the outputs nu of (26).
        g_bar = object_pose_estimate
        g_ec = self.reference_pose.inverse() * g_bar
        e_c = error_vector(g_ec)
        g_ee = self.estimator.error_pose(measurement, g_bar)
        e_e = error_vector(g_ee)
        We_c = self._W_c * e_c
        nu_c = -self._Ad_d_inv_T @ We_c
        R_ec = g_ec.rotation
        nu_e = np.concatenate([R_ec.T @ We_c[:3], R_ec.T @ We_c[3:]]) - self._W_e * e_e
        u_d6 = -gains.control * nu_c
        u_e = -gains.estimation * nu_e

        # Estimator dynamics (5) and the exact rate of u_d.
        V_wc = J6 @ state.dq
        V_bar = -(g_bar.inverse().action @ V_wc) + u_e
        e_c_dot = error_vector_rate(g_ec, V_bar)
        u_d6_dot = gains.control * (self._Ad_d_inv_T @ (self._W_c * e_c_dot))

        # Extended task space (12)-(16).
        ext = extended_task_space(state, axes, self.null_space, self._previous_basis, self.condition_limit)
        cond = ext.condition_number
        if commit:
            self._previous_basis = ext.basis
        J_n, J_n_dot = ext.null_space_jacobian, ext.null_space_jacobian_rate

        # Secondary objective (18) and its exact rate.
        if self.objective is not None and self.secondary_gain != 0.0 and robot.r > 0:
            h = self.objective.gradient(state)
            h_dot = self.objective.gradient_rate(state, h)
            if self.secondary_direction == "projected":
                D, D_dot = ext.basis, ext.basis_rate
            else:
                D, D_dot = J_n, J_n_dot
            xnd = self.secondary_gain * (D @ h)
            xnd_dot = self.secondary_gain * (D_dot @ h + D @ h_dot)
        else:
            xnd = np.zeros(robot.r)
            xnd_dot = np.zeros(robot.r)
        objective_value = self.objective.value(state) if self.objective is not None else float("nan")

        xed = np.concatenate([u_d6[axes], xnd])
        xed_dot = np.concatenate([u_d6_dot[axes], xnd_dot])
        Ji, Ji_dot = ext.inverse, ext.inverse_rate
        qd_dot = Ji @ xed
        qd_ddot = Ji @ xed_dot + Ji_dot @ xed
        xi = ext.jacobian @ state.dq - xed
        dq_err = state.dq - qd_dot  # = J_e^-1 xi_e

        # Torque of (23) mapped to the joints by (20), with u_xi = -K_xi xi_e of (31).
        if gains.inertia_shaped:
            k = gains.velocity[0]
            M_dq_err = M @ dq_err
            damping = -k * M_dq_err
            dissipation_xi = k * float(dq_err @ M_dq_err)
        else:
            K_xi_xi = gains.velocity * xi
            damping = -(ext.jacobian.T @ K_xi_xi)
            dissipation_xi = float(xi @ K_xi_xi)
        tau = M @ qd_ddot + state.C @ qd_dot + state.g - J6.T @ nu_c + damping

        nu_c_task = nu_c[axes]
        dissipation = (
            dissipation_xi
            + float(nu_c_task @ (self._K_c_task * nu_c_task))
            + float(nu_e @ (gains.estimation * nu_e))
        )
        w_pc, w_rc = gains.control_weight
        control_storage = 0.5 * w_pc * float(g_ec.translation @ g_ec.translation) + w_rc * rotation_potential(R_ec)
        kinetic = 0.5 * float(dq_err @ (M @ dq_err))
        return ControlOutput(
            torque=tau,
            estimator_input=u_e,
            estimate_velocity=V_bar,
            control_error=e_c,
            estimation_error=e_e,
            velocity_error=xi,
            desired_velocity=xed,
            desired_acceleration=xed_dot,
            desired_joint_velocity=qd_dot,
            joint_velocity_error=dq_err,
            null_space_velocity=xnd,
            null_space_velocity_error=xi[m:],
            dissipation=dissipation,
            kinetic_storage=kinetic,
            control_storage=control_storage,
            objective_value=objective_value,
            manipulability=float(np.prod(ext.singular_values)),
            condition_number=cond,
            extended=ext,
        )

    def estimation_storage(self, estimation_error_pose: pin.SE3) -> float:
        """1/2 w_pe |p_ee|^2 + w_re phi(R_ee) of (27) for a (true) g_ee."""
        w_pe, w_re = self.gains.estimation_weight
        p = estimation_error_pose.translation
        return 0.5 * w_pe * float(p @ p) + w_re * rotation_potential(estimation_error_pose.rotation)

    def estimation_supply(self, estimation_error_pose: pin.SE3, object_velocity: np.ndarray) -> float:
        """e_e^T W_e Ad(R_ee) V_wo^b: the power the moving target feeds into (27) through (7)."""
        e_e = error_vector(estimation_error_pose)
        R = estimation_error_pose.rotation
        w_pe, w_re = self.gains.estimation_weight
        return w_pe * float(e_e[:3] @ (R @ object_velocity[:3])) + w_re * float(e_e[3:] @ object_velocity[3:])
