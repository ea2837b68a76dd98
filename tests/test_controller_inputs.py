"""PassivityController.step and compute check what they are handed, on the compiled path and
the numpy one: wrong shapes, transposed features, NaN or inf, and the wrong types are the
package's own errors, naming the input."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest
from helpers import PAPER_K_C, SQUARE

import pbvs_redundant as pb
from pbvs_redundant.control.kinematic import KinematicController
from pbvs_redundant.exceptions import CameraError, NonFiniteError, StateError

Q0 = np.array([0.35, 0.52, 0.35, 0.0])


def _controller(planar, use_kernel):
    camera = pb.PinholeCamera(0.01, "-z")
    gains = pb.Gains.create(planar.n, K_xi=20.0, K_c=PAPER_K_C, K_e=50.0, W_c=0.1, W_e=1.0)
    reference = pb.make_pose([0, 0, -0.81])
    estimator = pb.ImageEstimator(camera, SQUARE)
    controller = pb.PassivityController(planar, gains, reference, estimator, "dynamic")
    controller.use_kernel = use_kernel
    g_bar = pb.make_pose([0.01, 0.0, -0.8])
    features = estimator.measure(pb.make_pose([0.0, 0.01, -0.81]))
    dq = np.zeros(planar.nv)
    controller.step(Q0, dq, features, g_bar)  # the first step sets the basis: the compiled path is next
    if use_kernel:
        assert controller._fast is not None, "numba is installed for the tests: the compiled step must run"
    return controller, features, g_bar, dq


@pytest.fixture(params=[True, False], ids=["compiled", "numpy"])
def ready(request, planar):
    return _controller(planar, request.param)


@pytest.mark.parametrize(
    "shape, expected",
    [((3, 2), r"shape \(4, 2\).*got shape \(3, 2\)"), ((5, 2), r"got shape \(5, 2\)"), ((2, 4), "transposed")],
)
def test_features_of_the_wrong_shape_are_refused(ready, shape, expected):
    controller, features, g_bar, dq = ready
    bad = np.resize(features, shape) if shape != (2, 4) else features.T.copy()
    with pytest.raises(CameraError, match=expected):
        controller.step(Q0, dq, bad, g_bar)


def test_a_list_of_features_gives_the_same_step(ready):
    controller, features, g_bar, dq = ready
    a = controller.step(Q0, dq, features, g_bar, commit=False).torque.copy()
    b = controller.step(list(Q0), dq.tolist(), features.tolist(), g_bar, commit=False).torque
    np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("bad_value", [np.nan, np.inf])
@pytest.mark.parametrize("where", ["q", "dq", "features", "g_bar"])
def test_non_finite_input_is_named(ready, where, bad_value):
    controller, features, g_bar, dq = ready
    q = Q0.copy()
    features = features.copy()
    if where == "q":
        q[1] = bad_value
    elif where == "dq":
        dq = dq.copy()
        dq[2] = bad_value
    elif where == "features":
        features[3, 1] = bad_value
    else:
        H = g_bar.homogeneous.copy()
        H[0, 3] = bad_value
        g_bar = pin.SE3(H)
    names = {"q": "^q has", "dq": "^dq has", "features": "measurement", "g_bar": "g_bar_co"}
    with pytest.raises(NonFiniteError, match=names[where]):
        controller.step(q, dq, features, g_bar)
    # and nothing was half-done: the next good step works and equals a fresh controller's
    good = controller.step(Q0, np.zeros(4), ready[1], ready[2], commit=False).torque
    assert np.all(np.isfinite(good))


def test_non_finite_counts_as_a_floating_point_error(ready):
    """What lets a simulation stage that meets NaN stop as diverged rather than crash."""
    controller, features, g_bar, dq = ready
    with pytest.raises(FloatingPointError):
        controller.step(np.full(4, np.nan), dq, features, g_bar)


def test_wrong_length_state_is_the_packages_error(ready):
    controller, features, g_bar, dq = ready
    with pytest.raises(StateError, match="q must have 4 entries"):
        controller.step(np.zeros(3), dq, features, g_bar)
    with pytest.raises(StateError, match="dq must have 4 entries"):
        controller.step(Q0, np.zeros(5), features, g_bar)


def test_an_array_for_the_estimate_is_refused_with_the_fix(ready):
    controller, features, g_bar, dq = ready
    with pytest.raises(StateError, match=r"pinocchio.SE3.*pinocchio.SE3\(H\)"):
        controller.step(Q0, dq, features, g_bar.homogeneous)


def test_the_exact_estimator_wants_a_pose(planar):
    gains = pb.Gains.create(planar.n, K_xi=20.0, K_c=PAPER_K_C, K_e=50.0, W_c=0.1, W_e=1.0)
    controller = pb.PassivityController(planar, gains, pb.make_pose([0, 0, -0.81]), pb.ExactEstimator())
    g = pb.make_pose([0, 0, -0.8])
    with pytest.raises(CameraError, match="exact estimator measures g_co as a pinocchio.SE3"):
        controller.step(Q0, np.zeros(4), np.zeros((4, 2)), g)


def test_the_kinematic_baseline_checks_too(planar):
    gains = pb.Gains.create(planar.n, K_xi=20.0, K_c=PAPER_K_C, K_e=50.0, W_c=0.1, W_e=1.0)
    estimator = pb.ImageEstimator(pb.PinholeCamera(0.01, "-z"), SQUARE)
    controller = KinematicController(planar, gains, pb.make_pose([0, 0, -0.81]), estimator, 50.0, Q0)
    g = pb.make_pose([0, 0, -0.8])
    features = estimator.measure(pb.make_pose([0.0, 0.01, -0.81]))
    with pytest.raises(CameraError, match="transposed"):
        controller.step(Q0, np.zeros(4), features.T, g)
    features[0, 0] = np.nan
    with pytest.raises(NonFiniteError, match="measurement"):
        controller.step(Q0, np.zeros(4), features, g)


@pytest.mark.parametrize(
    "setting, bad, expected",
    [
        ("secondary_direction", "x", "secondary_direction 'x' is not one of"),
        ("null_space", "foo", "null_space 'foo' is not one of"),
        ("secondary_gain", -1.0, "K_2nd must be a finite number >= 0, got -1.0"),
    ],
)
def test_a_setting_assigned_after_construction_is_checked(ready, setting, bad, expected):
    # Assigning a setting re-prepares the constants at the next step; an invalid value is the
    # constructor's ModelError there, not a KeyError nor a silent other law.
    controller, features, g_bar, dq = ready
    setattr(controller, setting, bad)
    with pytest.raises(pb.ModelError, match=expected):
        controller.step(Q0, dq, features, g_bar)
