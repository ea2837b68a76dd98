"""A MuJoCo model of an arm the package loads, compiled from the very URDF Pinocchio parsed.

``build_mujoco_arm(robot)`` hands ``robot.urdf_source`` to MuJoCo's own URDF importer (so the
inertias, frames, axes and joint types are MuJoCo's reading of the file, which the tests
compare with Pinocchio's), then makes the model the Robot's: locked joints welded at the
Robot's locked configuration, the Robot's root joint, its gravity and rotor inertias, RK4,
and contacts between the arm and the walls only. ``MujocoArm`` maps Pinocchio's (q, v) to
MuJoCo's (qpos, qvel) by joint name: a continuous joint is a (cos, sin) pair in q and one
hinge angle in qpos.
"""

from __future__ import annotations

import copy
import math
import os
import warnings
import xml.etree.ElementTree as ET
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import mujoco
import numpy as np
import pinocchio as pin

from ..exceptions import ModelError, StateError
from ..obstacles import Wall
from ..robot import Robot

__all__ = ["MESH_FORMATS", "ROOT_JOINT", "MujocoArm", "Payload", "build_mujoco_arm"]

#: Mesh file formats MuJoCo 4 decodes (checked: .dae, .ply, .glb, .gltf, .fbx have no decoder).
MESH_FORMATS = (".stl", ".obj", ".msh")

#: Name of the joint under the URDF's root link, as Pinocchio names it.
ROOT_JOINT = "root_joint"

#: Root joints (``robot.base_joint``) MuJoCo gets: (joint type, axis in the root link's frame).
BASE_JOINT_AXES = {
    "px": (mujoco.mjtJoint.mjJNT_SLIDE, (1.0, 0.0, 0.0)),
    "py": (mujoco.mjtJoint.mjJNT_SLIDE, (0.0, 1.0, 0.0)),
    "pz": (mujoco.mjtJoint.mjJNT_SLIDE, (0.0, 0.0, 1.0)),
    "rx": (mujoco.mjtJoint.mjJNT_HINGE, (1.0, 0.0, 0.0)),
    "ry": (mujoco.mjtJoint.mjJNT_HINGE, (0.0, 1.0, 0.0)),
    "rz": (mujoco.mjtJoint.mjJNT_HINGE, (0.0, 0.0, 1.0)),
}

#: Pinocchio joint models that are prismatic (MuJoCo slide joints); the other one-dof ones are hinges.
PRISMATIC_JOINTS = frozenset(["JointModelPX", "JointModelPY", "JointModelPZ", "JointModelPrismaticUnaligned"])

#: Thickness of a wall's box [m]: its face lies on the wall's plane, the box on the blocked side.
WALL_THICKNESS = 0.05

#: Half width [m] of the box of a wall without a size (a plane, as far as the arm can tell).
UNBOUNDED_WALL_HALF_SIZE = 50.0

#: Colour (RGBA) of the wall boxes.
WALL_RGBA = (0.6, 0.6, 0.65, 0.5)

#: Contact bits: arm geoms (contype 1, conaffinity 0) never touch each other; walls
#: (contype 0, conaffinity 1) touch the arm only; every other geom touches nothing.
ARM_CONTACT = (1, 0)
WALL_CONTACT = (0, 1)
NO_CONTACT = (0, 0)

#: The compiler settings the URDF importer needs here: keep visual geoms, keep the bodies of
#: fixed joints (frames such as the camera's), keep the mesh paths made absolute.
URDF_COMPILER = {"discardvisual": "false", "fusestatic": "false", "strippath": "false"}


