"""Tests of pbvs_redundant.visualization: the meshcat scene, its HTML export, a real browser.

The exported page is decoded back into meshcat commands (msgpack in base64 data URLs), so
the scene's structure and poses are checked without a browser; one test per robot then
renders the page in headless Chromium and looks at the screenshot.

Set PBVS_SCREENSHOT_DIR to keep the screenshots; PBVS_CHROMIUM to use another binary.
"""

from __future__ import annotations

import base64
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
import urllib.request
from html import unescape
from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import pbvs_redundant as pb

pytest.importorskip(
    "meshcat", reason="meshcat, a dependency of pbvs_redundant, is missing: pip install -e '.[full]'"
)

from pbvs_redundant.visualization import (  # noqa: E402
    DEFAULT_ROBOT_COLOR,
    MeshcatServer,
    SceneViewer,
    ViewerDependencyError,
    export_html,
    external_references,
    plot_feature_trajectories,
    plot_image_plane,
    serve_result,
)
from pbvs_redundant.visualization.scene import XML_NAMESPACES  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PLANAR_URDF = ROOT / "urdf" / "planar4.urdf"
CHROMIUM = os.environ.get("PBVS_CHROMIUM", "/usr/bin/chromium")
POINTS = np.array([[0.05, 0.05, 0.0], [-0.05, 0.05, 0.0], [-0.05, -0.05, 0.0], [0.05, -0.05, 0.0]])
DURATION = 0.05


# ---------------------------------------------------------------------------- runs
class Run:
    """A short simulation and what a viewer needs to draw it."""

    def __init__(self, robot, camera, reference, result, obstacles=()):
        self.robot, self.camera, self.reference = robot, camera, reference
        self.result, self.obstacles = result, list(obstacles)


def _planar_robot(load_visuals=True):
    return pb.Robot.from_urdf(
        PLANAR_URDF, "camera", task_axes=["vx", "vy", "wz"], load_visuals=load_visuals
    )


def _planar_run(robot) -> Run:
    camera = pb.PinholeCamera(0.01, "-z")
    reference = pb.make_pose([0.0, 0.0, -0.81])
    gains = pb.Gains.create(
        4, K_xi=20, K_c=np.array([2, 2, 1, 1, 1, 2]) * 100, K_e=50, W_c=0.1, W_e=1.0
    )
    controller = pb.PassivityController(
        robot,
        gains,
        reference,
        pb.ImageEstimator(camera, POINTS),
        "dynamic",
        pb.PostureObjective(robot, [1.39, -1.57, -0.87, 0.0]),
        2.0,
    )
    walls = [pb.Wall([0.0, 1.6, 0.0], [0.0, -1.0, 0.0], name="wall", size=(2.0, 1.0))]
    sim = pb.Simulation(
        robot,
        controller,
        camera,
        POINTS,
        [0.35, 0.52, 0.35, 0.0],
        pb.make_pose([0.1, -0.05, -0.81], [0, 0, 0.3]),
        pb.make_pose([0.05, 0.0, -0.81], [0, 0, 0.1]),
        motion=pb.LineMotion([0.0, 0.4, 0.0], [0.0, 0.0, 0.5]),
        duration=DURATION,
        dt=1e-3,
        obstacles=walls,
    )
    return Run(robot, camera, reference, sim.run(), walls)


@pytest.fixture(scope="module")
def planar():
    return _planar_run(_planar_robot())


@pytest.fixture(scope="module")
def panda():
    robot = pb.Robot.from_example_robot_data(
        "panda", "panda_hand_tcp", locked_joints=["panda_finger_joint1", "panda_finger_joint2"]
    )
    camera = pb.PinholeCamera(0.01, "+z", image_size=(0.006, 0.0045))
    reference = pb.make_pose([0.0, 0.0, 0.5])
    q0 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
    gains = pb.Gains.create(7, K_xi=5, K_c=[20, 20, 20, 5, 5, 5], K_e=20, W_c=1.0, W_e=1.0)
    controller = pb.PassivityController(
        robot, gains, reference, pb.ExactEstimator(), "dynamic", pb.JointLimitObjective(robot), 1.0
    )
    sim = pb.Simulation(
        robot,
        controller,
        camera,
        POINTS,
        q0,
        pb.make_pose([0.03, -0.02, 0.52], [0.1, 0, 0.2]),
        pb.make_pose([0.0, 0.0, 0.5], [0, 0.05, 0.1]),
        duration=DURATION,
        dt=5e-4,
    )
    return Run(robot, camera, reference, sim.run())


