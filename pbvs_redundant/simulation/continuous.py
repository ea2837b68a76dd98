"""Closed-loop simulation: plant (19), camera, estimator (5) and the controller, by RK4.

The controller is evaluated at every RK4 stage (continuous-time mode); q advances with
``pinocchio.integrate`` and the estimate g_bar_co on SE(3) by Runge-Kutta-Munthe-Kaas
(stage increments in the Lie algebra, corrected by the inverse right Jacobian of exp).
"""

from __future__ import annotations

import math
import time
import warnings
from collections.abc import Callable, Sequence

import numpy as np
import pinocchio as pin

from ..camera import PinholeCamera
from ..control.estimator import ExactEstimator
from ..control.passivity import ControlOutput
from ..control.protocol import Controller
from ..control.visual_feedback import disturbance_supply, estimation_supply, storage
from ..exceptions import DivergenceError, ModelError, SingularityWarning, StateError
from ..obstacles import Wall
from ..robot import Robot
from ..se3 import error_vector
from ..target import Motion, StaticMotion, check_feature_points
from ..tasks import JointLimitObjective
from . import compiled as compiled_loop
from .adaptive import AdaptationRun
from .plants import MujocoPlant, PinocchioPlant, TorqueLimits
from .recorder import Recorder, progress_bar
from .result import Result
from .sampled import SampledCamera, run_sampled
from .stops import STOPPING, deferred_interrupts, finish, stop_status

__all__ = ["Simulation"]

#: Divergence: joint speeds past this [rad/s or m/s] are treated as a blow-up.
DEFAULT_VELOCITY_LIMIT = 1e3
#: Singularity: warn once when cond(J_b) first exceeds this (the controller stops at its
#: condition_limit, 1e6 by default).
DEFAULT_CONDITION_WARNING = 1e3
#: Divergence: V growing past this factor of (V(0) + supplied energy + the run's energy
#: floor, see ``Simulation.energy_floor``) is runaway energy.
DEFAULT_ENERGY_FACTOR = 1e4
#: How the controller meets the plant: at every RK4 stage, or sampled with a camera.
SIMULATION_MODES = ("continuous", "sampled")