@dataclass(frozen=True, eq=False)
class MujocoArm:
    """A compiled MuJoCo model of a Robot and the maps between the two engines' coordinates.

    Attributes:
        model: The compiled ``mujoco.MjModel``.
        robot_name: The Robot's name (for messages).
        joint_names: The Robot's joints in ``robot.model`` order (the MuJoCo joints of the same
            names are the arm's; a scene may add others).
        q_address: Index in Pinocchio's q of each joint's first coordinate (the cosine for a
            continuous joint) (n_joints,).
        qpos_address: Index in MuJoCo's qpos of each joint's angle [rad] or position [m] (n_joints,).
        continuous: Whether each joint is continuous: (cos, sin) in q, one angle in qpos (n_joints,).
        dof_address: MuJoCo dof of each Pinocchio velocity coordinate (nv of the Robot,).
        robot_nq, robot_nv: Sizes of the Robot's q and v.
        arm_geom_ids: The arm's collision geoms (they touch walls only).
        wall_geom_ids: One box geom per wall, in the order the walls were given.
        camera_body: MuJoCo body the Robot's camera frame is fixed to.
        camera_in_body: Pose of the camera frame in that body, homogeneous (4, 4) [m].
    """

    model: mujoco.MjModel
    robot_name: str
    joint_names: tuple[str, ...]
    q_address: np.ndarray
    qpos_address: np.ndarray
    continuous: np.ndarray
    dof_address: np.ndarray
    robot_nq: int
    robot_nv: int
    arm_geom_ids: np.ndarray
    wall_geom_ids: np.ndarray
    camera_body: str
    camera_in_body: np.ndarray
    _scalar: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)
    _unit: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self):
        scalar, unit = ~self.continuous, self.continuous
        object.__setattr__(self, "_scalar", (self.q_address[scalar], self.qpos_address[scalar]))
        object.__setattr__(self, "_unit", (self.q_address[unit], self.qpos_address[unit]))

    def q_to_qpos(self, q, qpos: np.ndarray | None = None) -> np.ndarray:
        """MuJoCo qpos (model.nq,) of Pinocchio's q (robot nq,): the arm's joints from q, the
        rest from ``qpos`` (default the model's qpos0)."""
        q = _vector(q, self.robot_nq, "q", self.robot_name)
        out = self.model.qpos0.copy() if qpos is None else np.array(qpos, dtype=float)
        q_index, qpos_index = self._scalar
        out[qpos_index] = q[q_index]
        cos_index, qpos_index = self._unit
        out[qpos_index] = np.arctan2(q[cos_index + 1], q[cos_index])
        return out

    def qpos_to_q(self, qpos) -> np.ndarray:
        """Pinocchio's q (robot nq,) of MuJoCo's qpos (model.nq,): continuous joints as (cos, sin)."""
        qpos = _vector(qpos, self.model.nq, "qpos", self.robot_name)
        q = np.empty(self.robot_nq)
        q_index, qpos_index = self._scalar
        q[q_index] = qpos[qpos_index]
        cos_index, qpos_index = self._unit
        angle = qpos[qpos_index]
        q[cos_index], q[cos_index + 1] = np.cos(angle), np.sin(angle)
        return q

    def v_to_qvel(self, v, qvel: np.ndarray | None = None) -> np.ndarray:
        """MuJoCo qvel (model.nv,) of Pinocchio's v (robot nv,) [rad/s or m/s]; the rest from
        ``qvel`` (default zero)."""
        v = _vector(v, self.robot_nv, "v", self.robot_name)
        out = np.zeros(self.model.nv) if qvel is None else np.array(qvel, dtype=float)
        out[self.dof_address] = v
        return out

    def qvel_to_v(self, qvel) -> np.ndarray:
        """Pinocchio's v (robot nv,) of MuJoCo's qvel (model.nv,) [rad/s or m/s]."""
        return _vector(qvel, self.model.nv, "qvel", self.robot_name)[self.dof_address]