def _export(run: Run, directory: Path, name: str, **kwargs) -> Path:
    path = directory / name
    export_html(
        run.robot, run.result, run.camera, POINTS, run.reference, run.obstacles, path, **kwargs
    )
    return path


@pytest.fixture(scope="module")
def planar_html(planar, tmp_path_factory):
    return _export(planar, tmp_path_factory.mktemp("planar"), "animation.html")


@pytest.fixture(scope="module")
def panda_html(panda, tmp_path_factory):
    return _export(panda, tmp_path_factory.mktemp("panda"), "animation.html")


# ---------------------------------------------------------------------------- decoding a page
_COMMAND = re.compile(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)')


def scene_commands(html: str) -> list[dict]:
    """The meshcat commands a static page replays, decoded."""
    import umsgpack

    return [umsgpack.unpackb(base64.b64decode(data)) for data in _COMMAND.findall(html)]


def objects(commands) -> dict[str, dict]:
    return {c["path"]: c["object"] for c in commands if c["type"] == "set_object"}


def transforms(commands) -> dict[str, np.ndarray]:
    return {
        c["path"]: np.array(c["matrix"]).reshape(4, 4).T
        for c in commands
        if c["type"] == "set_transform"
    }


def animation_clips(commands) -> dict[str, dict]:
    (anim,) = [c for c in commands if c["type"] == "set_animation"]
    return {a["path"]: a["clip"] for a in anim["animations"]}


def track(clip, name) -> tuple[np.ndarray, np.ndarray]:
    """Key times [frames] and values of one track of a clip."""
    (tr,) = [t for t in clip["tracks"] if t["name"] == "." + name]
    return np.array([k["time"] for k in tr["keys"]]), np.array([k["value"] for k in tr["keys"]])


def positions(obj) -> np.ndarray:
    """Vertex positions (n, 3) of a set_object payload."""
    array = obj["geometries"][0]["data"]["attributes"]["position"]["array"]
    return np.frombuffer(array.data, dtype=np.float32).reshape(-1, 3)


P = "/meshcat/pbvs"


# ---------------------------------------------------------------------------- the scene
def test_planar_export_is_self_contained(planar_html):
    html = planar_html.read_text(encoding="utf-8")
    assert external_references(html) == []
    urls = set(re.findall(r"https?://[^\s\"'<>)]*", html))
    assert urls <= set(XML_NAMESPACES), urls - set(XML_NAMESPACES)
    assert "<scriptsrc" not in html.replace(" ", "").lower()


def test_planar_scene_structure(planar, planar_html):
    cmds = scene_commands(planar_html.read_text(encoding="utf-8"))
    objs = objects(cmds)
    for name in ("link1_0", "link2_0", "link3_0", "camera_0"):
        assert f"{P}/robot/visuals/{name}" in objs
    for path in (
        "camera/axes/x",
        "camera/frustum/edges",
        "camera/frustum/faces",
        "camera/reference/outline",
        "target/plate",
        "estimate/plate",
        "camera_path",
        "floor",
        "obstacles/0_wall",
    ):
        assert f"{P}/{path}" in objs, path
    for i in range(len(POINTS)):
        assert f"{P}/target/points/{i}" in objs
        assert f"{P}/estimate/points/{i}" in objs
        assert f"{P}/camera/reference/points/{i}" in objs
    # The robot's colour reaches every link; the ghost is translucent.
    for name in ("link1_0", "camera_0"):
        assert _close_colour(
            objs[f"{P}/robot/visuals/{name}"]["materials"][0]["color"], DEFAULT_ROBOT_COLOR
        )
    assert objs[f"{P}/estimate/plate"]["materials"][0]["opacity"] < 1.0


