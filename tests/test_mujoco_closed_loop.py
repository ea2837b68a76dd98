"""The closed loop on MuJoCo's plant agrees with the closed loop on Pinocchio's, and the plant's terms act.

With damping, friction and armature 0, no joint limit reached and no contact, MuJoCo
integrating the arm it compiled from the URDF and Pinocchio's RK4 of (19) are the same
system: the sampled loop (the law every control period, its torque held) must then give
the same joint trajectory, to <= 1e-6 rad over 2 s, for every shipped arm config and for
generated chains. A mismatch means the URDF import (inertias, frames, axes, joint types)
differs, which must never pass silently.
"""

from __future__ import annotations

import os
import warnings

import numpy as np
import pytest
from helpers import PAPER_K_C, PLANAR_URDF, ROOT, build_run

import pbvs_redundant as pb
from pbvs_redundant.chains import planar_chain_urdf, spatial_chain_urdf
from pbvs_redundant.exceptions import ConfigError
from pbvs_redundant.experiments.build import build_experiment
from pbvs_redundant.physics.mujoco_model import build_mujoco_arm

pytest.importorskip("mujoco")

CONFIGS = os.path.join(ROOT, "configs")
#: The bound of the issue: closed loop, 2 s, the configs' own dt.
AGREEMENT = 1e-6
SECONDS = 2.0


def _run(config, engine, *overrides):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the Panda's .dae visuals fall back to collision meshes
        experiment = build_experiment(
            os.path.join(CONFIGS, config),
            [f"simulation.duration={SECONDS}", "simulation.mode=sampled", f"plant.engine={engine}", *overrides],
        )
    return experiment.run()


@pytest.mark.parametrize(
    "config",
    [
        "panda_tracking.yaml",
        "panda_manipulability.yaml",
        "panda_on_rail.yaml",  # a prismatic base joint
        "paper_sim1_obstacle.yaml",  # the wall is never touched with K_2nd = 2
        "paper_sim2_singularity.yaml",
    ],
)
def test_shipped_arm_configs_agree_in_closed_loop(config):
    pinocchio = _run(config, "pinocchio")
    mujoco = _run(config, "mujoco")
    assert pinocchio.status == mujoco.status == "complete"
    assert mujoco.metadata["plant_engine"] == "mujoco"
    gap = float(np.max(np.abs(pinocchio["q"] - mujoco["q"])))
    assert gap <= AGREEMENT, f"{config}: max |q_mujoco - q_pinocchio| = {gap:.3g} rad"
    assert mujoco.metadata["max_contact_force"] == 0.0


def _chain_pair(robot, q0, **kwargs):
    # Inertia-shaped damping: light generated links at 1 kHz (as the Panda's configs).
    gains = pb.Gains.create(robot.n, K_xi=20.0, K_c=PAPER_K_C, K_e=50.0, W_c=0.1, W_e=1.0, inertia_shaped=True)
    runs = []
    for engine in ("pinocchio", "mujoco"):
        arm = build_mujoco_arm(robot, timestep=1e-3) if engine == "mujoco" else None
        sim = build_run(robot, q0, duration=SECONDS, mode="sampled", mujoco_arm=arm, gains=gains, **kwargs)
        runs.append(sim.run())
    return runs


@pytest.mark.parametrize(
    "robot, q0",
    [
        (
            pb.Robot.from_urdf_string(spatial_chain_urdf(8), "camera", name="chain8"),
            [0.3, 0.5, -0.2, 0.6, 0.1, -0.4, 0.2, 0.3],
        ),
        (
            pb.Robot.from_urdf_string(planar_chain_urdf(5, continuous=True), "camera", task_axes=["vx", "vy", "wz"]),
            [0.3, 0.6, -0.5, 0.4, 0.2],
        ),
    ],
    ids=["spatial_chain8", "planar_continuous5"],
)
def test_generated_chains_agree_in_closed_loop(robot, q0):
    kwargs = {"optical_axis": "-z"} if robot.m == 3 else {}
    pinocchio, mujoco = _chain_pair(robot, q0, **kwargs)
    assert pinocchio.status == mujoco.status == "complete"
    gap = float(np.max(np.abs(pinocchio["q"] - mujoco["q"])))
    assert gap <= AGREEMENT, f"{robot.name}: max |q_mujoco - q_pinocchio| = {gap:.3g}"


def test_a_heavier_plant_is_heavier_in_both_engines():
    pinocchio = _run("paper_sim1_obstacle.yaml", "pinocchio", "plant.mass_scale=1.2")
    mujoco = _run("paper_sim1_obstacle.yaml", "mujoco", "plant.mass_scale=1.2")
    nominal = _run("paper_sim1_obstacle.yaml", "mujoco")
    assert np.max(np.abs(pinocchio["q"] - mujoco["q"])) <= AGREEMENT
    assert np.max(np.abs(nominal["q"] - mujoco["q"])) > 1e-4


