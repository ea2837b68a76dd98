"""The camera of the sampled-data mode: images at a rate, with latency, noise and lost features.

``SampledCamera`` is the vision front end between the plant and the estimator (5):

- **Images**: captured every 1/rate s (on the plant's integration grid), each delivered
  ``latency`` s after its capture; the controller uses the newest image delivered by its
  control instant (older undelivered ones are skipped, as a real driver drops frames).
- **Features**: the k points projected by the pinhole model, plus Gaussian noise of
  standard deviation ``pixel_noise`` on each image coordinate [m], drawn from
  ``numpy.random.default_rng(seed)``. A point behind the camera or (with an image size)
  outside the image is dropped from that image, and every change of a point's visibility
  is recorded as an event. An image with fewer than 4 points is unusable.
- **Pose fit**: from a usable image, the object pose g_co that fits the visible features
  is found by Gauss-Newton on their reprojection error (the image estimator of [4],
  iterated; started from the current prediction), so lost points and noise enter the
  estimate the way they enter a real PnP step.
- **Prediction between images**: the fitted target is held still in the world,
  A = g_wc g_co, and carried along by the camera's own motion, known from the joint
  encoders: the predicted g_co(t) = g_wc(t)^-1 A. The estimator sees the measurement of
  this prediction (its features, or the pose for the exact estimator) at every control
  period, so between images it runs its model (5) with u_e recomputed from the
  predicted e_e: the correction decays the last image's error at the rate K_e W_e, where
  holding u_e for a whole frame would overshoot once K_e W_e / rate > 2.
- **Latency** is not compensated by default: an image is taken as current when it
  arrives (A uses g_wc at that time), so the camera's motion during the latency becomes
  estimation error. With ``latency_compensation`` the image is anchored with the camera
  pose at its capture time (timestamped images and the encoder history).
- Before the first image arrives the prediction is the initial estimate.
- **Loss**: the time without a usable image (``lost_for``) runs from the capture of the
  first image after the last usable one (from t = 0 before any) until a usable image
  arrives. An image with too few points, a pose fit that fails and an image still in
  flight count alike, so a latency longer than the run or noise that defeats every fit
  reach ``feature_loss_timeout`` as a target that left the image does.
"""

from __future__ import annotations

import math
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..camera import PinholeCamera
from ..control.adapter import compiled_step
from ..control.estimator import ImageEstimator
from ..control.visual_feedback import disturbance_supply, estimation_supply, storage
from ..exceptions import StateError
from .adaptive import AdaptationRun

__all__ = ["MIN_FEATURES", "Image", "SampledCamera"]

#: Points an image needs for a pose: four (coplanar or not) fix the six pose coordinates.
MIN_FEATURES = 4
#: Gauss-Newton iterations of the pose fit (it converges in 3-5 from the prediction).
FIT_ITERATIONS = 10


@dataclass(frozen=True)
class Image:
    """One camera image.

    Attributes:
        capture_time, delivery_time: When it was taken and when it reaches the controller [s].
        features: Measured features (k, 2) [m], NaN for dropped points.
        visible: Mask (k,) of the points in front of the camera and inside the image.
        object_pose: The true g_co at capture (used by the exact estimator only).
        camera_pose: The camera's world pose g_wc at capture.
    """

    capture_time: float
    delivery_time: float
    features: np.ndarray
    visible: np.ndarray
    object_pose: pin.SE3
    camera_pose: pin.SE3

    @property
    def usable(self) -> bool:
        return int(self.visible.sum()) >= MIN_FEATURES