def test_planar_frustum_follows_the_optical_axis(planar, panda):
    for run, sign in ((planar, -1.0), (panda, 1.0)):
        assert run.camera.sign == sign
    cmds = _live_commands(planar)
    corners = positions(objects(cmds)[f"{P}/camera/frustum/faces"])[1:]
    assert np.all(corners[:, 2] < 0)  # "-z": the planar camera looks down its -z axis
    assert np.allclose(corners[:, 2], -0.81)  # far rectangle at the reference depth


def _live_commands(run: Run) -> list[dict]:
    with SceneViewer(run.robot, run.camera, POINTS, run.reference, run.obstacles) as viewer:
        viewer.display(run.result["q"][0], run.result["g_co"][0], run.result["g_co_est"][0])
        return scene_commands(viewer.static_html())


def test_world_poses_compose_camera_and_object(planar, planar_html):
    """Camera at g_wc(q), target at g_wc g_co, estimate at g_wc g_bar_co; g_d in the camera."""
    res, robot = planar.result, planar.robot
    cmds = scene_commands(planar_html.read_text(encoding="utf-8"))
    clips = animation_clips(cmds)
    for i, frame in ((0, 0.0), (-1, DURATION * 30.0)):
        g_wc = robot.camera_pose(res["q"][i]).homogeneous
        for path, pose in (
            ("camera", g_wc),
            ("target", g_wc @ res["g_co"][i]),
            ("estimate", g_wc @ res["g_co_est"][i]),
        ):
            times, values = track(clips[f"{P}/{path}"], "position")
            k = int(np.argmin(np.abs(times - frame)))
            assert times[k] == pytest.approx(frame)
            assert np.allclose(values[k], pose[:3, 3], atol=1e-12), path
            _, quats = track(clips[f"{P}/{path}"], "quaternion")
            x, y, z, w = quats[k]
            R = pin.Quaternion(w, x, y, z).toRotationMatrix()
            assert np.allclose(R, pose[:3, :3], atol=1e-9), path
    assert np.allclose(transforms(cmds)[f"{P}/camera/reference"], planar.reference.homogeneous)


def test_animation_runs_in_real_time(planar):
    with SceneViewer(planar.robot, planar.camera, POINTS, planar.reference) as viewer:
        anim = viewer.animation(planar.result, fps=30.0)
        fast = viewer.animation(planar.result, fps=30.0, speed=2.0)
    clip = anim.clips[viewer.viewer["pbvs/camera"].path]
    times = np.array(clip.tracks["position"].frames) / clip.fps  # [s] of playback
    assert clip.fps == 30.0
    assert times[0] == 0.0 and times[-1] == pytest.approx(planar.result["t"][-1])
    assert np.all(np.diff(times) <= 1.0 / 30.0 + 1e-12)
    fast_clip = fast.clips[viewer.viewer["pbvs/camera"].path]
    assert fast_clip.tracks["position"].frames[-1] / fast_clip.fps == pytest.approx(times[-1] / 2.0)


def test_robot_without_visual_model_is_drawn_as_cylinders(planar):
    robot = _planar_robot(load_visuals=False)
    assert robot.visual_model is None
    run = Run(robot, planar.camera, planar.reference, planar.result, planar.obstacles)
    cmds = _live_commands(run)
    objs, poses = objects(cmds), transforms(cmds)
    joints = robot.joint_positions(planar.result["q"][0])
    for i in range(len(joints) - 1):
        assert f"{P}/robot/links/{i}" in objs
        M = poses[f"{P}/robot/links/{i}"]
        a, b = joints[i], joints[i + 1]
        # A unit cylinder along y, scaled to the segment and centred on it.
        assert np.linalg.norm(M[:3, 1]) == pytest.approx(max(np.linalg.norm(b - a), 1e-6))
        assert np.allclose(M[:3, 3], 0.5 * (a + b))
    assert _close_colour(objs[f"{P}/robot/links/0"]["materials"][0]["color"], DEFAULT_ROBOT_COLOR)


