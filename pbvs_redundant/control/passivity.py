"""The passivity-based dynamic visual feedback law (23) + (31) in the extended task space."""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..exceptions import CameraError, ModelError, NonFiniteError, StateError
from ..gains import Gains
from ..robot import Robot, RobotState
from ..tasks import SecondaryObjective
from ..tasks.base import OBJECTIVE_GIVEN
from . import adapter
from .adaptation import ParameterAdaptation
from .adapter import DONE
from .estimator import ExactEstimator, ImageEstimator
from .extended_space import extended_task_space
from .layout import Direction, Layout, OutputSlot, Slot, directory, given_layout, output_layout, plan_layouts
from .null_space import NULL_SPACE_METHODS, solve_spd
from .output import ControlOutput
from .visual_feedback import control_storage, estimation_storage, estimation_supply, visual_feedback

__all__ = ["CompiledPlan", "ControlOutput", "PassivityController"]

#: How grad H enters xnd_dot: through the orthonormal basis Z, through J_n as printed in (18),
#: or through (Z M Z^T)^-1 Z (docs/null_space_directions.md).
SECONDARY_DIRECTIONS = ("projected", "paper", "inertia")

#: Default ceiling on cond(J_b); past it J_e^-1 would turn small errors into huge torques.
DEFAULT_CONDITION_LIMIT = 1e6


def _kernel_wanted() -> bool:
    """Whether a compiled step is on offer (control.adapter): the default of ``use_kernel``."""
    return adapter.available()


class CompiledPlan(NamedTuple):
    """What the compiled step needs besides the robot's arrays, for the current settings.

    Attributes:
        step: The compiled step (``adapter.CompiledStep.step``), or None: the numpy code runs.
        floats: The float plan (layout.PLAN_FLOAT_FIELDS).
        ints: The int plan (layout.PLAN_INT_FIELDS), the directory first.
        output: The layout of the packed output.
        given: What Python hands in (layout.GIVEN_FIELDS); the controller fills it.
        given_layout: Its layout.
        basis: Where the basis Z sits in the packed output.
        whole_step: The compiled step can take the whole step (no active objective left to Python).
        objective_in_python: Python evaluates the objective (or its value) and hands it in.
        compiled_measurement: The estimator is the linearized image one (the compiled code
            forms e_e from the features) or the exact one (e_e = e(g_bar^-1 g_co)).
        blank: The output with the fields the compiled code does not know (added to the
            layout after it) at their ``fill``, to start from; None when it writes every field.
    """

    step: Callable | None
    floats: np.ndarray
    ints: np.ndarray
    output: Layout
    given: np.ndarray
    given_layout: Layout
    basis: Slot
    whole_step: bool
    objective_in_python: bool
    compiled_measurement: bool
    blank: np.ndarray | None


class _Setting:
    """A controller attribute that the compiled constants depend on: setting it re-prepares them."""

    def __set_name__(self, owner, name):
        self.slot = "_" + name

    def __get__(self, obj, owner=None):
        return self if obj is None else obj.__dict__[self.slot]

    def __set__(self, obj, value):
        obj.__dict__[self.slot] = value
        obj._plan = None


def checked_state(robot: Robot, q, dq) -> tuple[np.ndarray, np.ndarray]:
    """(q, dq) as float arrays of sizes (nq,), (nv,), or StateError; finiteness is not checked
    here (the compiled step declines non-finite input, ``check_finite`` names it)."""
    if type(q) is not np.ndarray or q.dtype != np.float64 or q.shape != (robot.nq,):
        q = robot.check_configuration(q)
    if type(dq) is not np.ndarray or dq.dtype != np.float64 or dq.shape != (robot.nv,):
        dq = robot.check_velocity(dq)
    return q, dq


