"""Adaptive dynamics: the regressor, the extended storage balance, the projection, the outcomes, bad input."""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin
import pytest
from helpers import PANDA_FINGERS, ROOT

import pbvs_redundant as pb
from pbvs_redundant.control.adaptation import PARAMETERS_PER_BODY, ParameterAdaptation, default_gain_weights
from pbvs_redundant.exceptions import ConfigError, DivergenceError
from pbvs_redundant.experiments.build import build_experiment

PANDA = os.path.join(ROOT, "configs", "panda_tracking.yaml")
SIM1 = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")
PAYLOAD = os.path.join(ROOT, "configs", "panda_adaptive_payload.yaml")


def _symmetric(M):
    return np.triu(M) + np.triu(M, 1).T


@pytest.mark.parametrize(
    "name, camera, locked",
    [("panda", "panda_hand_tcp", PANDA_FINGERS), ("ur5", "tool0", []), ("xarm7", "link7", [])],
)
def test_the_mixed_regressor_is_the_christoffel_model_term(name, camera, locked):
    """C(q, a) b = C(q, b) a for Pinocchio's C, and Y(q, a, b, c) theta = M c + C(q, a) b + N."""
    try:
        robot = pb.Robot.from_example_robot_data(name, camera, locked_joints=locked)
    except pb.ModelError as exc:  # pragma: no cover - an arm this example-robot-data lacks
        pytest.skip(str(exc))
    rng = np.random.default_rng(7)
    data = robot.model.createData()
    theta = robot.dynamic_parameters()
    for _ in range(5):
        q = pin.randomConfiguration(robot.model)
        a, b, c = rng.standard_normal((3, robot.nv))
        C_a = pin.computeCoriolisMatrix(robot.model, data, q, a).copy()
        C_b = pin.computeCoriolisMatrix(robot.model, data, q, b).copy()
        assert np.max(np.abs(C_a @ b - C_b @ a)) <= 1e-12 * max(1.0, np.max(np.abs(C_a @ b)))
        M = _symmetric(pin.crba(robot.model, data, q)) - np.diag(robot.model.armature)  # Y has no rotor term
        g = pin.computeGeneralizedGravity(robot.model, data, q)
        expected = M @ c + C_a @ b + g
        got = robot.mixed_regressor(q, a, b, c) @ theta
        assert np.max(np.abs(got - expected)) <= 1e-13 * np.max(np.abs(expected))


def _adaptive(config, *overrides, links="all", gain=1.0):
    return build_experiment(config, [*overrides, f"adaptation={{links: {links}, gain: {gain}}}"])


@pytest.mark.parametrize(
    "config, overrides",
    [
        (PANDA, ["simulation.duration=1.0", "estimator.type=exact", "robot.plant_mass_scale=1.2"]),
        (SIM1, ["simulation.duration=1.0", "estimator.type=exact", "plant.mass_scale=1.3"]),
        (
            PANDA,
            ["simulation.duration=1.0", "estimator.type=exact", "plant.payload={mass: 1.0, position: [0, 0, -0.05]}"],
        ),
    ],
    ids=["panda_heavier", "planar4_heavier", "panda_payload"],
)
def test_the_adaptive_storage_balances_when_the_plant_differs_from_the_model(config, overrides):
    """V_a(t) - V_a(0) + int nu^T K nu - int supply = 0 to integration error (<= 1e-6 V(0)),
    with V_a's kinetic term on the plant's M and the parameter term."""
    links = "payload" if "payload" in overrides[-1] else "all"
    result = _adaptive(config, *overrides, links=links).run()
    metrics = result.metrics()
    assert result.status == "complete"
    assert metrics["energy_balance_residual"] <= 1e-6 * metrics["V0"]
    assert metrics["max_V_increase"] <= 1e-9 * metrics["V0"]  # no supply: V_a never grows
    assert result["theta_hat"].shape == (len(result), result.metadata["adaptation_gain"].__len__())


def test_without_adaptation_the_mismatch_breaks_the_balance():
    """The same heavier plant without adaptation: V of (27) does not balance (unmodelled work)."""
    result = build_experiment(
        PANDA, ["simulation.duration=1.0", "estimator.type=exact", "robot.plant_mass_scale=1.2"]
    ).run()
    assert result.metrics()["relative_energy_balance_residual"] > 1e-3


def test_the_payload_is_learned_and_the_error_at_rest_vanishes():
    """A static target, 1 kg in the hand: without adaptation an error stays; with it, none."""
    common = ["simulation.duration=3.0", "target.motion={type: static}"]
    without = build_experiment(PAYLOAD, [*common, "adaptation=null"]).run()
    with_adaptation = build_experiment(PAYLOAD, common).run()
    position_without, _ = without.tracking_errors()
    position, angle = with_adaptation.tracking_errors()
    # 3 s of a static target (the full config, the target moving 5 s and resting 5 s, ends
    # at 1e-7 m; its comments have the numbers): a twentieth of the error left, and falling.
    assert position_without[-1] > 5e-3
    assert position[-1] < position_without[-1] / 20 and angle[-1] < 1e-2
    t = with_adaptation["t"]
    assert position[-1] < position[np.searchsorted(t, 2.0)]
    # The hand link's mass estimate moved towards the truth (not necessarily onto it).
    mass = 0  # the mass is the first parameter of the link
    model, truth = with_adaptation.metadata["theta_model"][mass], with_adaptation.metadata["theta_true"][mass]
    final = with_adaptation["theta_hat"][-1, mass]
    assert abs(final - truth) < abs(model - truth)


