"""The MuJoCo plant against Pinocchio: the same URDF, the same held torque, the same motion.

MuJoCo's URDF importer reads the file on its own; an open-loop run under a held torque,
integrated by RK4 in both engines, agrees to 1e-9 rad only when the two readings agree on
every inertia, frame, axis and joint type (and on the locking, the root joint, the continuous
joints' coordinates and the mass scale).
"""

from __future__ import annotations

import functools
import warnings

import helpers
import mujoco
import numpy as np
import pinocchio as pin
import pytest

import pbvs_redundant as pb
from pbvs_redundant.chains import planar_chain_urdf, spatial_chain_urdf
from pbvs_redundant.exceptions import ModelError, StateError
from pbvs_redundant.experiments.build import build_plant
from pbvs_redundant.physics import MujocoPlant, build_mujoco_arm
from pbvs_redundant.physics.mujoco_model import ROOT_JOINT

#: Step [s] and length [s] of the open-loop runs.
DT = 2e-4
DURATION = 0.5

#: The largest |q_mujoco - q_pinocchio| [rad or m] an open-loop run may show.
AGREEMENT = 1e-9

#: Joint acceleration [rad/s^2] the held torque adds to gravity compensation at q0, and the
#: start velocity [rad/s], scaled per joint by a fixed pattern: small enough to stay inside
#: every joint's limits over the run, large enough to exercise M, C and N.
HELD_ACCELERATION = 0.2
START_SPEED = 0.3


PLANAR_AXES = ["vx", "vy", "wz"]

#: Arms of example-robot-data that are checked where they load.
OPTIONAL_ARMS = ("ur5", "xarm7")


@functools.cache
def load(name: str) -> pb.Robot:
    """The arms of the agreement runs, each loaded once."""
    if name == "panda":
        return pb.Robot.from_example_robot_data("panda", "panda_hand_tcp", locked_joints=helpers.PANDA_FINGERS)
    if name == "panda_px":
        return pb.Robot.from_example_robot_data(
            "panda", "panda_hand_tcp", base_joint="px", locked_joints=helpers.PANDA_FINGERS
        )
    if name == "planar4":
        return pb.Robot.from_urdf(helpers.PLANAR_URDF, "camera", task_axes=PLANAR_AXES)
    if name == "chain7":
        # Gravity along +z, the chain's links at q = 0: it hangs, and swings without falling
        # through its joint limits (upright, with -z gravity, it falls over in 0.3 s).
        return pb.Robot.from_urdf_string(spatial_chain_urdf(7), "camera", gravity=[0.0, 0.0, 9.81], name="chain7")
    if name == "planar4_continuous":
        return pb.Robot.from_urdf_string(
            planar_chain_urdf(4, continuous=True), "camera", task_axes=PLANAR_AXES, name="planar4c"
        )
    if name == "planar4_locked":  # joint3 welded at 0.7 rad: MuJoCo bakes it into link3's pose
        return pb.Robot.from_urdf(
            helpers.PLANAR_URDF,
            "camera",
            task_axes=PLANAR_AXES,
            locked_joints=["joint3"],
            locked_configuration=[0.0, 0.0, 0.7, 0.0],
        )
    if name == "planar5_continuous_locked":  # a continuous joint welded at (cos, sin) of -2.5 rad
        return pb.Robot.from_urdf_string(
            planar_chain_urdf(5, continuous=True),
            "camera",
            task_axes=PLANAR_AXES,
            locked_joints=["joint2"],
            locked_configuration=cos_sin_pairs([0.0, -2.5, 0.0, 0.0, 0.0]),
            name="planar5c",
        )
    if name == "ur5":
        return pb.Robot.from_example_robot_data("ur5", "tool0")
    if name == "xarm7":
        return pb.Robot.from_example_robot_data("xarm7", "link7")
    raise KeyError(name)


def cos_sin_pairs(angles) -> np.ndarray:
    """The q of a chain of continuous joints at these angles [rad]: (cos, sin) per joint."""
    return np.ravel([[np.cos(angle), np.sin(angle)] for angle in angles])


def load_or_skip(name: str) -> pb.Robot:
    if name not in OPTIONAL_ARMS:
        return load(name)
    try:
        return load(name)
    except ModelError as exc:
        pytest.skip(f"{name} does not load here: {exc}")


def bounded(robot: pb.Robot) -> np.ndarray:
    """Which entries of q have finite limits (a free root joint's are +-1.8e308)."""
    lower, upper = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    return (np.abs(lower) < 1e3) & (np.abs(upper) < 1e3)


