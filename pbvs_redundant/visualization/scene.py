"""A meshcat scene of a run: the arm, its camera, the target, its estimate and the reference.

World poses come from the paper's frames (Fig. 1): the camera at g_wc(q) from the robot,
the target at g_wo = g_wc g_co, the estimate at g_wc g_bar_co, and the reference g_d, which
is an object pose relative to the camera, drawn in the camera's frame (where the target
should sit once e_c = 0).

Scene (under ``/meshcat/pbvs``): ``robot`` (the visual model's meshes, through Pinocchio's
``MeshcatVisualizer``; cylinders between ``Robot.joint_positions(q)`` when the robot has
no visual model), ``camera`` (axes, frustum, reference marker), ``target`` (a plate and
its feature points), ``estimate`` (a translucent ghost of the target), ``obstacles``
(walls as thin boxes) and ``camera_path`` (a line).

meshcat (a dependency of the package) is imported on first use; the server it draws on
(``server.MeshcatServer``) listens on a loopback address only. ``serve_result`` serves a run.
"""

from __future__ import annotations

import contextlib
import math
import os
import re
import sys
import time
import warnings
from collections.abc import Iterable, Sequence

import numpy as np
import pinocchio as pin

from ..camera import PinholeCamera
from ..exceptions import ConfigError, StateError
from ..obstacles import Wall
from ..robot import Robot
from .server import SERVER_REPLY_TIMEOUT, MeshcatServer, ViewerError, _meshcat

__all__ = ["DEFAULT_ROBOT_COLOR", "SceneViewer", "animation_frames", "external_references", "serve_result"]

#: RGBA of the arm (a saturated orange that nothing else in the scene uses, so a
#: screenshot shows where the robot is). ``None`` keeps the meshes' own materials.
DEFAULT_ROBOT_COLOR = (0.93, 0.42, 0.08, 1.0)

#: RGB of the other scene elements.
COLORS = {
    "target": (0.20, 0.45, 0.85),
    "feature": (0.85, 0.08, 0.12),
    "estimate": (0.55, 0.30, 0.80),
    "reference": (0.10, 0.70, 0.30),
    "frustum": (0.25, 0.25, 0.30),
    "wall": (0.55, 0.57, 0.62),
    "path": (0.10, 0.20, 0.55),
    "joint": (0.30, 0.30, 0.32),
    "grid": (0.58, 0.60, 0.64),
    "x": (0.90, 0.15, 0.15),
    "y": (0.15, 0.75, 0.20),
    "z": (0.15, 0.30, 0.95),
}

#: Background gradient, top and bottom, RGB in [0, 1].
BACKGROUND = ([0.99, 0.99, 1.0], [0.78, 0.81, 0.86])

#: Direction from the scene centre to the initial viewpoint, world frame.
VIEW_DIRECTION = (1.0, -1.4, 0.9)

#: Vertical field of view of meshcat's default perspective camera [deg].
MESHCAT_FIELD_OF_VIEW = 75.0

#: Most frames an animation may hold. A frame of the Panda scene takes ~0.7 ms to build
#: and pack and ~13 KB of memory at the peak, and sends 1.5 KB to the browser (measured):
#: 10**5 frames, 55 min of playback at 30 fps, take over a minute, ~1.3 GB here and a
#: 150 MB message there. A speed that needs more is a slip, not a slow motion.
MAX_ANIMATION_FRAMES = 100_000

ROOT = "pbvs"


