"""pbvs_redundant.vision: intrinsics, markers, the rendered eye camera and the marker detector.

The rendering tests need an OpenGL backend (EGL or OSMesa); they are skipped, with
``check_gl``'s reason, on a machine where none starts.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest

mujoco = pytest.importorskip("mujoco")
cv2 = pytest.importorskip("cv2")

from pbvs_redundant.camera import PinholeCamera  # noqa: E402
from pbvs_redundant.exceptions import ConfigError, ModelError, PbvsError  # noqa: E402
from pbvs_redundant.vision import (  # noqa: E402
    MARKER_FAMILIES,
    CameraRenderer,
    Intrinsics,
    Marker,
    MarkerDetector,
    RenderingError,
    add_eye_camera,
    add_lights,
    add_marker,
    add_occluder,
    check_gl,
    park,
    set_mocap_pose,
)

#: The package's default lens, and a pixel that gives a 48 x 37 deg view at 640 x 480.
FOCAL_LENGTH = 0.01
PIXEL_SIZE = 1.4e-5
RESOLUTION = (640, 480)
MARKER = Marker("tag36h11", 0, 0.1)
#: Corner errors against the ideal projection [px] the detector must meet.
MEDIAN_ERROR, MAX_ERROR = 0.3, 1.0
#: The camera's world pose in the rendered scenes (any pose: the marker is placed relative to it).
WORLD_CAMERA = pin.SE3(pin.rpy.rpyToMatrix(0.3, -0.2, 1.1), np.array([0.4, -0.3, 0.9]))
#: The "-z" camera frame is the "+z" one turned by pi about x.
FLIP = pin.SE3(np.diag([1.0, -1.0, -1.0]), np.zeros(3))


# ---------------------------------------------------------------------------- helpers
def facing_poses(intrinsics: Intrinsics, marker: Marker, count: int, seed: int, margin: float = 8.0):
    """Object poses g_co in a "+z" camera frame: marker 0.35-0.7 m ahead, facing the camera,
    tilted up to 35 deg about a random axis, spun at random, and inside the image (the whole
    board, ``margin`` px from the edges)."""
    rng = np.random.default_rng(seed)
    camera = intrinsics.pinhole()
    half = 0.5 * marker.outer_size
    board = np.array([[-half, half, 0.0], [half, half, 0.0], [half, -half, 0.0], [-half, -half, 0.0]])
    poses = []
    while len(poses) < count:
        depth = rng.uniform(0.35, 0.7)
        axis = np.append(rng.normal(size=2), 0.0)
        tilt = np.radians(rng.uniform(0.0, 35.0)) * axis / np.linalg.norm(axis)
        spin = np.array([0.0, 0.0, rng.uniform(-np.pi, np.pi)])
        rotation = pin.exp3(tilt) @ FLIP.rotation @ pin.exp3(spin)
        reach = 0.6 * 0.5 * intrinsics.sensor_size * depth / intrinsics.focal_length
        pose = pin.SE3(rotation, np.append(rng.uniform(-1.0, 1.0, 2) * reach, depth))
        uv = intrinsics.to_pixels(camera.project_pose(pose, board))
        if np.all(uv >= margin) and np.all(uv <= np.array(intrinsics.resolution) - 1 - margin):
            poses.append(pose)
    return poses


class Bench:
    """A marker, a "+z" and a "-z" eye camera at the same place, lights and an occluder."""

    def __init__(self, resolution=RESOLUTION, pixel_size=PIXEL_SIZE):
        self.cameras = {axis: Intrinsics(FOCAL_LENGTH, pixel_size, resolution, axis) for axis in ("+z", "-z")}
        spec = mujoco.MjSpec()
        add_marker(spec, MARKER, name="target")
        for axis, intrinsics in self.cameras.items():
            add_eye_camera(spec, intrinsics, name=f"eye{axis}")
        add_lights(spec)
        add_occluder(spec, [0.2, 0.2, 0.01], name="occluder")
        self.model = spec.compile()
        self.data = mujoco.MjData(self.model)
        set_mocap_pose(self.model, self.data, "eye+z", WORLD_CAMERA)
        set_mocap_pose(self.model, self.data, "eye-z", WORLD_CAMERA * FLIP)
        self.renderers = {axis: CameraRenderer(self.model, i, camera=f"eye{axis}") for axis, i in self.cameras.items()}
        self.detectors = {axis: MarkerDetector(MARKER, i) for axis, i in self.cameras.items()}

    def show(self, object_pose: pin.SE3) -> None:
        """Put the marker at g_co (in the "+z" camera frame)."""
        set_mocap_pose(self.model, self.data, "target", WORLD_CAMERA * object_pose)

    def detect(self, axis: str):
        return self.detectors[axis].detect(self.renderers[axis].render(self.data))

    def close(self):
        for renderer in self.renderers.values():
            renderer.close()


@pytest.fixture(scope="module")
def gl():
    try:
        return check_gl()
    except RenderingError as exc:
        pytest.skip(f"no OpenGL renderer: {exc}")


@pytest.fixture(scope="module")
def bench(gl):
    bench = Bench()
    yield bench
    bench.close()


# ---------------------------------------------------------------------------- intrinsics
@pytest.mark.parametrize("axis", ["+z", "-z"])
def test_intrinsics_round_trip_and_image_corners(axis):
    intrinsics = Intrinsics(FOCAL_LENGTH, PIXEL_SIZE, RESOLUTION, axis)
    rng = np.random.default_rng(3)
    features = rng.uniform(-1.0, 1.0, (50, 2)) * 0.5 * intrinsics.sensor_size
    np.testing.assert_allclose(intrinsics.from_pixels(intrinsics.to_pixels(features)), features, rtol=0, atol=1e-18)
    uv = rng.uniform(0.0, 640.0, (50, 2))
    np.testing.assert_allclose(intrinsics.to_pixels(intrinsics.from_pixels(uv)), uv, rtol=0, atol=1e-10)
    # Pixel centres at integers: the optical axis is the image centre, the sensor's edges the
    # outer edges of the border pixels; the image's top left is where the camera frame's x is
    # negative and its y is negative ("+z", y down) or positive ("-z", y up).
    width, height = RESOLUTION
    np.testing.assert_allclose(intrinsics.to_pixels(np.zeros((1, 2))), [[width / 2 - 0.5, height / 2 - 0.5]])
    half = 0.5 * intrinsics.sensor_size
    top_left = np.array([[-half[0], -half[1] if axis == "+z" else half[1]]])
    np.testing.assert_allclose(intrinsics.to_pixels(top_left), [[-0.5, -0.5]], atol=1e-9)
    np.testing.assert_allclose(intrinsics.to_pixels(-top_left), [[width - 0.5, height - 0.5]], atol=1e-9)


@pytest.mark.parametrize("axis", ["+z", "-z"])
def test_intrinsics_agree_with_pinhole_camera_and_opencv(axis):
    intrinsics = Intrinsics(FOCAL_LENGTH, PIXEL_SIZE, RESOLUTION, axis)
    sign = 1.0 if axis == "+z" else -1.0
    rng = np.random.default_rng(4)
    points = np.column_stack([rng.uniform(-0.1, 0.1, (20, 2)), sign * rng.uniform(0.3, 1.0, 20)])
    features = PinholeCamera(FOCAL_LENGTH, axis).project(points)
    np.testing.assert_allclose(intrinsics.project(points), intrinsics.to_pixels(features))
    opencv = points @ intrinsics.opencv_rotation.T
    projected, _ = cv2.projectPoints(opencv, np.zeros(3), np.zeros(3), intrinsics.camera_matrix, None)
    np.testing.assert_allclose(intrinsics.project(points), projected.reshape(-1, 2), rtol=0, atol=1e-9)
    assert np.tan(np.radians(intrinsics.fovy) / 2) * FOCAL_LENGTH == pytest.approx(0.5 * RESOLUTION[1] * PIXEL_SIZE)


@pytest.mark.parametrize(
    "kwargs, key",
    [
        ({"resolution": (640,)}, "camera.resolution"),
        ({"resolution": (640, 0)}, "camera.resolution"),
        ({"resolution": (640.5, 480)}, "camera.resolution"),
        ({"pixel_size": 0.0}, "camera.pixel_size"),
        ({"pixel_size": float("nan")}, "camera.pixel_size"),
        ({"pixel_size": "1e-5"}, "camera.pixel_size"),
        ({"focal_length": -0.01}, "camera.focal_length"),
        ({"optical_axis": "x"}, "camera.optical_axis"),
    ],
)
def test_bad_intrinsics_name_their_key(kwargs, key):
    args = {"focal_length": FOCAL_LENGTH, "pixel_size": PIXEL_SIZE, "resolution": RESOLUTION, **kwargs}
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        Intrinsics(**args)


# ---------------------------------------------------------------------------- markers
def test_unknown_family_names_the_key_and_the_families():
    with pytest.raises(ConfigError) as info:
        Marker("tag99h1", 0, 0.1)
    assert isinstance(info.value, PbvsError) and isinstance(info.value, ValueError)
    message = str(info.value)
    assert "target.marker.family" in message and "'tag99h1'" in message
    for family in ("tag36h11", "aruco_4x4_50", "aruco_original"):
        assert family in message


@pytest.mark.parametrize("marker_id", [-1, 587, 1.5, True])
def test_id_out_of_range_names_the_key_and_the_range(marker_id):
    with pytest.raises(ConfigError, match=r"target\.marker\.id.*0 to 586"):
        Marker("tag36h11", marker_id, 0.1)


def test_bad_size_names_the_key():
    with pytest.raises(ConfigError, match=r"target\.marker\.size"):
        Marker("tag36h11", 0, 0.0)


def test_families_include_apriltag_and_aruco():
    assert {
        "tag36h11",
        "tag25h9",
        "tag16h5",
        "aruco_4x4_50",
        "aruco_5x5_100",
        "aruco_6x6_250",
        "aruco_original",
    } <= set(MARKER_FAMILIES)


@pytest.mark.parametrize("family", ["tag36h11", "tag16h5", "aruco_4x4_50", "aruco_original"])
def test_texture_is_the_marker_inside_a_white_quiet_zone(family):
    marker = Marker(family, 3, 0.08)
    texture = marker.texture(pixels_per_cell=10)
    cells = marker.cells + 2
    assert texture.shape == (cells * 10, cells * 10, 3) and texture.dtype == np.uint8
    grey = texture[:, :, 0]
    assert np.all(grey[:10] == 255) and np.all(grey[-10:] == 255) and np.all(grey[:, :10] == 255)
    assert np.all(grey[10:20, 10:-10] == 0)  # the black border, one cell wide
    assert marker.outer_size == pytest.approx(0.08 * cells / marker.cells)
    # The texture alone decodes as the marker, with its corners where corners() says.
    detector = MarkerDetector(marker, Intrinsics(0.01, 1e-5, texture.shape[1::-1]))
    found = detector.detect(texture)
    assert found.found
    scale = texture.shape[0] / marker.outer_size  # px per m; image rows go along -y
    expected = np.column_stack([marker.corners()[:, 0], -marker.corners()[:, 1]]) * scale
    np.testing.assert_allclose(found.pixels, expected + texture.shape[0] / 2 - 0.5, atol=0.05)


# ---------------------------------------------------------------------------- rendering and detection
def test_gl_failure_is_one_line_naming_the_backend_and_the_packages():
    # An unknown backend fails on every machine (mujoco refuses it as it is imported).
    env = dict(os.environ, MUJOCO_GL="no-such-backend")
    script = (
        "try:\n"
        "    from pbvs_redundant.vision import check_gl\n"
        "    check_gl()\n"
        "except Exception as exc:\n"
        "    print(type(exc).__name__, exc)\n"
    )
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)
    message = out.stdout.strip()
    assert message.startswith("RenderingError ") and "\n" not in message, message
    for needed in ("MUJOCO_GL='no-such-backend'", "libegl1 libgl1-mesa-dri", "libosmesa6"):
        assert needed in message


def test_image_is_upright_and_corners_in_order(bench):
    # The marker up and to the left of the optical axis ("+z": x right, y down), upright.
    bench.show(pin.SE3(FLIP.rotation, np.array([-0.08, -0.05, 0.5])))
    image = bench.renderers["+z"].render(bench.data)
    assert image.shape == (480, 640, 3) and image.dtype == np.uint8
    rows, cols = np.nonzero(image[:, :, 0] > 128)  # the white quiet zone
    assert rows.mean() < 240 and cols.mean() < 320
    found = bench.detectors["+z"].detect(image)
    assert found.found
    # Upright and seen from the front: corners 0-3 are top left, top right, bottom right, bottom left.
    u, v = found.pixels.T
    assert u[0] < u[1] and u[3] < u[2] and v[0] < v[3] and v[1] < v[2]


def test_detection_accuracy_against_the_ideal_projection(bench):
    intrinsics = bench.cameras["+z"]
    camera = intrinsics.pinhole()
    errors = []
    for pose in facing_poses(intrinsics, MARKER, count=24, seed=0):
        bench.show(pose)
        found = bench.detect("+z")
        assert found.found, f"marker not found at {pose}"
        ideal = intrinsics.to_pixels(camera.project_pose(pose, MARKER.corners()))
        errors.append(np.linalg.norm(found.pixels - ideal, axis=1))
    errors = np.concatenate(errors)
    median, worst = float(np.median(errors)), float(errors.max())
    print(f"corner error over {errors.size} corners: median {median:.4f} px, max {worst:.4f} px")
    assert median <= MEDIAN_ERROR and worst <= MAX_ERROR, f"median {median:.4f} px, max {worst:.4f} px"


def test_accuracy_holds_with_pixel_noise_and_dim_light(bench):
    intrinsics = bench.cameras["+z"]
    camera = intrinsics.pinhole()
    rng = np.random.default_rng(5)
    errors = []
    for pose in facing_poses(intrinsics, MARKER, count=12, seed=2):
        bench.show(pose)
        image = bench.renderers["+z"].render(bench.data).astype(float)
        # A third of the light, and noise of 5 grey levels: a signal-to-noise ratio of 15.
        noisy = np.clip(np.rint(0.3 * image + rng.normal(0.0, 5.0, image.shape)), 0, 255).astype(np.uint8)
        found = bench.detectors["+z"].detect(noisy)
        assert found.found
        errors.append(
            np.linalg.norm(found.pixels - intrinsics.to_pixels(camera.project_pose(pose, MARKER.corners())), axis=1)
        )
    errors = np.concatenate(errors)
    assert np.median(errors) <= MEDIAN_ERROR and errors.max() <= MAX_ERROR, errors


def test_both_optical_axes_give_the_pinhole_features(bench):
    for pose in facing_poses(bench.cameras["+z"], MARKER, count=6, seed=1):
        bench.show(pose)
        features = {}
        for axis, intrinsics in bench.cameras.items():
            found = bench.detect(axis)
            assert found.found
            object_pose = pose if axis == "+z" else FLIP * pose  # g_co in that camera's frame
            expected = PinholeCamera(FOCAL_LENGTH, axis).project_pose(object_pose, MARKER.corners())
            np.testing.assert_allclose(found.features, expected, rtol=0, atol=MAX_ERROR * PIXEL_SIZE)
            np.testing.assert_allclose(found.features, intrinsics.from_pixels(found.pixels))
            features[axis] = found.features
        # The same image: the "-z" frame's y is the "+z" frame's -y.
        np.testing.assert_allclose(features["-z"], features["+z"] * [1.0, -1.0], rtol=0, atol=1e-9)


def test_occluded_marker_is_not_found_and_is_found_once_the_occluder_is_parked(bench):
    pose = pin.SE3(FLIP.rotation, np.array([0.0, 0.0, 0.5]))
    bench.show(pose)
    between = pin.SE3(FLIP.rotation, np.array([0.0, 0.0, 0.3]))
    set_mocap_pose(bench.model, bench.data, "occluder", WORLD_CAMERA * between)
    hidden = bench.detect("+z")
    assert not hidden.found
    assert hidden.pixels.shape == (4, 2) and np.all(np.isnan(hidden.pixels)) and np.all(np.isnan(hidden.features))
    park(bench.model, bench.data, "occluder")
    assert bench.detect("+z").found


def test_near_clip_is_the_renderers_not_the_models(bench):
    # The parked occluder makes MuJoCo's own near plane (znear x extent) 0.1 m; the eye camera
    # still draws an occluder 5 cm in front of it.
    assert bench.model.vis.map.znear * bench.model.stat.extent > 0.05
    bench.show(pin.SE3(FLIP.rotation, np.array([0.0, 0.0, 0.5])))
    set_mocap_pose(bench.model, bench.data, "occluder", WORLD_CAMERA * pin.SE3(np.eye(3), np.array([0, 0, 0.05])))
    assert not bench.detect("+z").found
    park(bench.model, bench.data, "occluder")
    assert bench.detect("+z").found


def test_configure_gl_picks_a_working_backend_when_none_is_set(gl):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    script = (
        "import os\n"
        "import mujoco\n"  # imported first, as a physics module would: the choice must still hold
        "from pbvs_redundant.vision import check_gl, configure_gl\n"
        "print(configure_gl(), os.environ['MUJOCO_GL'], check_gl())\n"
    )
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=300)
    chosen, environment, checked = out.stdout.split()
    assert chosen in ("egl", "osmesa") and environment == chosen and checked == chosen


def test_other_ids_of_the_family_are_ignored(gl):
    intrinsics = Intrinsics(FOCAL_LENGTH, PIXEL_SIZE, RESOLUTION)
    spec = mujoco.MjSpec()
    add_marker(spec, Marker("tag36h11", 1, 0.1))
    add_eye_camera(spec, intrinsics)
    model = spec.compile()
    data = mujoco.MjData(model)
    set_mocap_pose(model, data, "target", pin.SE3(FLIP.rotation, np.array([0.0, 0.0, 0.5])))
    with CameraRenderer(model, intrinsics) as renderer:
        image = renderer.render(data)
    assert MarkerDetector(Marker("tag36h11", 1, 0.1), intrinsics).detect(image).found
    assert not MarkerDetector(MARKER, intrinsics).detect(image).found


def test_renderer_refuses_a_camera_that_does_not_match(gl):
    intrinsics = Intrinsics(FOCAL_LENGTH, PIXEL_SIZE, RESOLUTION)
    spec = mujoco.MjSpec()
    add_eye_camera(spec, intrinsics)
    model = spec.compile()
    with pytest.raises(ModelError, match="no camera 'nose'"):
        CameraRenderer(model, intrinsics, camera="nose")
    with pytest.raises(ModelError, match="fovy"):
        CameraRenderer(model, Intrinsics(FOCAL_LENGTH, 2 * PIXEL_SIZE, RESOLUTION))
    with pytest.raises(ModelError, match="camera.resolution"):
        CameraRenderer(model, Intrinsics(FOCAL_LENGTH, PIXEL_SIZE / 2, (1280, 960)))


def test_set_mocap_pose_refuses_a_body_that_is_not_mocap():
    spec = mujoco.MjSpec()
    spec.worldbody.add_body(name="fixed")
    add_occluder(spec, 0.1, name="box")
    model = spec.compile()
    with pytest.raises(ModelError, match=r"'fixed' is not a mocap body.*\['box'\]"):
        set_mocap_pose(model, mujoco.MjData(model), "fixed", pin.SE3.Identity())