def build_mujoco_arm(
    robot: Robot,
    *,
    joint_damping: float | Sequence[float] | str = 0.0,
    joint_friction: float | Sequence[float] | str = 0.0,
    armature: float | Sequence[float] = 0.0,
    mass_scale: float = 1.0,
    walls: Sequence[Wall] = (),
    timestep: float = 1e-3,
    scene: Sequence[Callable[[mujoco.MjSpec], None]] = (),
    payload: Payload | None = None,
) -> MujocoArm:
    """The MuJoCo model of ``robot``, compiled from ``robot.urdf_source`` by MuJoCo's URDF importer.

    Args:
        robot: A Robot loaded from a URDF (``from_urdf``, ``from_urdf_string``,
            ``from_example_robot_data``).
        joint_damping: Viscous damping of each joint [N m s/rad or N s/m]: one number, one per
            joint of the Robot (``robot.model`` order), or ``"urdf"`` for the URDF's
            ``<dynamics damping>``. The URDF's values are not used by default.
        joint_friction: Dry friction (MuJoCo ``frictionloss``) [N m or N], as ``joint_damping``
            (``"urdf"``: the URDF's ``<dynamics friction>``).
        armature: Rotor inertia added to each joint [kg m^2 or kg], one number or one per
            joint; ``robot.model.armature`` (an SRDF's rotor inertias) is added to it.
        mass_scale: Every body's mass and rotational inertia times this (as the Pinocchio plant
            of ``robot.plant_mass_scale``).
        walls: Obstacles, each a thin box on the blocked side of its plane that the arm touches.
        timestep: Integration step of ``mj_step`` [s] (RK4).
        scene: Functions ``f(spec)`` applied to the ``mujoco.MjSpec`` before it is compiled
            (markers, cameras, lights); geoms they add touch nothing.
        payload: A solid sphere fixed in the camera frame (after ``mass_scale``), as the
            Pinocchio plant's ``plant.payload``.

    Raises:
        ModelError: A Robot without a URDF, a root joint MuJoCo is not given here (planar,
            free flyer), a missing collision mesh, bad joint parameters, or a model that does
            not compile.
    """
    where = f"robot {robot.name!r}"
    source = robot.urdf_source
    if source is None:
        raise ModelError(
            f"{where} was not loaded from a URDF (an SDF model or a bare pin.Model): "
            "plant.engine: mujoco compiles the robot's URDF; load it with Robot.from_urdf, "
            "from_urdf_string or from_example_robot_data"
        )
    if source.base_joint is not None and source.base_joint not in BASE_JOINT_AXES:
        raise ModelError(
            f"robot.base_joint {source.base_joint!r} of {where} is not available with "
            f"plant.engine: mujoco (its root joints: {sorted(BASE_JOINT_AXES)}); choose one of "
            "those, or the Pinocchio plant"
        )
    mass_scale = float(mass_scale)
    if not (math.isfinite(mass_scale) and mass_scale > 0.0):
        raise ModelError(f"mass_scale must be a positive number, got {mass_scale}")
    timestep = float(timestep)
    if not (math.isfinite(timestep) and timestep > 0.0):
        raise ModelError(f"timestep must be a positive number [s], got {timestep}")
    joint_names = tuple(robot.joint_names)
    damping = _per_joint(joint_damping, joint_names, "joint_damping", allow_urdf=True)
    friction = _per_joint(joint_friction, joint_names, "joint_friction", allow_urdf=True)
    added_armature = _per_joint(armature, joint_names, "armature", allow_urdf=False)

    text, dropped = _urdf_for_mujoco(source.text, source.package_dirs, where)
    if dropped:
        warnings.warn(_dropped_message(dropped, where), stacklevel=2)
    try:
        spec = mujoco.MjSpec.from_string(text)
    except Exception as exc:  # MuJoCo raises ValueError with its parser's message
        raise ModelError(f"MuJoCo cannot import the URDF of {where}: {exc}") from exc
    # Pinocchio gives a link without <inertial> no mass: never infer one from its geoms.
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_RK4
    spec.option.timestep = timestep
    spec.option.gravity = np.asarray(robot.model.gravity.linear, dtype=float)

    arm_geoms = _name_arm_geoms(spec)
    _weld_locked_joints(spec, robot, where)
    if source.base_joint is not None:
        _add_root_joint(spec, source.base_joint, where)
    _set_joint_parameters(spec, robot, damping, friction, added_armature, where)
    if mass_scale != 1.0:
        _scale_masses(spec, mass_scale)
    if payload is not None:
        _add_payload(spec, robot, payload, where)
    wall_geoms = [_add_wall(spec, index, wall) for index, wall in enumerate(walls)]
    for build in scene:
        build(spec)
    for geom in spec.geoms:
        if geom.name in wall_geoms:
            geom.contype, geom.conaffinity = WALL_CONTACT
        elif arm_geoms.get(geom.name, False):
            geom.contype, geom.conaffinity = ARM_CONTACT
        else:
            geom.contype, geom.conaffinity = NO_CONTACT
    try:
        model = spec.compile()
    except Exception as exc:
        raise ModelError(f"MuJoCo cannot compile the model of {where}: {exc}") from exc

    q_address, qpos_address, continuous, dof_address = _coordinate_maps(model, robot, where)
    camera_body, camera_in_body = _camera_body(model, robot, where)
    return MujocoArm(
        model=model,
        robot_name=robot.name,
        joint_names=joint_names,
        q_address=q_address,
        qpos_address=qpos_address,
        continuous=continuous,
        dof_address=dof_address,
        robot_nq=robot.nq,
        robot_nv=robot.nv,
        arm_geom_ids=_geom_ids(model, [name for name, collides in arm_geoms.items() if collides]),
        wall_geom_ids=_geom_ids(model, wall_geoms),
        camera_body=camera_body,
        camera_in_body=camera_in_body,
    )