class SampledCamera:
    """Images at ``rate`` with ``latency`` and noise, and the prediction between them.

    Args:
        camera: The pinhole model (its ``image_size`` decides what is outside the image).
        points: Feature points in the object frame (k, 3) [m].
        rate: Images per second [Hz].
        latency: Delay from capture to delivery [s].
        pixel_noise: Standard deviation of the noise on each image coordinate [m].
        seed: Seed of the noise.
        exact: True for the exact estimator (the image carries the true pose; no noise).
        latency_compensation: Anchor each image with the camera pose at its capture.
        view: A ``RenderedView``: each image is rendered and its features are the detected
            marker corners (all or none), the pinhole projection kept for comparison.
        use_kernel: Fit poses with the compiled twin when it is available.
    """

    def __init__(
        self,
        camera: PinholeCamera,
        points: np.ndarray,
        rate: float,
        latency: float = 0.0,
        pixel_noise: float = 0.0,
        seed: int = 0,
        exact: bool = False,
        latency_compensation: bool = False,
        view=None,
        use_kernel: bool = False,
    ):
        self.camera = camera
        self.points = np.asarray(points, dtype=float)
        self.k = len(self.points)
        try:
            self.rate = float(rate)
        except (TypeError, ValueError):
            self.rate = math.nan
        if not (math.isfinite(self.rate) and self.rate > 0):
            raise StateError(f"camera_rate must be a positive number [Hz], got {rate!r}")
        self.period = 1.0 / self.rate
        self.latency = float(latency)
        self.pixel_noise = float(pixel_noise)
        self.seed = int(seed)
        self.exact = bool(exact)
        self.latency_compensation = bool(latency_compensation)
        self.view = view
        #: Fit poses with the compiled twin (when numba is there), as the controller's step does.
        self.use_kernel = bool(use_kernel)
        self._homogeneous = np.hstack([self.points, np.ones((self.k, 1))])
        self._fitters: dict[bytes, ImageEstimator] = {}
        self.reset()

    def reset(self, initial_anchor: pin.SE3 | None = None) -> None:
        """Start a new run; ``initial_anchor`` is the world pose the estimate starts at."""
        self.rng = np.random.default_rng(self.seed)
        self.next_capture = 0.0
        self.captures = 0
        self.queue: deque[Image] = deque()
        self.anchor = initial_anchor
        self.current: Image | None = None  # the image the prediction comes from
        self.images = 0
        self.unusable = 0
        self.usable = 0
        #: Capture time of the first image after the last usable one (0: none usable yet).
        self.lost_since = 0.0
        #: The longest ``lost_for`` seen at a control instant [s].
        self.longest_gap = 0.0
        #: Why the images since the last usable one gave none: "features", "fit" or None
        #: (none has arrived).
        self.problem: str | None = None
        self.events: list[dict] = []
        self._visible = np.ones(self.k, dtype=bool)
        if self.view is not None:
            self.view.reset()

    # ------------------------------------------------------------------ capture
    def due(self, t: float, step: float) -> bool:
        """Whether an image is to be taken at plant time t (grid spacing ``step``)."""
        return t >= self.next_capture - 0.5 * step

    def capture(self, t: float, object_pose: pin.SE3, camera_pose: pin.SE3, q=None) -> None:
        """Take the image due at t from the true g_co and g_wc (and the joints q, which the
        rendered view draws); schedule the next one."""
        H = object_pose.homogeneous
        pc = self._homogeneous @ H[:3].T
        depth = self.camera.depths(pc)
        front = depth > 0.0
        features = np.full((self.k, 2), np.nan)
        features[front] = self.camera.project(pc[front])
        inside = front.copy()
        if self.camera.image_size is not None:
            half = 0.5 * self.camera.image_size
            inside[front] = np.all(np.abs(features[front]) <= half, axis=1)
        lost_reason = None
        if self.view is not None:
            ideal = np.where(inside[:, None], features, np.nan)
            features = self.view.look(t, q, camera_pose, camera_pose * object_pose, ideal)
            inside = np.all(np.isfinite(features), axis=1)
            lost_reason = "marker not detected"
        if self.pixel_noise > 0.0 and not self.exact:
            noise = self.rng.standard_normal((self.k, 2)) * self.pixel_noise
            features = features + noise
        features[~inside] = np.nan
        self._record_visibility(t, inside, front, lost_reason)
        self.queue.append(
            Image(t, t + self.latency, features, inside, pin.SE3(object_pose), pin.SE3(camera_pose))
        )
        self.captures += 1
        self.next_capture = self.captures * self.period

    def _record_visibility(self, t: float, visible: np.ndarray, front: np.ndarray, lost_reason=None) -> None:
        for i in np.nonzero(visible != self._visible)[0]:
            if visible[i]:
                event = {"t": round(t, 9), "point": int(i), "event": "regained"}
            else:
                reason = "behind the camera" if not front[i] else lost_reason or "outside the image"
                event = {"t": round(t, 9), "point": int(i), "event": "lost", "reason": reason}
            self.events.append(event)
        self._visible = visible.copy()

    # ------------------------------------------------------------------ use
    def update(self, t: float, camera_pose: pin.SE3, estimate: pin.SE3) -> bool:
        """At a control instant: take in the newest delivered image, if any.

        Returns True if a usable image replaced the prediction's anchor.
        """
        image = None
        while self.queue and self.queue[0].delivery_time <= t + 1e-12:
            image = self.queue.popleft()
        if image is None:
            return False
        self.images += 1
        if not image.usable:
            self.unusable += 1
            if self.problem != "features":
                self.events.append(
                    {
                        "t": round(image.capture_time, 9),
                        "event": "too few features",
                        "visible": int(image.visible.sum()),
                    }
                )
            self.problem = "features"
            return False
        anchor_camera = image.camera_pose if self.latency_compensation else camera_pose
        if self.exact:
            fitted = image.object_pose
        else:
            guess = self.predicted_pose(anchor_camera, estimate)
            try:
                fitted = self._fit(image, guess)
            except np.linalg.LinAlgError:
                self.unusable += 1
                self.events.append({"t": round(image.capture_time, 9), "event": "pose fit failed"})
                self.problem = "fit"
                return False
        if self.problem == "features":
            self.events.append({"t": round(image.capture_time, 9), "event": "features back"})
        self.problem = None
        self.usable += 1
        # The images still in flight were taken after this one: the next loss starts at the first.
        self.lost_since = self.queue[0].capture_time if self.queue else self.next_capture
        self.anchor = anchor_camera * fitted
        self.current = image
        return True

    def _fit(self, image: Image, guess: pin.SE3) -> pin.SE3:
        """The g_co that fits the image's visible features, by Gauss-Newton from ``guess``
        (the compiled twin ``compiled.estimator.fit_pose`` when the loop uses compiled code)."""
        mask = image.visible
        key = mask.tobytes()
        fitter = self._fitters.get(key)
        if fitter is None:
            fitter = ImageEstimator(self.camera, self.points[mask], iterations=FIT_ITERATIONS)
            self._fitters[key] = fitter
        compiled = compiled_step() if self.use_kernel else None
        if compiled is not None:
            points = fitter.feature_points
            H = compiled.fit_pose(
                np.ascontiguousarray(image.features[mask]), points.homogeneous, points.minus_skew,
                self.camera.focal_length, self.camera.sign, guess.homogeneous, fitter.iterations, fitter.tolerance,
            )
            if H.size == 0:
                raise np.linalg.LinAlgError("matrix is not positive definite")
            fitted = pin.SE3(H)
        else:
            fitted = guess * fitter.error_pose(image.features[mask], guess)
        if not np.all(np.isfinite(fitted.homogeneous)):
            raise np.linalg.LinAlgError("the pose fit did not converge")
        if np.any(self.camera.depths(self._homogeneous[mask] @ fitted.homogeneous[:3].T) <= 0.0):
            raise np.linalg.LinAlgError("the fitted pose puts a seen point behind the camera")
        return fitted

    def predicted_pose(self, camera_pose: pin.SE3, estimate: pin.SE3) -> pin.SE3:
        """g_co predicted for the camera at ``camera_pose``: g_wc^-1 A (A: the anchor)."""
        if self.anchor is None:
            return pin.SE3(estimate)
        return camera_pose.actInv(self.anchor)

    def lost_for(self, t: float) -> float:
        """How long no usable image has come at time t [s]: since the capture of the first
        image after the last usable one (0 while that image is not yet taken)."""
        return max(0.0, t - self.lost_since)

    def watch(self, t: float) -> float:
        """``lost_for(t)`` at a control instant, kept in ``longest_gap``."""
        lost = self.lost_for(t)
        self.longest_gap = max(self.longest_gap, lost)
        return lost

    def loss_reason(self) -> str:
        """What the images since the last usable one lacked, for the feature-loss message."""
        if self.problem == "features" and self.view is not None:
            return (
                "the marker was not detected in the rendered images (hidden by an occluder, out "
                "of the image, too small or too dark)"
            )
        if self.problem == "features":
            return (
                f"the camera has seen fewer than {MIN_FEATURES} of the {self.k} feature points "
                "(the target left the image or went behind the camera)"
            )
        if self.problem == "fit":
            return (
                f"every pose fit failed (camera.pixel_noise = {self.pixel_noise:g} m on "
                "each image coordinate)"
            )
        return (
            f"no image has arrived (camera.latency = {self.latency:g} s, camera.rate = "
            f"{self.rate:g} Hz)"
        )

    def finish(self, result) -> None:
        """Put what the rendered view recorded per image into ``result`` (nothing without one)."""
        if self.view is not None:
            self.view.finish(result)

    def image_age(self, t: float) -> float:
        """Time since the capture of the image the prediction comes from [s] (NaN: none)."""
        return float("nan") if self.current is None else t - self.current.capture_time


