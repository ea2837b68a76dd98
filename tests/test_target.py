"""The target (target.py): its motions against closed forms and finite differences, its feature points."""

import numpy as np
import pinocchio as pin
import pytest
from helpers import SQUARE

import pbvs_redundant as pb
from pbvs_redundant.experiments.build import build_motion
from pbvs_redundant.target import check_feature_points

START = pb.make_pose([0.4, -0.1, 0.6], [0.3, -0.2, 0.5])


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _fd_body_velocity(motion, t, initial, h=1e-6):
    """V^ = g^-1 dg/dt from a central difference of the 4x4 pose matrices (no log map)."""
    H = motion.pose(t, initial).homogeneous
    dH = (motion.pose(t + h, initial).homogeneous - motion.pose(t - h, initial).homogeneous) / (2 * h)
    X = np.linalg.inv(H) @ dH
    return np.r_[X[:3, 3], X[2, 1], X[0, 2], X[1, 0]]


def _assert_batch_matches(motion, times, initial):
    """poses_and_velocities at many times equals pose and body_velocity at each."""
    H, V = motion.poses_and_velocities(np.array(times), initial)
    assert H.shape == (len(times), 4, 4) and V.shape == (len(times), 6)
    for i, t in enumerate(times):
        pose, velocity = motion.pose_and_velocity(t, initial)
        assert np.allclose(H[i], motion.pose(t, initial).homogeneous, atol=1e-12), t
        assert np.allclose(pose.homogeneous, H[i], atol=1e-12), t
        assert np.allclose(V[i], motion.body_velocity(t, initial), atol=1e-12), t
        assert np.allclose(velocity, V[i], atol=1e-12), t


# ------------------------------------------------------------------------------ line
def test_line_pose_is_the_hand_integrated_closed_form():
    """dp/dt = v and dR/dt = w^ R (world frame), w = 0.5 about z: p0 + v t and Rz(0.5 t) R0, until T."""
    v = np.array([0.02, -0.04, 0.01])
    motion = pb.LineMotion(v, [0.0, 0.0, 0.5], duration=2.0)
    for t in (0.0, 0.3, 1.7, 2.0):
        g = motion.pose(t, START)
        assert np.allclose(g.translation, START.translation + v * t, atol=1e-15)
        assert np.allclose(g.rotation, _rz(0.5 * t) @ START.rotation, atol=1e-14)
    for t in (2.0 + 1e-9, 3.0, 100.0):  # at rest where it stopped
        g = motion.pose(t, START)
        assert np.allclose(g.translation, START.translation + 2.0 * v, atol=1e-15)
        assert np.allclose(g.rotation, _rz(1.0) @ START.rotation, atol=1e-14)
        assert np.array_equal(motion.body_velocity(t, START), np.zeros(6))


def test_line_rotating_about_x_and_translating_without_rotation():
    turning = pb.LineMotion([0.0, 0.0, 0.0], [-0.8, 0.0, 0.0])
    assert np.allclose(turning.pose(1.5, START).rotation, _rx(-1.2) @ START.rotation, atol=1e-14)
    sliding = pb.LineMotion([0.1, 0.0, -0.2])
    g, V = sliding.pose_and_velocity(2.0, START)
    assert np.allclose(g.translation, START.translation + [0.2, 0.0, -0.4])
    assert np.array_equal(g.rotation, START.rotation)
    # Body velocity of a pure translation: the world velocity seen in the object frame, R0^T v.
    assert np.allclose(V, np.r_[START.rotation.T @ [0.1, 0.0, -0.2], 0.0, 0.0, 0.0], atol=1e-15)


@pytest.mark.parametrize("angular_velocity", [[0.0, 0.0, 0.0], [0.3, -0.6, 0.9]])
def test_line_body_velocity_is_the_derivative_of_its_pose(angular_velocity):
    motion = pb.LineMotion([0.05, 0.02, -0.03], angular_velocity, duration=4.0)
    for t in (0.1, 1.3, 3.9):
        assert np.allclose(motion.body_velocity(t, START), _fd_body_velocity(motion, t, START), atol=1e-8)
    _assert_batch_matches(motion, [0.0, 0.7, 3.99, 4.0, 5.0], START)


