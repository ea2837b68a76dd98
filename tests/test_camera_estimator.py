import numpy as np
import pinocchio as pin
import pytest
from helpers import SQUARE

import pbvs_redundant as pb


@pytest.mark.parametrize("axis", ["+z", "-z"])
def test_image_jacobian_matches_finite_difference(axis):
    cam = pb.PinholeCamera(0.01, axis)
    s = 1.0 if axis == "+z" else -1.0
    cMo = pb.make_pose([0.05, -0.02, s * 0.7], [0.1, -0.2, 0.3])
    Jf = cam.image_jacobian(cMo, np.array(SQUARE))
    eps = 1e-7
    for i in range(6):
        d = np.zeros(6)
        d[i] = eps
        fp = cam.project_pose(cMo * pin.exp6(d), np.array(SQUARE)).reshape(-1)
        fm = cam.project_pose(cMo * pin.exp6(-d), np.array(SQUARE)).reshape(-1)
        assert np.allclose((fp - fm) / (2 * eps), Jf[:, i], atol=1e-8)


def test_projection_convention():
    cam = pb.PinholeCamera(0.02, "-z")
    f = cam.project(np.array([[0.1, 0.2, -0.5]]))
    assert np.allclose(f, [[0.02 * 0.1 / 0.5, 0.02 * 0.2 / 0.5]])


def test_linear_estimate_is_first_order_and_gauss_newton_exact():
    cam = pb.PinholeCamera(0.01, "-z")
    g_bar = pb.make_pose([0, 0, -0.81])
    errors = []
    for scale in [1e-2, 5e-3]:
        g_ee = pin.exp6(scale * np.array([1.0, -0.5, 0.3, 0.2, -0.4, 1.0]))
        g_co = g_bar * g_ee
        f = cam.project_pose(g_co, np.array(SQUARE))
        est = pb.ImageEstimator(cam, SQUARE).error_pose(f, g_bar)
        errors.append(np.linalg.norm(pin.log6(est.inverse() * g_ee).vector))
        exact = pb.ImageEstimator(cam, SQUARE, iterations=10).error_pose(f, g_bar)
        assert np.linalg.norm(pin.log6(exact.inverse() * g_ee).vector) < 1e-9
    assert errors[1] < 0.35 * errors[0]  # halving the error quarters the linearization error


@pytest.mark.parametrize(
    "points, match",
    [
        (SQUARE[:3], "at least 4 feature points"),
        ([[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]], "collinear"),
        ([[0, 0, 0], [0, 0, 0], [0.1, 0.1, 0], [0.1, 0, 0]], "coincide"),
        ([[0, 0], [1, 1], [1, 0], [0, 1]], r"\[x, y, z\] triples"),
    ],
)
def test_bad_feature_points(points, match):
    with pytest.raises(pb.CameraError, match=match):
        pb.ImageEstimator(pb.PinholeCamera(0.01), points)


def test_bad_camera_and_views():
    with pytest.raises(pb.CameraError, match="focal_length must be a positive"):
        pb.PinholeCamera(-1.0)
    with pytest.raises(pb.CameraError, match="optical_axis must be one of"):
        pb.PinholeCamera(0.01, "x")
    cam = pb.PinholeCamera(0.01, "+z", image_size=[0.004, 0.004])
    with pytest.raises(pb.CameraError, match="behind the camera"):
        cam.check_view(pb.make_pose([0, 0, -0.5]), np.array(SQUARE))
    with pytest.raises(pb.CameraError, match="outside the image"):
        cam.check_view(pb.make_pose([0.5, 0, 0.5]), np.array(SQUARE))


def test_feature_points_are_public_for_the_compiled_plan():
    # PassivityController packs the points (homogeneous, -[p]x) into the compiled plan through
    # this property, not the estimator's private attribute.
    est = pb.ImageEstimator(pb.PinholeCamera(0.01), SQUARE)
    pts = est.feature_points
    np.testing.assert_array_equal(pts.homogeneous[:, :3], est.points)
    assert pts.minus_skew.shape == (len(SQUARE), 3, 3)
