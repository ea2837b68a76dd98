"""A run as one self-contained ``animation.html`` that opens offline (meshcat's static export)."""

from __future__ import annotations

import os
from collections.abc import Sequence

from ..camera import PinholeCamera
from ..obstacles import Wall
from ..robot import Robot
from .scene import DEFAULT_ROBOT_COLOR, VIEW_DIRECTION, SceneViewer, _obstacles_from, external_references

__all__ = ["export_html", "external_references"]  # external_references: the check of scene.save_html

def export_html(
    robot: Robot,
    result,
    camera: PinholeCamera,
    points,
    reference_pose,
    obstacles: Sequence[Wall] | None = None,
    path: str | os.PathLike = "animation.html",
    *,
    fps: float = 30.0,
    speed: float = 1.0,
    robot_color=DEFAULT_ROBOT_COLOR,
    view_direction=VIEW_DIRECTION,
) -> str:
    """Write the run as a self-contained meshcat animation page that opens offline.

    Args:
        robot, camera, points, reference_pose: As for ``SceneViewer``.
        result: A ``Result`` (or mapping) with t, q, g_co, g_co_est (camera_position optional).
        obstacles: Walls; ``None`` takes those recorded in ``result.metadata``.
        path: The HTML file to write.
        fps, speed: Animation frame rate [1/s] and playback speed (1 = real time).

    Returns:
        ``path``. A temporary meshcat server on 127.0.0.1 builds the page and is stopped.
    """
    walls = _obstacles_from(result, obstacles)
    with SceneViewer(
        robot,
        camera,
        points,
        reference_pose,
        walls,
        robot_color=robot_color,
        view_direction=view_direction,
    ) as viewer:
        viewer.set_animation(result, fps=fps, speed=speed, play=True)
        return viewer.save_html(path)


