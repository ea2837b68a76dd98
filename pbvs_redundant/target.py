"""The target object: its feature points and how it moves in the world."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pinocchio as pin

from .exceptions import CameraError, ConfigError

__all__ = [
    "CallableMotion",
    "CircleMotion",
    "LineMotion",
    "MOTION_TYPES",
    "Motion",
    "StaticMotion",
    "check_feature_points",
]


#: The motions a config names (``target.motion.type``): StaticMotion, LineMotion, CircleMotion.
MOTION_TYPES = ("static", "line", "circle")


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

    def pose_and_velocity(self, t: float, initial: pin.SE3) -> tuple[pin.SE3, np.ndarray]:
        """(pose(t), body_velocity(t)) together; subclasses share the work between the two."""
        return self.pose(t, initial), self.body_velocity(t, initial)

    def poses_and_velocities(self, times: np.ndarray, initial: pin.SE3) -> tuple[np.ndarray, np.ndarray]:
        """Homogeneous poses (T, 4, 4) and body velocities (T, 6) at many times, as ``pose_and_velocity``."""
        H = np.empty((len(times), 4, 4))
        V = np.empty((len(times), 6))
        for i, t in enumerate(np.asarray(times, dtype=float).tolist()):
            g, V[i] = self.pose_and_velocity(t, initial)
            H[i] = g.homogeneous
        return H, V


class _InitialPose:
    """The rotation and translation of a motion's initial pose, kept while the pose is the same object."""

    __slots__ = ("pose", "R", "p", "RT")

    def __init__(self, pose: pin.SE3):
        self.pose = pose
        self.R = pose.rotation.copy()
        self.p = pose.translation.copy()
        self.RT = self.R.T.copy()


def _rotations(omega: np.ndarray, tau: np.ndarray) -> np.ndarray:
    """exp3(omega tau) (T, 3, 3) for a constant angular velocity omega (3,), by Rodrigues."""
    rate = float(np.linalg.norm(omega))
    out = np.broadcast_to(np.eye(3), (len(tau), 3, 3)).copy()
    if rate == 0.0:
        return out
    u = omega / rate
    K = np.array([[0.0, -u[2], u[1]], [u[2], 0.0, -u[0]], [-u[1], u[0], 0.0]])
    theta = rate * tau
    out += np.sin(theta)[:, None, None] * K + (1.0 - np.cos(theta))[:, None, None] * (K @ K)
    return out


def _initial(motion, initial: pin.SE3) -> _InitialPose:
    cached = motion.__dict__.get("_initial_cache")
    if cached is None or cached.pose is not initial:
        cached = motion.__dict__["_initial_cache"] = _InitialPose(initial)
    return cached


class StaticMotion(Motion):
    """The target stays where it starts."""

    def pose(self, t, initial):
        return initial

    def body_velocity(self, t, initial):
        return np.zeros(6)

    def pose_and_velocity(self, t, initial):
        return initial, np.zeros(6)

    def poses_and_velocities(self, times, initial):
        return np.broadcast_to(initial.homogeneous, (len(times), 4, 4)).copy(), np.zeros((len(times), 6))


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

    def pose_and_velocity(self, t, initial):
        """Both at once; without rotation the body velocity is a constant R0^T v."""
        tau = min(t, self.duration)
        init = _initial(self, initial)
        if self.angular_velocity.any():
            return self.pose(t, initial), self.body_velocity(t, initial)
        pose = pin.SE3(init.R, init.p + self.velocity * tau)
        V = np.zeros(6)
        if t < self.duration:
            V[:3] = init.RT @ self.velocity
        return pose, V

    def poses_and_velocities(self, times, initial):
        init = _initial(self, initial)
        t = np.asarray(times, dtype=float)
        tau = np.minimum(t, self.duration)
        R = _rotations(self.angular_velocity, tau) @ init.R
        H = np.zeros((len(t), 4, 4))
        H[:, :3, :3] = R
        H[:, :3, 3] = init.p + tau[:, None] * self.velocity
        H[:, 3, 3] = 1.0
        V = np.zeros((len(t), 6))
        V[:, :3] = self.velocity @ R  # R^T v per row
        V[:, 3:] = self.angular_velocity @ R
        V[t >= self.duration] = 0.0
        return H, V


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

    def pose_and_velocity(self, t, initial):
        """Both at once, in plain floats; with spin, as ``pose`` and ``body_velocity``."""
        if self.spin.any():
            return self.pose(t, initial), self.body_velocity(t, initial)
        init = _initial(self, initial)
        tau = min(t, self.duration)
        phase = self.angular_rate * tau
        c, s = math.cos(phase), math.sin(phase)
        pose = pin.SE3(init.R, init.p + self.radius * ((c - 1.0) * self.a + s * self.b))
        V = np.zeros(6)
        if t < self.duration:
            k = self.radius * self.angular_rate
            V[:3] = init.RT @ ((-k * s) * self.a + (k * c) * self.b)
        return pose, V

    def poses_and_velocities(self, times, initial):
        init = _initial(self, initial)
        t = np.asarray(times, dtype=float)
        tau = np.minimum(t, self.duration)
        phase = self.angular_rate * tau
        c, s = np.cos(phase)[:, None], np.sin(phase)[:, None]
        R = _rotations(self.spin, tau) @ init.R
        H = np.zeros((len(t), 4, 4))
        H[:, :3, :3] = R
        H[:, :3, 3] = init.p + self.radius * ((c - 1.0) * self.a + s * self.b)
        H[:, 3, 3] = 1.0
        k = self.radius * self.angular_rate
        v = (-k * s) * self.a + (k * c) * self.b
        V = np.zeros((len(t), 6))
        V[:, :3] = np.einsum("ti,tij->tj", v, R)  # R^T v per row
        V[:, 3:] = self.spin @ R
        V[t >= self.duration] = 0.0
        return H, V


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