# ---------------------------------------------------------------------------- the URDF text
#: Key of the visual mesh files that are not found, among the dropped files by format.
MISSING = "missing"


def _urdf_for_mujoco(text: str, package_dirs: Sequence[str], where: str) -> tuple[str, dict[str, set[str]]]:
    """The URDF with absolute mesh paths, without the visual meshes MuJoCo cannot read, with
    visuals standing in for the collision geometry of links that have none, and with the
    compiler settings of ``URDF_COMPILER``; and the dropped visual mesh files by format
    (``MISSING`` for files not found)."""
    try:
        root = ET.fromstring(text.encode("utf-8"))
    except ET.ParseError as exc:
        raise ModelError(f"the URDF of {where} does not parse: {exc}") from exc
    dropped: dict[str, set[str]] = {}
    for link in root.iter("link"):
        for visual in link.findall("visual"):
            mesh = visual.find("geometry/mesh")
            if mesh is None:
                continue
            path = _mesh_path(mesh.get("filename", ""), package_dirs)
            fmt = os.path.splitext(path or mesh.get("filename", ""))[1].lower()
            if path is None or fmt not in MESH_FORMATS:
                # A visual mesh is only for drawing: an unreadable or missing one goes.
                dropped.setdefault(fmt if path else MISSING, set()).add(mesh.get("filename", ""))
                link.remove(visual)
            else:
                mesh.set("filename", path)
        for collision in link.findall("collision"):
            mesh = collision.find("geometry/mesh")
            if mesh is None:
                continue
            filename = mesh.get("filename", "")
            path = _mesh_path(filename, package_dirs)
            if path is None:
                raise ModelError(
                    f'the collision mesh "{filename}" of link "{link.get("name")}" of {where} is '
                    f"not found under the package folders {list(package_dirs)}"
                )
            if os.path.splitext(path)[1].lower() not in MESH_FORMATS:
                raise ModelError(
                    f'the collision mesh "{filename}" of link "{link.get("name")}" of {where} is in '
                    f"a format MuJoCo cannot read; it reads {list(MESH_FORMATS)}"
                )
            mesh.set("filename", path)
        if link.find("collision") is None:
            for visual in link.findall("visual"):
                collision = copy.deepcopy(visual)
                collision.tag = "collision"
                for material in collision.findall("material"):
                    collision.remove(material)
                link.append(collision)
    extension = root.find("mujoco")
    if extension is None:
        extension = ET.Element("mujoco")
        root.insert(0, extension)
    compiler = extension.find("compiler")
    if compiler is None:
        compiler = ET.SubElement(extension, "compiler")
    for key, value in URDF_COMPILER.items():
        compiler.set(key, value)
    return ET.tostring(root, encoding="unicode"), dropped


