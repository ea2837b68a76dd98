"""From a validated experiment config to the objects of one run, and ``simulate``.

Data flows one way: config -> robot, camera, target, estimator -> controller ->
``Simulation`` -> ``Result`` (with the resolved config in ``result.metadata["config"]``).
Errors raised by the core while building are re-raised as ``ConfigError`` under the key
path of the section that caused them.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from ..camera import PinholeCamera
from ..control.adaptation import ParameterAdaptation
from ..control.estimator import ExactEstimator, ImageEstimator
from ..control.kinematic import KinematicController
from ..control.null_space import decompose
from ..control.passivity import PassivityController
from ..exceptions import ConfigError, SimulationError
from ..gains import Gains
from ..obstacles import Wall
from ..robot import Robot
from ..se3 import error_vector, make_pose
from ..simulation.continuous import Simulation
from ..simulation.rendered import Occluder, RenderedView, marker_points, scene_parts
from ..simulation.result import Result
from ..target import CircleMotion, LineMotion, StaticMotion, check_feature_points
from ..target import Motion as TargetMotion
from ..tasks import JointLimitObjective, ManipulabilityObjective, PostureObjective, SecondaryObjective
from .config import ExperimentConfig, as_config, build_robot, wrap_errors
from .schema import Motion, Pose, validate_part

__all__ = ["Experiment", "build_experiment", "build_robot", "pose", "simulate"]


@dataclass
class Experiment:
    """Everything one configured run needs, built and checked, not yet run.

    Attributes:
        config: The validated config it was built from.
        robot, camera, estimator, gains, controller, motion: The core objects (the
            controller of ``controller.type``: the passivity-based law or the baseline).
        objective: The secondary objective H(q), or None.
        obstacles: Walls whose distance to the arm is recorded.
        disturbance: tau_d(t) -> (n,) [N m], or None.
        simulation: The ``Simulation``, ready to ``run``.
    """

    config: ExperimentConfig
    robot: Robot
    camera: PinholeCamera
    estimator: ImageEstimator | ExactEstimator
    gains: Gains
    objective: SecondaryObjective | None
    controller: PassivityController | KinematicController
    motion: TargetMotion
    obstacles: list[Wall]
    disturbance: Callable[[float], np.ndarray] | None
    simulation: Simulation

    def run(self, progress=False) -> Result:
        """Run the simulation; the config goes into ``result.metadata["config"]``.

        A run that stops early raises the core's ``SimulationError`` with ``.result`` set
        (that result carries the config too).
        """
        try:
            result = self.simulation.run(progress=progress)
        except SimulationError as exc:
            if exc.result is not None:
                _annotate(exc.result, self.config)
            raise
        finally:
            if self.simulation.view is not None:  # a GL context per run, not per process
                self.simulation.view.close()
        return _annotate(result, self.config)


def _annotate(result: Result, config: ExperimentConfig) -> Result:
    result.metadata["name"] = config.name
    result.metadata["config"] = config.to_dict()
    return result


def pose(spec: Pose | Mapping) -> pin.SE3:
    """The SE3 of a config pose ``{position, rpy}`` (rpy as ``pinocchio.rpy.rpyToMatrix``)."""
    if isinstance(spec, Mapping):
        spec = validate_part(Pose, spec, "pose")
    return make_pose(spec.position, spec.rpy)


def build_motion(spec) -> TargetMotion:
    """The target motion of ``target.motion`` (a validated section or its mapping).

    ``time_scale`` s plays the same path s times faster: velocities times s, the
    duration divided by s (g_wo(t) of the scaled motion is g_wo(s t) of the given one).
    """
    if isinstance(spec, Mapping):
        spec = validate_part(Motion, spec, "target.motion")
    if spec.type == "static":
        return StaticMotion()
    s = spec.time_scale
    duration = math.inf if spec.duration is None else spec.duration / s
    if spec.type == "line":
        velocity = [s * v for v in spec.velocity]
        return LineMotion(velocity, [s * w for w in spec.angular_velocity], duration)
    return CircleMotion(
        spec.radius,
        s * spec.angular_rate,
        spec.axis,
        spec.start_direction,
        [s * w for w in spec.spin],
        duration,
    )


def build_plant(robot: Robot, mass_scale: float, payload=None) -> Robot | None:
    """The plant of ``plant.mass_scale`` and ``plant.payload``: every inertia of the arm times
    the scale, and a solid sphere of the payload's mass fixed in the camera frame.

    Mass, centre of mass and rotational inertia scale together, so M, C and N of (19)
    are the nominal ones times the scale. None for the nominal plant (scale 1, no payload).
    """
    if mass_scale == 1.0 and payload is None:
        return None
    model = robot.model.copy()
    for i in range(1, model.njoints):
        inertia = model.inertias[i]
        model.inertias[i] = pin.Inertia(
            mass_scale * inertia.mass, inertia.lever, mass_scale * inertia.inertia
        )
    label = f"masses x{mass_scale:g}" if mass_scale != 1.0 else ""
    if payload is not None:
        frame = model.frames[robot.camera_frame_id]
        sphere = 0.4 * payload.mass * payload.radius**2 * np.eye(3)
        centre = frame.placement.act(np.asarray(payload.position, dtype=float))
        joint = frame.parentJoint
        model.inertias[joint] = model.inertias[joint] + pin.Inertia(payload.mass, centre, sphere)
        label = ", ".join(x for x in (label, f"payload {payload.mass:g} kg") if x)
    return Robot(
        model,
        robot.camera_frame,
        task_axes=robot.task_axes,
        gravity=robot.model.gravity.linear,
        name=f"{robot.name} (plant, {label})",
    )


def build_adaptation(spec, robot: Robot):
    """The ``ParameterAdaptation`` of ``adaptation`` (None when the block is absent)."""
    if spec is None:
        return None
    model = robot.model
    if spec.links == "payload":
        joints = [model.frames[robot.camera_frame_id].parentJoint]
    elif spec.links == "all":
        joints = list(range(1, model.njoints))
    else:
        bodies = {f.name: f.parentJoint for f in model.frames if f.type == pin.FrameType.BODY}
        unknown = [name for name in spec.links if name not in bodies]
        if unknown:
            raise ConfigError(
                f"adaptation.links: {unknown} are not links of {robot.name}; links: {sorted(bodies)}"
            )
        by_joint: dict[int, list[str]] = {}
        for name in spec.links:
            by_joint.setdefault(bodies[name], []).append(name)
        shared = [names for names in by_joint.values() if len(names) > 1]
        if shared:
            raise ConfigError(
                f"adaptation.links: {' and '.join(shared[0])} are one rigid body of the model (fixed to "
                f"joint {model.names[bodies[shared[0][0]]]}, 10 parameters in all): give one of them"
            )
        joints = sorted(by_joint)
    if any(j < 1 for j in joints):
        raise ConfigError(f"adaptation.links: {spec.links} include the fixed base, which never moves: leave it out")
    with wrap_errors("adaptation.gain"):
        return ParameterAdaptation(robot, joints, spec.gain)


def build_intrinsics(cam):
    """The pixel intrinsics of the rendered camera (``vision.intrinsics.Intrinsics``), or None."""
    if cam.model != "rendered":
        return None
    from ..vision.intrinsics import Intrinsics

    with wrap_errors("camera"):
        return Intrinsics(cam.focal_length, cam.sensor_pixel_size(), cam.resolution, cam.optical_axis)


def build_marker(cfg):
    """The fiducial of ``target.marker`` (``vision.marker.Marker``), or None."""
    spec = cfg.target.marker
    if spec is None:
        return None
    from ..vision.marker import Marker

    with wrap_errors("target.marker"):
        return Marker(spec.family, spec.id, spec.size)


def facing_for(optical_axis: str) -> str:
    """The object-frame side the marker is printed on: the one that faces a camera looking
    along ``optical_axis`` at the target in its reference orientation (the object's z axis
    along the camera's)."""
    return "-z" if optical_axis == "+z" else "+z"


def build_torque_limits(spec, robot: Robot):
    """|tau| limits (n,) [N m] of ``plant.torque_limits``, or None."""
    if spec == "none":
        return None
    if spec == "model":
        limits = np.asarray(robot.model.effortLimit, dtype=float)
        bad = [name for name, v in zip(robot.joint_velocity_names(), limits, strict=True) if not (0 < v < math.inf)]
        if bad:
            raise ConfigError(
                f"plant.torque_limits: the URDF of {robot.name} gives no usable effort limit for "
                f"{', '.join(bad)} (0 or missing); give {robot.nv} numbers instead of model"
            )
        return limits
    if len(spec) != robot.nv:
        raise ConfigError(f"plant.torque_limits: expected {robot.nv} numbers for {robot.name}, got {len(spec)}")
    return np.asarray(spec, dtype=float)


def build_mujoco(cfg, robot: Robot, obstacles, marker, intrinsics, mass_scale: float):
    """(the MuJoCo arm as plant or None, the rendered view or None) of ``plant`` and ``camera``.

    The MuJoCo plant and the rendered camera share one compiled model: the arm from its URDF,
    the walls, and (for the camera) the marker, the eye camera, lights and occluders.
    """
    plant, cam = cfg.plant, cfg.camera
    rendered = cam.model == "rendered"
    if plant.engine != "mujoco" and not rendered:
        return None, None
    from ..vision.gl import import_mujoco

    with wrap_errors("camera" if rendered else "plant"):
        import_mujoco()  # an unusable MUJOCO_GL is refused here, in one line
    from ..physics.mujoco_model import Payload, build_mujoco_arm

    scene = None
    if rendered:
        occluders = [Occluder(o.size, o.depth, o.start, o.end, o.start_offset, o.end_offset) for o in cfg.occluders]
        scene = scene_parts(marker, intrinsics, occluders)
    engine = plant.engine == "mujoco"
    terms = {key: 0.0 for key in ("joint_damping", "joint_friction", "armature")}
    if engine:
        for key in terms:
            value = terms[key] = getattr(plant, key)
            if isinstance(value, list) and len(value) != robot.nv:
                raise ConfigError(
                    f"plant.{key}: expected a number or {robot.nv} numbers for {robot.name}, got {len(value)}"
                )
    with wrap_errors("plant"):
        arm = build_mujoco_arm(
            robot,
            **terms,
            mass_scale=mass_scale,
            walls=obstacles,
            timestep=cfg.simulation.dt,
            scene=scene or (),
            payload=None if not engine or plant.payload is None else Payload(
                plant.payload.mass, tuple(plant.payload.position), plant.payload.radius
            ),
        )
    view = None
    if rendered:
        with wrap_errors("camera"):
            view = RenderedView(
                arm,
                intrinsics,
                marker,
                facing=facing_for(cam.optical_axis),
                occluders=occluders,
                exposure_noise=cam.exposure_noise,
                lighting=[(c.time, c.scale) for c in cam.lighting],
                seed=cfg.simulation.seed,
            )
    return (arm if engine else None), view


def check_marker_in_view(view, robot: Robot, q0, object_pose) -> None:
    """Refuse a start where the rendered camera does not find the marker (before any run)."""
    g_wc = robot.camera_pose(q0)
    if not view.detects(q0, g_wc, g_wc * object_pose):
        raise ConfigError(
            "target.marker: the marker is not detected in the image rendered at q0 (target at "
            f"{np.round(object_pose.translation, 3).tolist()} m in the camera frame); bring it "
            "nearer, make it larger (size), put it inside the image, or move an occluder that hides it at t = 0"
        )


def build_gains(spec, n: int) -> Gains:
    """K_xi, K_c, K_e, W_c, W_e of ``controller`` for an arm of n joints."""
    return Gains.create(
        n,
        K_xi=spec.K_xi,
        K_c=spec.K_c,
        K_e=spec.K_e,
        W_c=spec.W_c,
        W_e=spec.W_e,
        inertia_shaped=spec.inertia_shaped_damping,
    )


def build_disturbance(spec, n: int) -> Callable[[float], np.ndarray] | None:
    """tau_d(t) (n,) [N m] of ``disturbance``: constant or step on [start, end), or a sinusoid."""
    if spec.type == "none":
        return None
    amplitude = np.broadcast_to(np.asarray(spec.amplitude, dtype=float), (n,)).copy()
    start = spec.start
    end = math.inf if spec.end is None else spec.end
    zero = np.zeros(n)
    if spec.type == "sinusoid":
        omega, phase = 2.0 * math.pi * spec.frequency, spec.phase

        def sinusoid(t: float) -> np.ndarray:
            return amplitude * math.sin(omega * (t - start) + phase) if start <= t < end else zero

        return sinusoid

    def constant(t: float) -> np.ndarray:
        return amplitude if start <= t < end else zero

    return constant


def build_objective(spec, robot: Robot) -> SecondaryObjective | None:
    """The secondary objective H(q) of ``secondary``."""
    with wrap_errors("secondary"):
        if spec.type == PostureObjective.name:
            return PostureObjective(robot, spec.q_ref)
        if spec.type == ManipulabilityObjective.name:
            return ManipulabilityObjective(robot)
        if spec.type == JointLimitObjective.name:
            return JointLimitObjective(robot, spec.margin)
    return None


def build_experiment(config, overrides: Iterable[str] | None = None) -> Experiment:
    """Validate ``config`` (a path, a mapping, or a loaded config) and build every object."""
    cfg = as_config(config, overrides)
    robot = build_robot(cfg)
    cam = cfg.camera
    marker = build_marker(cfg)
    intrinsics = build_intrinsics(cam)
    with wrap_errors("camera"):
        # The rendered camera's sensor is its pixels: features leave the image where they end.
        camera = intrinsics.pinhole() if intrinsics is not None else PinholeCamera(
            cam.focal_length, cam.optical_axis, cam.image_size
        )
    with wrap_errors("target.marker" if marker is not None else "target.points"):
        if marker is not None:
            points = check_feature_points(marker_points(marker, facing_for(cam.optical_axis)))
        else:
            points = check_feature_points(cfg.target.points)
    est = cfg.estimator
    with wrap_errors("estimator"):
        if est.type == "image":
            estimator = ImageEstimator(camera, points, iterations=est.iterations)
        else:
            estimator = ExactEstimator(camera, points)
    ctrl = cfg.controller
    with wrap_errors("controller"):
        gains = build_gains(ctrl, robot.n)
    secondary = cfg.secondary
    objective = build_objective(secondary, robot)
    reference = pose(cfg.reference)
    with wrap_errors("robot.q0"):
        q0 = robot.check_configuration(cfg.robot.q0, "q0")
    with wrap_errors("robot"):
        robot.check_inertia_matrix(q0, "q0")
    if ctrl.type == "kinematic_pbvs":
        with wrap_errors("controller.K_d"):
            controller = KinematicController(
                robot,
                gains,
                reference,
                estimator,
                ctrl.K_d,
                q0,
                objective,
                secondary.gain,
                ctrl.condition_limit,
            )
    else:
        adaptation = build_adaptation(cfg.adaptation, robot)
        with wrap_errors("secondary.gain"):
            controller = PassivityController(
                robot,
                gains,
                reference,
                estimator,
                ctrl.nullspace,
                objective,
                secondary.gain,
                ctrl.condition_limit,
                secondary_direction=getattr(secondary, "direction", "projected"),
                adaptation=adaptation,
            )
    with wrap_errors("robot.q0"):
        # The controllers' own test of cond(J_b) against their limit, at the start posture.
        decompose(robot.frame_jacobian(q0)[robot.axes], None, controller.condition_limit)
    with wrap_errors("target.motion"):
        motion = build_motion(cfg.target.motion)
    with wrap_errors("obstacles"):
        obstacles = [Wall(o.point, o.normal, o.name, o.size) for o in cfg.obstacles]
    disturbance = build_disturbance(cfg.disturbance, robot.nv)
    object_pose = pose(cfg.target.initial_pose)
    estimate_pose = pose(est.initial_pose)
    d_inv = reference.inverse()
    for key, g, what in (
        ("target.initial_pose", object_pose, "the target at t = 0"),
        ("estimator.initial_pose", estimate_pose, "the initial estimate"),
    ):
        with wrap_errors(key):
            camera.check_view(g, points, what)
            robot.check_task_plane(error_vector(d_inv * g), f"{what} (relative to the reference)")
    sim = cfg.simulation
    mass_scale = cfg.plant.mass_scale * cfg.robot.plant_mass_scale  # one of them is 1 (validated)
    plant = build_plant(robot, mass_scale, cfg.plant.payload)
    mujoco_arm, view = build_mujoco(cfg, robot, obstacles, marker, intrinsics, mass_scale)
    if view is not None:
        check_marker_in_view(view, robot, q0, object_pose)
    with wrap_errors("simulation"):
        simulation = Simulation(
            robot,
            controller,
            camera,
            points,
            q0,
            object_pose,
            estimate_pose,
            motion,
            duration=sim.duration,
            dt=sim.dt,
            dq0=cfg.robot.dq0,
            disturbance=disturbance,
            obstacles=obstacles,
            record_every=sim.record_every,
            plant=plant,
            mode=sim.mode,
            control_period=sim.control_period,
            camera_rate=cam.rate,
            camera_latency=cam.latency,
            pixel_noise=cam.pixel_noise,
            seed=sim.seed,
            feature_loss_timeout=sim.feature_loss_timeout,
            latency_compensation=cam.latency_compensation,
            mujoco_arm=mujoco_arm,
            torque_limits=build_torque_limits(cfg.plant.torque_limits, robot),
            view=view,
        )
    return Experiment(
        cfg,
        robot,
        camera,
        estimator,
        gains,
        objective,
        controller,
        motion,
        obstacles,
        disturbance,
        simulation,
    )


def simulate(config, overrides: Iterable[str] | None = None, progress=False) -> Result:
    """Run one experiment: ``config`` is a YAML path, a mapping, or a loaded config.

    Relative paths in a mapping (``robot.urdf``) are taken relative to the working folder;
    in a file, relative to the file's folder.

    Args:
        config: The experiment.
        overrides: ``"key.path=value"`` strings applied before validation.
        progress: True for a progress bar on stderr (runs longer than a second).

    Returns:
        The ``Result``; ``result.metadata["config"]`` holds the resolved config.
    """
    return build_experiment(config, overrides).run(progress=progress)
