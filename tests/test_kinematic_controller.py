"""The kinematic PBVS baseline: the resolved-rate law, the servo, and a closed loop."""

from __future__ import annotations

import os

import numpy as np
import pytest
from helpers import PANDA_Q0, SQUARE, random_state

import pbvs_redundant as pb
from pbvs_redundant.control.kinematic import KinematicController
from pbvs_redundant.exceptions import ConfigError
from pbvs_redundant.experiments.build import build_experiment
from pbvs_redundant.experiments.config import load_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM1 = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")


def test_resolved_rate_and_servo(panda):
    gains = pb.Gains.create(panda.n, K_c=[200, 200, 100, 100, 100, 200])
    reference = pb.make_pose([0, 0, 0.5])
    objective = pb.JointLimitObjective(panda, 0.2)
    ctrl = KinematicController(
        panda, gains, reference, pb.ExactEstimator(), 50.0, PANDA_Q0, objective, 10.0
    )
    q, dq = random_state(panda, seed=3, speed=0.3)
    state = panda.update(q, dq)
    g_bar = pb.make_pose([0.02, -0.01, 0.52], [0.05, -0.03, 0.1])
    g_co = pb.make_pose([0.01, 0.0, 0.5], [0.0, 0.02, 0.05])
    out = ctrl.compute(state, g_co, g_bar)

    J = state.body_jacobian_6d
    e_c = pb.error_vector(reference.inverse() * g_bar)
    u_d = -gains.control * (-reference.inverse().action.T @ (gains.W_c * e_c))
    # Resolved rate: J q_dot_d = u_d, and the rest is the projected gradient.
    np.testing.assert_allclose(J @ out.desired_joint_velocity, u_d, atol=1e-10)
    J_pinv = np.linalg.pinv(J)
    projector = np.eye(panda.n) - J_pinv @ J
    expected = J_pinv @ u_d + projector @ (10.0 * objective.gradient(state))
    np.testing.assert_allclose(out.desired_joint_velocity, expected, atol=1e-10)
    # Velocity servo with gravity compensation, K_d = 50 diag(M(q0)).
    K_d = 50.0 * np.diag(panda.update(PANDA_Q0, np.zeros(panda.nv)).M)
    np.testing.assert_allclose(out.torque, state.g + K_d * (expected - dq), atol=1e-9)
    # The visual feedback system is the passivity-based law's: same e_c, e_e, u_e.
    passive = pb.PassivityController(panda, gains, reference, pb.ExactEstimator())
    ref = passive.compute(state, g_co, g_bar)
    for name in ("control_error", "estimation_error", "estimator_input", "estimate_velocity"):
        np.testing.assert_allclose(getattr(out, name), getattr(ref, name), atol=1e-12)
    assert np.isnan(out.dissipation)


def test_baseline_converges_on_a_static_target():
    config = load_config(
        SIM1,
        [
            "controller.type=kinematic_pbvs",
            "controller.K_d=100",
            "target.motion={type: static}",
            "secondary.gain=0",
            "simulation.duration=2",
            "simulation.dt=0.002",
        ],
    )
    experiment = build_experiment(config)
    assert isinstance(experiment.controller, KinematicController)
    result = experiment.run()
    e_c = np.linalg.norm(result.e_c, axis=1)
    e_e = np.linalg.norm(result.e_e_true, axis=1)
    assert e_c[-1] < 0.05 * e_c[0] and e_e[-1] < 0.05 * e_e[0]
    assert np.isnan(result.metrics()["energy_balance_residual"])  # not a passive law


def test_config_of_the_baseline():
    with pytest.raises(ConfigError, match=r"^controller.K_d: expected a number or 4 numbers"):
        load_config(SIM1, ["controller.type=kinematic_pbvs", "controller.K_d=[1, 2]"])
    with pytest.raises(ConfigError, match=r"^controller.type: 'pid' is not one of"):
        load_config(SIM1, ["controller.type=pid"])
    with pytest.raises(ConfigError, match=r"^controller.K_d"):
        build_experiment(load_config(SIM1, ["controller.type=kinematic_pbvs", "controller.K_d=-1"]))


def test_servo_gains_follow_the_joint_inertias(planar):
    gains = pb.Gains.create(planar.n)
    q0 = np.array([0.35, 0.52, 0.35, 0.0])
    ctrl = KinematicController(
        planar,
        gains,
        pb.make_pose([0, 0, -0.81]),
        pb.ImageEstimator(pb.PinholeCamera(0.01, "-z"), SQUARE),
        [10, 20, 30, 40],
        q0,
    )
    M = planar.update(q0, np.zeros(4)).M
    np.testing.assert_allclose(ctrl.servo_gain, [10, 20, 30, 40] * np.diag(M))


@pytest.mark.parametrize("servo_gain", [[10, 20, 30], "abc", -1.0])
def test_a_bad_servo_gain_is_a_model_error(planar, servo_gain):
    # Neither 1 nor n numbers, or not numbers at all: the package's error with the value, not
    # numpy's broadcast ValueError.
    with pytest.raises(pb.ModelError, match=r"servo gain K_d must be a positive number or 4 positive numbers"):
        KinematicController(
            planar,
            pb.Gains.create(planar.n),
            pb.make_pose([0, 0, -0.81]),
            pb.ImageEstimator(pb.PinholeCamera(0.01, "-z"), SQUARE),
            servo_gain,
            np.array([0.35, 0.52, 0.35, 0.0]),
        )
