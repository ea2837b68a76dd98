"""Models that cannot be simulated are refused when they are built, naming the joint or link.

Each case is a small URDF (a three-joint planar arm with one defect), or a config through the
command line as a user runs it.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pinocchio as pin
import pytest
from helpers import PANDA_FINGERS, PLANAR_URDF, ROOT

import pbvs_redundant as pb
from pbvs_redundant.chains import planar_chain_urdf
from pbvs_redundant.experiments.build import build_experiment
from pbvs_redundant.experiments.config import load_config

PLANAR_AXES = ["vx", "vy", "wz"]
SIM1 = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")
_INERTIA = 'ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"'


def arm(*, base_mass=True, mass1="1", inertia1=_INERTIA, axis1="0 0 1", limit1='lower="-1" upper="1"',
        mimic2="", tip_mass="1", tip_inertia=_INERTIA):
    """A planar three-joint arm j1-j2-j3 about z with a ``camera`` frame; one part replaceable."""
    base = f'<inertial><mass value="1"/><inertia {_INERTIA}/></inertial>' if base_mass else ""
    limit = 'lower="-1" upper="1" effort="10" velocity="1"'
    return f"""<robot name="odd">
  <link name="base">{base}</link>
  <link name="l1"><inertial><origin xyz="0.5 0 0"/><mass value="{mass1}"/><inertia {inertia1}/></inertial></link>
  <link name="l2"><inertial><origin xyz="0.5 0 0"/><mass value="1"/><inertia {_INERTIA}/></inertial></link>
  <link name="l3"><inertial><origin xyz="0.5 0 0"/><mass value="{tip_mass}"/><inertia {tip_inertia}/></inertial></link>
  <link name="camera"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="{axis1}"/><limit {limit1} effort="10" velocity="1"/></joint>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="l2"/><origin xyz="1 0 0"/>
    <axis xyz="0 0 1"/><limit {limit}/>{mimic2}</joint>
  <joint name="j3" type="revolute"><parent link="l2"/><child link="l3"/><origin xyz="1 0 0"/>
    <axis xyz="0 0 1"/><limit {limit}/></joint>
  <joint name="camera_joint" type="fixed"><parent link="l3"/><child link="camera"/><origin xyz="1 0 0"/></joint>
