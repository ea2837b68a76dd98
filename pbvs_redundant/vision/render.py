"""Images from the eye camera: MuJoCo's offscreen renderer with the camera's own clip planes."""

from __future__ import annotations

import os

import mujoco
import numpy as np

from ..exceptions import ModelError
from .gl import check_gl, configure_gl, rendering_error
from .intrinsics import Intrinsics

__all__ = ["FAR_CLIP", "NEAR_CLIP", "CameraRenderer"]

#: The eye camera's near clip plane [m]: nearer surfaces are not drawn.
NEAR_CLIP = 0.01
#: The eye camera's far clip plane [m]: the workspace of an arm, short of ``scene.PARKED_POSITION``.
FAR_CLIP = 5.0


class CameraRenderer:
    """Renders the MuJoCo camera ``camera`` at the intrinsics' resolution.

    MuJoCo derives its clip planes from ``model.stat.extent``, which anything far away in the
    model (a parked occluder) enlarges; this renderer draws between ``near`` and ``far``
    instead, a property of the camera, not of the model.

    Args:
        model: A model with the camera (``scene.add_eye_camera``), its offscreen buffer at
            least the intrinsics' resolution.
        intrinsics: The camera's intrinsics (its resolution is the image size).
        camera: The camera's name.
        near, far: Clip planes [m].

    Raises:
        RenderingError: if no OpenGL renderer can start (``gl.check_gl``).
        ModelError: if the model has no such camera or its field of view or buffer does not
            match the intrinsics.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        intrinsics: Intrinsics,
        camera: str = "eye",
        near: float = NEAR_CLIP,
        far: float = FAR_CLIP,
    ):
        camera_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera)
        if camera_id < 0:
            names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(model.ncam)]
            raise ModelError(f"the MuJoCo model has no camera {camera!r}; cameras: {names}")
        fovy = float(model.cam_fovy[camera_id])
        if abs(fovy - intrinsics.fovy) > 1e-6 * intrinsics.fovy:
            raise ModelError(
                f"camera {camera!r} has fovy {fovy:.6g} deg, the intrinsics {intrinsics.fovy:.6g} deg: "
                "add it with scene.add_eye_camera(spec, intrinsics)"
            )
        buffer = (int(model.vis.global_.offwidth), int(model.vis.global_.offheight))
        if buffer[0] < intrinsics.width or buffer[1] < intrinsics.height:
            raise ModelError(
                f"the offscreen buffer {buffer} px is smaller than camera.resolution {intrinsics.resolution}: "
                "add the camera with scene.add_eye_camera(spec, intrinsics), which enlarges it"
            )
        if not 0.0 < near < far:
            raise ModelError(f"clip planes must satisfy 0 < near < far [m], got near={near}, far={far}")
        if configure_gl() is None:
            check_gl()  # raises, saying what was tried
        self.model = model
        self.intrinsics = intrinsics
        self.camera = camera
        self.camera_id = int(camera_id)
        self.near = float(near)
        self.far = float(far)
        self._renderer = None
        try:
            self._renderer = mujoco.Renderer(model, intrinsics.height, intrinsics.width)
        except Exception as exc:  # a third-party GL failure of any type means: cannot render
            message = " ".join(str(exc).split())
            raise rendering_error(f"{os.environ.get('MUJOCO_GL')}: {type(exc).__name__}: {message}") from exc
        self._scene_option = mujoco.MjvOption()

    def render(self, data: mujoco.MjData, out: np.ndarray | None = None) -> np.ndarray:
        """The camera image (height, width, 3) uint8 RGB, top row first, of the state in ``data``.

        Runs MuJoCo's kinematics (``mj_kinematics``, ``mj_camlight``) on ``data`` first, so that
        mocap poses just set and the joint positions after an ``mj_step`` are what is drawn;
        nothing that the dynamics reads is changed.
        """
        if self._renderer is None:
            raise RuntimeError("CameraRenderer.render called after close()")
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_camlight(self.model, data)
        self._renderer.update_scene(data, camera=self.camera_id, scene_option=self._scene_option)
        for view in self._renderer.scene.camera:
            # The frustum is given at the near plane: rescale it to keep the field of view.
            scale = self.near / view.frustum_near
            view.frustum_center *= scale
            view.frustum_width *= scale
            view.frustum_bottom *= scale
            view.frustum_top *= scale
            view.frustum_near = self.near
            view.frustum_far = self.far
        return self._renderer.render(out=out)

    def close(self) -> None:
        """Free the GL context (the renderer cannot render afterwards)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> CameraRenderer:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
