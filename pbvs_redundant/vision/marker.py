"""A fiducial marker (AprilTag or ArUco): its corners in the object frame and its printed image.

The marker lies in the object's z = 0 plane, centred on the origin, seen from +z. Its image
has columns along object +x and rows along object -y, so the four corners of the black
square (the ``size`` x ``size`` square of the marker's own black border) are, in the order
OpenCV's detector returns them (top-left, top-right, bottom-right, bottom-left of the
marker's image, whatever its rotation in the camera image):

    (-s/2, s/2, 0), (s/2, s/2, 0), (s/2, -s/2, 0), (-s/2, -s/2, 0),   s = size.

This is also the order of OpenCV's ``SOLVEPNP_IPPE_SQUARE`` object points. Around the black
square the printed image has a white quiet zone ``QUIET_ZONE_CELLS`` cells wide, which a
detector needs to find the square's outline.
"""

from __future__ import annotations

import functools
import math
import numbers
from dataclasses import dataclass

import cv2
import numpy as np

from ..exceptions import ConfigError

__all__ = ["MARKER_FAMILIES", "QUIET_ZONE_CELLS", "TEXTURE_PIXELS_PER_CELL", "Marker", "dictionary"]

#: The white margin around the black square, in cells (one cell: the AprilTag and ArUco minimum).
QUIET_ZONE_CELLS = 1
#: Texture pixels per marker cell: edges a texel (< 1/60 cell) wide, sharp at any distance
#: the tests use; the texture of a tag36h11 is 640 x 640.
TEXTURE_PIXELS_PER_CELL = 64
#: Black border width of the generated marker, in cells (OpenCV's detector expects 1).
_BORDER_BITS = 1

_APRILTAG = {"tag16h5": "16h5", "tag25h9": "25h9", "tag36h10": "36h10", "tag36h11": "36h11"}
_ARUCO = {
    f"aruco_{bits}x{bits}_{count}": f"{bits}X{bits}_{count}" for bits in (4, 5, 6, 7) for count in (50, 100, 250, 1000)
}
_CANDIDATES = {
    **{name: f"DICT_APRILTAG_{suffix}" for name, suffix in _APRILTAG.items()},
    **{name: f"DICT_{suffix}" for name, suffix in _ARUCO.items()},
    "aruco_original": "DICT_ARUCO_ORIGINAL",
    "aruco_mip_36h12": "DICT_ARUCO_MIP_36h12",
}
#: Family name (``target.marker.family``) -> the ``cv2.aruco`` dictionary constant, for the
#: families this OpenCV build has.
MARKER_FAMILIES: dict[str, int] = {
    name: getattr(cv2.aruco, attr) for name, attr in _CANDIDATES.items() if hasattr(cv2.aruco, attr)
}


@functools.cache
def dictionary(family: str) -> cv2.aruco.Dictionary:
    """The OpenCV dictionary of a family (``ConfigError`` naming ``target.marker.family`` if unknown)."""
    if family not in MARKER_FAMILIES:
        raise ConfigError(f"target.marker.family = {family!r} is not a marker family; valid: {sorted(MARKER_FAMILIES)}")
    return cv2.aruco.getPredefinedDictionary(MARKER_FAMILIES[family])


@dataclass(frozen=True)
class Marker:
    """One fiducial marker.

    Args:
        family: ``target.marker.family``: a key of ``MARKER_FAMILIES`` (``"tag36h11"``, ``"aruco_4x4_50"``, ...).
        id: ``target.marker.id``: 0 <= id < ``count``.
        size: ``target.marker.size``: side of the black square [m].

    Raises:
        ConfigError: naming the key of the value that is not valid, and what would be.
    """

    family: str
    id: int
    size: float

    def __post_init__(self):
        if not isinstance(self.family, str):
            raise ConfigError(f"target.marker.family must be a string, got {self.family!r}")
        count = self.count  # also checks the family
        if isinstance(self.id, bool) or not isinstance(self.id, numbers.Integral) or not 0 <= self.id < count:
            raise ConfigError(
                f"target.marker.id = {self.id!r} is out of range for {self.family}: a whole number 0 to {count - 1}"
            )
        object.__setattr__(self, "id", int(self.id))
        size = self.size
        if isinstance(size, bool) or not isinstance(size, numbers.Real) or not (math.isfinite(size) and size > 0):
            raise ConfigError(f"target.marker.size must be a positive number [m], got {size!r}")
        object.__setattr__(self, "size", float(size))

    @property
    def dictionary(self) -> cv2.aruco.Dictionary:
        """The family's OpenCV dictionary."""
        return dictionary(self.family)

    @property
    def count(self) -> int:
        """How many ids the family has."""
        return int(dictionary(self.family).bytesList.shape[0])

    @property
    def cells(self) -> int:
        """Cells along a side of the black square: the code bits plus the black border on each side."""
        return int(self.dictionary.markerSize) + 2 * _BORDER_BITS

    @property
    def cell_size(self) -> float:
        """Side of one cell [m]."""
        return self.size / self.cells

    @property
    def outer_size(self) -> float:
        """Side of the printed image, quiet zone included [m]."""
        return self.size * (self.cells + 2 * QUIET_ZONE_CELLS) / self.cells

    def corners(self) -> np.ndarray:
        """The black square's corners (4, 3) in the object frame [m], in the detector's order."""
        h = 0.5 * self.size
        return np.array([[-h, h, 0.0], [h, h, 0.0], [h, -h, 0.0], [-h, -h, 0.0]])

    def texture(self, pixels_per_cell: int = TEXTURE_PIXELS_PER_CELL) -> np.ndarray:
        """The printed image (n, n, 3) uint8 RGB, top row first, n = (cells + 2 quiet zone) pixels_per_cell.

        Black code on white, with the white quiet zone; every cell is exactly
        ``pixels_per_cell`` pixels, so the black square's edges fall on pixel edges.
        """
        if (
            isinstance(pixels_per_cell, bool)
            or not isinstance(pixels_per_cell, numbers.Integral)
            or pixels_per_cell < 1
        ):
            raise ConfigError(f"pixels_per_cell must be a positive whole number, got {pixels_per_cell!r}")
        side = self.cells * int(pixels_per_cell)
        code = cv2.aruco.generateImageMarker(self.dictionary, self.id, side, borderBits=_BORDER_BITS)
        margin = QUIET_ZONE_CELLS * int(pixels_per_cell)
        grey = np.pad(code, margin, constant_values=255)
        return np.ascontiguousarray(np.repeat(grey[:, :, None], 3, axis=2))
