import glob
import os

import example_robot_data
import numpy as np
import pinocchio as pin
import pytest
import yaml
from helpers import PANDA_FINGERS, PANDA_Q0, PLANAR_URDF, ROOT, random_state

import pbvs_redundant as pb
from pbvs_redundant.chains import planar_chain_urdf
from pbvs_redundant.experiments.config import validate_config


def test_planar_arm_dimensions(planar):
    assert (planar.n, planar.m, planar.r) == (4, 3, 1)
    assert planar.task_axes == ("vx", "vy", "wz")


def test_panda_fingers_locked_keep_mass_and_gravity(panda):
    full = example_robot_data.load("panda").model
    full_mass = sum(full.inertias[i].mass for i in range(1, full.njoints))
    assert panda.n == 7 and panda.r == 0 + 1
    assert np.isclose(panda.total_mass(), full_mass, rtol=1e-12)
    q_full = pin.neutral(full)
    q_full[:7] = PANDA_Q0
    g_full = pin.computeGeneralizedGravity(full, full.createData(), q_full)[:7]
    state = panda.update(PANDA_Q0, np.zeros(7))
    assert np.allclose(state.g, g_full, atol=1e-10)
    assert np.allclose(panda.model.gravity.linear, [0, 0, -9.81])


def test_update_is_consistent(panda):
    q, dq = random_state(panda, 3)
    s = panda.update(q, dq)
    assert np.allclose(s.M, s.M.T) and np.allclose(s.M @ s.M_inv, np.eye(7), atol=1e-10)
    # nle = C dq + g with the Coriolis matrix Pinocchio computes.
    nle = pin.nonLinearEffects(panda.model, panda.model.createData(), q, dq)
    assert np.allclose(s.C @ dq + s.g, nle, atol=1e-10)


def test_inertia_rate_is_C_plus_C_transpose(panda):
    q, dq = random_state(panda, 4)
    s = panda.update(q, dq)
    eps = 1e-6
    Mp = panda.update(pin.integrate(panda.model, q, eps * dq), dq).M
    Mm = panda.update(pin.integrate(panda.model, q, -eps * dq), dq).M
    assert np.allclose((Mp - Mm) / (2 * eps), s.C + s.C.T, atol=1e-7)


def test_body_jacobian_rate_matches_finite_difference(panda):
    q, dq = random_state(panda, 5)
    s = panda.update(q, dq)
    eps = 1e-6
    Jp = panda.frame_jacobian(pin.integrate(panda.model, q, eps * dq))
    Jm = panda.frame_jacobian(pin.integrate(panda.model, q, -eps * dq))
    assert np.allclose((Jp - Jm) / (2 * eps), s.body_jacobian_6d_rate, atol=1e-8)


def test_continuous_joints_nq_differs_from_nv():
    robot = pb.Robot.from_example_robot_data("kinova", "j2s6s200_end_effector")
    assert robot.nq != robot.nv and robot.r == 0
    q = robot.check_configuration(np.zeros(robot.nv))  # angles map onto (cos, sin)
    assert q.shape == (robot.nq,)
    assert np.allclose(robot.angles_from_configuration(q), 0.0)


def test_rail_base_joint_adds_a_prismatic_joint():
    robot = pb.Robot.from_example_robot_data(
        "panda", "panda_hand_tcp", locked_joints=PANDA_FINGERS, base_joint="px"
    )
    assert robot.n == 8 and robot.r == 2
    assert robot.model.joints[1].shortname() == "JointModelPX"


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(camera_frame="nope"), 'camera frame "nope" is not a frame'),
        (dict(locked_joints=["elbow"]), 'locked joint "elbow" is not a joint'),
        (dict(task_axes=["vx", "up"]), r"task axes \['up'\] are not in"),
        (dict(task_axes=["vx", "vy", "wz"]), "drop .* but panda moves the camera along"),
    ],
)
def test_bad_robot_choices_raise_model_error(kwargs, match):
    args = dict(camera_frame="panda_hand_tcp", locked_joints=PANDA_FINGERS)
    args.update(kwargs)
    with pytest.raises(pb.ModelError, match=match):
        pb.Robot.from_example_robot_data("panda", args.pop("camera_frame"), **args)


