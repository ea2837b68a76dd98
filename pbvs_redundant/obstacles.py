"""Obstacles in the workspace and the signed distance of the arm to them."""

from __future__ import annotations

import numpy as np

from .exceptions import ConfigError

__all__ = ["Wall"]


class Wall:
    """A plane {x : n . (x - p) = 0}; the free side is where n points.

    The arm is a chain of segments between its joint origins and the camera frame; a
    segment's signed distance to a plane is the smaller of its two end points'.

    Args:
        point: A point of the plane in the world frame (3,) [m].
        normal: Normal pointing to the free side (3,).
        name: A label.
        size: Optional drawing size (width, height) [m] for viewers and figures.
    """

    kind = "wall"

    def __init__(self, point, normal, name: str = "wall", size=(2.0, 2.0)):
        self.point = np.asarray(point, dtype=float).reshape(3)
        normal = np.asarray(normal, dtype=float).reshape(3)
        norm = np.linalg.norm(normal)
        if not np.isfinite(norm) or norm == 0.0:
            raise ConfigError(f"wall normal must be a nonzero vector, got {normal.tolist()}")
        self.normal = normal / norm
        self.name = name
        self.size = tuple(float(s) for s in size)

    def signed_distance(self, points: np.ndarray) -> float:
        """Smallest signed distance [m] of the points (k, 3) to the plane (negative: through it)."""
        return float(np.min((points - self.point) @ self.normal))

    def __repr__(self) -> str:
        return f"Wall(point={self.point.tolist()}, normal={self.normal.tolist()}, name={self.name!r})"
