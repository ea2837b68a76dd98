"""A pinhole camera on the end-effector: projection of feature points and the image Jacobian."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .exceptions import CameraError
from .se3 import skew

__all__ = ["OPTICAL_AXES", "FeaturePoints", "PinholeCamera"]

OPTICAL_AXES = ("+z", "-z")


class FeaturePoints:
    """Feature points (k, 3) with what the hot path reuses: homogeneous rows and -p_i^.

    Attributes:
        points: The points (k, 3) [m].
        homogeneous: Rows [p_i, 1] (k, 4): p_c = homogeneous @ H_co[:3].T in one product.
        minus_skew: -p_i^ (k, 3, 3).
    """

    def __init__(self, points: np.ndarray):
        self.points = np.asarray(points, dtype=float)
        self.k = self.points.shape[0]
        self.homogeneous = np.hstack([self.points, np.ones((self.k, 1))])
        self.minus_skew = -np.array([skew(p) for p in self.points]).reshape(self.k, 3, 3)


class PinholeCamera:
    """A pinhole camera looking along +z or -z of the camera frame.

    A point p = [x, y, z] in the camera frame with depth d = s z > 0 (s = +1 for ``+z``,
    -1 for ``-z``) is seen at f = lambda / d [x, y] on the image plane [m].

    Args:
        focal_length: lambda [m], positive.
        optical_axis: ``"+z"`` or ``"-z"``.
        image_size: Optional (width, height) of the sensor [m], centred on the optical axis.
    """

    def __init__(self, focal_length: float, optical_axis: str = "+z", image_size=None):
        focal_length = float(focal_length)
        if not np.isfinite(focal_length) or focal_length <= 0.0:
            raise CameraError(f"focal_length must be a positive number [m], got {focal_length}")
        if optical_axis not in OPTICAL_AXES:
            raise CameraError(f"optical_axis must be one of {list(OPTICAL_AXES)}, got {optical_axis!r}")
        if image_size is not None:
            image_size = np.asarray(image_size, dtype=float).reshape(-1)
            if image_size.shape != (2,) or not np.all(np.isfinite(image_size)) or np.any(image_size <= 0):
                raise CameraError(f"image_size must be two positive numbers [m], got {image_size}")
        self.focal_length = focal_length
        self.optical_axis = optical_axis
        self.image_size = image_size
        self.sign = 1.0 if optical_axis == "+z" else -1.0

    def depths(self, points_camera: np.ndarray) -> np.ndarray:
        """Depth along the optical axis (k,) [m] of points (k, 3) in the camera frame."""
        return self.sign * points_camera[:, 2]

    def project(self, points_camera: np.ndarray) -> np.ndarray:
        """Image coordinates (k, 2) [m] of points (k, 3) given in the camera frame."""
        d = self.depths(points_camera)
        return (self.focal_length / d)[:, None] * points_camera[:, :2]

    def project_pose(self, cMo: pin.SE3, points_object: np.ndarray) -> np.ndarray:
        """Image coordinates (k, 2) of object points (k, 3) for the object pose g_co."""
        H = cMo.homogeneous
        return self.project(points_object @ H[:3, :3].T + H[:3, 3])

    def image_jacobian(self, cMo: pin.SE3, points_object: np.ndarray) -> np.ndarray:
        """d f(g_co exp(xi^)) / d xi at xi = 0 (2k, 6): the linearized image Jacobian of [4]."""
        points = FeaturePoints(points_object)
        H = cMo.homogeneous
        out = np.empty((2 * points.k, 6))
        self.jacobian_into(H, points, points.homogeneous @ H[:3].T, out)
        return out

    def jacobian_into(self, H, points: FeaturePoints, pc: np.ndarray, out: np.ndarray) -> None:
        """Write the image Jacobian at g_co = H for camera-frame points pc into out[:, :6].

        Per point, f = s lambda / z [x, y]; with u = [x, y] / z,
        df/dp R = s lambda / z (R[:2] - u R[2]) and the rotation columns are that times -p^.
        """
        R = H[:3, :3]
        inv_z = 1.0 / pc[:, 2]
        u = pc[:, :2] * inv_z[:, None]
        B = (R[:2] - u[:, :, None] * R[2]) * ((self.sign * self.focal_length) * inv_z)[:, None, None]
        out[:, :3] = B.reshape(-1, 3)
        out[:, 3:6] = (B @ points.minus_skew).reshape(-1, 3)

    def visible(self, points_camera: np.ndarray, features: np.ndarray | None = None) -> np.ndarray:
        """Mask (k,) of points in front of the camera and, with an image size, inside the image."""
        ok = self.depths(points_camera) > 0.0
        if self.image_size is not None:
            f = self.project(points_camera) if features is None else features
            half = 0.5 * self.image_size
            ok &= np.all(np.abs(f) <= half, axis=1)
        return ok

    def check_view(self, cMo: pin.SE3, points_object: np.ndarray, what: str = "target") -> None:
        """Refuse a pose that puts a feature point behind the camera or outside the image."""
        pc = points_object @ cMo.rotation.T + cMo.translation
        d = self.depths(pc)
        if np.any(d <= 0.0):
            i = int(np.argmin(d))
            raise CameraError(
                f"{what}: feature point {i} is behind the camera (depth {d[i]:.3g} m along "
                f"{self.optical_axis}); place the target in front of the camera or flip optical_axis"
            )
        if self.image_size is not None:
            f = self.project(pc)
            half = 0.5 * self.image_size
            out = np.nonzero(np.any(np.abs(f) > half, axis=1))[0]
            if out.size:
                i = int(out[0])
                raise CameraError(
                    f"{what}: feature point {i} is outside the image at {f[i].round(6).tolist()} m "
                    f"(image half-size {half.tolist()} m)"
                )

    def __repr__(self) -> str:
        size = None if self.image_size is None else self.image_size.tolist()
        return f"PinholeCamera(focal_length={self.focal_length}, optical_axis={self.optical_axis!r}, image_size={size})"