def test_negative_redundancy_is_refused():
    with pytest.raises(pb.ModelError, match="r = n - m = -1 < 0"):
        pb.Robot.from_urdf_string(planar_chain_urdf(2), "camera", task_axes=["vx", "vy", "wz"])


def test_unknown_robot_and_missing_urdf():
    with pytest.raises(pb.ModelError, match="not in example-robot-data; choices"):
        pb.Robot.from_example_robot_data("pandaa", "x")
    with pytest.raises(pb.ModelError, match="does not exist"):
        pb.Robot.from_urdf("/nonexistent/arm.urdf", "camera")
    with pytest.raises(pb.ModelError, match="does not parse"):
        pb.Robot.from_urdf_string("<robot name='x'><link", "camera")


def test_bad_configurations_raise_state_error(planar):
    with pytest.raises(pb.StateError, match="q must have 4 entries"):
        planar.check_configuration([0.0, 1.0])
    with pytest.raises(pb.StateError, match="non-finite"):
        planar.check_configuration([0.0, np.nan, 0.0, 0.0])
    with pytest.raises(pb.StateError, match="dq must have 4 entries"):
        planar.check_velocity(np.zeros(5))
    # Entries that are not numbers are the same StateError, naming the input (not numpy's ValueError).
    with pytest.raises(pb.StateError, match=r"q must be 4 numbers, got \[0.0, 'x', 0.0, 0.0\]"):
        planar.check_configuration([0.0, "x", 0.0, 0.0])
    with pytest.raises(pb.StateError, match="dq must be 4 numbers, got 'abc'"):
        planar.check_velocity("abc")
    with pytest.raises(pb.StateError, match="^dq must be 4 numbers"):
        planar.check_velocity(object())


def test_planar_urdf_matches_paper_parameters(planar):
    model = planar.model
    masses = [model.inertias[i].mass for i in range(1, model.njoints)]
    assert np.allclose(masses, [9.5, 9.5, 2.0, 2.0])
    izz = [model.inertias[i].inertia[2, 2] for i in range(1, model.njoints)]
    assert np.allclose(izz, [1.147, 1.147, 0.5182, 0.5123])
    pts = planar.joint_positions(np.zeros(4))
    assert np.allclose(pts[:, 0], [0.0, 1.0, 2.0, 2.3, 2.3])
    assert PLANAR_URDF.endswith("planar4.urdf")


# ---------------------------------------------------------------------------- loading
def _shipped_arms():
    names = set()
    for path in glob.glob(os.path.join(ROOT, "configs", "*.yaml")):
        with open(path) as fh:
            robot = (yaml.safe_load(fh) or {}).get("robot") or {}
        if robot.get("example_robot_data"):
            names.add(robot["example_robot_data"])
    return sorted(names | {"ur5", "kinova", "xarm7"})  # and the arms the README names


def _model_facts(model):
    return {
        "sizes": (model.nq, model.nv, model.njoints, model.nframes),
        "joints": [(n, j.shortname(), j.idx_q, j.idx_v) for n, j in zip(model.names, model.joints, strict=True)],
        "placements": np.array([p.homogeneous for p in model.jointPlacements]),
        "inertias": np.array([i.toDynamicParameters() for i in model.inertias]),
        "frames": [(f.name, int(f.type), f.parentJoint, f.parentFrame) for f in model.frames],
        "frame_placements": np.array([f.placement.homogeneous for f in model.frames]),
        "limits": np.array([model.lowerPositionLimit, model.upperPositionLimit]),
        "rates": np.r_[model.effortLimit, model.velocityLimit, model.damping, model.friction],
        "armature": np.r_[model.armature, model.rotorInertia, model.rotorGearRatio],
        "gravity": model.gravity.vector,
        "references": {e.key(): np.array(e.data()) for e in model.referenceConfigurations},
    }


@pytest.mark.parametrize("name", _shipped_arms())
def test_loaded_model_is_the_loaders_model(name):
    """Parsing the loader's URDF directly gives the model example_robot_data.load builds
    (with the joints the configs lock, e.g. the Panda's mimic finger, locked in both)."""
    locked = PANDA_FINGERS if name == "panda" else []
    ours = _model_facts(pb.Robot.from_example_robot_data(name, "universe", locked_joints=locked).model)
    full = example_robot_data.load(name).model
    ids = [full.getJointId(j) for j in locked]
    theirs = _model_facts(pin.buildReducedModel(full, ids, pin.neutral(full)) if ids else full)
    assert ours.keys() == theirs.keys()
    for key in theirs:
        a, b = ours[key], theirs[key]
        if isinstance(b, dict):
            assert a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in b), key
        elif isinstance(b, np.ndarray):
            assert a.shape == b.shape and np.array_equal(a, b), key
        else:
            assert a == b, key