# ---------------------------------------------------------------------------- helpers
def _as_matrix(pose, what: str) -> np.ndarray:
    """A 4x4 homogeneous matrix from a pin.SE3 or an array."""
    if isinstance(pose, pin.SE3):
        return pose.homogeneous.copy()
    M = np.asarray(pose, dtype=float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise StateError(f"{what} must be a pin.SE3 or a finite 4x4 matrix, got shape {M.shape}")
    return M


def _hex(rgb) -> int:
    r, g, b = (int(round(255 * float(np.clip(c, 0.0, 1.0)))) for c in rgb[:3])
    return (r << 16) + (g << 8) + b


def _material(color, opacity: float = 1.0, **kwargs):
    g = _meshcat().geometry
    if opacity < 1.0:
        kwargs.setdefault("depthWrite", False)  # ghosts never hide what is behind them
    return g.MeshPhongMaterial(color=_hex(color), opacity=float(opacity), **kwargs)


def _rotation_from_y(direction) -> np.ndarray:
    """A rotation taking the y axis (meshcat's cylinder axis) onto ``direction``."""
    d = np.asarray(direction, dtype=float)
    return pin.Quaternion.FromTwoVectors(np.array([0.0, 1.0, 0.0]), d / np.linalg.norm(d)).matrix()


def _pose(rotation=None, translation=None) -> np.ndarray:
    T = np.eye(4)
    if rotation is not None:
        T[:3, :3] = rotation
    if translation is not None:
        T[:3, 3] = translation
    return T


def _place(node, T: np.ndarray, scale=None) -> None:
    """Pose a node in a live viewer or in an animation frame.

    An animation track stores a position and a quaternion, so a scale goes into its own
    track there; a live viewer takes it inside the matrix.
    """
    from meshcat.animation import AnimationFrameVisualizer

    if isinstance(node, AnimationFrameVisualizer):
        node.set_transform(T)
        if scale is not None:
            node.set_property("scale", "vector3", [float(s) for s in scale])
        return
    if scale is not None:
        T = T.copy()
        T[:3, :3] = T[:3, :3] * np.asarray(scale, dtype=float)[None, :]
    node.set_transform(T)


def animation_frames(duration: float, fps: float, speed: float, name: str = "speed") -> int:
    """How many frames (at most) animate a ``duration`` [s] run at ``fps``, ``speed`` x real time.

    ConfigError, naming ``name`` and the slowest valid speed, if that is more than
    ``MAX_ANIMATION_FRAMES`` (``speed`` and ``fps`` are positive and finite).
    """
    frames = float(duration) * fps / speed + 1.0  # inf for a speed that underflows
    if frames > MAX_ANIMATION_FRAMES:
        slowest = float(duration) * fps / (MAX_ANIMATION_FRAMES - 1)
        digits = math.floor(math.log10(slowest)) - 2  # 3 significant digits, rounded up
        slowest = math.ceil(slowest / 10.0**digits) * 10.0**digits
        count = f"{math.ceil(frames)}" if frames < 1e15 else f"{frames:.3g}"
        raise ConfigError(
            f"{name} {speed:g} makes {count} animation frames of the {duration:g} s run "
            f"at {fps:g} fps, more than the {MAX_ANIMATION_FRAMES} an animation can hold: "
            f"expected a {name} >= {slowest:.3g}"
        )
    return math.ceil(float(duration) * fps / speed) + 1


#: XML namespace names: identifiers written as URLs that a browser never fetches.
XML_NAMESPACES = (
    "http://www.w3.org/1999/xhtml",
    "http://www.w3.org/2000/svg",
    "http://www.w3.org/1998/Math/MathML",
    "http://www.w3.org/1999/xlink",
    "http://www.w3.org/XML/1998/namespace",
    "http://www.w3.org/2000/xmlns/",
)

_URL = re.compile(r"""(?:https?:)?//[A-Za-z0-9.\-]+\.[A-Za-z]{2,}[^\s"'`<>)\\]*""")
_ATTRIBUTE_URL = re.compile(r"""(?:src|href|action|poster)\s*=\s*["']?\s*(?:https?:)?//""", re.I)




def external_references(html: str) -> list[str]:
    """URLs in ``html`` that a browser could fetch (XML namespace names excluded).

    Catches absolute and protocol-relative URLs anywhere in the text, and ``src=``/
    ``href=`` attributes pointing off the page. An empty list means the page is
    self-contained as far as its text shows (binary payloads are base64 data URLs).
    """
    found = []
    for match in _URL.finditer(html):
        url = match.group(0)
        if not url.startswith(("http:", "https:")):
            # "//host.tld/..." right after a quote or "(" is protocol-relative; elsewhere it
            # is a JavaScript comment or part of a regular expression.
            before = html[max(0, match.start() - 1) : match.start()]
            if before not in ("'", '"', "(", "="):
                continue
        if url.rstrip("/") in (ns.rstrip("/") for ns in XML_NAMESPACES):
            continue
        found.append(url)
    found += [m.group(0) for m in _ATTRIBUTE_URL.finditer(html)]
    return sorted(set(found))


# ---------------------------------------------------------------------------- entry points
def _obstacles_from(result, obstacles) -> list[Wall]:
    """``obstacles`` if given, else the walls recorded in the result's metadata."""
    if obstacles is not None:
        return list(obstacles)
    walls = []
    for entry in getattr(result, "metadata", {}).get("obstacles", []) or []:
        walls.append(
            Wall(
                entry["point"],
                entry["normal"],
                name=entry.get("name", "wall"),
                size=entry.get("size", (2.0, 2.0)),
            )
        )
    return walls


# ---------------------------------------------------------------------------- the scene
class SceneViewer:
    """A meshcat scene of the visual feedback system; the poses are set by ``display``.

    Args:
        robot: The arm (its ``visual_model`` gives the meshes; without one the links
            are cylinders between its joint origins).
        camera: The pinhole camera (its optical axis and image size shape the frustum).
        points: Feature points in the object frame (k, 3) [m].
        reference_pose: g_d, the object pose relative to the camera the controller
            tracks (pin.SE3 or 4x4).
        obstacles: Walls, drawn as thin boxes on their free side's boundary.
        viewer: An existing ``meshcat.Visualizer``; default: start a server on ``host``.
        robot_color: RGBA for every link, or ``None`` for the meshes' own materials.
        host, port: Where a server started here listens (loopback only).
        view_direction: World direction from the scene centre to the initial viewpoint.

    Attributes:
        viewer: The ``meshcat.Visualizer``.
        server: The ``MeshcatServer`` started here, or ``None``.
        pinocchio_visualizer: The ``pinocchio.visualize.MeshcatVisualizer`` drawing
            the robot, or ``None`` without a visual model.
    """

    def __init__(
        self,
        robot: Robot,
        camera: PinholeCamera,
        points,
        reference_pose,
        obstacles: Sequence[Wall] = (),
        viewer=None,
        *,
        robot_color=DEFAULT_ROBOT_COLOR,
        host: str = "127.0.0.1",
        port: int | None = None,
        view_direction=VIEW_DIRECTION,
    ):
        _meshcat()
        if not isinstance(robot, Robot):
            raise ConfigError(f"robot must be a pbvs_redundant.Robot, got {type(robot).__name__}")
        if not isinstance(camera, PinholeCamera):
            raise ConfigError(f"camera must be a PinholeCamera, got {type(camera).__name__}")
        points = np.asarray(points, dtype=float)
        if (
            points.ndim != 2
            or points.shape[1] != 3
            or points.shape[0] == 0
            or not np.all(np.isfinite(points))
        ):
            raise ConfigError(
                f"points must be finite feature points of shape (k, 3), got {points.shape}"
            )
        obstacles = list(obstacles or ())
        for wall in obstacles:
            if not isinstance(wall, Wall):
                raise ConfigError(f"obstacles must be Wall objects, got {type(wall).__name__}")
        direction = np.asarray(view_direction, dtype=float).reshape(-1)
        if (
            direction.shape != (3,)
            or not np.isfinite(np.linalg.norm(direction))
            or np.linalg.norm(direction) == 0
        ):
            raise ConfigError(f"view_direction must be a nonzero 3-vector, got {view_direction}")
        if robot_color is not None:
            robot_color = np.asarray(robot_color, dtype=float).reshape(-1)
            if robot_color.shape == (3,):
                robot_color = np.append(robot_color, 1.0)
            if robot_color.shape != (4,) or np.any(robot_color < 0) or np.any(robot_color > 1):
                raise ConfigError(f"robot_color must be RGB or RGBA in [0, 1], got {robot_color}")

        self.robot = robot
        self.camera = camera
        self.points = points
        self.reference_pose = _as_matrix(reference_pose, "reference_pose")
        self.obstacles = obstacles
        self.robot_color = robot_color
        self.view_direction = direction / np.linalg.norm(direction)
        self.server = None
        if viewer is None:
            self.server = MeshcatServer(host, port)
            try:
                viewer = self.server.visualizer()
            except BaseException:
                self.server.close()
                raise
        self.viewer = viewer
        self.pinocchio_visualizer = None
        self._framed = False
        self._shift = np.zeros(3)
        self._floor = 0.0

        # Sizes: the arm's extent for frames and links, the target's for its details.
        q0 = robot.neutral()
        joints = robot.joint_positions(q0)
        self.reach = float(max(0.3, np.max(np.linalg.norm(joints - joints[0], axis=1))))
        extent = np.ptp(points, axis=0)
        self.target_size = float(max(np.max(extent), 0.02 * self.reach, 1e-3))
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    # ------------------------------------------------------------------ building
    @property
    def url(self) -> str:
        """Where a browser opens the live scene."""
        return self.viewer.url()

    def _build(self) -> None:
        vis = self.viewer
        vis[ROOT].delete()
        vis["/Background"].set_property("top_color", BACKGROUND[0])
        vis["/Background"].set_property("bottom_color", BACKGROUND[1])
        self._build_robot()
        self._build_camera()
        self._build_target(vis[f"{ROOT}/target"], ghost=False)
        self._build_target(vis[f"{ROOT}/estimate"], ghost=True)
        self._build_obstacles()

    def _build_robot(self) -> None:
        g = _meshcat().geometry
        robot = self.robot
        if robot.visual_model is not None:
            from pinocchio.visualize import MeshcatVisualizer

            visual_model = robot.visual_model
            if self.robot_color is not None:
                visual_model = _recoloured(visual_model, self.robot_color)
            viz = MeshcatVisualizer(robot.model, None, visual_model)
            viz.initViewer(viewer=self.viewer)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", UserWarning)
                viz.loadViewerModel(rootNodeName=f"{ROOT}/robot")
            self.pinocchio_visualizer = viz
            return
        color = DEFAULT_ROBOT_COLOR if self.robot_color is None else self.robot_color
        radius = 0.02 * self.reach
        n_points = len(robot.joint_positions(robot.neutral()))
        for i in range(n_points - 1):
            self.viewer[f"{ROOT}/robot/links/{i}"].set_object(
                g.Cylinder(1.0, radius), _material(color[:3], float(color[3]))
            )
        for i in range(n_points):
            self.viewer[f"{ROOT}/robot/joints/{i}"].set_object(
                g.Sphere(1.35 * radius), _material(COLORS["joint"])
            )

    def _axes(self, node, length: float, radius: float, opacity: float = 1.0) -> None:
        g = _meshcat().geometry
        turns = {"x": _rotation_from_y([1, 0, 0]), "y": np.eye(3), "z": _rotation_from_y([0, 0, 1])}
        for axis, R in turns.items():
            node[axis].set_object(g.Cylinder(length, radius), _material(COLORS[axis], opacity))
            node[axis].set_transform(_pose(R, R @ [0.0, 0.5 * length, 0.0]))

    def _frustum_corners(self) -> np.ndarray:
        """Corners (4, 3) of the frustum's far rectangle in the camera frame [m].

        The far rectangle sits at the reference depth, so at e_c = 0 it frames the target;
        without an image size it is 1.4 times the reference view of the feature points.
        """
        cam = self.camera
        ref_points = self.points @ self.reference_pose[:3, :3].T + self.reference_pose[:3, 3]
        depths = cam.depths(ref_points)
        depth = float(np.mean(depths)) if np.all(depths > 0) else 0.3 * self.reach
        if cam.image_size is not None:
            half = 0.5 * cam.image_size / cam.focal_length * depth
        elif np.all(depths > 0):
            half = 1.4 * np.max(np.abs(ref_points[:, :2] / depths[:, None]), axis=0) * depth
            half = np.maximum(half, 0.5 * self.target_size)
        else:
            half = np.array([0.5, 0.5]) * depth
        sx, sy = half
        z = cam.sign * depth
        return np.array([[sx, sy, z], [-sx, sy, z], [-sx, -sy, z], [sx, -sy, z]])

    def _build_camera(self) -> None:
        g = _meshcat().geometry
        node = self.viewer[f"{ROOT}/camera"]
        self._axes(node["axes"], 0.12 * self.reach, 0.004 * self.reach)
        corners = self._frustum_corners()
        apex = np.zeros(3)
        segments = []
        for i in range(4):
            segments += [apex, corners[i], corners[i], corners[(i + 1) % 4]]
        node["frustum/edges"].set_object(
            g.LineSegments(
                g.PointsGeometry(np.array(segments, dtype=np.float32).T),
                g.LineBasicMaterial(color=_hex(COLORS["frustum"])),
            )
        )
        faces = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 4], [0, 4, 1]])
        node["frustum/faces"].set_object(
            g.TriangularMeshGeometry(np.vstack([apex, corners]), faces),
            _material(COLORS["frustum"], 0.08),
        )
        # The reference g_d is relative to the camera: it rides along in the camera frame.
        ref = node["reference"]
        ref.set_transform(self.reference_pose)
        lo, hi = self.points.min(axis=0), self.points.max(axis=0)
        zc = 0.5 * (lo[2] + hi[2])
        outline = np.array(
            [[lo[0], lo[1], zc], [hi[0], lo[1], zc], [hi[0], hi[1], zc], [lo[0], hi[1], zc]]
        )
        ref["outline"].set_object(
            g.LineLoop(
                g.PointsGeometry(outline.astype(np.float32).T),
                g.LineBasicMaterial(color=_hex(COLORS["reference"])),
            )
        )
        radius = self._feature_radius()
        for i, p in enumerate(self.points):
            ref[f"points/{i}"].set_object(
                g.Sphere(1.7 * radius), _material(COLORS["reference"], 0.45)
            )
            ref[f"points/{i}"].set_transform(_pose(translation=p))

    def _feature_radius(self) -> float:
        return 0.07 * self.target_size

    def _build_target(self, node, ghost: bool) -> None:
        g = _meshcat().geometry
        lo, hi = self.points.min(axis=0), self.points.max(axis=0)
        thickness = 0.03 * self.target_size
        size = np.maximum(hi - lo, thickness)
        if ghost:
            plate, dots, opacity = COLORS["estimate"], COLORS["estimate"], 0.35
        else:
            plate, dots, opacity = COLORS["target"], COLORS["feature"], 1.0
        node["plate"].set_object(g.Box(size.tolist()), _material(plate, opacity if ghost else 0.9))
        node["plate"].set_transform(_pose(translation=0.5 * (lo + hi)))
        radius = self._feature_radius()
        for i, p in enumerate(self.points):
            node[f"points/{i}"].set_object(g.Sphere(radius), _material(dots, 0.5 if ghost else 1.0))
            node[f"points/{i}"].set_transform(_pose(translation=p))
        if not ghost:
            self._axes(node["axes"], 0.6 * self.target_size, 0.02 * self.target_size)

    def _build_obstacles(self) -> None:
        g = _meshcat().geometry
        thickness = 0.01 * self.reach
        for i, wall in enumerate(self.obstacles):
            node = self.viewer[f"{ROOT}/obstacles/{i}_{wall.name}"]
            w, h = wall.size
            node.set_object(g.Box([w, h, thickness]), _material(COLORS["wall"], 0.45))
            R = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), wall.normal).matrix()
            # The box lies on the blocked side, its face on the plane.
            node.set_transform(_pose(R, wall.point - 0.5 * thickness * wall.normal))

    # ------------------------------------------------------------------ poses
    def _robot_placements(self, q) -> Iterable[tuple[str, np.ndarray, np.ndarray | None]]:
        viz = self.pinocchio_visualizer
        if viz is not None:
            pin.forwardKinematics(viz.model, viz.data, q)
            pin.updateGeometryPlacements(viz.model, viz.data, viz.visual_model, viz.visual_data)
            for i, obj in enumerate(viz.visual_model.geometryObjects):
                scale = np.asarray(obj.meshScale, dtype=float)
                yield (
                    viz.getViewerNodeName(obj, pin.GeometryType.VISUAL),
                    viz.visual_data.oMg[i].homogeneous,
                    None if np.allclose(scale, 1.0) else scale,
                )
            return
        pts = self.robot.joint_positions(q)
        for i in range(len(pts) - 1):
            a, b = pts[i], pts[i + 1]
            length = float(np.linalg.norm(b - a))
            R = _rotation_from_y(b - a) if length > 1e-9 else np.eye(3)
            yield f"{ROOT}/robot/links/{i}", _pose(R, 0.5 * (a + b)), (1.0, max(length, 1e-6), 1.0)
        for i, p in enumerate(pts):
            yield f"{ROOT}/robot/joints/{i}", _pose(translation=p), None

    def _draw(self, sink, q, g_co: np.ndarray, g_co_est: np.ndarray) -> None:
        for path, T, scale in self._robot_placements(q):
            _place(sink[path], T, scale)
        g_wc = self.robot.camera_pose(q).homogeneous
        _place(sink[f"{ROOT}/camera"], g_wc)
        _place(sink[f"{ROOT}/target"], g_wc @ g_co)
        _place(sink[f"{ROOT}/estimate"], g_wc @ g_co_est)

    def display(self, q, g_co=None, g_co_est=None) -> None:
        """Show the arm at q with the target at g_co and its estimate at g_co_est.

        Args:
            q: Configuration (nq,) or joint angles (nv,).
            g_co: Object pose in the camera frame (pin.SE3 or 4x4); default g_d.
            g_co_est: Estimated object pose; default ``g_co``.
        """
        q = self.robot.check_configuration(q)
        g_co = self.reference_pose if g_co is None else _as_matrix(g_co, "g_co")
        g_co_est = g_co if g_co_est is None else _as_matrix(g_co_est, "g_co_est")
        self._draw(self.viewer, q, g_co, g_co_est)
        if not self._framed:
            self.frame(self._scene_points(q[None], g_co[None], g_co_est[None]))

    def set_path(self, positions) -> None:
        """Draw the camera's path, world positions (N, 3) [m], as a line."""
        g = _meshcat().geometry
        positions = np.asarray(positions, dtype=float)
        node = self.viewer[f"{ROOT}/camera_path"]
        if positions.ndim != 2 or positions.shape[1] != 3 or len(positions) < 2:
            node.delete()
            return
        node.set_object(
            g.Line(
                g.PointsGeometry(positions.astype(np.float32).T),
                g.LineBasicMaterial(color=_hex(COLORS["path"])),
            )
        )

    # ------------------------------------------------------------------ the view
    def look_at(self, target, position) -> None:
        """Point meshcat's orbit camera from ``position`` at ``target`` (world) [m].

        meshcat 0.3.2's orbit camera always aims at the browser scene's origin and has no
        command to move its target, so the scene is shifted instead: everything under
        ``/meshcat`` and the world axes move by -target. Poses sent to the
        viewer stay in world coordinates.
        """
        target = np.asarray(target, dtype=float).reshape(3)
        offset = np.asarray(position, dtype=float).reshape(3) - target
        if not np.all(np.isfinite(offset)) or np.linalg.norm(offset) == 0:
            raise ConfigError(f"look_at needs distinct finite points, got {target} and {position}")
        self._shift = -target
        self.viewer.set_transform(_pose(translation=self._shift))
        self.viewer["/Axes"].set_transform(_pose(translation=self._shift))
        self.viewer["/Cameras/default"].set_transform(np.eye(4))
        # The camera's parent is y-up: a world offset (x, y, z) reads (x, z, -y) there.
        self.viewer["/Cameras/default/rotated/<object>"].set_property(
            "position", [float(offset[0]), float(offset[2]), float(-offset[1])]
        )
        self._framed = True

    def _build_floor(self, lo: np.ndarray, hi: np.ndarray) -> None:
        """A grid under the scene's footprint, at the floor height.

        Drawn as short segments: a software WebGL renderer (headless Chromium's
        SwiftShader) drops a whole line once one end is behind the viewpoint, which
        leaves meshcat's own 20 m grid with only its far half.
        """
        g = _meshcat().geometry
        span = float(max(np.max(hi[:2] - lo[:2]), 0.2))
        step = next((s for s in (0.05, 0.1, 0.25, 0.5, 1.0, 2.0) if span / s <= 16), 5.0)
        margin = 0.2 * span
        x = (
            np.arange(np.floor((lo[0] - margin) / step), np.ceil((hi[0] + margin) / step) + 1)
            * step
        )
        y = (
            np.arange(np.floor((lo[1] - margin) / step), np.ceil((hi[1] + margin) / step) + 1)
            * step
        )
        z = self._floor
        segments = []
        for xi in x:
            for y0, y1 in zip(y[:-1], y[1:], strict=True):
                segments += [(xi, y0, z), (xi, y1, z)]
        for yi in y:
            for x0, x1 in zip(x[:-1], x[1:], strict=True):
                segments += [(x0, yi, z), (x1, yi, z)]
        self.viewer["/Grid"].set_property("visible", False)
        self.viewer[f"{ROOT}/floor"].set_object(
            g.LineSegments(
                g.PointsGeometry(np.array(segments, dtype=np.float32).T),
                g.LineBasicMaterial(color=_hex(COLORS["grid"])),
            )
        )

    def frame(self, points) -> None:
        """Choose a viewpoint that shows all ``points`` (M, 3) [m] and put the grid under them."""
        points = np.asarray(points, dtype=float).reshape(-1, 3)
        points = points[np.all(np.isfinite(points), axis=1)]
        if len(points) == 0:
            return
        lo, hi = points.min(axis=0), points.max(axis=0)
        centre = 0.5 * (lo + hi)
        radius = max(float(np.max(np.linalg.norm(points - centre, axis=1))), 0.5 * self.target_size)
        half_fov = np.radians(0.5 * MESHCAT_FIELD_OF_VIEW)
        # At this distance the bounding sphere just fits the (vertical) field of view.
        distance = 1.05 * radius / np.sin(half_fov)
        # The floor is z = 0 unless the scene reaches below it (a target under the arm).
        self._floor = min(0.0, float(lo[2]) - 0.02 * self.target_size)
        self._build_floor(lo, hi)
        self.look_at(centre, centre + distance * self.view_direction)

    def _scene_points(self, qs, g_cos, g_ests) -> np.ndarray:
        """World points that the initial view should show, along (a subsample of) a run."""
        picks = np.unique(np.linspace(0, len(qs) - 1, min(len(qs), 25)).round().astype(int))
        out = []
        for i in picks:
            joints = self.robot.joint_positions(qs[i])
            g_wc = self.robot.camera_pose(qs[i]).homogeneous
            out.append(joints)
            for g_co in (g_cos[i], g_ests[i]):
                g_wo = g_wc @ g_co
                out.append(self.points @ g_wo[:3, :3].T + g_wo[:3, 3])
        return np.vstack(out)

    # ------------------------------------------------------------------ results
    def _trajectory(self, result):
        try:
            t = np.asarray(result["t"], dtype=float)
            q = np.asarray(result["q"], dtype=float)
            g_co = np.asarray(result["g_co"], dtype=float)
            g_est = np.asarray(result["g_co_est"], dtype=float)
        except KeyError as exc:
            raise StateError(f"the result lacks an array the viewer needs: {exc}") from None
        n = len(t)
        if n == 0:
            raise StateError("the result holds no samples")
        if q.shape != (n, self.robot.nq):
            raise StateError(
                f"the result's q has shape {q.shape} but {self.robot.name} needs "
                f"({n}, {self.robot.nq}): is it a run of this robot?"
            )
        for name, arr in (("g_co", g_co), ("g_co_est", g_est)):
            if arr.shape != (n, 4, 4):
                raise StateError(f"the result's {name} has shape {arr.shape}, expected ({n}, 4, 4)")
        return t, q, g_co, g_est

    @staticmethod
    def _frame_samples(t: np.ndarray, fps: float, speed: float):
        """Sample indices and animation times [s] for playback at ``speed`` x real time."""
        if not (np.isfinite(fps) and fps > 0):
            raise ConfigError(f"fps must be positive, got {fps}")
        if not (np.isfinite(speed) and speed > 0):
            raise ConfigError(f"speed must be positive, got {speed}")
        t0, t1 = float(t[0]), float(t[-1])
        animation_frames(t1 - t0, fps, speed)
        times = t0 + np.arange(0.0, max(t1 - t0, 0.0), speed / fps)
        if len(times) == 0 or times[-1] < t1 - 1e-9:
            times = np.append(times, t1)
        idx = (
            np.clip(np.searchsorted(t, times), 1, len(t) - 1)
            if len(t) > 1
            else np.zeros(len(times), int)
        )
        if len(t) > 1:
            nearer_left = np.abs(times - t[idx - 1]) <= np.abs(t[idx] - times)
            idx = np.where(nearer_left, idx - 1, idx)
        return idx, (times - t0) / speed

    def animation(self, result, fps: float = 30.0, speed: float = 1.0):
        """The run as a ``meshcat.animation.Animation`` (``speed`` x real time).

        Each frame shows the recorded sample nearest to its time; a last frame shows the
        final sample. Send it with ``viewer.set_animation(...)`` or use ``set_animation``.
        """
        meshcat = _meshcat()
        t, q, g_co, g_est = self._trajectory(result)
        idx, play_times = self._frame_samples(t, fps, speed)
        anim = meshcat.animation.Animation(default_framerate=fps)
        for i, tp in zip(idx, play_times, strict=True):
            with anim.at_frame(self.viewer, float(tp * fps)) as frame:
                self._draw(frame, q[i], g_co[i], g_est[i])
        return anim

    def set_animation(
        self, result, fps: float = 30.0, speed: float = 1.0, play: bool = True, repetitions: int = 1
    ):
        """Load the run into the viewer as an animation (time slider, play/pause).

        Also draws the camera path, shows the first sample and frames the whole run.
        """
        t, q, g_co, g_est = self._trajectory(result)
        anim = self.animation(result, fps=fps, speed=speed)
        self._draw(self.viewer, q[0], g_co[0], g_est[0])
        self.set_path(self._camera_path(result, q))
        self.frame(self._scene_points(q, g_co, g_est))
        with self._request("loading the animation"):
            self.viewer.set_animation(anim, play=play, repetitions=repetitions)
        return anim

    def _camera_path(self, result, q) -> np.ndarray:
        if "camera_position" in result:
            return np.asarray(result["camera_position"], dtype=float)
        return np.array([self.robot.camera_pose(qi).translation for qi in q])

    def play(self, result, speed: float = 1.0, fps: float = 30.0) -> None:
        """Replay the run in the live viewer at ``speed`` x real time (blocks; Ctrl-C stops)."""
        t, q, g_co, g_est = self._trajectory(result)
        idx, play_times = self._frame_samples(t, fps, speed)
        self.set_path(self._camera_path(result, q))
        if not self._framed:
            self.frame(self._scene_points(q, g_co, g_est))
        start = time.perf_counter()
        for i, tp in zip(idx, play_times, strict=True):
            wait = start + tp - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            self._draw(self.viewer, q[i], g_co[i], g_est[i])

    # ------------------------------------------------------------------ export
    @contextlib.contextmanager
    def _request(self, what: str):
        import zmq

        try:
            yield
        except zmq.Again:
            raise ViewerError(
                f"the meshcat server did not answer within {SERVER_REPLY_TIMEOUT:g} s while {what}"
            ) from None

    def static_html(self) -> str:
        """The whole scene, animation included, as one self-contained HTML page."""
        with self._request("exporting the scene"):
            return self.viewer.static_html()

    def save_html(self, path: str | os.PathLike = "animation.html") -> str:
        """Write ``static_html()`` to ``path``; refuse a page that would fetch anything."""
        html = self.static_html()
        refs = external_references(html)
        if refs:
            raise ViewerError(f"the exported page would load external resources: {refs[:5]}")
        path = os.fspath(path)
        directory = os.path.dirname(os.path.abspath(path))
        os.makedirs(directory, exist_ok=True)
        tmp = os.path.join(directory, f".{os.path.basename(path)}.partial")
        with open(tmp, "w", encoding="utf-8") as fh:
            fh.write(html)
        os.replace(tmp, path)
        return path

    def jupyter_cell(self, height: int = 400):
        """The live viewer in a notebook cell (an iframe on the server's URL)."""
        return self.viewer.jupyter_cell(height=height)

    def render_static(self, height: int = 400):
        """A self-contained snapshot of the scene (animation included) for a notebook cell.

        Unlike ``jupyter_cell`` it needs no running server once rendered, so it survives
        in a saved notebook.
        """
        with self._request("exporting the scene"):
            return self.viewer.render_static(height=height)

    def close(self) -> None:
        """Stop the server this viewer started (a viewer passed in is left alone)."""
        if self.server is not None:
            self.server.close()

    def __enter__(self) -> SceneViewer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def __repr__(self) -> str:
        where = self.server.web_url if self.server is not None else "external viewer"
        return f"SceneViewer({self.robot.name!r}, {where})"