def _close_colour(packed: int, rgb) -> bool:
    channels = np.array([(packed >> 16) & 255, (packed >> 8) & 255, packed & 255])
    return bool(np.all(np.abs(channels - 255 * np.asarray(rgb[:3])) <= 1.0))


def test_obstacles_default_to_the_result_metadata(planar, tmp_path):
    path = tmp_path / "walls.html"
    export_html(planar.robot, planar.result, planar.camera, POINTS, planar.reference, None, path)
    assert f"{P}/obstacles/0_wall" in objects(scene_commands(path.read_text(encoding="utf-8")))


def test_panda_export_is_self_contained(panda, panda_html):
    html = panda_html.read_text(encoding="utf-8")
    assert external_references(html) == []
    cmds = scene_commands(html)
    objs = objects(cmds)
    meshes = [p for p in objs if p.startswith(f"{P}/robot/visuals/")]
    assert len(meshes) == len(panda.robot.visual_model.geometryObjects)
    clips = animation_clips(cmds)
    assert all(m in clips for m in meshes)
    # With the image size, the frustum's far rectangle is the image seen at the reference depth.
    corners = positions(objs[f"{P}/camera/frustum/faces"])[1:]
    assert np.allclose(
        np.abs(corners[:, :2]), [0.003 / 0.01 * 0.5, 0.00225 / 0.01 * 0.5], atol=1e-6
    )
    assert np.all(corners[:, 2] > 0)


def test_external_references_finds_fetchable_urls():
    assert external_references('<script src="https://cdn.example.org/three.js"></script>')
    assert external_references("<link href='//fonts.example.com/a.css'>")
    assert external_references("fetch('http://example.com/x.json')")
    assert external_references('e.createElementNS("http://www.w3.org/1999/xhtml","a")') == []
    assert external_references("x = a // comment about example.com\n") == []


def test_missing_meshcat_says_how_to_reinstall(planar, monkeypatch):
    monkeypatch.setitem(sys.modules, "meshcat", None)
    with pytest.raises(ViewerDependencyError, match=r"a dependency of pbvs_redundant.*pip install -e '\.\[full\]'"):
        SceneViewer(planar.robot, planar.camera, POINTS, planar.reference)


def test_bad_inputs_are_refused(planar):
    with pytest.raises(pb.ConfigError, match="points"):
        SceneViewer(planar.robot, planar.camera, POINTS[:, :2], planar.reference)
    with pytest.raises(pb.ConfigError, match="loopback"):
        MeshcatServer(host="0.0.0.0")
    with SceneViewer(planar.robot, planar.camera, POINTS, planar.reference) as viewer:
        with pytest.raises(pb.StateError, match="q has shape"):
            viewer.animation(
                {
                    **{k: planar.result[k] for k in ("t", "g_co", "g_co_est")},
                    "q": np.zeros((len(planar.result["t"]), 7)),
                }
            )


# ---------------------------------------------------------------------------- the server
def _listening_addresses(pid: int) -> list[str]:
    """Local addresses (hex, as in /proc/net/tcp*) that process ``pid`` listens on."""
    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        if not os.path.exists(table):
            continue
        with open(table) as fh:
            for line in fh.readlines()[1:]:
                fields = line.split()
                if fields[3] == "0A" and fields[9] in inodes:  # 0A: LISTEN
                    found.append(fields[1].split(":")[0])
    return found


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/net/tcp")
def test_server_listens_on_loopback_only(planar):
    viewer = serve_result(
        planar.result,
        planar.robot,
        planar.camera,
        POINTS,
        planar.reference,
        block=False,
        out=open(os.devnull, "w"),
    )
    try:
        assert viewer.url.startswith("http://127.0.0.1:")
        assert viewer.server.zmq_url.startswith("tcp://127.0.0.1:")
        deadline = time.time() + 10
        while (
            len(addresses := _listening_addresses(viewer.server.process.pid)) < 2
            and time.time() < deadline
        ):
            time.sleep(0.1)
        assert len(addresses) >= 2, addresses  # the web and the ZeroMQ port
        assert set(addresses) == {"0100007F"}, addresses  # 127.0.0.1, never 0.0.0.0 or ::
        with urllib.request.urlopen(viewer.url, timeout=10) as page:
            assert b"MeshCat" in page.read()
    finally:
        viewer.close()
    assert not viewer.server.alive