def test_geometry_is_built_only_when_read_and_matches_the_reduced_model(monkeypatch):
    real = pin.buildGeomFromUrdfString
    calls = []
    monkeypatch.setattr(pin, "buildGeomFromUrdfString", lambda *a, **k: calls.append(1) or real(*a, **k))
    robot = pb.Robot.from_example_robot_data("panda", "panda_hand_tcp", locked_joints=PANDA_FINGERS)
    robot.update(PANDA_Q0, np.zeros(7))
    assert calls == []
    visual = robot.visual_model
    assert calls == [1] and robot.visual_model is visual  # built once
    loader = example_robot_data.load("panda")
    ids = [loader.model.getJointId(j) for j in PANDA_FINGERS]
    model, expected = pin.buildReducedModel(loader.model, loader.visual_model, ids, pin.neutral(loader.model))
    assert [g.name for g in visual.geometryObjects] == [g.name for g in expected.geometryObjects]
    for ours, theirs in zip(visual.geometryObjects, expected.geometryObjects, strict=True):
        assert (ours.parentJoint, ours.parentFrame) == (theirs.parentJoint, theirs.parentFrame)
        assert np.allclose(ours.placement.homogeneous, theirs.placement.homogeneous)
        assert os.path.realpath(ours.meshPath) == os.path.realpath(theirs.meshPath)
    assert visual.ngeoms > 0 and all(g.parentJoint < robot.model.njoints for g in visual.geometryObjects)


def test_a_robot_is_parsed_once_and_each_robot_owns_its_model(monkeypatch):
    real = pin.buildModelFromXML
    calls = []
    monkeypatch.setattr(pin, "buildModelFromXML", lambda *a, **k: calls.append(1) or real(*a, **k))
    xml = planar_chain_urdf(5).replace("planar5", "planar5_parsed_once")  # not in the cache yet
    a = pb.Robot.from_urdf_string(xml, "camera", task_axes=["vx", "vy", "wz"])
    b = pb.Robot.from_urdf_string(xml, "camera", task_axes=["vx", "vy", "wz"])
    assert len(calls) == 1
    assert a.model is not b.model
    a.model.inertias[1] = pin.Inertia.Zero()
    a.model.gravity.linear = np.array([1.0, 2.0, 3.0])
    assert b.model.inertias[1].mass == 2.0 and np.allclose(b.model.gravity.linear, [0, 0, -9.81])
    c = pb.Robot.from_urdf_string(xml, "camera", task_axes=["vx", "vy", "wz"])
    assert c.model.inertias[1].mass == 2.0


def test_a_changed_urdf_file_is_read_again_even_with_the_same_mtime(tmp_path):
    path = tmp_path / "arm.urdf"
    path.write_text(planar_chain_urdf(4))
    stamp = os.stat(path).st_mtime_ns
    raw = {"robot": {"urdf": str(path), "camera_frame": "camera", "task_axes": ["vx", "vy", "wz"],
                     "q0": [0.3, 0.5, 0.3, 0.1]},
           "reference": {"position": [0, 0, -0.8]}}
    assert validate_config(raw)["robot"]["dq0"] == [0.0] * 4
    path.write_text(planar_chain_urdf(5))
    os.utime(path, ns=(stamp, stamp))
    with pytest.raises(pb.ConfigError, match="robot.q0: expected 5 numbers"):
        validate_config(raw)
    assert pb.Robot.from_urdf(path, "camera", task_axes=["vx", "vy", "wz"]).n == 5


def test_no_configuration_at_all_is_named(planar):
    with pytest.raises(pb.StateError, match="q0 must be 4 numbers, got None"):
        planar.check_configuration(None, "q0")
    with pytest.raises(pb.StateError, match="dq must be 4 numbers, got None"):
        planar.check_velocity(None)