class Simulation:
    """One closed-loop run of the dynamic visual feedback system (24) with (31).

    Args:
        robot: The arm; it is also the plant unless ``plant`` is given.
        controller: A ``Controller`` (the passivity-based law or the kinematic baseline); its
            estimator sees the measurements.
        camera: The camera model (features are recorded with it).
        points: Feature points in the object frame (k, 3) [m].
        q0: Initial configuration (nq,) or joint angles (nv,).
        object_pose: g_co at t = 0 (camera frame at q0).
        estimate_pose: g_bar_co at t = 0 (default: ``object_pose``).
        motion: Target motion in the world (default static).
        duration: Simulated time [s].
        dt: Integration step [s].
        dq0: Initial joint velocity (default zero).
        disturbance: tau_d(t) -> (n,) [N m], the joint torque disturbance of (19).
        obstacles: Walls whose signed distance to the arm is recorded.
        record_every: Record one sample every this many steps (the final state is always recorded).
        plant: A different model for the plant (e.g. with a payload error), same joints.
        velocity_limit, energy_factor: Divergence thresholds (see module constants).
        condition_warning: Warn once (``warnings.warn`` and ``metadata["warnings"]``) when
            cond(J_b) first exceeds this; the controller's ``condition_limit`` stops the run. The
            runaway-energy test applies only to a passive law in the continuous mode.
        mode: ``"continuous"`` (the law at every RK4 stage) or ``"sampled"`` (the law every
            ``control_period`` with zero-order hold, a camera at ``camera_rate``; see
            ``simulation/sampled.py``).
        control_period: Sampled mode: the control period [s], a whole multiple of dt
            (default dt).
        camera_rate: Sampled mode: images per second [Hz] (default one per control period).
        camera_latency: Sampled mode: delay from capture to delivery [s].
        pixel_noise: Sampled mode: std of the noise on each image coordinate [m].
        seed: Sampled mode: seed of the noise.
        feature_loss_timeout: Sampled mode: stop with FeatureLossError once fewer than 4
            features have been visible for longer than this [s].
        latency_compensation: Sampled mode: anchor each image at its capture time.
        mujoco_arm: Sampled mode: the arm compiled by MuJoCo (``physics.build_mujoco_arm``,
            its timestep dt) as the plant, instead of RK4 on ``plant``'s dynamics (which
            still gives the energy floor of the divergence test).
        torque_limits: Sampled mode: |tau_i| <= limit_i [N m] (n,) applied to the commanded
            torque (saturation), or None.
        view: Sampled mode: a ``RenderedView`` (simulation/rendered.py): features are the
            marker corners detected in rendered images instead of the pinhole projection.
    """

    def __init__(
        self,
        robot: Robot,
        controller: Controller,
        camera: PinholeCamera,
        points,
        q0,
        object_pose: pin.SE3,
        estimate_pose: pin.SE3 | None = None,
        motion: Motion | None = None,
        duration: float = 1.0,
        dt: float = 1e-3,
        dq0=None,
        disturbance: Callable[[float], np.ndarray] | None = None,
        obstacles: Sequence[Wall] = (),
        record_every: int = 1,
        plant: Robot | None = None,
        velocity_limit: float = DEFAULT_VELOCITY_LIMIT,
        energy_factor: float = DEFAULT_ENERGY_FACTOR,
        condition_warning: float = DEFAULT_CONDITION_WARNING,
        mode: str = "continuous",
        control_period: float | None = None,
        camera_rate: float | None = None,
        camera_latency: float = 0.0,
        pixel_noise: float = 0.0,
        seed: int = 0,
        feature_loss_timeout: float = 0.1,
        latency_compensation: bool = False,
        mujoco_arm=None,
        torque_limits=None,
        view=None,
    ):
        self.robot = robot
        self.plant = plant or robot
        if self.plant.nv != robot.nv or self.plant.nq != robot.nq:
            raise ModelError("the plant model must have the same joints as the controller's model")
        self.controller = controller
        self.camera = camera
        self.points = check_feature_points(points)
        self.q0 = robot.check_configuration(q0, "q0")
        self.plant.check_inertia_matrix(self.q0, "q0")  # a singular M(q0) is a model error, not a divergence
        self.dq0 = np.zeros(robot.nv) if dq0 is None else robot.check_velocity(dq0, "dq0")
        self.object_pose = pin.SE3(object_pose)
        self.estimate_pose = pin.SE3(estimate_pose if estimate_pose is not None else object_pose)
        self.motion = motion or StaticMotion()
        duration, dt = float(duration), float(dt)
        if not (np.isfinite(dt) and dt > 0):
            raise StateError(f"dt must be a positive number of seconds, got {dt}")
        if not (np.isfinite(duration) and duration > 0):
            raise StateError(f"duration must be a positive number of seconds, got {duration}")
        if dt > duration:
            raise StateError(f"dt = {dt} s is larger than the duration {duration} s")
        self.duration, self.dt = duration, dt
        self.steps = int(round(duration / dt))
        self.disturbance = disturbance
        self.obstacles = list(obstacles)
        self.record_every = int(record_every)
        if self.record_every < 1:
            raise StateError(f"record_every must be a positive integer, got {record_every}")
        self.mujoco_arm = mujoco_arm
        self.view = view
        if (mujoco_arm is not None or view is not None or torque_limits is not None) and mode != "sampled":
            what = "mujoco_arm" if mujoco_arm is not None else "view" if view is not None else "torque_limits"
            raise StateError(f"{what} needs mode='sampled' (the law every control_period, its torque held)")
        if mujoco_arm is not None:
            step = float(mujoco_arm.model.opt.timestep)
            if abs(step - self.dt) > 1e-12 * self.dt:
                raise StateError(
                    f"mujoco_arm steps {step:g} s, the simulation dt = {self.dt:g} s: build it with "
                    "build_mujoco_arm(..., timestep=dt)"
                )
        self.torque_limits = TorqueLimits(torque_limits, robot.nv)
        self.velocity_limit = float(velocity_limit)
        self.energy_factor = float(energy_factor)
        self.condition_warning = float(condition_warning)
        self._setup_mode(
            mode,
            control_period,
            camera_rate,
            camera_latency,
            pixel_noise,
            seed,
            feature_loss_timeout,
            latency_compensation,
        )
        camera.check_view(self.object_pose, self.points, "target at t = 0")
        camera.check_view(self.estimate_pose, self.points, "initial estimate")
        d_inv = controller.reference_pose.inverse()
        robot.check_task_plane(error_vector(d_inv * self.object_pose), "the initial target pose (relative to g_d)")
        robot.check_task_plane(error_vector(d_inv * self.estimate_pose), "the initial estimate (relative to g_d)")
        self.world_object_pose = robot.camera_pose(self.q0) * self.object_pose
        self.joint_limits = JointLimitObjective(robot) if _has_limits(robot) else None
        self._zero_torque = np.zeros(robot.nv)
        self._target_key, self._target_memo = None, {}
        self._g_wo = self._g_co = self.last_camera_pose = None
        self._fast_plant = None  # set at the start of each run (the controller's use_kernel may change)
        #: Integrate with the compiled loop where it applies (simulation/compiled.py); False: the Python loop.
        self.compiled_loop = True
        self.run_energy_floor = 0.0  # energy_floor(), set at the start of each run

    def _compiled_plant(self):
        """The compiled M^-1 (tau - C dq - N) when the plant is the controller's model, or None."""
        if self.plant is not self.robot or not getattr(self.controller, "use_kernel", False):
            return None
        from ..control.adapter import compiled_step

        compiled = compiled_step()
        return None if compiled is None else compiled.forward_dynamics

    def _setup_mode(self, mode, period, rate, latency, noise, seed, timeout, compensation):
        if mode not in SIMULATION_MODES:
            raise StateError(f"mode {mode!r} is not one of {list(SIMULATION_MODES)}")
        self.mode = mode
        # The runaway-energy test needs V(t) <= V(0) + supplied energy, which only the
        # passive law in continuous time guarantees.
        self.checks_energy = mode == "continuous" and self.controller.passive
        self.sampled_camera = None
        if mode == "continuous":
            return
        period = self.dt if period is None else float(period)
        substeps = int(round(period / self.dt))
        if substeps < 1 or abs(substeps * self.dt - period) > 1e-9 * period:
            raise StateError(f"control_period = {period:g} s must be a whole multiple of dt = {self.dt:g} s")
        if period > self.duration:
            raise StateError(f"control_period = {period} s is longer than the duration")
        for name, value in (("camera_latency", latency), ("pixel_noise", noise)):
            if not (np.isfinite(value) and value >= 0):
                raise StateError(f"{name} must be a finite number >= 0, got {value}")
        if not (np.isfinite(timeout) and timeout >= 0):
            raise StateError(f"feature_loss_timeout must be a number >= 0 [s], got {timeout}")
        self.control_period, self.substeps = period, substeps
        self.control_steps = int(round(self.duration / period))
        self.feature_loss_timeout = float(timeout)
        self.sampled_camera = SampledCamera(
            self.camera,
            self.points,
            1.0 / period if rate is None else rate,
            latency,
            noise,
            seed,
            exact=isinstance(self.controller.estimator, ExactEstimator),
            latency_compensation=compensation,
            view=self.view,
        )

    def sampled_plant(self):
        """A fresh plant for one sampled run: MuJoCo's arm, or RK4 on ``plant``'s dynamics."""
        if self.mujoco_arm is not None:
            return MujocoPlant(self.mujoco_arm, self.disturbance)
        return PinocchioPlant(self.plant, self.disturbance)

    @property
    def static_target(self) -> bool:
        """Whether the target never moves (then it supplies no power to (27))."""
        return isinstance(self.motion, StaticMotion)

    def target_at(self, t: float):
        """(g_wo(t), V_wo(t)) of the target (V_wo None when static), memoized per t.

        RK4 evaluates at t, t + h/2 twice and t + h, and the next step starts at t + h, so
        a few entries halve the calls to the motion, which can cost as much as a controller
        step (motions are functions of t only).
        """
        key = (self.motion, self.world_object_pose)
        if self._target_key is None or self._target_key[0] is not key[0] or self._target_key[1] is not key[1]:
            self._target_key, self._target_memo = key, {}
        memo = self._target_memo
        hit = memo.get(t)
        if hit is None:
            if self.static_target:
                g_wo, V_wo = self.motion.pose(t, self.world_object_pose), None
            else:
                g_wo, V_wo = self.motion.pose_and_velocity(t, self.world_object_pose)
            if len(memo) >= 4:
                del memo[next(iter(memo))]
            hit = memo[t] = (g_wo, V_wo)
        return hit

    # ------------------------------------------------------------------ one evaluation
    def evaluate(self, t: float, q, dq, g_bar: pin.SE3, commit: bool):
        """One evaluation of the closed loop at (t, q, dq, g_bar): the plant's acceleration, the
        controller's output, V of (27) (at committed evaluations), the supply, g_co, g_ee, tau_d."""
        g_wo, V_wo = self.target_at(t)
        self._g_wo = g_wo
        # The controller's step runs the robot's Pinocchio pass, then asks _measure for the
        # features the camera sees from there.
        out = self.controller.step(q, dq, self._measure, g_bar, commit=commit)
        g_co = self._g_co
        static = self.static_target
        tau = out.torque
        if self.disturbance is None:
            tau_d = self._zero_torque
            supply = 0.0
        else:
            tau_d = np.asarray(self.disturbance(t), float)
            tau = tau + tau_d
            supply = disturbance_supply(out, tau_d)
        ddq = self._forward_dynamics(q, dq, tau)
        # The storage and the true g_ee are only read at committed (recorded) evaluations;
        # intermediate RK4 stages need g_ee only for the supply of a moving target.
        if commit or not static:
            g_ee = g_bar.actInv(g_co)
        else:
            g_ee = None
        if commit:
            V = storage(self.controller.gains, out, g_ee)
        else:
            V = float("nan")
        if not static:
            supply += estimation_supply(self.controller.gains, g_ee, V_wo)
        return ddq, out, V, supply, g_co, g_ee, tau_d

    def _measure(self, camera_pose: pin.SE3):
        """What the estimator measures of the target from the camera pose g_wc (kept for the record)."""
        self.last_camera_pose = camera_pose
        g_co = self._g_co = camera_pose.actInv(self._g_wo)  # g_wc^-1 g_wo
        return self.controller.estimator.measure(g_co)

    def _forward_dynamics(self, q, dq, tau) -> np.ndarray:
        """Joint acceleration of the plant (19) under tau.

        When the plant is the controller's own model and the controller's step has just run
        its Pinocchio pass at this very (q, dq), M^-1 (tau - C dq - N) from that pass is the
        plant's acceleration (ABA computes the same, to rounding); otherwise ABA runs.
        """
        fast = self._fast_plant
        if fast is not None and self.robot.views_are_for(q, dq):
            ddq = np.empty(self.robot.nv)
            M_inv, C, g = self.robot.dynamics_views[1:]
            fast(M_inv, C, g, dq, tau, ddq)
            return ddq
        return self.plant.forward_dynamics(q, dq, tau)

    # ------------------------------------------------------------------ the run
    def run(self, progress: bool | Callable[[int, int], None] = False) -> Result:
        """Integrate the closed loop; raises SimulationError subclasses with ``.result`` set.

        Args:
            progress: True for a progress bar on stderr (shown for runs longer than a
                second), or a callback ``progress(step, steps)``.
        """
        self.run_energy_floor = self.energy_floor()
        if self.mode == "sampled":
            return run_sampled(self, progress)
        self.controller.reset()
        self._fast_plant = self._compiled_plant()
        rec = Recorder(self, self.steps // self.record_every + 2)
        bar = progress_bar(progress, self.steps)
        if self.compiled_loop and compiled_loop.applicable(self):
            return compiled_loop.run_compiled(self, rec, bar)
        h = self.dt
        model = self.robot.model
        adapt = AdaptationRun.of(self)  # theta_hat of an adaptive law, integrated with the state
        q, dq, g = self.q0.copy(), self.dq0.copy(), pin.SE3(self.estimate_pose)
        dissipated = supplied = supplied_abs = 0.0
        start = time.perf_counter()
        V0 = None
        status, message, error = "complete", "", None
        step = 0
        interrupts = deferred_interrupts().start()
        try:
            for step in range(self.steps + 1):
                interrupts.check()
                t = step * h
                if adapt is not None:
                    theta = adapt.theta
                    adapt.use(theta)
                a1, o1, V, s1, g_co, g_ee, tau_d = self.evaluate(t, q, dq, g, commit=True)
                if adapt is not None:
                    V = adapt.storage(V, o1, q)
                    r1 = adapt.rate()
                if V0 is None:
                    V0 = V
                if o1.condition_number > self.condition_warning and not rec.warnings:
                    self.warn_singularity(rec, t, o1.condition_number)
                rec.track(t, q, dq, o1, V, V - V0 + dissipated - supplied, g_co, g, self.last_camera_pose)
                stop = self.stop_reason(t, dq, V, V0, supplied_abs, o1)
                if step % self.record_every == 0 or step == self.steps or stop is not None:
                    rec.record(t, q, dq, o1, V, s1, dissipated, supplied, g_co, g, self.last_camera_pose)
                    if adapt is not None:
                        adapt.record()
                if stop is not None:
                    raise stop
                if step == self.steps:
                    break
                # RK4 on (q, dq) and RKMK4 on g_bar, with the controller at every stage.
                K1 = o1.estimate_velocity
                E2 = pin.exp6(0.5 * h * K1)
                dq2 = dq + 0.5 * h * a1
                if adapt is not None:
                    adapt.use(theta + 0.5 * h * r1)
                a2, o2, _, s2, *_ = self.evaluate(
                    t + 0.5 * h,
                    pin.integrate(model, q, 0.5 * h * dq),
                    dq2,
                    g * E2,
                    commit=False,
                )
                K2 = pin.Jlog6(E2) @ o2.estimate_velocity
                E3 = pin.exp6(0.5 * h * K2)
                dq3 = dq + 0.5 * h * a2
                if adapt is not None:
                    r2 = adapt.rate()
                    adapt.use(theta + 0.5 * h * r2)
                a3, o3, _, s3, *_ = self.evaluate(
                    t + 0.5 * h,
                    pin.integrate(model, q, 0.5 * h * dq2),
                    dq3,
                    g * E3,
                    commit=False,
                )
                K3 = pin.Jlog6(E3) @ o3.estimate_velocity
                E4 = pin.exp6(h * K3)
                dq4 = dq + h * a3
                if adapt is not None:
                    r3 = adapt.rate()
                    adapt.use(theta + h * r3)
                a4, o4, _, s4, *_ = self.evaluate(
                    # (step + 1) h, not t + h: the next step's first evaluation has the same
                    # time bit for bit, so the memoized target pose is reused.
                    (step + 1) * h,
                    pin.integrate(model, q, h * dq3),
                    dq4,
                    g * E4,
                    commit=False,
                )
                K4 = pin.Jlog6(E4) @ o4.estimate_velocity
                if adapt is not None:
                    r4 = adapt.rate()
                    adapt.advance(theta + (h / 6.0) * (r1 + 2.0 * r2 + 2.0 * r3 + r4), t + h)
                q = pin.integrate(model, q, (h / 6.0) * (dq + 2.0 * dq2 + 2.0 * dq3 + dq4))
                dq = dq + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
                g = g * pin.exp6((h / 6.0) * (K1 + 2.0 * K2 + 2.0 * K3 + K4))
                dissipated += (h / 6.0) * (
                    o1.dissipation + 2.0 * o2.dissipation + 2.0 * o3.dissipation + o4.dissipation
                )
                supplied += (h / 6.0) * (s1 + 2.0 * s2 + 2.0 * s3 + s4)
                supplied_abs += (h / 6.0) * (abs(s1) + 2.0 * abs(s2) + 2.0 * abs(s3) + abs(s4))
                # A sum is finite exactly when every entry is (short of overflow near 1e308).
                if not math.isfinite(float(q.sum()) + float(dq.sum()) + float(g.homogeneous.sum())):
                    raise DivergenceError(self.divergence_message(t + h, "the state became non-finite"))
                if bar is not None:
                    bar(step + 1)
        except STOPPING as exc:
            status, message, error = stop_status(exc, step * h, self.divergence_message)
        finally:
            interrupts.stop()
            if bar is not None:
                bar(None)
        wall = time.perf_counter() - start
        result = rec.result(status, message, wall)
        if adapt is not None:
            adapt.finish(result)
        return finish(result, status, message, error)

    def warn_singularity(self, rec, t: float, condition_number: float, stacklevel: int = 3) -> None:
        """Warn once per run (SingularityWarning, kept in the result's warnings); ``stacklevel``
        points the warning at the caller of ``run``."""
        note = (
            f"near a singularity at t = {t:.4f} s: cond(J_b) = {condition_number:.3g} "
            f"(warning above {self.condition_warning:g}, stop above {self.controller.condition_limit:g})"
        )
        rec.warnings.append(note)
        warnings.warn(note, SingularityWarning, stacklevel=stacklevel)

    def energy_floor(self) -> float:
        """The absolute part of the runaway-energy bound [J]: the kinetic energy of the plant at
        q0 at the joint speed velocity_limit / sqrt(energy_factor).

        V may rise by what the supply delivered, and a little more where the plant differs from
        the model (unmodelled work) or the integration errs, so the test is
        V > energy_factor (V(0) + int |supply|) + floor. A floor in the problem's own units
        keeps it meaningful at any scale, V(0) ~ 0 included (the arm starting at g_d): it is
        what the arm holds moving energy_factor^-1/2 as fast as the velocity limit allows,
        1/2 lambda_max(M(q0)) (velocity_limit^2 / energy_factor); the speed test catches
        what lies beyond.
        """
        M = self.plant.inertia_matrix(self.q0)
        # Without a speed test (an infinite limit) the floor still needs a speed: the default's.
        speed = self.velocity_limit if math.isfinite(self.velocity_limit) else DEFAULT_VELOCITY_LIMIT
        return 0.5 * float(np.linalg.eigvalsh(M)[-1]) * speed**2 / self.energy_factor

    def stop_reason(self, t, dq, V, V0, supplied_abs, out: ControlOutput) -> DivergenceError | None:
        """The DivergenceError the state at time t calls for, or None (the checks of every loop)."""
        if not math.isfinite(V) or not math.isfinite(float(out.torque.sum())):
            return DivergenceError(self.divergence_message(t, "the torque or the storage V became non-finite"))
        speed = float(np.max(np.abs(dq)))
        if speed > self.velocity_limit:
            if t == 0.0:  # nothing was integrated yet: the start itself is too fast, not the step
                return DivergenceError(
                    f"simulation stopped at t = 0 s: the initial joint speed dq0 = {speed:.3g} is above the "
                    f"divergence limit {self.velocity_limit:g} [rad/s or m/s]; start slower (robot.dq0)"
                )
            return DivergenceError(
                self.divergence_message(t, f"a joint speed reached {speed:.3g} (limit {self.velocity_limit:g})")
            )
        floor = self.run_energy_floor
        bound = self.energy_factor * (V0 + supplied_abs) + floor
        if self.checks_energy and V > bound:
            return DivergenceError(
                self.divergence_message(
                    t,
                    f"the storage V = {V:.3g} J ran away from V(0) = {V0:.3g} J (bound "
                    f"{self.energy_factor:g} (V(0) + supplied {supplied_abs:.3g} J) + floor {floor:.3g} J)",
                )
            )
        return None

    def check(self, t, dq, V, V0, supplied_abs, out: ControlOutput) -> None:
        """Raise the DivergenceError of ``stop_reason``, if any."""
        stop = self.stop_reason(t, dq, V, V0, supplied_abs, out)
        if stop is not None:
            raise stop

    def divergence_message(self, t: float, what: str) -> str:
        """The message of a divergence at time t, with the advice (a smaller dt, lower gains)."""
        return (
            f"simulation diverged at t = {t:.4f} s: {what}; reduce simulation.dt (now {self.dt:g} s) "
            "or lower the gains (K_xi, K_c, K_e): stiff modes K_xi / eig(M_e) need a small step"
        )


def _has_limits(robot: Robot) -> bool:
    try:
        JointLimitObjective(robot)
    except ModelError:
        return False
    return True