def test_notebook_snapshot_is_self_contained(planar):
    with SceneViewer(planar.robot, planar.camera, POINTS, planar.reference) as viewer:
        viewer.set_animation(planar.result)
        cell = viewer.render_static(height=300)
    assert "srcdoc=" in cell.data and "height: 300px" in cell.data
    assert external_references(unescape(cell.data.split('srcdoc="', 1)[1])) == []


def test_play_replays_in_real_time(planar):
    with SceneViewer(planar.robot, planar.camera, POINTS, planar.reference) as viewer:
        start = time.perf_counter()
        viewer.play(planar.result, speed=1.0)
        elapsed = time.perf_counter() - start
    assert DURATION <= elapsed < DURATION + 2.0


# ---------------------------------------------------------------------------- image plane
def test_image_plane_with_image_border(panda, tmp_path):
    from matplotlib.patches import Rectangle

    fig = plot_image_plane(panda.result, panda.camera, title="Panda")
    ax = fig.axes[0]
    (border,) = [p for p in ax.patches if isinstance(p, Rectangle)]
    assert border.get_width() == pytest.approx(6.0) and border.get_height() == pytest.approx(
        4.5
    )  # mm
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"true", "estimated", "start", "end", "image border"} <= set(labels)
    # One solid and one dashed trajectory per feature point, plus start and end markers.
    k = len(POINTS)
    assert len([ln for ln in ax.lines if ln.get_linestyle() == "-"]) == k
    assert len([ln for ln in ax.lines if ln.get_linestyle() == "--"]) == k
    fig.savefig(tmp_path / "image_plane.png")


def test_image_plane_without_image_size_uses_the_data_extent(planar):
    fig = plot_image_plane(planar.result, planar.camera, estimate=False, unit="m")
    ax = fig.axes[0]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "data extent (no image size)" in labels and "estimated" not in labels
    f = planar.result["features"].reshape(-1, 2)
    x0, x1 = ax.get_xlim()
    assert x0 < f[:, 0].min() and x1 > f[:, 0].max()


def test_feature_trajectories_check_shapes():
    with pytest.raises(pb.StateError, match=r"\(N, k, 2\)"):
        plot_feature_trajectories(np.zeros((5, 4)))
    with pytest.raises(pb.StateError, match="unit"):
        plot_feature_trajectories(np.zeros((5, 4, 2)), unit="inch")


# ---------------------------------------------------------------------------- a real browser
#: Chromium flags: the issue's headless set plus software WebGL for meshcat's canvas
#: (SwiftShader through ANGLE) and a resolver that fails every host, so the page must
#: render with no network at all.
CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--no-first-run",
    "--disable-component-update",
    "--disable-sync",
    "--disable-quic",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--host-resolver-rules=MAP * ~NOTFOUND",
    "--window-size=1024,768",
)