def checked_measurement(estimator, measurement, object_pose_estimate):
    """The measurement as the estimator reads it, or a CameraError / StateError that says what
    was expected: image features (k, 2) [x, y] rows, or g_co as a ``pinocchio.SE3``; the
    estimate g_bar_co a ``pinocchio.SE3``."""
    if type(object_pose_estimate) is not pin.SE3:
        raise StateError(
            "the estimate g_bar_co must be a pinocchio.SE3, got "
            f"{type(object_pose_estimate).__name__}" + _homogeneous_hint(object_pose_estimate)
        )
    if isinstance(estimator, ImageEstimator):
        k = len(estimator.points)
        if type(measurement) is np.ndarray and measurement.dtype == np.float64 and measurement.shape == (k, 2):
            return measurement
        try:
            features = np.asarray(measurement, dtype=float)
        except (TypeError, ValueError):
            raise CameraError(
                f"features must be an array ({k}, 2) of image coordinates [x, y], one row per feature "
                f"point, got {type(measurement).__name__}"
            ) from None
        if features.shape != (k, 2):
            hint = " (transposed? one row [x, y] per point)" if features.shape == (2, k) else ""
            raise CameraError(
                f"features must have shape ({k}, 2), one row [x, y] per feature point of the target, "
                f"got shape {features.shape}{hint}"
            )
        return features
    if type(measurement) is not pin.SE3:
        raise CameraError(
            f"the exact estimator measures g_co as a pinocchio.SE3, got {type(measurement).__name__}"
            + _homogeneous_hint(measurement)
        )
    return measurement


def _homogeneous_hint(value) -> str:
    if isinstance(value, np.ndarray) and value.shape == (4, 4):
        return "; for a 4x4 homogeneous matrix H pass pinocchio.SE3(H)"
    return ""


def check_finite(q: np.ndarray, dq: np.ndarray, measurement, object_pose_estimate: pin.SE3) -> None:
    """Raise NonFiniteError naming the first input with NaN or inf."""
    features = measurement.homogeneous if type(measurement) is pin.SE3 else measurement
    for name, value in (
        ("q", q),
        ("dq", dq),
        ("the measurement (features or g_co)", features),
        ("the estimate g_bar_co", object_pose_estimate.homogeneous),
    ):
        if not np.all(np.isfinite(value)):
            raise NonFiniteError(f"{name} has non-finite entries: {np.asarray(value).tolist()}")


def step_by_update(controller, q, dq, measurement, object_pose_estimate: pin.SE3, commit: bool) -> ControlOutput:
    """``controller.compute(robot.update(q, dq), ...)``, with ``measurement`` given or as a
    function of the camera pose g_wc: the step of any controller that has no faster one."""
    q, dq = checked_state(controller.robot, q, dq)
    state = controller.robot.update(q, dq)
    if callable(measurement):
        measurement = measurement(state.camera_pose)
    return controller.compute(state, measurement, object_pose_estimate, commit)


def _checked_settings(robot: Robot, gains: Gains, null_space, secondary_direction, secondary_gain) -> float:
    """K_2nd as a float, or ModelError naming the setting that is not valid and what would be."""
    if null_space not in NULL_SPACE_METHODS:
        raise ModelError(f"null_space {null_space!r} is not one of {list(NULL_SPACE_METHODS)}")
    if gains.velocity.shape != (robot.n,):
        raise ModelError(f"K_xi has {gains.velocity.size} entries for an arm with {robot.n} joints")
    if secondary_direction not in SECONDARY_DIRECTIONS:
        raise ModelError(
            f"secondary_direction {secondary_direction!r} is not one of {list(SECONDARY_DIRECTIONS)}"
        )
    try:
        gain = float(secondary_gain)
    except (TypeError, ValueError):
        raise ModelError(f"secondary gain K_2nd must be a finite number >= 0, got {secondary_gain!r}") from None
    if not np.isfinite(gain) or gain < 0:
        raise ModelError(f"secondary gain K_2nd must be a finite number >= 0, got {gain}")
    return gain


