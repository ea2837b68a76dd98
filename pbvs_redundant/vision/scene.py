"""Scene callables for a MuJoCo ``MjSpec``: the marker, the eye camera, lights and occluders.

Each ``add_*`` edits a spec before it is compiled (``functools.partial(add_marker,
marker=...)`` is a scene callable ``f(spec)``; ``vision_scene`` bundles them). Every object
the vision code moves is a mocap body, placed with ``set_mocap_pose`` from a
``pinocchio.SE3`` world pose; none of their geoms collides (contype = conaffinity = 0) or
has mass that matters (mocap bodies are not simulated).

- The marker body's frame is the object frame of ``Marker.corners()``: the black square in
  its z = 0 plane, seen from +z.
- The eye body's frame is the package camera frame of ``Intrinsics`` (x right, y down,
  looking along +z for ``"+z"``; x right, y up, looking along -z for ``"-z"``). A MuJoCo
  camera looks along its own -z with y up, so for ``"+z"`` it is turned by pi about x.
- An occluder is a grey box, parked at ``PARKED_POSITION`` (below the world, beyond the
  eye camera's far clip plane, ``render.FAR_CLIP``) until it is placed.

A parked occluder is part of the compiled model, and MuJoCo's ``model.stat.extent`` (which
sets its default clip planes and the free camera's distance) grows to reach it.
``CameraRenderer`` sets its own clip planes, so the eye camera does not depend on it.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping

import mujoco
import numpy as np
import pinocchio as pin

from ..exceptions import ConfigError, ModelError
from .intrinsics import Intrinsics
from .marker import TEXTURE_PIXELS_PER_CELL, Marker

__all__ = [
    "EYE_SAMPLES",
    "HEADLIGHT",
    "MARKER_THICKNESS",
    "PARKED_POSITION",
    "add_eye_camera",
    "add_lights",
    "add_marker",
    "add_occluder",
    "park",
    "set_mocap_pose",
    "vision_scene",
]

#: Thickness of the marker's board [m]; its front face is the body's z = 0 plane.
MARKER_THICKNESS = 1e-3
#: Where a parked occluder waits: 10 m below the world origin [m], out of the eye camera's view.
PARKED_POSITION = (0.0, 0.0, -10.0)
#: The headlight (a directional light at the viewing camera, along its view): mostly ambient,
#: so that the marker's white is at least 0.5 + 0.5 cos(tilt) (0.9 at 35 deg), the same across
#: the whole marker, and without specular highlights.
HEADLIGHT = {"ambient": (0.5, 0.5, 0.5), "diffuse": (0.5, 0.5, 0.5), "specular": (0.0, 0.0, 0.0)}
#: The overhead light added by ``add_lights``: directional, straight down, no shadows.
OVERHEAD_DIFFUSE = (0.3, 0.3, 0.3)
#: The occluder's colour (RGBA): mid grey, neither the marker's black nor its white.
OCCLUDER_RGBA = (0.5, 0.5, 0.5, 1.0)
#: Multisamples of the offscreen buffer set by ``add_eye_camera``: none. The marker's corners
#: are edges inside its texture, which texture filtering smooths whatever the multisampling
#: (the corner errors came out identical with 0, 2, 4 and 8 samples), while multisampling
#: slows Mesa's software renderer several times over; it smooths only the outlines of
#: geometry (the board's edge, occluders, the arm).
EYE_SAMPLES = 0
#: A MuJoCo camera looks along its -z with y up; the package's "+z" camera is that turned by
#: pi about x (w, x, y, z).
_CAMERA_QUAT = {"+z": (0.0, 1.0, 0.0, 0.0), "-z": (1.0, 0.0, 0.0, 0.0)}


def add_marker(
    spec: mujoco.MjSpec, marker: Marker, name: str = "target", pixels_per_cell: int = TEXTURE_PIXELS_PER_CELL
) -> mujoco.MjsBody:
    """Add the mocap body ``name`` carrying ``marker`` on a thin board; return the body.

    The board is a box ``Marker.outer_size`` square (black square plus quiet zone) and
    ``MARKER_THICKNESS`` thick, its front face at z = 0, textured with
    ``marker.texture(pixels_per_cell)`` on a matte material (no specular, no reflection),
    and casts no shadow. Texture and material are named ``{name}_marker``.
    """
    image = marker.texture(pixels_per_cell)
    height, width = image.shape[:2]
    texture = spec.add_texture(
        name=f"{name}_marker", type=mujoco.mjtTexture.mjTEXTURE_2D, width=width, height=height, nchannel=3
    )
    texture.data = image.tobytes()
    material = spec.add_material(name=f"{name}_marker", specular=0.0, shininess=0.0, reflectance=0.0)
    material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = texture.name
    body = spec.worldbody.add_body(name=name, mocap=True)
    half = 0.5 * marker.outer_size
    half_thickness = 0.5 * MARKER_THICKNESS
    body.add_geom(
        name=f"{name}_marker",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half, half, half_thickness],
        pos=[0.0, 0.0, -half_thickness],
        material=material.name,
        contype=0,
        conaffinity=0,
        castshadow=False,
    )
    return body


def add_eye_camera(
    spec: mujoco.MjSpec, intrinsics: Intrinsics, name: str = "eye", samples: int | None = EYE_SAMPLES
) -> mujoco.MjsBody:
    """Add the mocap body ``name`` with the camera ``name``, whose frame is the package camera frame.

    The camera's ``fovy`` and ``resolution`` are the intrinsics'; the offscreen buffer
    (``spec.visual.global_.offwidth/offheight``) is enlarged to hold its image.

    Args:
        samples: Multisamples of the offscreen buffer (``spec.visual.quality.offsamples``),
            shared by every offscreen renderer of the model; None leaves the spec's.
    """
    body = spec.worldbody.add_body(name=name, mocap=True)
    body.add_camera(
        name=name,
        quat=list(_CAMERA_QUAT[intrinsics.optical_axis]),
        fovy=intrinsics.fovy,
        resolution=[intrinsics.width, intrinsics.height],
    )
    visual = spec.visual.global_
    visual.offwidth = max(int(visual.offwidth), intrinsics.width)
    visual.offheight = max(int(visual.offheight), intrinsics.height)
    if samples is not None:
        spec.visual.quality.offsamples = int(samples)
    return body


def add_lights(spec: mujoco.MjSpec, name: str = "overhead") -> mujoco.MjsLight:
    """Set the headlight to ``HEADLIGHT`` and add a shadowless overhead light ``name``; return it."""
    headlight = spec.visual.headlight
    headlight.active = 1
    for key, value in HEADLIGHT.items():
        setattr(headlight, key, list(value))
    return spec.worldbody.add_light(
        name=name,
        type=mujoco.mjtLightType.mjLIGHT_DIRECTIONAL,
        pos=[0.0, 0.0, 3.0],
        dir=[0.0, 0.0, -1.0],
        diffuse=list(OVERHEAD_DIFFUSE),
        specular=[0.0, 0.0, 0.0],
        castshadow=False,
    )


def add_occluder(spec: mujoco.MjSpec, size, name: str = "occluder") -> mujoco.MjsBody:
    """Add a mocap box ``name`` of side lengths ``size`` (3,) [m] (or a cube of side ``size``), parked.

    It starts (and ``park`` puts it back) at ``PARKED_POSITION``.
    """
    sides = np.broadcast_to(np.asarray(size, dtype=float), (3,))
    if not (np.all(np.isfinite(sides)) and np.all(sides > 0)):
        raise ConfigError(f"occluder {name!r}: size must be positive side lengths [m], got {size!r}")
    body = spec.worldbody.add_body(name=name, mocap=True, pos=list(PARKED_POSITION))
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=(0.5 * sides).tolist(),
        rgba=list(OCCLUDER_RGBA),
        contype=0,
        conaffinity=0,
    )
    return body


def vision_scene(
    marker: Marker,
    intrinsics: Intrinsics,
    target: str = "target",
    camera: str = "eye",
    occluders: Mapping[str, object] | None = None,
    lights: bool = True,
) -> Callable[[mujoco.MjSpec], None]:
    """A scene callable ``f(spec)`` adding the marker, the eye camera, the lights and occluders.

    Args:
        occluders: name -> size (see ``add_occluder``).
        lights: Whether to call ``add_lights``.
    """

    def scene(spec: mujoco.MjSpec) -> None:
        add_marker(spec, marker, name=target)
        add_eye_camera(spec, intrinsics, name=camera)
        if lights:
            add_lights(spec)
        for name, size in (occluders or {}).items():
            add_occluder(spec, size, name=name)

    return scene


# ---------------------------------------------------------------------------- poses
def _mocap_index(model: mujoco.MjModel, body_name: str) -> int:
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, body_name)
    index = int(model.body_mocapid[body]) if body >= 0 else -1
    if index < 0:
        names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, b) for b in np.nonzero(model.body_mocapid >= 0)[0]]
        raise ModelError(f"{body_name!r} is not a mocap body of the MuJoCo model; mocap bodies: {names}")
    return index


def set_mocap_pose(model: mujoco.MjModel, data: mujoco.MjData, body_name: str, pose: pin.SE3) -> None:
    """Put the mocap body ``body_name`` at the world pose ``pose`` (g_w,body).

    Sets ``data.mocap_pos`` and ``data.mocap_quat``; the body's world pose follows at the next
    kinematics pass (``mj_kinematics``, ``mj_forward``, ``mj_step``, or ``CameraRenderer.render``).
    """
    index = _mocap_index(model, body_name)
    data.mocap_pos[index] = pose.translation
    quat = np.empty(4)
    mujoco.mju_mat2Quat(quat, np.ascontiguousarray(pose.rotation).reshape(-1))
    data.mocap_quat[index] = quat


def park(model: mujoco.MjModel, data: mujoco.MjData, body_name: str) -> None:
    """Put the mocap body ``body_name`` (an occluder) back at ``PARKED_POSITION``."""
    set_mocap_pose(model, data, body_name, pin.SE3(np.eye(3), np.array(PARKED_POSITION)))
