"""The rendered camera of the sampled loop: MuJoCo draws what the eye sees, OpenCV finds the marker.

``RenderedView.look`` is what ``SampledCamera.capture`` calls instead of the pinhole
projection: it poses the arm (q), the eye camera (g_wc), the marker (g_wo) and the
occluders (at time t) in the compiled scene, renders the image, applies the exposure
(lighting changes, pixel noise), and detects the marker's four corners. A frame without a
detection gives NaN features, which the sampled camera treats as a dropped measurement.

Per image it keeps the capture time, whether the marker was found, the detected corners and
the pinhole projection of the true corners (for the corner error in pixels), and, when asked
to, the image itself (JPEG, corners drawn) for ``camera.mp4``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pinocchio as pin

__all__ = ["FACINGS", "Occluder", "RenderedView", "marker_points", "scene_parts"]

#: The object-frame side a marker may be printed on: its normal, +z or -z.
FACINGS = ("+z", "-z")
#: Names of the scene's bodies.
TARGET_BODY, EYE_CAMERA = "target", "eye"
#: JPEG quality of the frames kept for the video.
JPEG_QUALITY = 90
#: Colour (BGR) and size of the detected corners drawn on the video frames.
CORNER_COLOUR, CORNER_RADIUS = (0, 0, 255), 4


def occluder_name(i: int) -> str:
    return f"occluder{i}"


def marker_frame(facing: str) -> pin.SE3:
    """The marker's own frame (printed face towards its +z) in the object frame: the
    identity for ``+z``, a half turn about x for ``-z``."""
    if facing not in FACINGS:
        raise ValueError(f"facing must be one of {FACINGS}, got {facing!r}")
    if facing == "+z":
        return pin.SE3.Identity()
    return pin.SE3(np.diag([1.0, -1.0, -1.0]), np.zeros(3))


def marker_points(marker, facing: str) -> np.ndarray:
    """The marker's corners (4, 3) in the object frame [m], in the detector's order."""
    frame = marker_frame(facing)
    return marker.corners() @ frame.rotation.T + frame.translation


def scene_parts(marker, intrinsics, occluders=()) -> list:
    """The scene callables that add the marker, the eye camera, lights and the ``Occluder`` boxes."""
    from ..vision.scene import vision_scene

    boxes = {occluder_name(i): tuple(o.size) for i, o in enumerate(occluders)}
    return [vision_scene(marker, intrinsics, target=TARGET_BODY, camera=EYE_CAMERA, occluders=boxes)]


@dataclass(frozen=True)
class Occluder:
    """A box crossing the line of sight: at ``depth`` along the optical axis, its centre moves
    in the camera frame from ``start_offset`` to ``end_offset`` (x, y) [m] between ``start``
    and ``end`` [s]; out of sight otherwise."""

    size: tuple
    depth: float
    start: float
    end: float
    start_offset: tuple = (-0.2, 0.0)
    end_offset: tuple = (0.2, 0.0)

    def pose_in_camera(self, t: float, sign: float) -> pin.SE3 | None:
        """Its pose in the camera frame at t (sign: +1 looking along +z, -1 along -z), or None."""
        if not self.start <= t <= self.end:
            return None
        s = (t - self.start) / (self.end - self.start)
        x, y = (1.0 - s) * np.asarray(self.start_offset, float) + s * np.asarray(self.end_offset, float)
        return pin.SE3(np.eye(3), np.array([x, y, sign * self.depth]))


class RenderedView:
    """Rendered images of the scene and the marker corners found in them.

    Args:
        arm: The compiled arm with the vision scene (``physics.build_mujoco_arm`` with
            ``scene_parts``); the view draws into its own MjData.
        intrinsics: The camera's intrinsics (``vision.intrinsics.Intrinsics``).
        marker: The fiducial (``vision.marker.Marker``).
        facing: The object-frame side the marker is printed on (``FACINGS``).
        occluders: ``Occluder`` boxes.
        exposure_noise: Std of Gaussian noise on each pixel value [grey levels].
        lighting: (time [s], scale) exposure changes, in time order.
        seed: Seed of the pixel noise.
        keep_frames: Keep every image (JPEG, corners drawn) for a video.
    """

    def __init__(
        self,
        arm,
        intrinsics,
        marker,
        facing="+z",
        occluders=(),
        exposure_noise=0.0,
        lighting=(),
        seed=0,
        keep_frames=False,
    ):
        import mujoco

        from ..vision.detect import MarkerDetector

        self.arm = arm
        self.model = arm.model
        self.data = mujoco.MjData(arm.model)
        self.intrinsics = intrinsics
        self.marker = marker
        self.facing = facing
        self.frame = marker_frame(facing)
        self.occluders = list(occluders)
        self.exposure_noise = float(exposure_noise)
        self.lighting = sorted((float(t), float(s)) for t, s in lighting)
        self.seed = int(seed)
        self.keep_frames = bool(keep_frames)
        self.renderer = None
        self._open_renderer()  # now: a missing camera or GL is an error before any run
        self.detector = MarkerDetector(marker, intrinsics)
        self.sign = 1.0 if intrinsics.optical_axis == "+z" else -1.0
        self.reset()

    def reset(self) -> None:
        """Start a new run: no images yet, the noise from its seed."""
        self.rng = np.random.default_rng(self.seed)
        self.times: list[float] = []
        self.found: list[bool] = []
        self.detected: list[np.ndarray] = []
        self.ideal: list[np.ndarray] = []
        self.frames: list[bytes] = []

    # ------------------------------------------------------------------ one image
    def render(self, t: float, q, camera_pose: pin.SE3, object_pose: pin.SE3) -> np.ndarray:
        """The image (H, W, 3) uint8 the eye sees at time t: arm at q, target at g_wo."""

        from ..vision.scene import park, set_mocap_pose

        model, data = self.model, self.data
        if q is not None:
            data.qpos[:] = self.arm.q_to_qpos(q)
        set_mocap_pose(model, data, EYE_CAMERA, camera_pose)
        set_mocap_pose(model, data, TARGET_BODY, object_pose * self.frame)
        for i, occluder in enumerate(self.occluders):
            pose = occluder.pose_in_camera(t, self.sign)
            if pose is None:
                park(model, data, occluder_name(i))
            else:
                set_mocap_pose(model, data, occluder_name(i), camera_pose * pose)
        if self.renderer is None:  # closed after a run: a GL context again
            self._open_renderer()
        image = self.renderer.render(data)  # runs MuJoCo's kinematics on data first
        return self._expose(t, image)

    def _expose(self, t: float, image: np.ndarray) -> np.ndarray:
        """Lighting changes and pixel noise, clipped to 0..255."""
        scale = 1.0
        for time, factor in self.lighting:
            if t >= time:
                scale = factor
        if scale == 1.0 and self.exposure_noise == 0.0:
            return image
        out = image.astype(float) * scale
        if self.exposure_noise > 0.0:
            out += self.rng.standard_normal(out.shape) * self.exposure_noise
        return np.clip(np.rint(out), 0, 255).astype(np.uint8)

    def look(self, t: float, q, camera_pose: pin.SE3, object_pose: pin.SE3, ideal: np.ndarray) -> np.ndarray:
        """The detected corners (4, 2) [m] at time t, NaN when the marker is not found;
        ``ideal`` (4, 2) [m] is the pinhole projection of the true corners, kept for the record."""
        image = self.render(t, q, camera_pose, object_pose)
        detection = self.detector.detect(image)
        features = np.asarray(detection.features, float) if detection.found else np.full((4, 2), np.nan)
        self.times.append(float(t))
        self.found.append(bool(detection.found))
        self.detected.append(features)
        self.ideal.append(np.asarray(ideal, float))
        if self.keep_frames:
            self.frames.append(self._frame(image, detection))
        return features.copy()

    def detects(self, q, camera_pose: pin.SE3, object_pose: pin.SE3) -> bool:
        """Whether the marker is found in the image at (q, g_wc, g_wo) (nothing recorded)."""
        image = self.render(0.0, q, camera_pose, object_pose)
        return bool(self.detector.detect(image).found)

    def _frame(self, image: np.ndarray, detection) -> bytes:
        import cv2

        bgr = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
        if detection.found:
            for u, v in np.asarray(detection.pixels, float):
                cv2.circle(bgr, (int(round(u)), int(round(v))), CORNER_RADIUS, CORNER_COLOUR, -1)
        ok, buffer = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
        return buffer.tobytes()

    # ------------------------------------------------------------------ the record
    def feature_errors_px(self) -> np.ndarray:
        """|detected - ideal| per corner of the images where the marker was found [px]."""
        if not any(self.found):
            return np.zeros(0)
        detected = np.array([d for d, f in zip(self.detected, self.found, strict=True) if f])
        ideal = np.array([d for d, f in zip(self.ideal, self.found, strict=True) if f])
        error = np.linalg.norm(detected - ideal, axis=2) / self.intrinsics.pixel_size
        return error[np.isfinite(error)]

    def finish(self, result) -> None:
        """The per-image arrays (``frame_*``) and the detection metrics into ``result``."""
        k = len(self.marker.corners())
        n = len(self.times)
        result.arrays["frame_time"] = np.array(self.times, float)
        result.arrays["frame_detected"] = np.array(self.found, bool)
        result.arrays["frame_features"] = np.array(self.detected, float).reshape(n, k, 2)
        result.arrays["frame_ideal_features"] = np.array(self.ideal, float).reshape(n, k, 2)
        errors = self.feature_errors_px()
        nan = float("nan")
        result.metadata.update(
            camera_model="rendered",
            resolution=list(self.intrinsics.resolution),
            pixel_size=self.intrinsics.pixel_size,
            marker={"family": self.marker.family, "id": self.marker.id, "size": self.marker.size},
            detection_rate=(sum(self.found) / n) if n else nan,
            median_feature_error_px=float(np.median(errors)) if errors.size else nan,
            max_feature_error_px=float(np.max(errors)) if errors.size else nan,
        )

    def _open_renderer(self) -> None:
        """Start the eye camera's renderer (it chooses and checks the GL backend)."""
        from ..vision.render import CameraRenderer

        self.renderer = CameraRenderer(self.model, self.intrinsics, camera=EYE_CAMERA)

    def close(self) -> None:
        """Free the GL context (the next image starts a new one)."""
        if self.renderer is not None:
            self.renderer.close()
            self.renderer = None
