"""The L2-gain bound of docs/theory.md (experiments/l2_gain.py): the constants are sharp, and
over sinusoidal and random torque disturbances and a moving target, on the planar arm and the
Panda, the measured ratios never exceed the bound."""

from __future__ import annotations

import json
import os

import numpy as np
import pinocchio as pin
import pytest

from pbvs_redundant.experiments.build import build_experiment
from pbvs_redundant.experiments.folders import write_run
from pbvs_redundant.experiments.l2_gain import METRICS_KEY, l2_gain, l2_gain_metrics, visual_epsilon
from pbvs_redundant.simulation.continuous import Simulation

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PLANAR = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")
PANDA = os.path.join(ROOT, "configs", "panda_tracking.yaml")
#: Start at V(0) = 0: the target on the reference, the estimate exact, no null-space motion.
AT_REST = {
    PLANAR: [
        "estimator.type=exact",
        "estimator.initial_pose={position: [0, 0, -0.81], rpy: [0, 0, 0]}",
        "secondary.gain=0",
        "obstacles=[]",
    ],
    PANDA: [
        "estimator.type=exact",
        "target.initial_pose={position: [0, 0, 0.5], rpy: [0, 0, 0]}",
        "secondary.gain=0",
    ],
}
STATIC = "target.motion={type: static}"
#: Torque amplitudes [N m]: the planar arm's links weigh 2-9.5 kg, the Panda's wrist 0.0065 kg m^2.
AMPLITUDE = {PLANAR: 5.0, PANDA: 0.2}
DURATION = {PLANAR: 1.5, PANDA: 1.0}


def random_torque(n: int, amplitude: float, knot: float, duration: float, seed: int):
    """A seeded random tau_d(t) (n,): normal values at knots every ``knot`` seconds, joined by
    raised cosines (C1, so RK4 integrates it to its order; a piecewise-constant input would
    add an O(h) error at every jump that sits inside a step)."""
    values = amplitude * np.random.default_rng(seed).standard_normal((int(duration / knot) + 2, n))

    def tau_d(t: float) -> np.ndarray:
        k, u = divmod(t / knot, 1.0)
        a, b = values[int(k)], values[int(k) + 1]
        return a + (b - a) * (0.5 - 0.5 * np.cos(np.pi * u))

    return tau_d


def run_case(config, overrides, disturbance=None):
    """(the experiment, its result, L2Gain); ``disturbance`` (a callable) replaces the config's."""
    exp = build_experiment(config, overrides)
    if disturbance is None:
        result, tau_d = exp.run(), exp.disturbance
    else:
        sim = exp.simulation
        result = Simulation(
            exp.robot, exp.controller, exp.camera, sim.points, sim.q0, sim.object_pose, sim.estimate_pose,
            exp.motion, duration=sim.duration, dt=sim.dt, disturbance=disturbance, obstacles=exp.obstacles,
        ).run()  # fmt: skip
        tau_d = disturbance
    assert result.complete, result.message
    moving = exp.config.target.motion.type != "static"
    return exp, result, l2_gain(result, exp.robot, exp.gains, tau_d, exp.motion if moving else None)


def sinusoid(config, frequency):
    return f"disturbance={{type: sinusoid, amplitude: {AMPLITUDE[config]}, frequency: {frequency}}}"


CASES = [
    *(
        pytest.param(config, [sinusoid(config, f), STATIC], None, id=f"{name}-sinusoid-{f}Hz")
        for config, name in ((PLANAR, "planar4"), (PANDA, "panda"))
        for f in (0.5, 2.0, 8.0)
    ),
    *(
        pytest.param(config, [STATIC], ("random", seed), id=f"{name}-random-{seed}")
        for config, name in ((PLANAR, "planar4"), (PANDA, "panda"))
        for seed in (0, 1)
    ),
    pytest.param(PLANAR, [], None, id="planar4-moving-target"),
    pytest.param(PANDA, [], None, id="panda-moving-target"),
    pytest.param(PANDA, [sinusoid(PANDA, 2.0)], None, id="panda-moving-target-and-sinusoid"),
]


@pytest.mark.parametrize("config, overrides, random", CASES)
def test_measured_ratio_never_exceeds_the_bound(config, overrides, random):
    overrides = [*AT_REST[config], f"simulation.duration={DURATION[config]}", *overrides]
    disturbance = None
    if random is not None:
        n = 4 if config == PLANAR else 7
        disturbance = random_torque(n, AMPLITUDE[config], 0.02, DURATION[config], random[1])
    exp, result, gain = run_case(config, overrides, disturbance)
    assert result["V"][0] == pytest.approx(0.0, abs=1e-20)
    # The run meets the hypotheses: the balance closes, D >= eps |y|^2 at every sample and the
    # rebuilt outputs give the recorded supply s^T tau_d + y_e^T V_wo.
    assert gain.applies, gain
    assert gain.supply_residual < 1e-9 and gain.dissipation_margin > -1e-9
    # From V(0) = 0 the raw ratio is bounded too (dV = -V(T) <= 0 only adds to the corrected one).
    assert gain.storage_change <= 0.0
    assert gain.measured_gain <= gain.corrected_gain <= gain.gain_bound
    # The sharper per-channel statement.
    assert gain.channel_ratio <= 1.0
    # Its consequences for one input alone: tau_d -> s within 1 / eps_k, V_wo -> y_e within 1 / eps_v.
    (s, y_e), (tau, V_wo) = gain.output_norms, gain.input_norms
    if V_wo == 0.0:
        assert s <= tau * gain.kinetic_gain_bound
        assert y_e <= tau / (2.0 * np.sqrt(1.0 / (gain.kinetic_gain_bound * gain.visual_gain_bound)))
    if tau == 0.0:
        assert y_e <= V_wo * gain.visual_gain_bound