def test_line_duration_must_be_positive():
    for bad in (0.0, -1.0, float("nan")):
        with pytest.raises(pb.ConfigError, match="line motion duration must be positive"):
            pb.LineMotion([0.1, 0, 0], duration=bad)


# ------------------------------------------------------------------------------ circle
def test_circle_runs_on_its_circle_from_the_start_point():
    """axis z, start direction x, radius r: the centre is p0 - r x; a quarter turn later the
    origin is at p0 + r (-1, 1, 0), half a turn later at p0 - 2 r x."""
    r, rate = 0.05, 2.0
    motion = pb.CircleMotion(r, rate, axis=[0, 0, 1], start_direction=[1, 0, 0])
    p0 = START.translation
    assert np.allclose(motion.pose(0.0, START).translation, p0, atol=1e-15)
    assert np.allclose(motion.pose(0.25 * np.pi, START).translation, p0 + r * np.array([-1.0, 1.0, 0.0]))
    assert np.allclose(motion.pose(0.5 * np.pi, START).translation, p0 - 2 * r * np.array([1.0, 0.0, 0.0]))
    centre = p0 - r * np.array([1.0, 0.0, 0.0])
    for t in np.linspace(0.0, 4.0, 9):
        g = motion.pose(t, START)
        assert np.isclose(np.linalg.norm(g.translation - centre), r)
        assert np.isclose(g.translation[2], p0[2])  # stays in the plane normal to the axis
        assert np.array_equal(g.rotation, START.rotation)  # no spin
        # The speed along the circle is r * rate.
        assert np.isclose(np.linalg.norm(motion.body_velocity(t, START)[:3]), r * rate)


def test_circle_start_direction_is_projected_onto_the_plane_and_axis_normalised():
    tilted = pb.CircleMotion(0.1, 1.0, axis=[0, 0, 2.0], start_direction=[1.0, 0.0, 5.0])
    assert np.allclose(tilted.axis, [0, 0, 1]) and np.allclose(tilted.a, [1, 0, 0])
    assert np.allclose(tilted.b, [0, 1, 0])  # axis x a
    default = pb.CircleMotion(0.1, 1.0, axis=[1, 0, 0])  # x is the axis: the start direction is y
    assert np.allclose(default.a, [0, 1, 0]) and np.isclose(default.a @ default.axis, 0.0)


@pytest.mark.parametrize("spin", [[0.0, 0.0, 0.0], [0.2, -0.4, 0.6]])
def test_circle_body_velocity_is_the_derivative_of_its_pose(spin):
    motion = pb.CircleMotion(0.07, 1.5, axis=[1, 1, 0], spin=spin, duration=3.0)
    for t in (0.05, 1.1, 2.9):
        assert np.allclose(motion.body_velocity(t, START), _fd_body_velocity(motion, t, START), atol=1e-8)
    assert np.array_equal(motion.body_velocity(3.5, START), np.zeros(6))
    assert motion.pose(3.5, START).isApprox(motion.pose(3.0, START), 1e-14)
    _assert_batch_matches(motion, [0.0, 0.4, 2.999, 3.0, 4.0], START)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(radius=0.0), "positive radius and a nonzero axis"),
        (dict(axis=[0, 0, 0]), "positive radius and a nonzero axis"),
        (dict(axis=[0, 0, 1], start_direction=[0, 0, -3]), "parallel to its axis"),
    ],
)
def test_circle_refuses_a_degenerate_circle(kwargs, match):
    args = {"radius": 0.05, "angular_rate": 1.0, **kwargs}
    with pytest.raises(pb.ConfigError, match=match):
        pb.CircleMotion(**args)