def _recoloured(visual_model: pin.GeometryModel, color) -> pin.GeometryModel:
    """A copy of the visual model whose objects all take ``color``.

    meshcat 0.3.2 draws a Collada file with the file's own materials and ignores the one
    sent with it, so mesh objects are sent as the triangles Pinocchio already loaded
    (vertices already scaled, hence meshScale 1) with a material of the given colour.
    """
    import coal

    model = visual_model.copy()
    for obj in model.geometryObjects:
        obj.meshColor = np.asarray(color, dtype=float)
        if isinstance(obj.geometry, coal.BVHModelBase) and obj.geometry.num_tris > 0:
            obj.meshPath = ""
            obj.meshScale = np.ones(3)
    return model


def serve_result(
    result,
    robot: Robot,
    camera: PinholeCamera,
    points,
    reference_pose,
    obstacles: Sequence[Wall] | None = None,
    *,
    host: str = "127.0.0.1",
    port: int | None = None,
    fps: float = 30.0,
    speed: float = 1.0,
    open_browser: bool = False,
    block: bool = True,
    robot_color=DEFAULT_ROBOT_COLOR,
    out=None,
) -> SceneViewer:
    """Serve the run on a loopback address; a browser opening the URL plays it in real time.

    The animation starts when the page opens; meshcat's control panel (Open Controls >
    Animations) has play, pause, reset, a time slider and the time scale.

    Args:
        result, robot, camera, points, reference_pose, obstacles: As for ``export_html``.
        host, port: Loopback address and web port of the server.
        fps, speed: Animation frame rate [1/s] and playback speed (1 = real time).
        open_browser: Also open the URL in the default browser.
        block: Serve until Ctrl-C, then stop the server; otherwise return at once.
        out: Stream for the URL message (default stdout).

    Returns:
        The ``SceneViewer`` (its server already stopped when ``block``).
    """
    out = sys.stdout if out is None else out
    walls = _obstacles_from(result, obstacles)
    viewer = SceneViewer(
        robot, camera, points, reference_pose, walls, robot_color=robot_color, host=host, port=port
    )
    try:
        viewer.set_animation(result, fps=fps, speed=speed, play=True)
    except BaseException:
        viewer.close()
        raise
    print(f"meshcat viewer: {viewer.url}", file=out)
    print(
        "  plays on opening; Open Controls > Animations for play/pause and the time slider",
        file=out,
    )
    if open_browser:
        import webbrowser

        webbrowser.open(viewer.url, new=2)
    if not block:
        return viewer
    print("  Ctrl-C stops the server", file=out)
    try:
        while viewer.server is not None and viewer.server.alive:
            time.sleep(0.5)
    except KeyboardInterrupt:
        pass
    finally:
        viewer.close()
    return viewer
