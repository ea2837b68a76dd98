"""A serial arm in Pinocchio with a camera frame, task axes and the single update point.

``Robot`` owns the Pinocchio model; ``Robot.update(q, dq)`` makes every Pinocchio call the
controller needs for one (q, dq) and returns a ``RobotState`` that everything else reads.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from .exceptions import ModelError, StateError

__all__ = ["AXIS_NAMES", "Robot", "RobotState"]

#: Components of the camera's body twist, in the paper's order [v; w].
AXIS_NAMES = ("vx", "vy", "vz", "wx", "wy", "wz")

#: A dropped task axis counts as unreachable when its Jacobian row stays below this [m/rad].
DROPPED_AXIS_TOLERANCE = 1e-9

_BASE_JOINTS = {
    "px": pin.JointModelPX,
    "py": pin.JointModelPY,
    "pz": pin.JointModelPZ,
    "rx": pin.JointModelRX,
    "ry": pin.JointModelRY,
    "rz": pin.JointModelRZ,
    "planar": pin.JointModelPlanar,
    "free_flyer": pin.JointModelFreeFlyer,
}


def _base_joint_model(base_joint: str | None):
    if base_joint is None:
        return None
    if base_joint not in _BASE_JOINTS:
        raise ModelError(
            f"base joint {base_joint!r} is not one of {sorted(_BASE_JOINTS)} "
            "(px/py/pz: prismatic rail along x/y/z; rx/ry/rz: revolute base)"
        )
    return _BASE_JOINTS[base_joint]()


@dataclass(frozen=True)
class RobotState:
    """What one update at (q, dq) computed; arrays are read-only by convention.

    Attributes:
        q: Configuration (nq,).
        dq: Joint velocity (nv,) [rad/s or m/s].
        M: Joint inertia matrix (nv, nv), symmetric.
        M_inv: Its inverse (nv, nv), symmetric.
        C: Coriolis matrix (nv, nv), with M_dot = C + C^T.
        g: Generalized gravity N(q) of (19) (nv,) [N m].
        body_jacobian_6d: LOCAL camera-frame Jacobian, all six rows (6, nv).
        body_jacobian_6d_rate: Its time derivative (6, nv).
        camera_pose: World pose of the camera frame g_wc.
    """

    q: np.ndarray
    dq: np.ndarray
    M: np.ndarray
    M_inv: np.ndarray
    C: np.ndarray
    g: np.ndarray
    body_jacobian_6d: np.ndarray
    body_jacobian_6d_rate: np.ndarray
    camera_pose: pin.SE3


class Robot:
    """A serial arm with a camera frame and the task axes its camera is controlled along.

    Args:
        model: Pinocchio model of the arm (not modified; locked joints are removed from a copy).
        camera_frame: Name of the frame the camera is rigidly attached to.
        task_axes: Subset of ``AXIS_NAMES`` the task controls; default all six.
        locked_joints: Names of joints to lock at ``locked_configuration`` (e.g. fingers).
        locked_configuration: Configuration of the full model used for locked joints
            (default: neutral).
        gravity: World gravity [m/s^2] (3,), default the model's.
        visual_model: Optional Pinocchio geometry model for viewers.
        name: A label for messages and results.
    """

    def __init__(
        self,
        model: pin.Model,
        camera_frame: str,
        task_axes: Sequence[str] | None = None,
        locked_joints: Sequence[str] = (),
        locked_configuration: np.ndarray | None = None,
        gravity: Sequence[float] | None = None,
        visual_model: pin.GeometryModel | None = None,
        name: str = "",
        source: str = "",
    ):
        self.name = name or model.name
        self.source = source
        model, visual_model = _lock_joints(model, visual_model, locked_joints, locked_configuration)
        self.model = model
        self.visual_model = visual_model
        if gravity is not None:
            gravity = np.asarray(gravity, dtype=float).reshape(-1)
            if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
                raise ModelError(f"gravity must be 3 finite numbers [m/s^2], got {gravity}")
            self.model.gravity.linear = gravity
        self.locked_joints = tuple(locked_joints)
        if not model.existFrame(camera_frame):
            names = [f.name for f in model.frames]
            raise ModelError(f'camera frame "{camera_frame}" is not a frame of the robot; frames: {names}')
        self.camera_frame = camera_frame
        self.camera_frame_id = model.getFrameId(camera_frame)
        self.task_axes = _check_axes(task_axes)
        self.axes = np.array([AXIS_NAMES.index(a) for a in self.task_axes], dtype=int)
        self.dropped_axes = np.array(
            [i for i, a in enumerate(AXIS_NAMES) if a not in self.task_axes], dtype=int
        )
        self.nq, self.nv = model.nq, model.nv
        self.n = model.nv
        self.m = len(self.axes)
        self.r = self.n - self.m
        if self.r < 0:
            raise ModelError(
                f"the arm has {self.n} joints but the task has {self.m} axes {list(self.task_axes)}: "
                f"redundancy r = n - m = {self.r} < 0; drop task axes or use an arm with at least "
                f"{self.m} joints"
            )
        masses = [model.inertias[i].mass for i in range(1, model.njoints)]
        if sum(masses) <= 0.0:
            raise ModelError(f'robot "{self.name}" has no link with mass: dynamics need inertias')
        self.data = model.createData()
        #: Pinocchio's own arrays (M and M^-1 upper triangles, C, N) that every pass overwrites:
        #: views, read once here because each attribute read builds a new array object (~0.7 us).
        self.dynamics_views = (self.data.M, self.data.Minv, self.data.C, self.data.g)
        self._pass_arguments = (None, None)
        # Views of the joint placements' translations in data.oMi, live like dynamics_views.
        self._joint_placements = [self.data.oMi[j] for j in range(1, model.njoints)]
        self._joint_origin_views = [placement.translation for placement in self._joint_placements]
        # The camera frame's placement in data.oMf (updated by each pass), as views.
        placement = self._camera_placement = self.data.oMf[self.camera_frame_id]
        self.camera_views = (placement.rotation, placement.translation)
        #: Every joint's configuration is a vector: q (+) v = q + v and q1 (-) q0 = q1 - q0.
        self.vector_space = model.nq == model.nv and all(
            j.shortname() in _VECTOR_SPACE_JOINTS for j in model.joints[1:]
        )
        self._scratch = model.createData()
        self._plant = model.createData()
        # 1 above the diagonal, 1/2 on it, 0 below: M = H * M_upper + (H * M_upper)^T.
        self._upper_half = np.triu(np.ones((self.nv, self.nv)), 1) + 0.5 * np.eye(self.nv)
        self._crba_symmetric = _crba_fills_both_triangles(model)
        self._check_dropped_axes()

    # ------------------------------------------------------------------ loading
    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike,
        camera_frame: str,
        *,
        base_joint: str | None = None,
        package_dirs: Sequence[str] = (),
        load_visuals: bool = True,
        **kwargs,
    ) -> Robot:
        """Load an arm from a URDF file (``base_joint``: optional root joint, e.g. ``"px"``)."""
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ModelError(f"URDF file {path!r} does not exist")
        root = _base_joint_model(base_joint)
        try:
            model = pin.buildModelFromUrdf(path, root) if root else pin.buildModelFromUrdf(path)
        except Exception as exc:  # Pinocchio raises ValueError/RuntimeError on bad XML
            raise ModelError(f"URDF file {path!r} does not parse: {exc}") from exc
        visual = None
        if load_visuals:
            dirs = list(package_dirs) + [os.path.dirname(os.path.abspath(path))]
            try:
                visual = pin.buildGeomFromUrdf(model, path, pin.GeometryType.VISUAL, package_dirs=dirs)
            except Exception:  # meshes are optional: the controller never needs them
                visual = None
        kwargs.setdefault("name", os.path.splitext(os.path.basename(path))[0])
        return cls(model, camera_frame, visual_model=visual, source=path, **kwargs)

    @classmethod
    def from_urdf_string(cls, xml: str, camera_frame: str, *, base_joint: str | None = None, **kwargs) -> Robot:
        """Build an arm from URDF text (used for generated chains)."""
        root = _base_joint_model(base_joint)
        try:
            model = pin.buildModelFromXML(xml, root) if root else pin.buildModelFromXML(xml)
        except Exception as exc:
            raise ModelError(f"URDF text does not parse: {exc}") from exc
        return cls(model, camera_frame, **kwargs)

    @classmethod
    def from_example_robot_data(
        cls, robot_name: str, camera_frame: str, *, base_joint: str | None = None, **kwargs
    ) -> Robot:
        """Load an arm shipped by example-robot-data (``"panda"``, ``"ur5"``, ...)."""
        try:
            import example_robot_data
            from example_robot_data.robots_loader import ROBOTS
        except ImportError as exc:  # pragma: no cover - dependency of the package
            raise ModelError(
                "example-robot-data loaders are missing: pip install example-robot-data-loaders"
            ) from exc
        if robot_name not in ROBOTS:
            raise ModelError(
                f"robot {robot_name!r} is not in example-robot-data; choices: {sorted(ROBOTS)}"
            )
        wrapper = example_robot_data.load(robot_name)
        model, visual = wrapper.model, wrapper.visual_model
        if base_joint is not None:
            # The root joint is added while the model is built, so build it from the URDF.
            loader = ROBOTS[robot_name]
            subpath = f"{loader.path}/{loader.urdf_subpath}/{loader.urdf_filename}"
            models_dir = example_robot_data.getModelPath(subpath)
            path = os.path.join(models_dir, subpath)
            model = pin.buildModelFromUrdf(path, _base_joint_model(base_joint))
            share = os.path.dirname(os.path.dirname(models_dir))  # meshes are package://example-robot-data/...
            visual = pin.buildGeomFromUrdf(
                model, path, pin.GeometryType.VISUAL, package_dirs=[models_dir, share]
            )
        kwargs.setdefault("name", robot_name)
        return cls(model, camera_frame, visual_model=visual, source=f"example-robot-data:{robot_name}", **kwargs)

    # ------------------------------------------------------------------ checks
    def check_configuration(self, q, name: str = "q") -> np.ndarray:
        """q as a float array of length nq, or a clear StateError.

        For arms whose joints all have one degree of freedom, joint angles (length nv) are
        also accepted and mapped onto continuous joints' (cos, sin) coordinates.
        """
        q = np.asarray(q, dtype=float).reshape(-1)
        if q.shape == (self.nv,) and self.nq != self.nv:
            q = self.configuration_from_angles(q)
        if q.shape != (self.nq,):
            extra = f" (or {self.nv} joint angles)" if self.nq != self.nv else ""
            raise StateError(f"{name} must have {self.nq} entries{extra} for {self.name}, got {q.size}")
        if not np.all(np.isfinite(q)):
            raise StateError(f"{name} has non-finite entries: {q}")
        return q

    def check_velocity(self, dq, name: str = "dq") -> np.ndarray:
        """dq as a float array of length nv, or a clear StateError."""
        dq = np.asarray(dq, dtype=float).reshape(-1)
        if dq.shape != (self.nv,):
            raise StateError(f"{name} must have {self.nv} entries for {self.name}, got {dq.size}")
        if not np.all(np.isfinite(dq)):
            raise StateError(f"{name} has non-finite entries: {dq}")
        return dq

    def configuration_from_angles(self, angles) -> np.ndarray:
        """Configuration (nq,) from one coordinate per degree of freedom (nv,)."""
        angles = np.asarray(angles, dtype=float).reshape(-1)
        if angles.shape != (self.nv,):
            raise StateError(f"expected {self.nv} joint angles, got {angles.size}")
        q = pin.neutral(self.model)
        for j in range(1, self.model.njoints):
            joint = self.model.joints[j]
            iq, iv = joint.idx_q, joint.idx_v
            if joint.nq == 1 and joint.nv == 1:
                q[iq] = angles[iv]
            elif joint.nq == 2 and joint.nv == 1:
                q[iq], q[iq + 1] = np.cos(angles[iv]), np.sin(angles[iv])
            else:
                raise StateError(
                    f"joint {self.model.names[j]} has {joint.nv} degrees of freedom: give q with "
                    f"{self.nq} configuration entries instead of joint angles"
                )
        return q

    def angles_from_configuration(self, q) -> np.ndarray:
        """One coordinate per degree of freedom (nv,) for one-dof joints (inverse of the above)."""
        return pin.difference(self.model, pin.neutral(self.model), np.asarray(q, dtype=float))

    @property
    def joint_names(self) -> list[str]:
        return list(self.model.names)[1:]

    def joint_velocity_names(self) -> list[str]:
        """One label per velocity coordinate."""
        out = []
        for j in range(1, self.model.njoints):
            nv = self.model.joints[j].nv
            name = self.model.names[j]
            out += [name] if nv == 1 else [f"{name}[{k}]" for k in range(nv)]
        return out

    def neutral(self) -> np.ndarray:
        return pin.neutral(self.model)

    def _check_dropped_axes(self) -> None:
        if self.dropped_axes.size == 0:
            return
        rng = np.random.default_rng(0)
        q0 = pin.neutral(self.model)
        worst, worst_axis, worst_q = 0.0, None, None
        for trial in range(12):
            q = q0 if trial == 0 else pin.integrate(self.model, q0, rng.uniform(-np.pi, np.pi, self.nv))
            J = self.frame_jacobian(q)[self.dropped_axes]
            k = np.unravel_index(np.argmax(np.abs(J)), J.shape)
            if abs(J[k]) > worst:
                worst, worst_axis, worst_q = abs(J[k]), AXIS_NAMES[self.dropped_axes[k[0]]], q
        if worst > DROPPED_AXIS_TOLERANCE:
            dropped = [AXIS_NAMES[i] for i in self.dropped_axes]
            raise ModelError(
                f"task_axes {list(self.task_axes)} drop {dropped}, but {self.name} moves the camera "
                f"along {worst_axis} (Jacobian entry {worst:.3g} at q = {np.round(worst_q, 3).tolist()}); "
                "the passivity proof holds only when the dropped axes are unreachable for every q: "
                "use all six axes, or drop only axes the arm cannot move along"
            )

    def check_task_plane(self, error: np.ndarray, what: str) -> None:
        """Refuse an error vector (6,) with components along dropped axes."""
        if self.dropped_axes.size == 0:
            return
        off = np.abs(np.asarray(error)[self.dropped_axes])
        if np.any(off > 1e-9):
            k = int(np.argmax(off))
            raise ModelError(
                f"{what} has a component {off[k]:.3g} along the dropped axis "
                f"{AXIS_NAMES[self.dropped_axes[k]]}; with task_axes {list(self.task_axes)} the arm "
                "cannot remove it: place the target and the estimate in the task plane"
            )

    # ------------------------------------------------------------------ the update point
    def dynamics_pass(
        self, q: np.ndarray, dq: np.ndarray, inverse: bool = True
    ) -> tuple[np.ndarray, np.ndarray, pin.SE3]:
        """Every Pinocchio call of one controller step at (q, dq): (J_b, dJ_b/dt, g_wc).

        The set is the cheapest that gives M, M^-1, C, N, J_b and dJ_b/dt: the Coriolis pass
        also runs the forward kinematics and fills the joint Jacobians and their rates
        (exactly what ``computeJointJacobiansTimeVariation`` would), so it comes last and the
        frame Jacobians read it directly. M, M^-1 (upper triangles), C and N stay in
        ``dynamics_views`` until the next pass; ``update`` takes a snapshot of them.
        ``inverse=False`` skips M^-1 (its view then holds a stale value) for a caller that
        factors M itself.
        """
        model, data, fid = self.model, self.data, self.camera_frame_id
        pin.crba(model, data, q)
        pin.computeGeneralizedGravity(model, data, q)
        if inverse:
            pin.computeMinverse(model, data, q)
        pin.computeCoriolisMatrix(model, data, q, dq)
        J6 = pin.getFrameJacobian(model, data, fid, pin.LOCAL)
        J6_dot = pin.getFrameJacobianTimeVariation(model, data, fid, pin.LOCAL)
        camera_pose = pin.updateFramePlacement(model, data, fid)  # a copy, not a view
        self._pass_arguments = (q, dq)
        return J6, J6_dot, camera_pose

    def views_are_for(self, q: np.ndarray, dq: np.ndarray) -> bool:
        """Whether ``dynamics_views`` hold the last pass at these very arrays (not copies)."""
        done = self._pass_arguments
        return done[0] is q and done[1] is dq

    def update(self, q: np.ndarray, dq: np.ndarray) -> RobotState:
        """``dynamics_pass`` at (q, dq), with a snapshot of what it computed."""
        J6, J6_dot, camera_pose = self.dynamics_pass(q, dq)
        data = self.data
        # Only the upper triangles of M and M^-1 are guaranteed: mirror them (the diagonal
        # is halved and doubled, which is exact).
        half = self._upper_half
        if self._crba_symmetric:
            M = data.M.copy()
        else:
            M = data.M * half
            M = M + M.T
        M_inv = data.Minv * half
        M_inv = M_inv + M_inv.T
        # Filling __dict__ directly skips the frozen dataclass's nine guarded setattrs.
        state = object.__new__(RobotState)
        state.__dict__.update(
            q=q, dq=dq, M=M, M_inv=M_inv, C=data.C.copy(order="F"), g=data.g.copy(),
            body_jacobian_6d=J6, body_jacobian_6d_rate=J6_dot, camera_pose=camera_pose,
        )
        return state

    # ------------------------------------------------------------------ helpers off the hot path
    def frame_jacobian(self, q: np.ndarray) -> np.ndarray:
        """LOCAL camera-frame Jacobian (6, nv) at q, on a scratch data."""
        pin.computeJointJacobians(self.model, self._scratch, q)
        pin.updateFramePlacement(self.model, self._scratch, self.camera_frame_id)
        return pin.getFrameJacobian(self.model, self._scratch, self.camera_frame_id, pin.LOCAL)

    def camera_pose(self, q: np.ndarray) -> pin.SE3:
        """World pose g_wc of the camera frame at q."""
        pin.framesForwardKinematics(self.model, self._scratch, q)
        return pin.SE3(self._scratch.oMf[self.camera_frame_id])

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """World positions (njoints, 3) of the joint origins followed by the camera frame."""
        pin.framesForwardKinematics(self.model, self._scratch, q)
        pts = [self._scratch.oMi[j].translation for j in range(1, self.model.njoints)]
        pts.append(self._scratch.oMf[self.camera_frame_id].translation)
        return np.array(pts)

    def joint_origins(self) -> np.ndarray:
        """World positions (njoints - 1, 3) of the joint origins at the last ``dynamics_pass``
        (its Coriolis pass ran the forward kinematics): no new pass."""
        return np.array(self._joint_origin_views)

    def forward_dynamics(self, q: np.ndarray, dq: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint acceleration of the plant (19) by the articulated-body algorithm."""
        return pin.aba(self.model, self._plant, q, dq, tau).copy()

    def integrate(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """q (+) v on the configuration manifold (never q + v for continuous joints)."""
        return pin.integrate(self.model, q, v)

    def total_mass(self) -> float:
        return float(sum(self.model.inertias[i].mass for i in range(1, self.model.njoints)))

    def __repr__(self) -> str:
        return (
            f"Robot({self.name!r}, n={self.n}, m={self.m}, r={self.r}, "
            f"camera_frame={self.camera_frame!r}, task_axes={list(self.task_axes)})"
        )


#: Joints whose configuration space is a vector space (integrate is +, difference is -).
_VECTOR_SPACE_JOINTS = frozenset(
    ["JointModelRX", "JointModelRY", "JointModelRZ", "JointModelPX", "JointModelPY", "JointModelPZ",
     "JointModelRevoluteUnaligned", "JointModelPrismaticUnaligned", "JointModelTranslation"]
)


def _crba_fills_both_triangles(model: pin.Model) -> bool:
    """Whether this Pinocchio's crba writes the whole symmetric M (4.x does; 3.x only the upper).

    Checked on a fresh data at a random configuration, with the lower triangle poisoned first.
    """
    data = model.createData()
    data.M[:, :] = np.nan
    q = pin.randomConfiguration(model) if np.all(np.isfinite(model.upperPositionLimit)) else pin.neutral(model)
    pin.crba(model, data, q)
    M = data.M
    return bool(np.all(np.isfinite(M)) and np.array_equal(M, M.T))


def _check_axes(task_axes) -> tuple[str, ...]:
    if task_axes is None:
        return AXIS_NAMES
    axes = [str(a) for a in task_axes]
    unknown = [a for a in axes if a not in AXIS_NAMES]
    if unknown:
        raise ModelError(f"task axes {unknown} are not in {list(AXIS_NAMES)}")
    if len(set(axes)) != len(axes):
        raise ModelError(f"task axes {axes} repeat an axis")
    if not axes:
        raise ModelError(f"task axes are empty; choose some of {list(AXIS_NAMES)}")
    return tuple(a for a in AXIS_NAMES if a in axes)


def _lock_joints(model, visual_model, locked_joints, locked_configuration):
    if not locked_joints:
        return model.copy(), visual_model
    ids = []
    for name in locked_joints:
        if not model.existJointName(name):
            raise ModelError(f'locked joint "{name}" is not a joint of the robot; joints: {list(model.names)[1:]}')
        ids.append(model.getJointId(name))
    q_ref = pin.neutral(model) if locked_configuration is None else np.asarray(locked_configuration, float)
    if q_ref.shape != (model.nq,):
        raise StateError(f"locked_configuration must have {model.nq} entries, got {q_ref.size}")
    mass_before = sum(model.inertias[i].mass for i in range(1, model.njoints))
    if visual_model is not None:
        reduced, visual_model = pin.buildReducedModel(model, visual_model, ids, q_ref)
    else:
        reduced = pin.buildReducedModel(model, ids, q_ref)
    mass_after = sum(reduced.inertias[i].mass for i in range(1, reduced.njoints))
    if abs(mass_after - mass_before) > 1e-9 * max(1.0, mass_before):
        raise ModelError(
            f"locking {list(locked_joints)} changed the total mass from {mass_before} to {mass_after} kg"
        )
    reduced.gravity = model.gravity
    return reduced, visual_model