# ---------------------------------------------------------------------------- the loop
def run_sampled(sim, progress=False):
    """The sampled-data run of ``Simulation`` (``mode="sampled"``); see ``Simulation.run``.

    At each control instant t_k = k T (T = ``control_period``): the joints are read, the
    newest delivered image updates the prediction, the controller is evaluated once on
    the predicted measurement, and its torque is held (zero-order hold) while the plant
    (19) is integrated by ``T / dt`` RK4 steps (the disturbance at every stage). The
    estimator (5) is software running at the control rate: g_bar <- g_bar exp(T V_bar),
    exact for the V_bar held over the period. The storage and the balance terms are
    recorded at the control instants (the balance is no identity here).
    """
    from ..exceptions import DivergenceError, FeatureLossError
    from .recorder import Recorder, progress_bar
    from .stops import STOPPING, deferred_interrupts, finish, stop_status

    robot, controller = sim.robot, sim.controller
    cam: SampledCamera = sim.sampled_camera
    T, n_sub, h = sim.control_period, sim.substeps, sim.dt
    steps = sim.control_steps
    controller.reset()
    rec = Recorder(sim, steps // sim.record_every + 2)
    k_pts = len(sim.points)
    extra = {
        "visible_features": np.zeros(rec.a["t"].shape[0]),
        "image_age": np.zeros(rec.a["t"].shape[0]),
        "features_measured": np.zeros((rec.a["t"].shape[0], k_pts, 2)),
        "tau_applied": np.zeros((rec.a["t"].shape[0], robot.nv)),
        "contact_force": np.zeros(rec.a["t"].shape[0]),
    }
    q, dq, g = sim.q0.copy(), sim.dq0.copy(), pin.SE3(sim.estimate_pose)
    cam.reset(robot.camera_pose(sim.q0) * sim.estimate_pose)
    cam.use_kernel = bool(getattr(controller, "use_kernel", False))  # as the controller's step, this run
    static = sim.static_target
    disturbance = sim.disturbance
    plant = sim.sampled_plant()
    plant.reset(q, dq)
    adapt = AdaptationRun.of(sim)  # theta_hat of an adaptive law: updated once per period
    limits = sim.torque_limits
    saturated_steps = 0
    max_contact = 0.0
    dissipated = supplied = supplied_abs = 0.0
    walls = bool(sim.obstacles)
    bar = progress_bar(progress, steps)
    start = time.perf_counter()
    V0 = None
    status, message, error = "complete", "", None
    k = 0

    interrupts = deferred_interrupts().start()
    try:
        for k in range(steps + 1):
            interrupts.check()
            t = k * T
            state = robot.update(q, dq)
            g_wc = state.camera_pose
            g_wo, V_wo = sim.target_at(t)  # V_wo None for a static target
            g_co = g_wc.actInv(g_wo)
            if cam.due(t, h):
                cam.capture(t, g_co, g_wc, q)
            cam.update(t, g_wc, g)
            lost = cam.watch(t)
            if lost > sim.feature_loss_timeout:
                raise FeatureLossError(
                    f"t = {t:.4f} s: no usable image for {lost:.3f} s, longer than "
                    f"simulation.feature_loss_timeout = {sim.feature_loss_timeout:g} s: "
                    + cam.loss_reason()
                )
            measurement = controller.estimator.measure(cam.predicted_pose(g_wc, g))
            out = controller.compute(state, measurement, g, commit=True)
            g_ee = g.actInv(g_co)
            V = storage(controller.gains, out, g_ee)
            if adapt is not None:
                V = adapt.storage(V, out, q)
                theta_rate = adapt.rate()
            if V0 is None:
                V0 = V
            supply = 0.0
            if disturbance is not None:
                supply += disturbance_supply(out, np.asarray(disturbance(t), float))
            if not static:
                supply += estimation_supply(controller.gains, g_ee, V_wo)
            rec.track(t, q, dq, out, V, V - V0 + dissipated - supplied, g_co, g, g_wc)
            stop = sim.stop_reason(t, dq, V, V0, supplied_abs, out)
            tau, saturated = limits.apply(out.torque)
            saturated_steps += saturated
            if k % sim.record_every == 0 or k == steps or stop is not None:
                i = rec.i
                rec.record(t, q, dq, out, V, supply, dissipated, supplied, g_co, g, g_wc)
                extra["visible_features"][i] = int(cam._visible.sum())
                extra["image_age"][i] = cam.image_age(t)
                extra["features_measured"][i] = (
                    cam.current.features if cam.current is not None else np.nan
                )
                extra["tau_applied"][i] = tau
                extra["contact_force"][i] = plant.contact_force()
                if adapt is not None:
                    adapt.record()
            if stop is not None:
                raise stop
            if k == steps:
                break
            for i in range(n_sub):
                ts = t + i * h
                if i > 0 and cam.due(ts, h):
                    g_wc_s = robot.camera_pose(q)
                    cam.capture(
                        ts, g_wc_s.actInv(sim.motion.pose(ts, sim.world_object_pose)), g_wc_s, q
                    )
                plant.step(ts, tau, h)
                q, dq = plant.q, plant.dq
                max_contact = max(max_contact, plant.contact_force())
                if not math.isfinite(float(q.sum()) + float(dq.sum())):
                    raise DivergenceError(
                        sim.divergence_message(ts + h, "the state became non-finite")
                    )
                if i < n_sub - 1:  # the extrema between control instants (the next one tracks the last)
                    if walls:
                        points = robot.joint_positions(q)
                        rec.track_state(q, dq, points[:-1], points[-1])
                    else:
                        rec.track_state(q, dq)
            g = g * pin.exp6(T * out.estimate_velocity)
            if adapt is not None:
                adapt.advance(adapt.theta + T * theta_rate, t + T)
            dissipated += T * out.dissipation
            supplied += T * supply
            supplied_abs += T * abs(supply)
            if bar is not None:
                bar(k + 1)
    except STOPPING as exc:
        status, message, error = stop_status(exc, k * T, sim.divergence_message)
    finally:
        interrupts.stop()
        if bar is not None:
            bar(None)
    n = rec.i
    result = rec.result(status, message, time.perf_counter() - start)
    for key, values in extra.items():
        result.arrays[key] = values[:n].copy()
    result.metadata.update(
        mode="sampled",
        control_period=T,
        camera_rate=cam.rate,
        camera_latency=cam.latency,
        pixel_noise=cam.pixel_noise,
        latency_compensation=cam.latency_compensation,
        seed=cam.seed,
        images=cam.images,
        unusable_images=cam.unusable,
        usable_images=cam.usable,
        # Measured as for feature_loss_timeout, up to where the run ended.
        longest_image_gap=max(cam.longest_gap, cam.lost_for(k * T)),
        events=list(cam.events),
        plant_engine=plant.engine,
        torque_limits=None if limits.limits is None else limits.limits.tolist(),
        # Control instants whose commanded torque was clipped, of those evaluated.
        saturated_fraction=saturated_steps / max(k + 1, 1),
        max_contact_force=max_contact,
    )
    cam.finish(result)
    if adapt is not None:
        adapt.finish(result)
    return finish(result, status, message, error)