def test_friction_and_damping_change_the_motion_and_torque_limits_clip():
    free = _run("panda_tracking.yaml", "mujoco")
    rubbing = _run(
        "panda_tracking.yaml", "mujoco", "plant.joint_friction=0.5", "plant.joint_damping=0.5", "plant.armature=0.01"
    )
    assert np.max(np.abs(free["q"] - rubbing["q"])) > 1e-4
    clipped = _run("panda_tracking.yaml", "mujoco", "plant.torque_limits=[20,20,20,20,5,5,5]")
    assert 0.0 < clipped.metadata["saturated_fraction"] <= 1.0
    assert np.all(np.abs(clipped["tau_applied"]) <= np.array([20, 20, 20, 20, 5, 5, 5]) + 1e-12)
    assert np.max(np.abs(clipped["tau"])) > 20.0  # what the law asked for is kept beside it
    assert free.metadata["saturated_fraction"] == 0.0


def test_the_wall_pushes_back_in_sim1_without_the_secondary_objective():
    """Sim. I with K_2nd = 0: the arm drives into the wall; on MuJoCo the wall stops it."""
    overrides = ["secondary.gain=0", "simulation.duration=10"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        experiment = build_experiment(
            os.path.join(CONFIGS, "paper_sim1_obstacle.yaml"),
            ["simulation.mode=sampled", "plant.engine=mujoco", *overrides],
        )
    try:
        result = experiment.run()
    except pb.SimulationError as exc:  # pushing against a wall may end the run; the contact is recorded
        result = exc.result
    assert result.metadata["max_contact_force"] > 1.0
    assert np.max(result["contact_force"]) > 0.0
    # Through the wall by no more than MuJoCo's contact softness (the Pinocchio plant passes through).
    assert result.metrics()["min_obstacle_distance"] > -0.05


def test_pinocchio_only_keys_are_refused_with_the_engine_named():
    with pytest.raises(ConfigError, match=r"plant.joint_friction: needs plant.engine: mujoco"):
        _run("paper_sim1_obstacle.yaml", "pinocchio", "plant.joint_friction=0.1")
    with pytest.raises(ConfigError, match=r"plant.joint_damping: expected a number or 4 numbers"):
        _run("paper_sim1_obstacle.yaml", "mujoco", "plant.joint_damping=[0.1,0.2]")
    with pytest.raises(ConfigError, match=r"simulation.mode: plant.torque_limits runs the sampled loop"):
        build_experiment(
            os.path.join(CONFIGS, "paper_sim1_obstacle.yaml"),
            ["plant.torque_limits=model", "simulation.mode=continuous"],
        )
    with pytest.raises(ConfigError, match=r"simulation.mode: plant.engine: mujoco runs the sampled loop"):
        build_experiment(
            os.path.join(CONFIGS, "paper_sim1_obstacle.yaml"), ["plant.engine=mujoco", "simulation.mode=continuous"]
        )


def test_old_plant_mass_scale_key_still_works_and_is_not_given_twice():
    old = _run("paper_sim1_obstacle.yaml", "mujoco", "robot.plant_mass_scale=1.2")
    new = _run("paper_sim1_obstacle.yaml", "mujoco", "plant.mass_scale=1.2")
    assert np.array_equal(old["q"], new["q"])
    with pytest.raises(ConfigError, match="plant.mass_scale: give the plant's mass scale once"):
        _run("paper_sim1_obstacle.yaml", "mujoco", "robot.plant_mass_scale=1.2", "plant.mass_scale=1.1")


def test_planar4_file_loads_the_same_model_for_pinocchio():
    """The collision geometry MuJoCo needs does not change Pinocchio's model of the paper's arm."""
    robot = pb.Robot.from_urdf(PLANAR_URDF, "camera", task_axes=["vx", "vy", "wz"])
    assert robot.nv == 4 and abs(robot.total_mass() - 23.0) < 1e-9


def test_a_payload_weighs_the_same_in_both_engines():
    """plant.payload: Pinocchio adds it to the camera link's inertia, MuJoCo welds a body there."""
    overrides = ["adaptation=null"]
    pinocchio = _run("panda_adaptive_payload.yaml", "pinocchio", *overrides)
    mujoco = _run("panda_adaptive_payload.yaml", "mujoco", *overrides)
    nominal = _run("panda_tracking.yaml", "mujoco")
    assert np.max(np.abs(pinocchio["q"] - mujoco["q"])) <= AGREEMENT
    assert np.max(np.abs(nominal["q"] - mujoco["q"])) > 1e-3


def test_a_mujoco_arm_stepping_another_dt_is_refused():
    robot = pb.Robot.from_urdf(PLANAR_URDF, "camera", task_axes=["vx", "vy", "wz"])
    arm = build_mujoco_arm(robot, timestep=2e-3)
    with pytest.raises(pb.StateError, match=r"mujoco_arm steps 0.002 s, the simulation dt = 0.001 s"):
        build_run(robot, [0.35, 0.52, 0.35, 0.0], optical_axis="-z", mode="sampled", mujoco_arm=arm)
