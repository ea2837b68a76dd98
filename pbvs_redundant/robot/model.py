"""A serial arm in Pinocchio with a camera frame, task axes and the single update point.

``Robot`` owns the Pinocchio model; ``Robot.update(q, dq)`` makes every Pinocchio call the
controller needs for one (q, dq) and returns a ``RobotState`` that everything else reads.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..exceptions import ModelError, StateError
from .checks import check_joints, check_mimic_joints, lock_joints, locked_joint_ids, unit_coordinates
from .urdf import UrdfSource, geometry_builder, parse_urdf, parse_urdf_file

__all__ = ["AXIS_NAMES", "Robot", "RobotState"]

#: Components of the camera's body twist, in the paper's order [v; w].
AXIS_NAMES = ("vx", "vy", "vz", "wx", "wy", "wz")

#: A dropped task axis counts as unreachable when its Jacobian row stays below this [m/rad].
DROPPED_AXIS_TOLERANCE = 1e-9

#: M(q) counts as singular when its smallest eigenvalue is below this times its largest.
SINGULAR_INERTIA_RTOL = 1e-10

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
        visual_model: Optional Pinocchio geometry model of the full ``model`` for viewers, or a
            function of the full model that builds one (called on the first read of
            ``visual_model``: simulations never need geometry).
        name: A label for messages and results.
        mimic_joints: Joint -> the joint it mimics (URDF ``<mimic>``); each such pair must be
            locked, since the arm's joints all move independently here.
        urdf_source: The URDF the model was parsed from (set by the ``from_urdf*`` loaders),
            for engines that compile the same file (``pbvs_redundant.physics``); None for a
            model built otherwise.

    Attributes set from the locking (besides the arguments):
        full_joint_names: The joints of the full ``model`` (before locking), in its order.
        locked_configuration_full: The full model's configuration the locked joints were
            locked at (nq of the full model,), or None when no joint is locked.
        locked_joint_coordinates: Locked joint name -> its coordinates in that configuration
            (one value [rad or m], or (cos, sin) for a continuous joint).
    """

    def __init__(
        self,
        model: pin.Model,
        camera_frame: str,
        task_axes: Sequence[str] | None = None,
        locked_joints: Sequence[str] = (),
        locked_configuration: np.ndarray | None = None,
        gravity: Sequence[float] | None = None,
        visual_model: pin.GeometryModel | Callable[[pin.Model], pin.GeometryModel] | None = None,
        name: str = "",
        source: str = "",
        mimic_joints: Mapping[str, str] | None = None,
        urdf_source: UrdfSource | None = None,
    ):
        self.name = name or model.name
        self.source = source
        self.urdf_source = urdf_source
        full_model = model
        locked_ids = locked_joint_ids(full_model, locked_joints)
        check_mimic_joints(full_model, mimic_joints or {}, locked_joints)
        model, q_ref = lock_joints(full_model, locked_ids, locked_configuration)
        self.model = model
        self.full_joint_names = tuple(full_model.names)[1:]
        self.locked_configuration_full = None if q_ref is None else np.array(q_ref, dtype=float)
        self.locked_joint_coordinates = {
            full_model.names[j]: _joint_coordinates(full_model, j, q_ref) for j in locked_ids
        }
        # Geometry is built, and reduced like the model, on the first read of visual_model.
        self._visual_model: pin.GeometryModel | None = None
        self._visual_source = None
        if visual_model is not None:
            build = visual_model if callable(visual_model) else (lambda _full, g=visual_model: g)
            full = full_model.copy() if locked_ids else model
            self._visual_source = (build, full, locked_ids, q_ref)
        if gravity is not None:
            gravity = np.asarray(gravity, dtype=float).reshape(-1)
            if gravity.shape != (3,) or not np.all(np.isfinite(gravity)):
                raise ModelError(f"gravity must be 3 finite numbers [m/s^2], got {gravity}")
            self.model.gravity.linear = gravity
        self.locked_joints = tuple(locked_joints)
        check_joints(model, self.name)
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
        if self.total_mass() <= 0.0:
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
            j.shortname() in VECTOR_SPACE_JOINTS for j in model.joints[1:]
        )
        self._scratch = model.createData()
        self._regressor_data = model.createData()
        self._zero_velocity = np.zeros(model.nv)
        self._plant = model.createData()
        # 1 above the diagonal, 1/2 on it, 0 below: M = H * M_upper + (H * M_upper)^T.
        self._upper_half = np.triu(np.ones((self.nv, self.nv)), 1) + 0.5 * np.eye(self.nv)
        self._crba_symmetric = _crba_fills_both_triangles(model)
        #: (joint name, slice of q) of each joint whose coordinates are a unit quaternion or
        #: a unit complex number (free flyer, spherical, planar, continuous joints).
        self._unit_coordinates = unit_coordinates(model)
        self._check_dropped_axes()

    @property
    def visual_model(self) -> pin.GeometryModel | None:
        """Visual geometry for viewers (meshes), matching ``model``; None without one.

        Built on the first read (a model with meshes takes a fraction of a second to load).
        """
        if self._visual_source is not None:
            build, full, locked_ids, q_ref = self._visual_source
            self._visual_source = None
            try:
                geometry = build(full)
            except Exception:  # meshes are optional: the controller never needs them
                geometry = None
            if geometry is not None and locked_ids:
                geometry = pin.buildReducedModel(full, geometry, locked_ids, q_ref)[1]
            self._visual_model = geometry
        return self._visual_model

    @visual_model.setter
    def visual_model(self, geometry: pin.GeometryModel | None) -> None:
        self._visual_source = None
        self._visual_model = geometry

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
        """Load an arm from a URDF file (``base_joint``: optional root joint, e.g. ``"px"``).

        The model is parsed once per process for each file content and base joint; with
        ``load_visuals`` the meshes are loaded when ``visual_model`` is first read.
        """
        path = os.fspath(path)
        if not os.path.isfile(path):
            raise ModelError(f"URDF file {path!r} does not exist")
        parsed = parse_urdf_file(path, base_joint)
        dirs = list(package_dirs) + [os.path.dirname(os.path.abspath(path))]
        kwargs.setdefault("name", os.path.splitext(os.path.basename(path))[0])
        visual = geometry_builder(parsed.text, dirs) if load_visuals else None
        return cls(
            parsed.model, camera_frame, visual_model=visual, source=path,
            mimic_joints=parsed.mimic_joints, urdf_source=UrdfSource(parsed.text, tuple(dirs), base_joint),
            **kwargs,
        )

    @classmethod
    def from_urdf_string(cls, xml: str, camera_frame: str, *, base_joint: str | None = None, **kwargs) -> Robot:
        """Build an arm from URDF text (used for generated chains)."""
        parsed = parse_urdf(xml, base_joint, "URDF text")
        return cls(
            parsed.model, camera_frame, mimic_joints=parsed.mimic_joints,
            urdf_source=UrdfSource(parsed.text, (), base_joint), **kwargs,
        )

    @classmethod
    def from_example_robot_data(
        cls, robot_name: str, camera_frame: str, *, base_joint: str | None = None, **kwargs
    ) -> Robot:
        """Load an arm shipped by example-robot-data (``"panda"``, ``"ur5"``, ...).

        The URDF the loader names is parsed directly (as the loader does: its SRDF's reference
        configurations and rotor parameters too, a free-flyer root where it adds one), once
        per process; the meshes are loaded when ``visual_model`` is first read.
        """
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
        loader = ROBOTS[robot_name]
        kwargs.setdefault("name", robot_name)
        source = f"example-robot-data:{robot_name}"
        if not loader.urdf_filename:  # an SDF model: only its loader builds it
            if base_joint is not None:
                raise ModelError(
                    f"robot {robot_name!r} of example-robot-data is an SDF model: base_joint "
                    f"{base_joint!r} needs a URDF model; leave base_joint out"
                )
            wrapper = example_robot_data.load(robot_name)
            return cls(wrapper.model, camera_frame, visual_model=wrapper.visual_model, source=source, **kwargs)
        subpath = os.path.join(loader.path, loader.urdf_subpath, loader.urdf_filename)
        models_dir = loader.model_path or example_robot_data.getModelPath(subpath)
        path = os.path.join(models_dir, subpath)
        srdf = None
        if loader.srdf_filename:
            srdf = os.path.join(models_dir, loader.path, loader.srdf_subpath, loader.srdf_filename)
        free_flyer = base_joint is None and loader.free_flyer
        root_joint = "free_flyer" if free_flyer else base_joint
        parsed = parse_urdf_file(path, root_joint, srdf, loader.has_rotor_parameters, free_flyer)
        # Meshes are package://example-robot-data/robots/... (the loader's package folder).
        dirs = [os.path.normpath(os.path.join(models_dir, "..", "..")), models_dir]
        return cls(
            parsed.model, camera_frame, visual_model=geometry_builder(parsed.text, dirs),
            source=source, mimic_joints=parsed.mimic_joints,
            urdf_source=UrdfSource(parsed.text, tuple(dirs), root_joint), **kwargs,
        )

    # ------------------------------------------------------------------ checks
    def check_configuration(self, q, name: str = "q") -> np.ndarray:
        """q as a float array of length nq, or a clear StateError.

        For arms whose joints all have one degree of freedom, joint angles (length nv) are
        also accepted and mapped onto continuous joints' (cos, sin) coordinates.
        """
        q = _float_vector(q, name, f"{self.nq} numbers")
        if q.shape == (self.nv,) and self.nq != self.nv:
            q = self.configuration_from_angles(q)
        if q.shape != (self.nq,):
            extra = f" (or {self.nv} joint angles)" if self.nq != self.nv else ""
            raise StateError(f"{name} must have {self.nq} entries{extra} for {self.name}, got {q.size}")
        if not np.all(np.isfinite(q)):
            raise StateError(f"{name} has non-finite entries: {q}")
        if self._unit_coordinates:
            q = q.copy()
            for joint, part in self._unit_coordinates:
                norm = float(np.linalg.norm(q[part]))
                if norm < 1e-9:
                    what = "quaternion (x, y, z, w)" if part.stop - part.start == 4 else "(cos, sin) pair"
                    raise StateError(
                        f'{name}[{part.start}:{part.stop}] of joint "{joint}" is {q[part].tolist()}: a '
                        f"{what} must be nonzero (it is normalized), e.g. "
                        f"{[0.0, 0.0, 0.0, 1.0] if part.stop - part.start == 4 else [1.0, 0.0]}"
                    )
                q[part] /= norm
        return q

    def inertia_matrix(self, q: np.ndarray) -> np.ndarray:
        """M(q) of (19), both triangles (n, n), on a scratch Data (the dynamics views untouched)."""
        M = pin.crba(self.model, self._scratch, q)
        return np.triu(M) + np.triu(M, 1).T

    def check_inertia_matrix(self, q: np.ndarray, name: str = "q") -> None:
        """Refuse a configuration where the joint inertia matrix M(q) of (19) is singular.

        M is singular when some joint velocities move no mass (for example a base joint
        coaxial with the first joint under a massless base link): the message names the joints
        of each such null vector of M.
        """
        eigenvalues, vectors = np.linalg.eigh(self.inertia_matrix(q))
        scale = max(float(eigenvalues[-1]), 0.0)
        singular = eigenvalues <= SINGULAR_INERTIA_RTOL * scale
        if not np.any(singular):
            return
        labels = self.joint_velocity_names()
        groups = []
        for v in vectors[:, singular].T:
            moving = [labels[i] for i in np.flatnonzero(np.abs(v) > 1e-3 * np.abs(v).max())]
            groups.append("{" + ", ".join(moving) + "}")
        raise ModelError(
            f"the joint inertia matrix M({name}) of {self.name} is singular (smallest eigenvalue "
            f"{eigenvalues[0]:.3g}, largest {scale:.3g}): the joints {'; '.join(groups)} move the "
            "same bodies, or bodies without mass, so their accelerations are undetermined; give "
            "the links between them mass and inertia, or lock or remove one of the joints"
        )

    def check_velocity(self, dq, name: str = "dq") -> np.ndarray:
        """dq as a float array of length nv, or a clear StateError."""
        dq = _float_vector(dq, name, f"{self.nv} numbers")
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

    def mixed_regressor(self, q: np.ndarray, a: np.ndarray, b: np.ndarray, c: np.ndarray) -> np.ndarray:
        """Y (n, 10 (njoints - 1)) with Y theta = M(q) c + C(q, a) b + N(q), theta the stacked
        ``inertias[j].toDynamicParameters()`` of every joint's body.

        Pinocchio's regressor is Y(q, v, w) theta = M w + C(q, v) v + N. Its C is the Christoffel
        one, C(q, a) b = C(q, b) a, so the mixed term follows by polarization:
        Y(q, 0, c) + (Y(q, a + b, 0) - Y(q, a - b, 0)) / 4 (three regressor calls; the gravity
        of the last two cancels). Runs on its own Data: the dynamics views are left as they are.
        """
        model, data = self.model, self._regressor_data
        zero = self._zero_velocity
        out = pin.computeJointTorqueRegressor(model, data, q, zero, c).copy()
        plus = pin.computeJointTorqueRegressor(model, data, q, a + b, zero).copy()
        minus = pin.computeJointTorqueRegressor(model, data, q, a - b, zero)
        out += 0.25 * (plus - minus)
        return out

    def dynamic_parameters(self) -> np.ndarray:
        """theta (10 (njoints - 1),): each joint body's [m, m c, I about the joint origin] as
        ``pinocchio.Inertia.toDynamicParameters`` stacks them, in joint order."""
        return np.concatenate([self.model.inertias[j].toDynamicParameters() for j in range(1, self.model.njoints)])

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
VECTOR_SPACE_JOINTS = frozenset(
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


def _joint_coordinates(model: pin.Model, joint_id: int, q: np.ndarray) -> tuple[float, ...]:
    """The entries of q (nq,) that belong to one joint of the model."""
    joint = model.joints[joint_id]
    return tuple(float(x) for x in q[joint.idx_q : joint.idx_q + joint.nq])


def _float_vector(value, name: str, expected: str) -> np.ndarray:
    """``value`` as a flat float array, or StateError naming it and what was expected."""
    if value is None:  # np.asarray(None, float) is a NaN scalar: say what was missing instead
        raise StateError(f"{name} must be {expected}, got None")
    try:
        return np.asarray(value, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise StateError(f"{name} must be {expected}, got {value!r}") from None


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