def _dropped_message(dropped: dict[str, set[str]], where: str) -> str:
    """The one warning of a build that dropped visual meshes: their formats and a few files."""
    files = sorted(set().union(*dropped.values()))
    shown = ", ".join(os.path.basename(f) for f in files[:3]) + (", ..." if len(files) > 3 else "")
    unreadable = sorted(k for k in dropped if k != MISSING)
    reasons = []
    if unreadable:
        reasons.append(f"MuJoCo cannot read {', '.join(unreadable)} meshes (it reads {', '.join(MESH_FORMATS)})")
    if MISSING in dropped:
        reasons.append(f"{len(dropped[MISSING])} visual mesh files are not found")
    return (
        f"{'; '.join(reasons)}: {len(files)} visual meshes of {where} are dropped ({shown}) and "
        "its collision geometry is drawn instead"
    )


def _mesh_path(filename: str, package_dirs: Sequence[str]) -> str | None:
    """The absolute file of a URDF mesh name (``package://``, ``file://``, absolute or
    relative to a package folder), or None when no such file exists."""
    if filename.startswith("file://"):
        filename = filename[len("file://") :]
    if filename.startswith("package://"):
        inside = filename[len("package://") :]
        # Pinocchio's convention: a package folder holds the package; ROS's: it is the package.
        candidates = [os.path.join(folder, inside) for folder in package_dirs]
        if "/" in inside:
            candidates += [os.path.join(folder, inside.split("/", 1)[1]) for folder in package_dirs]
    elif os.path.isabs(filename):
        candidates = [filename]
    else:
        candidates = [os.path.join(folder, filename) for folder in package_dirs]
    for candidate in candidates:
        if os.path.isfile(candidate):
            return os.path.abspath(candidate)
    return None


# ---------------------------------------------------------------------------- the spec
def _name_arm_geoms(spec: mujoco.MjSpec) -> dict[str, bool]:
    """Name every geom the URDF gave ``<link>/collision/<k>`` or ``<link>/visual/<k>``; the
    name -> whether it is collision geometry (the importer puts visuals in group 1, no contact)."""
    names = {}
    for body in spec.bodies:
        counts = {"collision": 0, "visual": 0}
        for geom in body.geoms:
            kind = "visual" if geom.contype == 0 and geom.conaffinity == 0 else "collision"
            geom.name = f"{body.name}/{kind}/{counts[kind]}"
            counts[kind] += 1
            names[geom.name] = kind == "collision"
    return names


def _weld_locked_joints(spec: mujoco.MjSpec, robot: Robot, where: str) -> None:
    """Remove the Robot's locked joints, their value baked into the child body's pose, and the
    equality constraints of mimic joints (the Robot allows those only when both are locked)."""
    locked = set(robot.locked_joints)
    for equality in list(spec.equalities):
        if equality.type == mujoco.mjtEq.mjEQ_JOINT and (equality.name1 in locked or equality.name2 in locked):
            spec.delete(equality)
    for name in robot.locked_joints:
        joint = spec.joint(name)
        if joint is None:
            raise ModelError(f'locked joint "{name}" of {where} is not a joint of its MuJoCo model')
        coordinates = robot.locked_joint_coordinates[name]
        # One value, or (cos, sin) for a continuous joint.
        value = coordinates[0] if len(coordinates) == 1 else math.atan2(coordinates[1], coordinates[0])
        body = joint.parent
        axis = np.asarray(joint.axis, dtype=float)
        axis = axis / np.linalg.norm(axis)
        displacement = value - float(joint.ref)
        body_quat = np.asarray(body.quat, dtype=float)
        body_quat = body_quat / np.linalg.norm(body_quat)
        if joint.type == mujoco.mjtJoint.mjJNT_HINGE:
            turn = np.zeros(4)
            mujoco.mju_axisAngle2Quat(turn, axis, displacement)
            # A turn about an axis through the joint's position p: x -> p + R (x - p).
            pivot = np.asarray(joint.pos, dtype=float)
            turned_pivot = np.zeros(3)
            mujoco.mju_rotVecQuat(turned_pivot, pivot, turn)
            shift = pivot - turned_pivot
            new_quat = np.zeros(4)
            mujoco.mju_mulQuat(new_quat, body_quat, turn)
            body.quat = new_quat
        elif joint.type == mujoco.mjtJoint.mjJNT_SLIDE:
            shift = axis * displacement
        else:
            raise ModelError(f'locked joint "{name}" of {where} is neither a hinge nor a slide in MuJoCo')
        shift_in_parent = np.zeros(3)
        mujoco.mju_rotVecQuat(shift_in_parent, shift, body_quat)
        body.pos = np.asarray(body.pos, dtype=float) + shift_in_parent
        spec.delete(joint)