# ------------------------------------------------------------------------------ time_scale
def test_time_scale_plays_a_circle_faster():
    """build_motion's law: g_wo(t) of the scaled motion is g_wo(s t) of the given one."""
    spec = {
        "type": "circle",
        "radius": 0.05,
        "angular_rate": 0.8,
        "axis": [0, 1, 1],
        "start_direction": None,
        "spin": [0.1, 0.0, 0.3],
        "duration": 6.0,
    }
    base, fast = build_motion(spec), build_motion({**spec, "time_scale": 3.0})
    assert fast.duration == 2.0
    for t in (0.0, 0.5, 1.9, 2.5):
        assert fast.pose(t, START).isApprox(base.pose(3.0 * t, START), 1e-12)
    assert np.allclose(fast.body_velocity(0.5, START), 3.0 * base.body_velocity(1.5, START))
    assert build_motion({**spec, "duration": None}).duration == np.inf


# ------------------------------------------------------------------------------ static, callable
def test_static_target_stays_put():
    motion = pb.StaticMotion()
    assert motion.pose(5.0, START) is START
    assert np.array_equal(motion.body_velocity(5.0, START), np.zeros(6))
    H, V = motion.poses_and_velocities(np.array([0.0, 1.0, 2.0]), START)
    assert np.array_equal(H, np.stack([START.homogeneous] * 3)) and np.array_equal(V, np.zeros((3, 6)))
    H[0, 0, 0] = 7.0  # writable rows of their own (not a broadcast view)
    assert H[1, 0, 0] == START.homogeneous[0, 0]


def test_callable_displacement_acts_in_the_world_frame():
    """g_wo(t) = D(t) g_wo(0): a world translation D(t) = (v t, I) moves the origin by v t and
    its body velocity, by finite differences, is R0^T v."""
    v = np.array([0.1, -0.2, 0.05])
    motion = pb.CallableMotion(lambda t: pin.SE3(np.eye(3), v * t))
    assert np.allclose(motion.pose(2.0, START).translation, START.translation + 2.0 * v)
    assert np.allclose(motion.pose(2.0, START).rotation, START.rotation)
    for t in (0.0, 0.5):  # t = 0: a one-sided difference
        assert np.allclose(motion.body_velocity(t, START), np.r_[START.rotation.T @ v, 0, 0, 0], atol=1e-7)
    given = pb.CallableMotion(lambda t: pin.SE3.Identity(), body_velocity=lambda t: [1, 2, 3, 4, 5, t])
    assert np.array_equal(given.body_velocity(0.5, START), [1, 2, 3, 4, 5, 0.5])


def test_callable_rotation_about_the_world_origin():
    """D(t) = (Rz(w t), 0) turns the object about the world z axis through the origin."""
    motion = pb.CallableMotion(lambda t: pin.SE3(_rz(0.4 * t), np.zeros(3)))
    g = motion.pose(1.0, START)
    assert np.allclose(g.translation, _rz(0.4) @ START.translation)
    assert np.allclose(g.rotation, _rz(0.4) @ START.rotation)
    assert np.allclose(motion.body_velocity(1.0, START), _fd_body_velocity(motion, 1.0, START), atol=1e-6)


# ------------------------------------------------------------------------------ feature points
def test_feature_points_come_back_as_a_float_array():
    pts = check_feature_points(SQUARE)
    assert pts.dtype == float and pts.shape == (4, 3) and np.array_equal(pts, SQUARE)
    cube = [[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    assert check_feature_points(cube).shape == (8, 3)


@pytest.mark.parametrize(
    "points, match",
    [
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [np.nan, 0, 0]], "non-finite"),
        ([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 1, 1e-9]], "points 2 and 3 coincide"),
        ([[0, 0, 0], [1, 1, 1], [2, 2, 2], [-3, -3, -3]], "collinear"),
        ([0.0, 1.0, 2.0], r"\[x, y, z\] triples, got shape \(3,\)"),
        (SQUARE[:3], "at least 4 feature points .* got 3"),
    ],
)
def test_bad_feature_points_say_what_is_wrong(points, match):
    with pytest.raises(pb.CameraError, match=match):
        check_feature_points(points)