def test_the_projection_keeps_links_physical_and_never_raises_the_storage():
    robot = pb.Robot.from_urdf(os.path.join(ROOT, "urdf", "planar4.urdf"), "camera", task_axes=["vx", "vy", "wz"])
    adaptation = ParameterAdaptation(robot, [1, 2], 1.0)
    theta = adaptation.nominal.copy()
    theta[0] = -0.5  # a negative mass
    truth = adaptation.nominal
    projected = adaptation.project(theta)
    assert projected[0] == 0.0 and adaptation.projections == 1
    assert adaptation.storage(projected, truth) <= adaptation.storage(theta, truth)
    # In a run with a large gain the projection acts, and the balance stays <= 0 (it only removes energy).
    result = _adaptive(SIM1, "simulation.duration=1.0", "estimator.type=exact", "plant.mass_scale=1.3", gain=30).run()
    metrics = result.metrics()
    assert result.metadata["projections"] > 0
    theta_hat = result["theta_hat"].reshape(len(result), -1, PARAMETERS_PER_BODY)
    assert np.all(theta_hat[:, :, 0] >= 0.0)
    residual = result.energy_residual
    assert np.max(residual) <= 1e-6 * metrics["V0"]


def test_the_default_gain_is_scaled_per_parameter_kind():
    weights = default_gain_weights()
    assert weights.shape == (PARAMETERS_PER_BODY,) and weights[0] == 1.0 and np.all(weights > 0)


def test_a_diverging_estimate_stops_the_run_with_the_prefix():
    experiment = _adaptive(SIM1, "simulation.duration=1.0", "plant.mass_scale=1.3", gain=1e14)
    with pytest.raises(DivergenceError) as info:
        experiment.run()
    assert info.value.result is not None and info.value.result.status == "diverged"
    assert "diverged" in str(info.value)


@pytest.mark.parametrize(
    "overrides, message",
    [
        (["adaptation={links: [no_such_link]}"], r"adaptation\.links: \['no_such_link'\] are not links of panda"),
        (["adaptation={links: all, gain: 0}"], r"adaptation\.gain"),
        (["adaptation={links: all, gain: -1}"], r"adaptation\.gain"),
        (["adaptation={links: all, gain: [1, 2]}"], r"adaptation\.gain: .*70 positive numbers"),
        (["adaptation={links: somewhere}"], r"adaptation\.links"),
        (["adaptation={links: all}", "controller.type=kinematic_pbvs"], r"adaptation: .*controller\.type: passivity"),
    ],
)
def test_bad_adaptation_input_names_the_key(overrides, message):
    with pytest.raises(ConfigError, match=message):
        build_experiment(PANDA, ["simulation.duration=0.01", *overrides])


def test_the_adaptive_step_is_the_same_compiled_and_numpy():
    """The compiled step gives q_d_dot and q_d_ddot, the regressor term follows on Pinocchio:
    the torque and theta_hat_dot equal the numpy code's (Panda, random states)."""
    from helpers import random_state

    runs = {}
    for kernel in (True, False):
        experiment = _adaptive(PANDA, "simulation.duration=0.01", links="all")
        controller = experiment.controller
        controller.use_kernel = kernel
        adaptation = controller.adaptation
        adaptation.estimate = adaptation.nominal * 1.1  # an estimate away from the model
        features = experiment.estimator.measure(experiment.simulation.object_pose)
        g_bar = experiment.simulation.estimate_pose
        outputs = []
        for seed in range(4):
            q, dq = random_state(experiment.robot, seed, speed=0.5)
            controller.step(q, dq, features, g_bar)  # commit a basis: the compiled step needs one
            out = controller.step(q, dq, features, g_bar)
            outputs.append((out.torque.copy(), adaptation.rate.copy(), out.desired_joint_acceleration.copy()))
        runs[kernel] = outputs
    for (tau_c, rate_c, acc_c), (tau_n, rate_n, acc_n) in zip(runs[True], runs[False], strict=True):
        assert np.max(np.abs(tau_c - tau_n)) <= 1e-9 * max(1.0, np.max(np.abs(tau_n)))
        assert np.max(np.abs(rate_c - rate_n)) <= 1e-9 * max(1.0, np.max(np.abs(rate_n)))
        assert np.max(np.abs(acc_c - acc_n)) <= 1e-9 * max(1.0, np.max(np.abs(acc_n)))


def test_links_of_one_body_or_the_base_are_refused_by_name():
    with pytest.raises(ConfigError, match=r"adaptation\.links: panda_link7 and panda_hand are one rigid body"):
        build_experiment(PANDA, ["simulation.duration=0.01", "adaptation={links: [panda_link7, panda_hand]}"])
    with pytest.raises(ConfigError, match=r"adaptation\.links: .*fixed base"):
        build_experiment(PANDA, ["simulation.duration=0.01", "adaptation={links: [panda_link0]}"])