def screenshot(html: Path, png: Path, budget_ms: int = 5000) -> np.ndarray:
    """Render ``html`` in headless Chromium; the screenshot as an RGB array (768, 1024, 3)."""
    from PIL import Image

    if not os.path.exists(CHROMIUM):
        pytest.skip(
            f"no browser at {CHROMIUM}: install the Debian package chromium "
            "(.ci/install-browser.sh) to run the headless-browser test"
        )
    with tempfile.TemporaryDirectory(prefix="pbvs-chromium-") as profile:
        cmd = [
            CHROMIUM,
            *CHROMIUM_FLAGS,
            f"--user-data-dir={profile}",
            f"--screenshot={png}",
            f"--virtual-time-budget={budget_ms}",
            html.resolve().as_uri(),
        ]
        proc = subprocess.run(cmd, capture_output=True, timeout=180, stdin=subprocess.DEVNULL)
    assert png.exists(), (
        f"chromium wrote no screenshot (exit {proc.returncode}): {proc.stderr[-2000:]!r}"
    )
    keep = os.environ.get("PBVS_SCREENSHOT_DIR")
    if keep:
        os.makedirs(keep, exist_ok=True)
        shutil.copy(png, Path(keep) / f"{html.parent.name}_{png.name}")
    return np.asarray(Image.open(png).convert("RGB"))


def hue_mask(
    image: np.ndarray, rgb, hue_tolerance=12.0, min_saturation=0.45, min_value=0.3
) -> np.ndarray:
    """Pixels whose hue is within ``hue_tolerance`` degrees of ``rgb``'s (shading keeps the hue)."""
    from matplotlib.colors import rgb_to_hsv

    hsv = rgb_to_hsv(image.astype(float) / 255.0)
    hue = rgb_to_hsv(np.asarray(rgb[:3], dtype=float)[None, None, :])[0, 0, 0]
    diff = np.abs(hsv[..., 0] - hue)
    diff = np.minimum(diff, 1.0 - diff) * 360.0
    return (diff < hue_tolerance) & (hsv[..., 1] > min_saturation) & (hsv[..., 2] > min_value)


def _check_rendered(image: np.ndarray) -> None:
    assert image.shape == (768, 1024, 3)
    colours = np.unique(image.reshape(-1, 3), axis=0)
    assert len(colours) > 100, (
        f"the page is nearly one colour ({len(colours)} colours): blank canvas?"
    )
    robot = hue_mask(image, DEFAULT_ROBOT_COLOR)
    # The robot fills a good part of the initial view; nothing else in the scene is orange.
    assert robot.sum() > 2000, f"only {robot.sum()} robot-coloured pixels: the robot is not drawn"
    ys, xs = np.nonzero(robot)
    assert xs.min() > 0 and xs.max() < 1023, "the robot touches the image border: bad framing"
    target = hue_mask(image, (0.20, 0.45, 0.85))
    assert target.sum() > 20, "the target plate is not visible"


@pytest.mark.slow
def test_browser_renders_planar_scene(planar_html, tmp_path):
    _check_rendered(screenshot(planar_html, tmp_path / "planar.png"))


@pytest.mark.slow
def test_browser_renders_panda_scene(panda_html, tmp_path):
    _check_rendered(screenshot(panda_html, tmp_path / "panda.png"))


def test_two_servers_get_their_own_ports():
    """A second viewer (another notebook, a CLI view) finds the next free ports."""
    first = MeshcatServer()
    try:
        second = MeshcatServer()
        try:
            assert first.web_url != second.web_url and first.zmq_url != second.zmq_url
            for server in (first, second):
                with urllib.request.urlopen(server.web_url, timeout=10) as page:
                    assert b"MeshCat" in page.read()
        finally:
            second.close()
    finally:
        first.close()


def _has_ipv6_loopback() -> bool:
    import socket

    try:
        with socket.socket(socket.AF_INET6) as sock:
            sock.bind(("::1", 0))
        return True
    except OSError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc/net/tcp6")
