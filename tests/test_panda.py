"""The 3D case: the Panda configs (configs/panda_*.yaml) and the outcomes their comments state.

The runs keep each config's whole target motion (5 s) and cut the rest after it to 1.5 s
(the errors are below 1e-3 by t = 5.3 s in the full runs); they run two at a time.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from pbvs_redundant import DivergenceError, load_config, simulate
from pbvs_redundant.experiments.folders import SETTLING_TIME, tracking_metrics
from pbvs_redundant.experiments.reproduce import run_scenarios

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = os.path.join(ROOT, "configs")
#: The Panda's joint torque limits [N m] (Franka's datasheet).
PANDA_TORQUE_LIMITS = np.array([87.0, 87.0, 87.0, 87.0, 12.0, 12.0, 12.0])
#: 5 s of motion, then 1.5 s at rest.
SHORT = ("simulation.duration=6.5",)
DECAYED = 1e-3


def _config(name, *overrides):
    return load_config(os.path.join(CONFIGS, f"{name}.yaml"), [*SHORT, *overrides])


@pytest.fixture(scope="module")
def runs():
    configs = [
        ("tracking", _config("panda_tracking")),
        ("manipulability", _config("panda_manipulability")),
        ("manipulability_k0", _config("panda_manipulability", "secondary.gain=0")),
        ("rail", _config("panda_on_rail")),
    ]
    results, _ = run_scenarios(configs, jobs=2)
    return results


def _norms(result, key):
    return np.linalg.norm(result[key], axis=1)


def _moving(result):
    t = result["t"]
    return (t >= SETTLING_TIME) & (t <= 5.0)


@pytest.mark.parametrize("name", ["tracking", "manipulability", "manipulability_k0", "rail"])
def test_tracking_is_bounded_while_moving_and_decays_after(runs, name):
    result = runs[name]
    assert result.complete
    assert np.max(_norms(result, "e_c")[_moving(result)]) < 0.02
    assert np.linalg.norm(result["e_c"][-1]) < DECAYED
    assert np.linalg.norm(result["e_e"][-1]) < DECAYED
    assert np.linalg.norm(result["e_e_true"][-1]) < DECAYED


def test_panda_tracking_respects_joint_and_torque_limits(runs):
    result = runs["tracking"]
    assert np.min(result["joint_limit_distance"]) > 0.5
    peak = np.max(np.abs(result["tau"]), axis=0)
    assert np.all(peak < PANDA_TORQUE_LIMITS), peak
    metrics = tracking_metrics(result)
    assert metrics["joint_limits_violated"] is False
    assert metrics["max_control_error_while_moving"] < 0.02
    assert metrics["tracking_window"] == [SETTLING_TIME, 5.0]


def test_manipulability_ends_higher_with_the_objective(runs):
    with_objective, without = runs["manipulability"], runs["manipulability_k0"]
    start = with_objective["manipulability"][0]
    assert start == pytest.approx(without["manipulability"][0])
    assert start < 0.03  # near the stretched-elbow singularity
    w, w0 = with_objective["manipulability"][-1], without["manipulability"][-1]
    assert w > 1.3 * w0, (w, w0)
    assert np.min(with_objective["joint_limit_distance"]) > 0.0


def test_rail_carries_the_arm_near_its_posture(runs):
    result = runs["rail"]
    config = result.metadata["config"]
    assert result["q"].shape[1] == 8 and result.metadata["r"] == 2
    q_ref = np.array(config["secondary"]["q_ref"])
    rail = result["q"][:, 0]
    assert rail[-1] > 0.3  # the target moves 0.4 m along x
    assert np.linalg.norm(result["q"][-1, 1:] - q_ref[1:]) < 0.8
    assert np.max(np.abs(result["tau"][:, 1:]), axis=0).max() < PANDA_TORQUE_LIMITS.max()


def test_constant_damping_diverges_at_one_kilohertz():
    """The configs' reason for inertia-shaped damping: K_xi = 20 I diverges at dt = 1 ms."""
    config = _config(
        "panda_tracking", "controller.inertia_shaped_damping=false", "simulation.duration=0.2"
    )
    with pytest.raises(DivergenceError) as info:
        simulate(config)
    assert info.value.result.t[-1] < 0.1