def build_quietly(robot: pb.Robot, **kwargs):
    """``build_mujoco_arm`` without the warning about the visual meshes MuJoCo cannot read."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return build_mujoco_arm(robot, timestep=DT, **kwargs)


def start_state(robot: pb.Robot) -> tuple[np.ndarray, np.ndarray]:
    """q0 inside every bounded joint's range (off its middle), dq0 a fixed pattern."""
    angles = np.empty(robot.nv)
    pattern = np.sin(1.0 + np.arange(robot.nv))
    lower, upper = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    limited = bounded(robot)
    for j in range(1, robot.model.njoints):
        joint = robot.model.joints[j]
        iq, iv = joint.idx_q, joint.idx_v
        if joint.nq == 1 and limited[iq]:
            angles[iv] = lower[iq] + (0.5 + 0.1 * pattern[iv]) * (upper[iq] - lower[iq])
        else:
            angles[iv] = 0.3 * pattern[iv]
    return robot.configuration_from_angles(angles), START_SPEED * np.cos(np.arange(robot.nv))


def held_torque(robot: pb.Robot, q0: np.ndarray) -> np.ndarray:
    """Gravity compensation at q0 plus M(q0) times a small fixed acceleration [N m]."""
    data = robot.model.createData()
    gravity = pin.computeGeneralizedGravity(robot.model, data, q0).copy()
    inertia = pin.crba(robot.model, data, q0)
    inertia = np.triu(inertia) + np.triu(inertia, 1).T
    return gravity + inertia @ (HELD_ACCELERATION * np.sin(2.0 + np.arange(robot.nv)))


def pinocchio_run(model: pin.Model, q0, dq0, tau, steps: int, damping=None) -> np.ndarray:
    """q (steps, nq) after each RK4 step of ddq = aba(q, dq, tau - damping dq)."""
    data = model.createData()
    damping = np.zeros(model.nv) if damping is None else damping

    def acceleration(q, dq):
        return pin.aba(model, data, q, dq, tau - damping * dq).copy()

    q, dq = np.array(q0, dtype=float), np.array(dq0, dtype=float)
    out = np.empty((steps, model.nq))
    for k in range(steps):
        k1_q, k1_dq = dq, acceleration(q, dq)
        q2, dq2 = pin.integrate(model, q, 0.5 * DT * k1_q), dq + 0.5 * DT * k1_dq
        k2_q, k2_dq = dq2, acceleration(q2, dq2)
        q3, dq3 = pin.integrate(model, q, 0.5 * DT * k2_q), dq + 0.5 * DT * k2_dq
        k3_q, k3_dq = dq3, acceleration(q3, dq3)
        q4, dq4 = pin.integrate(model, q, DT * k3_q), dq + DT * k3_dq
        k4_q, k4_dq = dq4, acceleration(q4, dq4)
        q = pin.integrate(model, q, DT / 6.0 * (k1_q + 2.0 * k2_q + 2.0 * k3_q + k4_q))
        dq = dq + DT / 6.0 * (k1_dq + 2.0 * k2_dq + 2.0 * k3_dq + k4_dq)
        out[k] = q
    return out


def mujoco_run(arm, q0, dq0, tau, steps: int) -> np.ndarray:
    plant = MujocoPlant(arm)
    plant.reset(q0, dq0)
    out = np.empty((steps, arm.robot_nq))
    for k in range(steps):
        plant.step(tau)
        out[k] = plant.state()[0]
    return out


def configuration_gap(model: pin.Model, q_a: np.ndarray, q_b: np.ndarray) -> float:
    """max |q_a (-) q_b| over a trajectory (angles for continuous joints)."""
    return max(float(np.abs(pin.difference(model, a, b)).max()) for a, b in zip(q_a, q_b, strict=True))


AGREEMENT_ARMS = [
    "panda",
    "planar4",
    "chain7",
    "panda_px",
    "planar4_continuous",
    "planar4_locked",
    "planar5_continuous_locked",
    "ur5",
    "xarm7",
]


@pytest.mark.parametrize("name", AGREEMENT_ARMS)
def test_open_loop_run_agrees_with_pinocchio(name):
    robot = load_or_skip(name)
    arm = build_quietly(robot)
    q0, dq0 = start_state(robot)
    tau = held_torque(robot, q0)
    steps = round(DURATION / DT)
    expected = pinocchio_run(robot.model, q0, dq0, tau, steps)
    got = mujoco_run(arm, q0, dq0, tau, steps)
    lower, upper = robot.model.lowerPositionLimit, robot.model.upperPositionLimit
    limited = bounded(robot)
    inside = (expected[:, limited] > lower[limited]) & (expected[:, limited] < upper[limited])
    assert np.all(inside), "a joint limit is hit: MuJoCo's limit constraint would act"
    assert np.abs(expected[-1] - q0).max() > 1e-2, "the arm hardly moved: the run tests nothing"
    assert configuration_gap(robot.model, got, expected) <= AGREEMENT


