"""The target object: its feature points and how it moves in the world."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pinocchio as pin

from .exceptions import CameraError, ConfigError

__all__ = [
    "CallableMotion",
    "CircleMotion",
    "LineMotion",
    "Motion",
    "StaticMotion",
    "check_feature_points",
]


def check_feature_points(points) -> np.ndarray:
    """Feature points (k, 3) in the object frame [m]: k >= 4, distinct and not collinear."""
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise CameraError(f"feature points must be a list of [x, y, z] triples, got shape {pts.shape}")
    if pts.shape[0] < 4:
        raise CameraError(f"at least 4 feature points are needed for a pose estimate, got {pts.shape[0]}")
    if not np.all(np.isfinite(pts)):
        raise CameraError("feature points have non-finite coordinates")
    diff = pts[:, None, :] - pts[None, :, :]
    dist = np.linalg.norm(diff, axis=2) + np.eye(len(pts))
    if dist.min() < 1e-6:
        i, j = np.unravel_index(np.argmin(dist), dist.shape)
        raise CameraError(f"feature points {i} and {j} coincide ({pts[i].tolist()})")
    s = np.linalg.svd(pts - pts.mean(axis=0), compute_uv=False)
    if s[1] < 1e-6 * s[0]:
        raise CameraError("feature points are collinear: they must span a plane or a volume")
    return pts


class Motion:
    """World motion of the target: pose(t) given its world pose at t = 0."""

    def pose(self, t: float, initial: pin.SE3) -> pin.SE3:  # pragma: no cover - interface
        raise NotImplementedError

    def body_velocity(self, t: float, initial: pin.SE3) -> np.ndarray:
        """V_wo^b (6,) [m/s, rad/s]; by central difference unless a subclass knows it."""
        h = 1e-6
        a, b = self.pose(max(t - h, 0.0), initial), self.pose(t + h, initial)
        return pin.log6(a.inverse() * b).vector / (t + h - max(t - h, 0.0))


class StaticMotion(Motion):
    """The target stays where it starts."""

    def pose(self, t, initial):
        return initial

    def body_velocity(self, t, initial):
        return np.zeros(6)


class LineMotion(Motion):
    """A straight line at constant velocity while rotating at constant rate, then rest (Sec. IV).

    Args:
        velocity: Velocity of the object origin in the world frame (3,) [m/s].
        angular_velocity: Angular velocity in the world frame (3,) [rad/s].
        duration: Time T_move [s] after which the target stops.
    """

    def __init__(self, velocity, angular_velocity=(0.0, 0.0, 0.0), duration: float = np.inf):
        self.velocity = np.asarray(velocity, dtype=float).reshape(3)
        self.angular_velocity = np.asarray(angular_velocity, dtype=float).reshape(3)
        self.duration = float(duration)
        if not self.duration > 0:
            raise ConfigError(f"line motion duration must be positive [s], got {duration}")

    def pose(self, t, initial):
        tau = min(t, self.duration)
        R = pin.exp3(self.angular_velocity * tau) @ initial.rotation
        return pin.SE3(R, initial.translation + self.velocity * tau)

    def body_velocity(self, t, initial):
        if t >= self.duration:
            return np.zeros(6)
        R = self.pose(t, initial).rotation
        return np.concatenate([R.T @ self.velocity, R.T @ self.angular_velocity])


class CircleMotion(Motion):
    """The object origin runs on a circle starting at its initial position; optional spin.

    Args:
        radius: Circle radius [m].
        angular_rate: Rate along the circle [rad/s].
        axis: Normal of the circle's plane in the world frame (3,).
        start_direction: World direction from the centre to the start point (3,), projected
            onto the plane; default: a direction perpendicular to ``axis``.
        spin: Angular velocity of the object in the world frame (3,) [rad/s].
        duration: Time after which the target stops [s] (default: never).
    """

    def __init__(self, radius, angular_rate, axis=(0, 0, 1), start_direction=None, spin=(0, 0, 0), duration=np.inf):
        self.radius = float(radius)
        self.angular_rate = float(angular_rate)
        axis = np.asarray(axis, dtype=float).reshape(3)
        if np.linalg.norm(axis) == 0 or self.radius <= 0:
            raise ConfigError("circle motion needs a positive radius and a nonzero axis")
        self.axis = axis / np.linalg.norm(axis)
        if start_direction is None:
            trial = np.array([1.0, 0.0, 0.0]) if abs(self.axis[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
        else:
            trial = np.asarray(start_direction, dtype=float).reshape(3)
        a = trial - self.axis * (self.axis @ trial)
        if np.linalg.norm(a) < 1e-9:
            raise ConfigError("circle start_direction is parallel to its axis")
        self.a = a / np.linalg.norm(a)
        self.b = np.cross(self.axis, self.a)
        self.spin = np.asarray(spin, dtype=float).reshape(3)
        self.duration = float(duration)

    def pose(self, t, initial):
        tau = min(t, self.duration)
        phase = self.angular_rate * tau
        offset = self.radius * ((np.cos(phase) - 1.0) * self.a + np.sin(phase) * self.b)
        R = pin.exp3(self.spin * tau) @ initial.rotation
        return pin.SE3(R, initial.translation + offset)

    def body_velocity(self, t, initial):
        if t >= self.duration:
            return np.zeros(6)
        phase = self.angular_rate * t
        v = self.radius * self.angular_rate * (-np.sin(phase) * self.a + np.cos(phase) * self.b)
        R = self.pose(t, initial).rotation
        return np.concatenate([R.T @ v, R.T @ self.spin])


class CallableMotion(Motion):
    """A user motion: ``displacement(t)`` is a world-frame SE3 with displacement(0) = identity.

    The world pose is g_wo(t) = displacement(t) * g_wo(0). ``body_velocity(t)`` may be given;
    otherwise it is obtained by central differences (it only enters the recorded supply rate).
    """

    def __init__(self, displacement: Callable[[float], pin.SE3], body_velocity=None):
        self.displacement = displacement
        self._velocity = body_velocity

    def pose(self, t, initial):
        return self.displacement(t) * initial

    def body_velocity(self, t, initial):
        if self._velocity is not None:
            return np.asarray(self._velocity(t), dtype=float).reshape(6)
        return super().body_velocity(t, initial)