def _add_root_joint(spec: mujoco.MjSpec, base_joint: str, where: str) -> None:
    """Pinocchio's root joint under the URDF's root link (which then moves, and its mass counts)."""
    root = spec.worldbody.first_body()
    if root is None or root.first_joint() is not None:
        raise ModelError(f"the URDF of {where} has no fixed root link to put robot.base_joint {base_joint!r} under")
    kind, axis = BASE_JOINT_AXES[base_joint]
    root.add_joint(name=ROOT_JOINT, type=kind, axis=list(axis))


def _set_joint_parameters(spec, robot: Robot, damping, friction, added_armature, where: str) -> None:
    """Damping, dry friction and armature of each Robot joint, by name."""
    rotor_armature = np.asarray(robot.model.armature, dtype=float).reshape(-1)
    for k, name in enumerate(robot.joint_names):
        joint = spec.joint(name)
        if joint is None:
            raise ModelError(f'joint "{name}" of {where} is not a joint of its MuJoCo model')
        velocity_index = robot.model.joints[robot.model.getJointId(name)].idx_v
        if damping is not None:
            joint.damping = [damping[k], 0.0, 0.0]  # linear only: the polynomial terms are off
        if friction is not None:
            joint.frictionloss = friction[k]
        joint.armature = added_armature[k] + rotor_armature[velocity_index]


def _scale_masses(spec: mujoco.MjSpec, mass_scale: float) -> None:
    """Every body's mass and rotational inertia times ``mass_scale`` (centres of mass unchanged)."""
    for body in spec.bodies[1:]:  # the world body first
        body.mass = mass_scale * body.mass
        body.inertia = mass_scale * np.asarray(body.inertia, dtype=float)
        full = np.asarray(body.fullinertia, dtype=float)
        if np.all(np.isfinite(full)):  # NaN marks "not given": the diagonal inertia is used
            body.fullinertia = mass_scale * full


def _add_wall(spec: mujoco.MjSpec, index: int, wall: Wall) -> str:
    """A thin box on the blocked side of the wall's plane, its face on the plane; the name."""
    normal = np.asarray(wall.normal, dtype=float)
    size = getattr(wall, "size", None)
    if size:
        half_width, half_height = 0.5 * float(size[0]), 0.5 * float(size[1])
    else:
        half_width = half_height = UNBOUNDED_WALL_HALF_SIZE
    # The box's z axis along the normal, turned as the 3D viewer turns its wall box.
    x, y, z, w = pin.Quaternion.FromTwoVectors(np.array([0.0, 0.0, 1.0]), normal).coeffs()
    name = f"wall/{index}/{wall.name}"
    spec.worldbody.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[half_width, half_height, 0.5 * WALL_THICKNESS],
        pos=np.asarray(wall.point, dtype=float) - 0.5 * WALL_THICKNESS * normal,
        quat=[w, x, y, z],
        rgba=list(WALL_RGBA),
    )
    return name


# ---------------------------------------------------------------------------- after compiling
def _coordinate_maps(model: mujoco.MjModel, robot: Robot, where: str):
    """(q_address, qpos_address, continuous, dof_address) of the Robot's joints, by name."""
    q_address, qpos_address, continuous = [], [], []
    dof_address = np.empty(robot.nv, dtype=int)
    for name in robot.joint_names:
        pin_joint = robot.model.joints[robot.model.getJointId(name)]
        joint_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if joint_id < 0:
            raise ModelError(f'joint "{name}" of {where} is not a joint of its MuJoCo model')
        kind = model.jnt_type[joint_id]
        expected = (
            mujoco.mjtJoint.mjJNT_SLIDE if pin_joint.shortname() in PRISMATIC_JOINTS else mujoco.mjtJoint.mjJNT_HINGE
        )
        if pin_joint.nv != 1 or kind != expected:
            raise ModelError(
                f'joint "{name}" of {where} is {pin_joint.shortname()} in Pinocchio and '
                f"{mujoco.mjtJoint(kind).name} in MuJoCo: only revolute, continuous and prismatic "
                "joints are mapped"
            )
        q_address.append(pin_joint.idx_q)
        qpos_address.append(model.jnt_qposadr[joint_id])
        continuous.append(pin_joint.nq == 2)
        dof_address[pin_joint.idx_v] = model.jnt_dofadr[joint_id]
    return (
        np.array(q_address, dtype=int),
        np.array(qpos_address, dtype=int),
        np.array(continuous, dtype=bool),
        dof_address,
    )


