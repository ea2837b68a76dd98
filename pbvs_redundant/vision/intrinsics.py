"""A pixel camera: the package's metric image coordinates in pixels, and what MuJoCo and OpenCV need.

The package's ``PinholeCamera`` gives image coordinates on the sensor in metres,
f = lambda / d [x, y] (d the depth along the optical axis). A detector works in pixels.
With square pixels of side ``pixel_size`` and the principal point at the image centre:

    u = c_x + f_x / pixel_size,      v = c_y + s_v f_y / pixel_size,

in OpenCV's pixel convention: u to the right, v down, pixel centres at integers, so the
image spans [-0.5, width - 0.5] x [-0.5, height - 0.5] and c = (width / 2 - 0.5,
height / 2 - 0.5). The sign s_v follows the camera frame of each optical axis:

- ``"+z"``: x right, y down, looking along +z (OpenCV's and ROS's optical frame): s_v = +1.
- ``"-z"``: x right, y up, looking along -z (OpenGL's and MuJoCo's camera frame): s_v = -1.

Both frames are right-handed and are the same camera turned by pi about x.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np

from ..camera import OPTICAL_AXES, PinholeCamera
from ..exceptions import CameraError, ConfigError

__all__ = ["Intrinsics"]

# The turn from the package camera frame to OpenCV's (x right, y down, looking along +z).
_TO_OPENCV = {"+z": np.eye(3), "-z": np.diag([1.0, -1.0, -1.0])}


def _positive_length(value, key: str) -> float:
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise ConfigError(f"{key} must be a positive number [m], got {value!r}")
    value = float(value)
    if not (math.isfinite(value) and value > 0.0):
        raise ConfigError(f"{key} must be a positive number [m], got {value!r}")
    return value


def _resolution(value) -> tuple[int, int]:
    key = "camera.resolution"
    try:
        items = list(value)
    except TypeError:
        items = None
    if items is None or len(items) != 2:
        raise ConfigError(f"{key} must be [width, height] in pixels, got {value!r}")
    out = []
    for item in items:
        integral = isinstance(item, numbers.Integral) or (isinstance(item, numbers.Real) and float(item).is_integer())
        if isinstance(item, bool) or not integral or int(item) <= 0:
            raise ConfigError(f"{key} must be two positive whole numbers of pixels [width, height], got {value!r}")
        out.append(int(item))
    return out[0], out[1]


@dataclass(frozen=True)
class Intrinsics:
    """Square pixels on a centred sensor: the pixel view of ``PinholeCamera(focal_length, optical_axis)``.

    Args:
        focal_length: lambda [m] (``camera.focal_length``).
        pixel_size: The side of a pixel on the sensor [m] (``camera.pixel_size``).
        resolution: (width, height) [px] (``camera.resolution``).
        optical_axis: ``"+z"`` or ``"-z"`` (``camera.optical_axis``); see the module docstring
            for the frame each one means.

    Raises:
        ConfigError: naming the key of the value that is not valid.
    """

    focal_length: float
    pixel_size: float
    resolution: tuple[int, int]
    optical_axis: str = "+z"

    def __post_init__(self):
        set_ = object.__setattr__
        set_(self, "focal_length", _positive_length(self.focal_length, "camera.focal_length"))
        set_(self, "pixel_size", _positive_length(self.pixel_size, "camera.pixel_size"))
        set_(self, "resolution", _resolution(self.resolution))
        if self.optical_axis not in OPTICAL_AXES:
            raise ConfigError(f"camera.optical_axis must be one of {list(OPTICAL_AXES)}, got {self.optical_axis!r}")

    # ------------------------------------------------------------------ geometry
    @property
    def width(self) -> int:
        """Image width [px]."""
        return self.resolution[0]

    @property
    def height(self) -> int:
        """Image height [px]."""
        return self.resolution[1]

    @property
    def focal_pixels(self) -> float:
        """f_x = f_y = focal_length / pixel_size [px]."""
        return self.focal_length / self.pixel_size

    @property
    def principal_point(self) -> np.ndarray:
        """(c_x, c_y) = (width / 2 - 0.5, height / 2 - 0.5) [px]: the image centre, pixel centres at integers."""
        return np.array([0.5 * self.width - 0.5, 0.5 * self.height - 0.5])

    @property
    def sensor_size(self) -> np.ndarray:
        """(width, height) of the sensor [m]: the ``image_size`` of the matching ``PinholeCamera``."""
        return self.pixel_size * np.array(self.resolution, dtype=float)

    @property
    def fovy(self) -> float:
        """Vertical field of view [deg], 2 atan(height pixel_size / (2 lambda)): MuJoCo's camera ``fovy``."""
        return math.degrees(2.0 * math.atan(0.5 * self.sensor_size[1] / self.focal_length))

    @property
    def fovx(self) -> float:
        """Horizontal field of view [deg]."""
        return math.degrees(2.0 * math.atan(0.5 * self.sensor_size[0] / self.focal_length))

    @property
    def camera_matrix(self) -> np.ndarray:
        """OpenCV's K (3, 3) [px]: [[f_x, 0, c_x], [0, f_y, c_y], [0, 0, 1]], for OpenCV's optical frame."""
        f = self.focal_pixels
        cx, cy = self.principal_point
        return np.array([[f, 0.0, cx], [0.0, f, cy], [0.0, 0.0, 1.0]])

    @property
    def opencv_rotation(self) -> np.ndarray:
        """R (3, 3) taking camera-frame points to OpenCV's optical frame, p_cv = R p_c.

        Identity for ``"+z"``, diag(1, -1, -1) for ``"-z"``: a pose from ``cv2.solvePnP`` with
        ``camera_matrix`` is R g_co.
        """
        return _TO_OPENCV[self.optical_axis].copy()

    def pinhole(self) -> PinholeCamera:
        """The package's ``PinholeCamera`` of this camera, with the sensor as its ``image_size``."""
        return PinholeCamera(self.focal_length, self.optical_axis, image_size=self.sensor_size)

    # ------------------------------------------------------------------ conversions
    @property
    def _v_sign(self) -> float:
        return 1.0 if self.optical_axis == "+z" else -1.0

    def to_pixels(self, features) -> np.ndarray:
        """Pixel coordinates (k, 2) [px] (u right, v down) of image coordinates (k, 2) [m].

        u = c_x + f_x / pixel_size, v = c_y + s_v f_y / pixel_size (s_v = +1 for ``"+z"``,
        -1 for ``"-z"``). NaN stays NaN. Any shape (..., 2) is accepted.
        """
        f = np.asarray(features, dtype=float)
        if f.shape[-1:] != (2,):
            raise CameraError(f"features must have shape (k, 2) [m], got {f.shape}")
        uv = np.empty_like(f)
        uv[..., 0] = f[..., 0] / self.pixel_size
        uv[..., 1] = self._v_sign * f[..., 1] / self.pixel_size
        return uv + self.principal_point

    def from_pixels(self, pixels) -> np.ndarray:
        """Image coordinates (k, 2) [m] of pixel coordinates (k, 2) [px]: the inverse of ``to_pixels``."""
        uv = np.asarray(pixels, dtype=float)
        if uv.shape[-1:] != (2,):
            raise CameraError(f"pixels must have shape (k, 2) [px], got {uv.shape}")
        centred = uv - self.principal_point
        f = np.empty_like(centred)
        f[..., 0] = centred[..., 0] * self.pixel_size
        f[..., 1] = self._v_sign * centred[..., 1] * self.pixel_size
        return f

    def project(self, points_camera) -> np.ndarray:
        """Pixel coordinates (k, 2) [px] of points (k, 3) in the camera frame: ``PinholeCamera.project`` in pixels."""
        return self.to_pixels(self.pinhole().project(np.asarray(points_camera, dtype=float)))