@pytest.mark.skipif(not _has_ipv6_loopback(), reason="this machine has no IPv6 loopback")
def test_server_on_ipv6_loopback_listens_there_only(planar):
    """host ::1: both sockets on ::1 alone, bracketed URLs, and a scene that really loads."""
    viewer = serve_result(
        planar.result,
        planar.robot,
        planar.camera,
        POINTS,
        planar.reference,
        host="::1",
        block=False,
        out=open(os.devnull, "w"),
    )
    try:
        assert viewer.url.startswith("http://[::1]:"), viewer.url
        assert viewer.server.zmq_url.startswith("tcp://[::1]:"), viewer.server.zmq_url
        deadline = time.time() + 10
        while (
            len(addresses := _listening_addresses(viewer.server.process.pid)) < 2
            and time.time() < deadline
        ):
            time.sleep(0.1)
        assert len(addresses) >= 2, addresses  # the web and the ZeroMQ port
        assert set(addresses) == {"00000000000000000000000001000000"}, addresses  # ::1
        with urllib.request.urlopen(viewer.url, timeout=10) as page:
            assert b"MeshCat" in page.read()
        html = viewer.static_html()  # a round trip through the IPv6 ZeroMQ socket
        assert any(c["type"] == "set_animation" for c in scene_commands(html))
    finally:
        viewer.close()
    assert not viewer.server.alive


def test_a_server_that_cannot_start_says_why(planar):
    """The server's own reason reaches the caller: a port in use is named with its number."""
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        started = time.monotonic()
        with pytest.raises(pb.ConfigError) as info:
            MeshcatServer(port=port)
    assert str(info.value) == (
        f"port {port} on 127.0.0.1 is in use (Address already in use): choose another port, "
        "or none to take the first free one from 7000"
    )
    assert time.monotonic() - started < 20


def test_too_many_animation_frames_are_refused_before_any_is_built(planar):
    """The slowest valid speed follows from the frame count of the run and the frame rate."""
    from pbvs_redundant.visualization.scene import MAX_ANIMATION_FRAMES, animation_frames

    t = planar.result["t"]
    duration = float(t[-1] - t[0])
    with pytest.raises(pb.ConfigError) as info:
        SceneViewer._frame_samples(t, 30.0, 1e-9)
    message = str(info.value)
    assert message.startswith("speed 1e-09 makes ") and "expected a speed >= " in message
    slowest = float(message.rsplit(">= ", 1)[1])
    assert animation_frames(duration, 30.0, slowest) <= MAX_ANIMATION_FRAMES
    with pytest.raises(pb.ConfigError):
        animation_frames(duration, 30.0, 0.99 * slowest)
    # A higher frame rate needs a proportionally faster speed; the count is what is built.
    with pytest.raises(pb.ConfigError):
        SceneViewer._frame_samples(t, 60.0, slowest)
    idx, _ = SceneViewer._frame_samples(t, 30.0, 0.01)
    assert len(idx) <= animation_frames(duration, 30.0, 0.01) <= len(idx) + 1
    with pytest.raises(pb.ConfigError):
        SceneViewer._frame_samples(t, 30.0, 5e-324)  # the time step underflows to 0


@pytest.mark.parametrize(
    "script, expected",
    [
        (
            "import sys\nprint('Port: 6000 in use', file=sys.stderr)\n"
            "print('Exception: no free port in [6000, 7000)', file=sys.stderr)\nsys.exit(1)\n",
            "exited with code 1 before listening: Exception: no free port in [6000, 7000)",
        ),
        ("import time\ntime.sleep(30)\n", "did not report its URLs within 0.5 s"),
    ],
    ids=["exits", "hangs"],
)
def test_a_server_failure_is_reported_with_its_last_words(tmp_path, monkeypatch, script, expected):
    """Any server that does not start: its last stderr line, or the timeout, and no process left."""
    from pbvs_redundant.visualization import server as meshcat_viewer

    fake = tmp_path / "server.py"
    fake.write_text(script)
    monkeypatch.setattr(meshcat_viewer, "_SERVER_SCRIPT", str(fake))
    made = []
    real_popen = subprocess.Popen

    def popen(*args, **kwargs):
        made.append(real_popen(*args, **kwargs))
        return made[-1]

    monkeypatch.setattr(meshcat_viewer.subprocess, "Popen", popen)
    started = time.monotonic()
    with pytest.raises(meshcat_viewer.ViewerError) as info:
        MeshcatServer(timeout=0.5)
    assert str(info.value).endswith(expected), str(info.value)
    assert time.monotonic() - started < 10
    assert made and made[0].poll() is not None