@dataclass(frozen=True)
class Payload:
    """A solid sphere of ``mass`` [kg] and ``radius`` [m] centred at ``position`` [m] in the camera frame."""

    mass: float
    position: tuple
    radius: float


def _camera_links(robot: Robot):
    """(link name, the camera frame's pose in the link) for each URDF link the camera frame is
    fixed to: the camera frame itself if it is a link, then every link moved by its joint.

    A URDF link is a Pinocchio BODY frame and a MuJoCo body of the same name.
    """
    frames = robot.model.frames
    camera = frames[robot.camera_frame_id]
    candidates = [camera] if camera.type == pin.FrameType.BODY else []
    candidates += [f for f in frames if f.type == pin.FrameType.BODY and f.parentJoint == camera.parentJoint]
    for frame in candidates:
        yield frame.name, frame.placement.inverse() * camera.placement


def _add_payload(spec: mujoco.MjSpec, robot: Robot, payload: Payload, where: str) -> None:
    """A massive body welded to the link the camera frame is fixed to."""
    for name, camera_in_link in _camera_links(robot):
        body = spec.body(name)
        if body is None:
            continue
        centre = camera_in_link.act(np.asarray(payload.position, dtype=float))
        child = body.add_body(name="payload", pos=centre)
        child.ipos = [0.0, 0.0, 0.0]  # the centre of mass at the body's origin (else the compiler copies pos)
        child.mass = float(payload.mass)
        child.inertia = [0.4 * payload.mass * payload.radius**2] * 3
        child.explicitinertial = True
        return
    raise ModelError(f'the camera frame "{robot.camera_frame}" of {where} is fixed to no body for a payload')


def _camera_body(model: mujoco.MjModel, robot: Robot, where: str) -> tuple[str, np.ndarray]:
    """The MuJoCo body the camera frame is fixed to, and the frame's pose in it (4, 4)."""
    for name, camera_in_link in _camera_links(robot):
        if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, name) >= 0:
            return name, camera_in_link.homogeneous
    raise ModelError(f'the camera frame "{robot.camera_frame}" of {where} is fixed to no body of its MuJoCo model')


def _geom_ids(model: mujoco.MjModel, names: Sequence[str]) -> np.ndarray:
    return np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name) for name in names], dtype=int)


# ---------------------------------------------------------------------------- arguments
def _per_joint(value, joint_names: Sequence[str], what: str, allow_urdf: bool) -> np.ndarray | None:
    """One non-negative number per joint (robot.model order); None for ``"urdf"``."""
    if allow_urdf and isinstance(value, str) and value == "urdf":
        return None
    try:
        values = np.broadcast_to(np.asarray(value, dtype=float), (len(joint_names),)).copy()
    except (TypeError, ValueError):
        extra = ', or "urdf" for the URDF\'s <dynamics>' if allow_urdf else ""
        raise ModelError(
            f"{what} must be one number or {len(joint_names)} (one per joint {list(joint_names)}){extra}, got {value!r}"
        ) from None
    if not np.all(np.isfinite(values)) or np.any(values < 0.0):
        raise ModelError(f"{what} must be finite and >= 0 for every joint {list(joint_names)}, got {values.tolist()}")
    return values


def _vector(value, size: int, name: str, robot_name: str) -> np.ndarray:
    out = np.asarray(value, dtype=float).reshape(-1)
    if out.shape != (size,):
        raise StateError(f"{name} must have {size} entries for {robot_name}, got {out.size}")
    return out