def test_bound_with_storage_at_the_start():
    """From V(0) > 0 (the paper's initial estimate, the posture objective on, a moving target and
    a sinusoid) the corrected ratio stays below the bound, while the raw ratio need not."""
    overrides = ["estimator.type=exact", "simulation.duration=1.5", sinusoid(PLANAR, 2.0)]
    _, result, gain = run_case(PLANAR, overrides)
    assert result["V"][0] > 0.1 and np.any(result["xnd_dot"] != 0.0)
    assert gain.applies, gain
    assert gain.corrected_gain <= gain.gain_bound and gain.channel_ratio <= 1.0


@pytest.mark.parametrize("config", [PLANAR, PANDA], ids=["planar4", "panda"])
def test_visual_epsilon_is_the_exact_infimum(config):
    """nu_c^T S^T K_c S nu_c + nu_e^T K_e nu_e >= eps_v |W_e e_e|^2 for errors on the task axes,
    with equality for the worst e_e and its minimizing e_c."""
    exp = build_experiment(config)
    gains, axes, reference = exp.gains, exp.robot.axes, exp.controller.reference_pose
    rng = np.random.default_rng(3)
    A = reference.inverse().action.T
    W_c, W_e, K_c, K_e = gains.W_c, gains.W_e, gains.control[axes], gains.estimation
    angle = 0.4
    R = pin.exp3(np.array([0.0, 0.0, angle]) if len(axes) < 6 else rng.standard_normal(3) * angle)
    P = np.zeros((6, 6))
    P[:3, :3] = P[3:, 3:] = R.T

    def dissipation(e_c, e_e):
        nu_c = -A @ (W_c * e_c)
        nu_e = P @ (W_c * e_c) - W_e * e_e
        return float(nu_c[axes] @ (K_c * nu_c[axes]) + nu_e @ (gains.estimation * nu_e))

    eps = float(visual_epsilon(gains, reference, axes, R[None])[0])
    for _ in range(200):
        e_c, e_e = np.zeros(6), np.zeros(6)
        e_c[axes], e_e[axes] = rng.standard_normal((2, len(axes)))
        assert dissipation(e_c, e_e) >= eps * float(np.sum((W_e * e_e) ** 2)) * (1 - 1e-12)
    # The worst u = W_e e_e and the z = W_c e_c that minimizes the dissipation for it.
    B = A[np.ix_(axes, axes)]
    Q = B.T @ (K_c[:, None] * B)
    P_S = P[np.ix_(axes, axes)]
    K = np.diag(K_e[axes])
    H = P_S @ np.linalg.inv(Q) @ P_S.T + np.linalg.inv(K)
    u = np.linalg.eigh(H)[1][:, -1]
    eta = np.linalg.solve(P_S @ Q @ P_S.T + K, K @ u)  # P z at the minimum
    e_c, e_e = np.zeros(6), np.zeros(6)
    e_c[axes], e_e[axes] = (P_S.T @ eta) / W_c[axes], u / W_e[axes]
    assert dissipation(e_c, e_e) == pytest.approx(eps, rel=1e-10)


def test_metrics_only_for_runs_with_a_disturbance_or_a_moving_target(tmp_path):
    quiet = [*AT_REST[PLANAR], "simulation.duration=0.3", STATIC]
    exp = build_experiment(PLANAR, quiet)
    result = exp.run()
    assert l2_gain_metrics(result, exp.robot) == {}
    metrics = write_run(result, str(tmp_path / "quiet"), exp.robot, figures=False)
    assert METRICS_KEY not in metrics and not any(k.startswith("l2") for k in metrics)

    exp = build_experiment(PLANAR, [*quiet, sinusoid(PLANAR, 2.0)])
    result = exp.run()
    write_run(result, str(tmp_path / "disturbed"), None, figures=False)  # the robot rebuilt from the config
    with open(tmp_path / "disturbed" / "metrics.json") as fh:
        written = json.load(fh)[METRICS_KEY]
    assert written["applies"] is True
    assert written["measured"] <= written["measured_corrected"] <= written["bound"]
    assert set(written) == {
        "bound", "bound_kinetic", "bound_visual", "measured", "measured_corrected", "channel_ratio",
        "storage_change", "applies",
    }  # fmt: skip


@pytest.mark.parametrize(
    "overrides",
    [
        ["robot.plant_mass_scale=1.2"],
        ["estimator.type=image"],
        ["simulation.mode=sampled", "simulation.control_period=0.002"],
    ],
    ids=["masses-off", "linearized-estimate", "sampled-loop"],
)
def test_runs_outside_the_hypotheses_are_flagged(overrides):
    """A plant the law does not model, the linearized image estimate (its e_e leaves the task
    plane) and the sampled loop break the energy balance or the task-plane structure."""
    exp = build_experiment(PLANAR, ["estimator.type=exact", "simulation.duration=0.3", *overrides])
    result = exp.run()
    assert l2_gain_metrics(result, exp.robot)[METRICS_KEY]["applies"] is False
