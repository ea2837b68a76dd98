"""A pinhole camera on the end-effector: projection of feature points and the image Jacobian."""

from __future__ import annotations

import numpy as np
import pinocchio as pin

from .exceptions import CameraError
from .se3 import skew

__all__ = ["OPTICAL_AXES", "PinholeCamera"]

OPTICAL_AXES = ("+z", "-z")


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
        return self.project(points_object @ cMo.rotation.T + cMo.translation)

    def image_jacobian(self, cMo: pin.SE3, points_object: np.ndarray) -> np.ndarray:
        """d f(g_co exp(xi^)) / d xi at xi = 0 (2k, 6): the linearized image Jacobian of [4]."""
        R = cMo.rotation
        pc = points_object @ R.T + cMo.translation
        k = pc.shape[0]
        out = np.empty((2 * k, 6))
        for i in range(k):
            x, y, z = pc[i]
            scale = self.focal_length / (self.sign * z)
            dfdp = scale * np.array([[1.0, 0.0, -x / z], [0.0, 1.0, -y / z]])
            dfdp_R = dfdp @ R
            out[2 * i : 2 * i + 2, :3] = dfdp_R
            out[2 * i : 2 * i + 2, 3:] = -dfdp_R @ skew(points_object[i])
        return out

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
