"""A rendered eye-in-hand camera and a fiducial detector: images from MuJoCo, features from OpenCV.

- ``Intrinsics``: square pixels on a centred sensor, the pixel view of ``PinholeCamera``
  (``to_pixels`` / ``from_pixels``, MuJoCo's ``fovy``, OpenCV's ``camera_matrix``).
- ``Marker``: an AprilTag or ArUco marker, its corners in the object frame and its texture.
- ``scene``: callables that put the marker, the eye camera, lights and occluders into a
  ``mujoco.MjSpec`` (mocap bodies placed with ``set_mocap_pose``).
- ``CameraRenderer``: the eye camera's RGB image (``gl`` chooses the OpenGL backend).
- ``MarkerDetector``: the marker's corners in an image, in pixels and as image coordinates.

Needs ``mujoco`` and ``opencv-python-headless`` (or ``opencv-python``), which the core
package does not; nothing outside this subpackage imports it.
"""

from __future__ import annotations

from .gl import RenderingError, check_gl, configure_gl, import_mujoco

# Before the modules that import mujoco: an unknown MUJOCO_GL is a RenderingError, not mujoco's
# RuntimeError from deep inside its import.
import_mujoco()

from .detect import REFINEMENTS, Detection, MarkerDetector  # noqa: E402
from .intrinsics import Intrinsics  # noqa: E402
from .marker import MARKER_FAMILIES, Marker  # noqa: E402
from .render import CameraRenderer  # noqa: E402
from .scene import (  # noqa: E402
    PARKED_POSITION,
    add_eye_camera,
    add_lights,
    add_marker,
    add_occluder,
    park,
    set_mocap_pose,
    vision_scene,
)

__all__ = [
    "MARKER_FAMILIES",
    "PARKED_POSITION",
    "REFINEMENTS",
    "CameraRenderer",
    "Detection",
    "Intrinsics",
    "Marker",
    "MarkerDetector",
    "RenderingError",
    "add_eye_camera",
    "add_lights",
    "add_marker",
    "add_occluder",
    "check_gl",
    "configure_gl",
    "park",
    "set_mocap_pose",
    "vision_scene",
]