@pytest.mark.parametrize("name", AGREEMENT_ARMS)
def test_moving_mass_and_body_poses_agree_with_pinocchio(name):
    """The mass MuJoCo moves is the Robot's, and every link sits where Pinocchio puts it."""
    robot = load_or_skip(name)
    arm = build_quietly(robot)
    model = arm.model
    moving = [b for b in range(model.nbody) if model.body_weldid[b] != 0]
    assert sum(model.body_mass[b] for b in moving) == pytest.approx(robot.total_mass(), rel=1e-12)
    data = mujoco.MjData(model)
    pin_data = robot.model.createData()
    for seed in range(3):
        q, _ = helpers.random_state(robot, seed)
        data.qpos[:] = arm.q_to_qpos(q)
        mujoco.mj_kinematics(model, data)
        pin.framesForwardKinematics(robot.model, pin_data, q)
        for frame_id, frame in enumerate(robot.model.frames):
            body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, frame.name)
            if frame.type != pin.FrameType.BODY or body < 0:
                continue
            np.testing.assert_allclose(data.xpos[body], pin_data.oMf[frame_id].translation, atol=1e-12)
            np.testing.assert_allclose(data.xmat[body].reshape(3, 3), pin_data.oMf[frame_id].rotation, atol=1e-12)
        body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, arm.camera_body)
        body_pose = np.eye(4)
        body_pose[:3, :3], body_pose[:3, 3] = data.xmat[body].reshape(3, 3), data.xpos[body]
        np.testing.assert_allclose(body_pose @ arm.camera_in_body, robot.camera_pose(q).homogeneous, atol=1e-12)


def test_root_joint_is_named_as_pinocchio_names_it():
    arm = build_quietly(load("panda_px"))
    assert arm.joint_names[0] == ROOT_JOINT
    assert mujoco.mj_name2id(arm.model, mujoco.mjtObj.mjOBJ_JOINT, ROOT_JOINT) >= 0


def test_mass_scale_agrees_with_the_scaled_pinocchio_plant():
    robot = load("panda")
    scaled = build_plant(robot, 1.2)
    arm = build_quietly(robot, mass_scale=1.2)
    q0, dq0 = start_state(robot)
    tau = held_torque(robot, q0)  # the nominal model's torque: the scaled plant moves differently
    steps = round(DURATION / DT)
    expected = pinocchio_run(scaled.model, q0, dq0, tau, steps)
    nominal = pinocchio_run(robot.model, q0, dq0, tau, steps)
    assert configuration_gap(robot.model, expected, nominal) > 1e-3, "the scale changes nothing visible"
    assert configuration_gap(robot.model, mujoco_run(arm, q0, dq0, tau, steps), expected) <= AGREEMENT


def test_damping_and_armature_agree_with_pinocchio():
    """Viscous damping D dq and rotor inertia (Pinocchio's model.armature is carried over too)."""
    robot = load("chain7")
    damping = np.linspace(0.2, 0.8, robot.nv)
    rotor = pin.Model(robot.model)
    rotor.armature = np.full(robot.nv, 0.01)
    robot_with_rotor = pb.Robot(rotor, "camera", urdf_source=robot.urdf_source, name="chain7 with rotors")
    arm = build_quietly(robot_with_rotor, joint_damping=damping, armature=0.02)
    np.testing.assert_allclose(arm.model.dof_armature[arm.dof_address], 0.03)
    model = pin.Model(robot.model)
    model.armature = np.full(robot.nv, 0.03)
    q0, dq0 = start_state(robot)
    tau = held_torque(robot, q0)
    steps = round(DURATION / DT)
    expected = pinocchio_run(model, q0, dq0, tau, steps, damping=damping)
    assert configuration_gap(model, mujoco_run(arm, q0, dq0, tau, steps), expected) <= AGREEMENT


def test_urdf_dynamics_are_used_only_when_asked():
    robot = load("panda")
    default = build_quietly(robot)
    assert np.all(default.model.dof_damping == 0.0) and np.all(default.model.dof_frictionloss == 0.0)
    from_urdf = build_quietly(robot, joint_damping="urdf", joint_friction="urdf")
    np.testing.assert_allclose(from_urdf.model.dof_damping, 0.003)  # panda.urdf's <dynamics damping>