</robot>"""


def cli(*argv, cwd):
    return subprocess.run(
        [sys.executable, "-m", "pbvs_redundant", *argv], capture_output=True, text=True, timeout=120, cwd=cwd
    )


def test_the_test_arm_itself_is_accepted():
    robot = pb.Robot.from_urdf_string(arm(), "camera", task_axes=PLANAR_AXES)
    robot.check_inertia_matrix(robot.neutral())
    assert robot.n == 3


# ---------------------------------------------------------------------------- odd URDFs (issue 12, item 7)
@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(mass1="-1"), 'link "l1" of URDF text has mass -1 kg: a mass must be >= 0'),
        (dict(inertia1='ixx="-0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"'),
         r'link "l1" of URDF text has an inertia tensor with eigenvalues \[-0.01, 0.01, 0.01\]'),
        # Positive diagonal, but not positive semi-definite: the products of inertia count.
        (dict(inertia1='ixx="0.01" iyy="0.01" izz="0.01" ixy="0.02" ixz="0" iyz="0"'),
         'link "l1" of URDF text has an inertia tensor .* positive semi-definite'),
        (dict(axis1="0 0 0"), 'joint "j1" of odd moves nothing .*zero.*give it a unit axis'),
        (dict(limit1='lower="1" upper="-1"'), 'joint "j1" of odd has lower limit 1 > upper limit -1'),
        (dict(mimic2='<mimic joint="j1" multiplier="2"/>'),
         r'joint "j2" mimics "j1" \(URDF <mimic>\).*lock both \(locked_joints: \[j1, j2\]\)'),
    ],
    ids=["negative mass", "negative inertia", "indefinite inertia", "zero axis", "lower > upper", "mimic"],
)
def test_odd_urdf_is_refused_naming_the_joint_or_link(kwargs, message, tmp_path):
    with pytest.raises(pb.ModelError, match=message):
        pb.Robot.from_urdf_string(arm(**kwargs), "camera", task_axes=PLANAR_AXES)
    path = tmp_path / "odd.urdf"
    path.write_text(arm(**kwargs))
    with pytest.raises(pb.ModelError, match=message.replace("URDF text", "URDF file .*")):
        pb.Robot.from_urdf(path, "camera", task_axes=PLANAR_AXES)


def test_a_mimic_pair_is_accepted_only_when_both_joints_are_locked():
    xml = arm(mimic2='<mimic joint="j1" multiplier="1"/>')
    kwargs = dict(task_axes=PLANAR_AXES, base_joint="planar")
    robot = pb.Robot.from_urdf_string(xml, "camera", locked_joints=["j1", "j2"], **kwargs)
    assert robot.joint_names == ["root_joint", "j3"]
    for locked in (["j1"], ["j2"], []):
        with pytest.raises(pb.ModelError, match='joint "j2" mimics "j1"'):
            pb.Robot.from_urdf_string(xml, "camera", locked_joints=locked, **kwargs)
    # A model built with Pinocchio's mimic joints is refused the same way.
    with pytest.raises(pb.ModelError, match='joint "j2" mimics "j1"'):
        pb.Robot(pin.buildModelFromXML(xml, mimic=True), "camera", task_axes=PLANAR_AXES)


def test_panda_mimic_finger_must_be_locked_with_its_pair():
    with pytest.raises(pb.ModelError, match='"panda_finger_joint2" mimics "panda_finger_joint1"'):
        pb.Robot.from_example_robot_data("panda", "panda_hand_tcp", locked_joints=PANDA_FINGERS[:1])
    robot = pb.Robot.from_example_robot_data("panda", "panda_hand_tcp", locked_joints=PANDA_FINGERS)
    assert robot.n == 7


def test_inertias_of_a_model_built_in_code_are_checked_per_joint():
    model = pin.buildModelFromXML(arm())
    model.inertias[2] = pin.Inertia(-1.0, np.zeros(3), 0.01 * np.eye(3))
    with pytest.raises(pb.ModelError, match='bodies moved by joint "j2" of odd have mass -1 kg'):
        pb.Robot(model, "camera", task_axes=PLANAR_AXES)


# ---------------------------------------------------------------------------- locked joints (issue 12, item 14)
def test_a_joint_locked_twice_is_refused():
    with pytest.raises(pb.ModelError, match='locked joints .* name "panda_finger_joint1" twice'):
        pb.Robot.from_example_robot_data(
            "panda", "panda_hand_tcp", locked_joints=PANDA_FINGERS + ["panda_finger_joint1"]
        )


def test_locking_every_joint_says_no_joint_is_left():
    with pytest.raises(pb.ModelError, match="are every joint of the robot: no joint is left to move"):
        pb.Robot.from_urdf_string(arm(), "camera", task_axes=["vx"], locked_joints=["j1", "j2", "j3"])


def test_locking_the_joints_next_to_the_base_keeps_their_mass_on_the_world():
    # Bodies locked to the world leave the dynamics, not the mass balance of the model.
    robot = pb.Robot.from_urdf_string(planar_chain_urdf(5), "camera", task_axes=PLANAR_AXES, locked_joints=["joint1"])
    assert robot.joint_names == ["joint2", "joint3", "joint4", "joint5"]


# ---------------------------------------------------------------------------- unit coordinates in q
def test_a_zero_quaternion_of_a_free_flyer_is_refused_and_others_are_normalized():
    robot = pb.Robot.from_urdf_string(arm(), "camera", base_joint="free_flyer")
    q = np.zeros(robot.nq)
    with pytest.raises(pb.StateError, match=r'q0\[3:7\] of joint "root_joint" is \[0.0, 0.0, 0.0, 0.0\]'):
        robot.check_configuration(q, "q0")
    q[6] = 2.0
    assert np.allclose(robot.check_configuration(q)[3:7], [0, 0, 0, 1])


def test_a_zero_cos_sin_pair_of_a_continuous_joint_is_refused():
    robot = pb.Robot.from_urdf_string(arm().replace('type="revolute"', 'type="continuous"'), "camera",
                                      task_axes=PLANAR_AXES)
    q = robot.neutral()
    q[2:4] = 0.0
    with pytest.raises(pb.StateError, match=r'q\[2:4\] of joint "j2" is \[0.0, 0.0\]: a \(cos, sin\) pair'):
        robot.check_configuration(q)


# ---------------------------------------------------------------------------- singular M(q0) (issue 11, item 6)
@pytest.mark.parametrize("base_joint, names", [("rz", "root_joint, j1"), ("planar", r"root_joint\[2\], j1")])
def test_a_base_joint_coaxial_with_the_first_joint_over_a_massless_link_is_refused(base_joint, names):
    robot = pb.Robot.from_urdf_string(arm(base_mass=False), "camera", task_axes=PLANAR_AXES, base_joint=base_joint)
    with pytest.raises(pb.ModelError, match=r"M\(q0\) of odd is singular .*the joints \{" + names + r"\} move"):
        robot.check_inertia_matrix(robot.neutral(), "q0")


def test_a_simulation_built_by_hand_refuses_a_singular_inertia_too():
    """The Python API path: Simulation checks M(q0) of its plant as build_experiment does."""
    from helpers import build_run

    robot = pb.Robot.from_urdf_string(arm(base_mass=False), "camera", task_axes=PLANAR_AXES, base_joint="rz")
    q0 = robot.neutral() + 0.3
    with pytest.raises(pb.ModelError, match=r"M\(q0\) of odd is singular"):
        build_run(robot, q0, optical_axis="-z")


def test_a_joint_that_moves_no_mass_is_named():
    massless = 'ixx="0" iyy="0" izz="0" ixy="0" ixz="0" iyz="0"'
    robot = pb.Robot.from_urdf_string(arm(tip_mass="0", tip_inertia=massless), "camera", task_axes=PLANAR_AXES)
    with pytest.raises(pb.ModelError, match=r"the joints \{j3\} move"):
        robot.check_inertia_matrix(robot.neutral())


def test_singular_inertia_through_the_command_line_names_the_joints(tmp_path):
    with open(PLANAR_URDF) as fh:
        text = fh.read()
    start = text.index("<inertial>")  # the base link's: massless, so rz and joint1 are coaxial
    path = tmp_path / "massless_base.urdf"
    path.write_text(text[:start] + text[text.index("</inertial>") + len("</inertial>"):])
    overrides = [f"robot.urdf={path}", "robot.base_joint=rz", "robot.q0=[0, 0.35, 0.52, 0.35, 0.0]",
                 "secondary.q_ref=[0, 1.39, -1.57, -0.87, 0.0]"]
    proc = cli("validate", SIM1, *[arg for o in overrides for arg in ("--set", o)], cwd=tmp_path)
    assert proc.returncode == 2 and proc.stdout == ""
    assert proc.stderr.count("\n") == 1
    assert "robot: the joint inertia matrix M(q0) of massless_base is singular" in proc.stderr
    assert "{root_joint, joint1}" in proc.stderr and "dt" not in proc.stderr


# ---------------------------------------------------------------------------- singular q0 (issue 12, item 1)
@pytest.mark.parametrize("command", ["validate", "run"])
def test_a_start_posture_singular_for_the_controller_exits_2(command, tmp_path):
    out = tmp_path / "out"
    argv = [command, SIM1, "--set", "robot.q0=[0, 0, 0, 0]"] + (["--out", str(out)] if command == "run" else [])
    proc = cli(*argv, cwd=tmp_path)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "robot.q0: cond(J_b) = " in proc.stderr and "exceeds the limit 1e+06" in proc.stderr
    assert not out.exists()


def test_the_build_time_check_uses_the_controllers_condition_number_and_limit():
    config = load_config(SIM1)
    robot = build_experiment(config).robot
    q0 = robot.check_configuration(config["robot"]["q0"])
    s = np.linalg.svd(robot.frame_jacobian(q0)[robot.axes], compute_uv=False)
    cond = s[0] / s[-1]
    build_experiment(SIM1, [f"controller.condition_limit={1.001 * cond}"])
    with pytest.raises(pb.ConfigError, match=r"robot.q0: cond\(J_b\) = .* exceeds the limit"):
        build_experiment(SIM1, [f"controller.condition_limit={0.999 * cond}"])