def _inertia_direction(Z: np.ndarray, Z_dot: np.ndarray, M: np.ndarray, C: np.ndarray):
    """D = (Z M Z^T)^-1 Z (r, n) and its rate D_dot = A^-1 (Z_dot - A_dot D), A = Z M Z^T,
    A_dot = Z_dot M Z^T + Z M_dot Z^T + Z M Z_dot^T with M_dot = C + C^T."""
    ZM = Z @ M
    A = ZM @ Z.T
    A_dot = Z_dot @ ZM.T
    A_dot += A_dot.T
    A_dot += Z @ (C + C.T) @ Z.T
    D = solve_spd(A, Z)
    return D, solve_spd(A, Z_dot - A_dot @ D)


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
        secondary_direction: How the gradient h enters the null-space velocity; the joint
            motion it asks for is Z^T xnd_dot with either null space (J_e^-1 = [J^#, Z^T]), so
            the null-space contribution to dH/dt is h^T Z^T xnd_dot. Only that contribution
            has a sign: the whole dH/dt = h^T dq also has h^T J^# u_d and h^T (dq - qd_dot).
            ``"projected"`` (default): xnd_dot = K_2nd Z h with the orthonormal basis Z, a
            contribution K_2nd |Z h|^2 >= 0. With the ``svd`` null space this is exactly (18).
            ``"paper"``: xnd_dot = K_2nd J_n h literally; with the ``dynamic`` J_n =
            (Z M Z^T)^-1 Z M the contribution K_2nd (Z h)^T (Z M Z^T)^-1 Z M h has no sign
            (on the paper's Sim. I start it is negative). ``"inertia"``: xnd_dot =
            K_2nd (Z M Z^T)^-1 Z h, the contribution K_2nd (Z h)^T (Z M Z^T)^-1 (Z h) >= 0:
            the null-space force Z h of the torque h through the null-space inertia
            Z M Z^T that the ``dynamic`` J_n decouples. See docs/null_space_directions.md.
        condition_limit: Stop with SingularityError once cond(J_b) exceeds this.
        adaptation: A ``ParameterAdaptation``: the model term of (23) uses its estimate
            theta_hat, and each evaluation leaves theta_hat_dot in its ``rate``.
    """

    #: V of (27) is this law's storage function (the ``Controller`` protocol).
    passive = True

    gains = _Setting()
    reference_pose = _Setting()
    estimator = _Setting()
    objective = _Setting()
    null_space = _Setting()
    secondary_gain = _Setting()
    secondary_direction = _Setting()
    condition_limit = _Setting()
    use_kernel = _Setting()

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
        adaptation: ParameterAdaptation | None = None,
    ):
        secondary_gain = _checked_settings(robot, gains, null_space, secondary_direction, secondary_gain)
        self.robot = robot
        #: Adapted inertial parameters (control/adaptation.py), or None: the model's, fixed.
        #: The compiled step computes the rest of the law; the regressor term follows on Pinocchio.
        self.adaptation = adaptation
        self.secondary_direction = secondary_direction
        self.gains = gains
        self.reference_pose = pin.SE3(reference_pose)
        self.estimator = estimator
        self.null_space = null_space
        self.objective = objective
        self.secondary_gain = secondary_gain
        self.condition_limit = float(condition_limit)
        self._previous_basis: np.ndarray | None = None
        #: The compiled SVD's first guess of J_b's left singular vectors (m, m): the last step's.
        self.svd_start = np.eye(robot.m)
        #: Use the compiled step (compiled/, through control.adapter) when numba is there;
        #: False forces the numpy code.
        self.use_kernel = _kernel_wanted()
        self._plan = None
        self._prepare()

    def _prepare(self) -> None:
        """Constants of the law for the current settings (redone after any of them is set)."""
        gains, robot = self.gains, self.robot
        # A setting assigned after construction is checked here, as the constructor checks it.
        _checked_settings(robot, gains, self.null_space, self.secondary_direction, self.secondary_gain)
        axes = robot.axes
        d_inv = self.reference_pose.inverse()
        Ad_T = d_inv.action.T
        self._minus_Ad_d_inv_T = -Ad_T
        self._H_d_inv = d_inv.homogeneous
        self._W_c = gains.W_c
        self._W_e = gains.W_e
        self._minus_K_e = -gains.estimation
        self._K_c_task = gains.control[axes]
        # u_d = -K_c nu_c restricted to the task axes, as one map of e_c: G e_c.
        self._G = (gains.control[:, None] * Ad_T * self._W_c[None, :])[axes]
        self._all_axes = len(axes) == 6
        objective = self.objective
        self._active = objective is not None and self.secondary_gain != 0.0 and robot.r > 0
        # The constants of the compiled step, in two arrays (control/layout.py).
        est = self.estimator
        image = isinstance(est, ImageEstimator) and est.iterations == 0
        if image:
            pts = est.feature_points
            P_h, minus_skew = pts.homogeneous, pts.minus_skew
            lam, sign = est.camera.focal_length, est.camera.sign
        else:
            P_h, minus_skew, lam, sign = np.zeros((0, 4)), np.zeros((0, 3, 3)), 1.0, 1.0
        form = objective.compiled_form() if objective is not None else None
        kind = form.kind if form is not None else OBJECTIVE_GIVEN
        data = form.data if form is not None else {}
        q_index, v_index = (form.q_index, form.v_index) if form is not None else ((), ())
        self._kernel_image = image
        #: An objective the kernel cannot evaluate: Python evaluates it and hands in H (h, dh/dt).
        self._python_objective = objective is not None and kind == OBJECTIVE_GIVEN
        n, m = robot.n, robot.m
        floats, ints = plan_layouts(n, m, len(P_h), len(q_index), len(data.get("posture", ())),
                                    len(data.get("zero_pairs", ())))
        int_data = {name: value for name, value in data.items() if name in ints}
        data = {name: value for name, value in data.items() if name not in int_data}
        output, given = output_layout(n, m), given_layout(n)
        w_pc, w_rc = (float(x) for x in gains.control_weight)
        plan_f = floats.pack({
            "w_pc": w_pc, "w_rc": w_rc, "focal_length": lam, "sign": sign, "condition_limit": self.condition_limit,
            "secondary_gain": self.secondary_gain, "reference_inverse": self._H_d_inv,
            "minus_adjoint_transpose": self._minus_Ad_d_inv_T, "control_map": self._G, "control_weight": self._W_c,
            "estimation_weight": self._W_e, "minus_estimation_gain": self._minus_K_e,
            "task_control_gain": self._K_c_task, "velocity_gain": gains.velocity, "points": P_h,
            "minus_skew": minus_skew, "posture": (), "limit_lower": (), "limit_upper": (), "limit_margin": (), **data,
        })
        plan_i = ints.pack({
            "directory": directory(output, floats, ints, given), "n": n, "m": m, "k": len(P_h),
            "dynamic": self.null_space == "dynamic", "inertia_shaped": gains.inertia_shaped, "image": image,
            "direction": Direction[self.secondary_direction], "active": self._active, "objective": kind,
            "limited": len(q_index), "axes": axes, "q_index": q_index, "v_index": v_index, "zero_pairs": (),
            **int_data,
        }, dtype=np.int64)
        given_values = given.pack({})
        self._given_error = given.view(given_values, "estimation_error")
        self._given_gradient = given.view(given_values, "gradient")
        self._given_gradient_rate = given.view(given_values, "gradient_rate")
        self._given_value_at = given["objective_value"].start
        self._no_features = np.zeros((0, 2))
        compiled = adapter.compiled_step() if self.use_kernel else None
        # A field of the output the compiled code has no slot for is not written by it: it
        # starts at its fill, and without one the numpy code takes every step.
        unknown = [field for field in output.fields if field.name not in OutputSlot.__members__]
        if any(field.fill is None for field in unknown):
            compiled = None
        blank = None
        if unknown:
            blank = np.zeros(output.size)
            for field in unknown:
                start, stop, _ = output[field.name]
                blank[start:stop] = field.fill
        self._plan = CompiledPlan(
            None if compiled is None else compiled.step, plan_f, plan_i, output, given_values, given, output["basis"],
            not (self._active and kind == OBJECTIVE_GIVEN), self._python_objective,
            image or isinstance(est, ExactEstimator), blank,
        )
        #: The plan when the compiled step takes the whole step (``step``'s fast path), else None.
        self._fast = self._plan if compiled is not None and self._plan.whole_step else None

    @property
    def compiled_plan(self) -> CompiledPlan | None:
        """The constants of the compiled step for the current settings, or None when the numpy
        code runs (``use_kernel`` False, no compiled step on offer, or settings it lacks)."""
        if self._plan is None:
            self._prepare()
        return self._plan if self._plan.step is not None else None

    @property
    def previous_basis(self) -> np.ndarray | None:
        """The null-space basis Z (r, n) of the last committed step, which the next aligns to
        (None before the first)."""
        return self._previous_basis

    @previous_basis.setter
    def previous_basis(self, basis: np.ndarray | None) -> None:
        self._previous_basis = basis

    def reset(self) -> None:
        """Forget the previous null-space basis (start of a new trajectory)."""
        self._previous_basis = None
        self.svd_start = np.eye(self.robot.m)

    def step(
        self,
        q: np.ndarray,
        dq: np.ndarray,
        measurement,
        object_pose_estimate: pin.SE3,
        commit: bool = True,
    ) -> ControlOutput:
        """The whole real-time step: from (q, dq), the measurement and g_bar_co to (tau, u_e, ...).

        This is what a 1 kHz loop calls. With the compiled kernel it runs the Pinocchio calls
        of ``Robot.update`` and hands Pinocchio's arrays straight to the kernel (no snapshot
        of the robot state is made); otherwise it is ``compute(robot.update(q, dq), ...)``.

        Args:
            q, dq: Configuration (nq,) and joint velocity (nv,).
            measurement: What the estimator measures (image features (k, 2), or g_co for the
                exact estimator), or a function of the camera's world pose g_wc returning it
                (a simulation measures the target from where the camera is).
            object_pose_estimate: The estimator state g_bar_co.
            commit: As for ``compute``.
        """
        if self._plan is None:
            self._prepare()
        robot = self.robot
        q, dq = checked_state(robot, q, dq)
        fast = self._fast
        if fast is None or self._previous_basis is None:
            return step_by_update(self, q, dq, measurement, object_pose_estimate, commit)
        J6, J6_dot, camera_pose = robot.dynamics_pass(q, dq)
        if callable(measurement):
            measurement = measurement(camera_pose)
        measurement = checked_measurement(self.estimator, measurement, object_pose_estimate)
        M, M_inv, C, g = robot.dynamics_views
        out = self._run_kernel(fast, M, M_inv, C, g, J6, J6_dot, q, dq, measurement, object_pose_estimate, None)
        if out is None:  # a step the numpy code must decide (it raises where it should): not the kernel again
            return self._compute_numpy(robot.update(q, dq), measurement, object_pose_estimate, commit)
        if commit:
            start, stop, shape = fast.basis
            self._previous_basis = out.packed[start:stop].reshape(shape)
        if self.adaptation is not None:
            self._adapt(out, q, dq)
        return out

    def _adapt(self, out: ControlOutput, q: np.ndarray, dq: np.ndarray) -> None:
        """The compiled step's torque with the adapted model term (the regressor runs on
        Pinocchio, after the step gave q_d_dot and q_d_ddot); theta_hat_dot in ``rate``."""
        out.torque[:] += self.adaptation.torque_and_rate(
            q, dq, out.desired_joint_velocity, out.desired_joint_acceleration, out.joint_velocity_error
        )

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
        if self._plan is None:
            self._prepare()
        measurement = checked_measurement(self.estimator, measurement, object_pose_estimate)
        if self.use_kernel and self._previous_basis is not None:
            out = self._compute_compiled(state, measurement, object_pose_estimate, commit)
            if out is not None:
                if self.adaptation is not None:
                    self._adapt(out, state.q, state.dq)
                return out
        return self._compute_numpy(state, measurement, object_pose_estimate, commit)

    def _compute_numpy(self, state: RobotState, measurement, object_pose_estimate: pin.SE3, commit: bool):
        """``compute`` by the numpy code, on a measurement ``checked_measurement`` returned."""
        check_finite(state.q, state.dq, measurement, object_pose_estimate)
        robot, gains = self.robot, self.gains
        m, r = robot.m, robot.r
        M, dq = state.M, state.dq
        J6 = state.body_jacobian_6d

        # Visual feedback system (5)-(9) and the outputs nu of (26).
        g_bar = object_pose_estimate
        H_ec, e_c, e_e, We_c, nu_e, u_e, V_bar = visual_feedback(
            self._H_d_inv, self._W_c, self._W_e, self._minus_K_e, self.estimator, measurement, g_bar, J6, dq
        )
        R_ec = H_ec[:3, :3]
        nu_c = self._minus_Ad_d_inv_T @ We_c

        # The exact rate of u_d: e_c_dot = [R v; (tr R I - R^T) w / 2].
        trace = float(H_ec[0, 0] + H_ec[1, 1] + H_ec[2, 2])
        w = V_bar[3:]
        e_c_dot = np.empty(6)
        e_c_dot[:3] = R_ec @ V_bar[:3]
        e_c_dot[3:] = 0.5 * (trace * w - w @ R_ec)
        G = self._G

        # Extended task space (12)-(16).
        ext = extended_task_space(state, robot.axes, self.null_space, self._previous_basis, self.condition_limit)
        if commit:
            self._previous_basis = np.ascontiguousarray(ext.basis)
        J_e, Ji = ext.jacobian, ext.inverse

        # Secondary objective (18) and its exact rate.
        objective = self.objective
        xed = np.empty(robot.n)
        xed_dot = np.empty(robot.n)
        xed[:m] = G @ e_c
        xed_dot[:m] = G @ e_c_dot
        if objective is not None and self.secondary_gain != 0.0 and r > 0:
            objective_value, h, h_dot = objective.evaluate(state)
            direction = self.secondary_direction
            if direction == "projected":
                D, D_dot = ext.basis, ext.basis_rate
            elif direction == "paper":
                D, D_dot = J_e[m:], ext.jacobian_rate[m:]
            else:
                D, D_dot = _inertia_direction(ext.basis, ext.basis_rate, M, state.C)
            k2 = self.secondary_gain
            xed[m:] = k2 * (D @ h)
            xed_dot[m:] = k2 * (D_dot @ h + D @ h_dot)
        else:
            xed[m:] = 0.0
            xed_dot[m:] = 0.0
            objective_value = objective.value(state) if objective is not None else float("nan")

        qd_dot = Ji @ xed
        qd_ddot = Ji @ xed_dot
        qd_ddot += ext.inverse_rate @ xed
        xi = J_e @ dq
        xi -= xed
        dq_err = dq - qd_dot  # = J_e^-1 xi_e

        # Torque of (23) mapped to the joints by (20), with u_xi = -K_xi xi_e of (31).
        M_dq_err = M @ dq_err
        tau = M @ qd_ddot
        tau += state.C @ qd_dot
        tau += state.g
        if self.adaptation is not None:  # the model term with the adapted parameters
            tau += self.adaptation.torque_and_rate(state.q, dq, qd_dot, qd_ddot, dq_err)
        tau -= J6.T @ nu_c
        if gains.inertia_shaped:
            k = gains.velocity[0]
            tau -= k * M_dq_err
            dissipation_xi = k * float(dq_err @ M_dq_err)
        else:
            K_xi_xi = gains.velocity * xi
            tau -= J_e.T @ K_xi_xi
            dissipation_xi = float(xi @ K_xi_xi)

        nu_c_task = nu_c if self._all_axes else nu_c[robot.axes]
        dissipation = (
            dissipation_xi
            + float(nu_c_task @ (self._K_c_task * nu_c_task))
            - float(nu_e @ u_e)  # nu_e^T K_e nu_e, since u_e = -K_e nu_e exactly
        )
        return ControlOutput.from_fields(
            torque=tau,
            estimator_input=u_e,
            estimate_velocity=V_bar,
            control_error=e_c,
            estimation_error=e_e,
            velocity_error=xi,
            desired_velocity=xed,
            desired_acceleration=xed_dot,
            desired_joint_velocity=qd_dot,
            desired_joint_acceleration=qd_ddot,
            joint_velocity_error=dq_err,
            dissipation=dissipation,
            kinetic_storage=0.5 * float(dq_err @ M_dq_err),
            control_storage=control_storage(gains, e_c, trace),
            objective_value=objective_value,
            extended=ext,
        )

    def _compute_compiled(self, state, measurement, g_bar, commit) -> ControlOutput | None:
        """``compute`` by the compiled step, or None where the numpy code must decide."""
        if self._plan is None:  # a setting changed since compute prepared (or a direct call)
            self._prepare()
        plan = self._plan
        if plan.step is None:  # _prepare declined the compiled step for these settings
            return None
        # The step is compiled for Pinocchio's column-major arrays (Robot.update keeps C so);
        # M and M^-1 are symmetric, so their transposes serve.
        M, M_inv, C = state.M, state.M_inv, state.C
        out = self._run_kernel(
            plan, M.T if M.flags.c_contiguous else M, M_inv.T if M_inv.flags.c_contiguous else M_inv,
            np.asfortranarray(C), state.g, state.body_jacobian_6d, state.body_jacobian_6d_rate,
            state.q, state.dq, measurement, g_bar, state,
        )
        if out is not None and commit:
            self._previous_basis = out._get("basis")
        return out

    def _run_kernel(self, plan: CompiledPlan, M, M_inv, C, g, J6, J6_dot, q, dq, measurement, g_bar, state):
        """One call of the compiled step; None when it declines.

        ``state`` is the robot update when the caller has one; an objective the kernel cannot
        evaluate is then evaluated on it (or on a new update at (q, dq)).
        """
        if self._kernel_image:
            features = measurement  # checked_measurement made it (k, 2) float
        else:
            features = self._no_features
            self._given_error[:] = self.estimator.estimation_error(measurement, g_bar)
        given = plan.given
        if self._python_objective:
            if state is None:
                state = self.robot.update(q, dq)
            if self._active:
                given[self._given_value_at], self._given_gradient[:], self._given_gradient_rate[:] = (
                    self.objective.evaluate(state)
                )
            else:
                given[self._given_value_at] = self.objective.value(state)
        lay = plan.output
        packed = np.empty(lay.size) if plan.blank is None else plan.blank.copy()
        code = plan.step(
            M, M_inv, C, g, J6, J6_dot, q, dq, self._previous_basis, self.svd_start, g_bar.homogeneous,
            features, given, plan.floats, plan.ints, packed,
        )
        if code != DONE:
            return None
        return ControlOutput.wrap(packed, self.robot.n, self.robot.m, lay)

    def estimation_storage(self, estimation_error_pose: pin.SE3) -> float:
        """1/2 w_pe |p_ee|^2 + w_re phi(R_ee) of (27) for a (true) g_ee."""
        return estimation_storage(self.gains, estimation_error_pose)

    def estimation_supply(self, estimation_error_pose: pin.SE3, object_velocity: np.ndarray) -> float:
        """e_e^T W_e Ad(R_ee) V_wo^b: the power the moving target feeds into (27) through (7)."""
        return estimation_supply(self.gains, estimation_error_pose, object_velocity)