def test_continuous_joints_map_by_name_and_round_trip():
    robot = load("planar4_continuous")
    arm = build_quietly(robot)
    assert robot.nq == 2 * robot.nv and arm.model.nq == robot.nv
    angles = np.array([0.4, -2.9, 3.1, 1.0])
    q = robot.configuration_from_angles(angles)
    qpos = arm.q_to_qpos(q)
    for name, angle in zip(robot.joint_names, angles, strict=True):
        joint = mujoco.mj_name2id(arm.model, mujoco.mjtObj.mjOBJ_JOINT, name)
        assert qpos[arm.model.jnt_qposadr[joint]] == pytest.approx(angle, abs=1e-15)
    np.testing.assert_allclose(arm.qpos_to_q(qpos), q, atol=1e-15)
    v = np.array([0.1, -0.2, 0.3, -0.4])
    np.testing.assert_array_equal(arm.qvel_to_v(arm.v_to_qvel(v)), v)
    with pytest.raises(StateError, match="8 entries"):
        arm.q_to_qpos(angles)


def test_arm_pushed_into_a_wall_touches_it_without_passing_through():
    """planar4 made rigid (joints 2 to 4 locked straight, else the held torque on joint1 folds
    it) turned toward a wall just beyond its joints' reach (2.3 m): only its camera box
    (0.04 m half width) touches, after about 0.85 s."""
    robot = pb.Robot.from_urdf(
        helpers.PLANAR_URDF, "link1", task_axes=["wz"], locked_joints=["joint2", "joint3", "joint4"]
    )
    wall = pb.Wall([2.32, 0.0, 0.0], [-1.0, 0.0, 0.0], name="stop")
    arm = build_quietly(robot, walls=[wall])
    assert arm.wall_geom_ids.size == 1 and arm.arm_geom_ids.size == 4  # planar4's visuals collide
    plant = MujocoPlant(arm)
    plant.reset([0.3], [0.0])
    substeps = 10
    forces, deepest = [], 0.0
    for _ in range(round(1.5 / DT) // substeps):
        plant.step([-20.0], substeps=substeps)
        forces.append(plant.contact_force())
        deepest = min([deepest] + [plant.data.contact[i].dist for i in range(plant.data.ncon)])
    assert forces[0] == 0.0 and forces[-1] > 1.0
    assert -deepest < 0.01
    assert joint_distance_to_wall(robot, plant.state()[0], wall) > 0.0


def joint_distance_to_wall(robot: pb.Robot, q: np.ndarray, wall: pb.Wall) -> float:
    return wall.signed_distance(robot.joint_positions(q))


def test_contact_force_changes_no_state():
    robot = load("planar4")
    arm = build_quietly(robot, walls=[pb.Wall([2.32, 0.0, 0.0], [-1.0, 0.0, 0.0])])
    runs = []
    for probe in (False, True):
        plant = MujocoPlant(arm)
        plant.reset([0.3, 0.0, 0.0, 0.0], np.zeros(4))
        for _ in range(300):
            plant.step([-20.0, 0.0, 0.0, 0.0], substeps=10)
            if probe:
                plant.contact_force()
        runs.append(plant.state()[0])
    np.testing.assert_array_equal(runs[0], runs[1])


def test_unreadable_visual_meshes_warn_once_naming_their_format():
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        build_mujoco_arm(load("panda"))
    assert len(caught) == 1 and ".dae" in str(caught[0].message)


def test_planar_base_is_refused_naming_the_config_key():
    robot = pb.Robot.from_urdf(helpers.PLANAR_URDF, "camera", base_joint="planar")
    with pytest.raises(ModelError, match=r"robot\.base_joint 'planar'.*plant\.engine: mujoco"):
        build_mujoco_arm(robot)


def test_a_robot_without_a_urdf_is_refused():
    robot = pb.Robot(load("planar4").model, "camera", task_axes=PLANAR_AXES)
    assert robot.urdf_source is None
    with pytest.raises(ModelError, match="not loaded from a URDF"):
        build_mujoco_arm(robot)


def test_scene_geoms_touch_nothing():
    def add_prop(spec):
        spec.worldbody.add_geom(name="prop", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.1, 0, 0], pos=[1, 0, 0])

    arm = build_quietly(load("planar4"), scene=[add_prop])
    prop = mujoco.mj_name2id(arm.model, mujoco.mjtObj.mjOBJ_GEOM, "prop")
    assert arm.model.geom_contype[prop] == 0 and arm.model.geom_conaffinity[prop] == 0


def test_a_diverging_plant_raises_instead_of_resetting(tmp_path, monkeypatch):
    """MuJoCo resets a state whose acceleration is huge and goes on: the plant says so."""
    monkeypatch.chdir(tmp_path)  # MuJoCo appends its warning to MUJOCO_LOG.TXT in the working folder
    plant = MujocoPlant(build_quietly(load("planar4")))
    plant.reset([0.3, 0.0, 0.0, 0.0], np.zeros(4))
    with pytest.raises(pb.DivergenceError):
        plant.step([1e300, 0.0, 0.0, 0.0])
    with pytest.raises(StateError, match="non-finite"):
        plant.step([np.nan, 0.0, 0.0, 0.0])
