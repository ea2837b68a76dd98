"""Truthful run statuses and metrics: runs that stop at once, run-wide extrema, the runaway test."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers import PANDA_Q0, build_run

import pbvs_redundant as pb
from pbvs_redundant.experiments.batch import expand_sweep, run_batch
from pbvs_redundant.experiments.build import build_experiment
from pbvs_redundant.experiments.config import load_config
from pbvs_redundant.experiments.folders import write_run

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM1 = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")
PANDA = os.path.join(ROOT, "configs", "panda_tracking.yaml")
PLANAR_Q0 = [0.35, 0.52, 0.35, 0.0]
WALL = pb.Wall([1.8, 0.9, 0.0], [-1.0, 0.0, 0.0], name="wall")
#: Joint speeds past the default velocity limit (1e3) at t = 0: the run stops at its first sample.
FAST_START = "robot.dq0=[2000, 0, 0, 0]"
#: A torque no arm survives: the first RK4 step takes the joints past the velocity limit.
KICK = ["disturbance.type=constant", "disturbance.amplitude=1e7"]


def _run(sim):
    try:
        return sim.run()
    except pb.SimulationError as exc:
        return exc.result


def _experiment(config, sets):
    experiment = build_experiment(load_config(config, sets))
    try:
        return experiment.run()
    except pb.SimulationError as exc:
        return exc.result


def _cli(*args, cwd=None):
    return subprocess.run([sys.executable, "-m", "pbvs_redundant", *args], capture_output=True, text=True,
                          cwd=cwd, timeout=300)


# ---------------------------------------------------------------------------- stops at once
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_a_singular_start_gives_an_empty_result_with_metrics_and_a_folder(planar, tmp_path, compiled):
    sim = build_run(planar, [0.0, 0.0, 0.0, 0.0], optical_axis="-z", depth=0.6, duration=0.05, obstacles=[WALL])
    sim.compiled_loop = compiled
    with pytest.raises(pb.SingularityError, match="cond") as info:
        sim.run()
    result = info.value.result
    assert result.status == "singular" and len(result) == 0 and "cond(J_b)" in result.message
    metrics = result.metrics()
    assert metrics["no_motion"] and metrics["samples"] == 0 and metrics["simulated_time"] == 0.0
    assert math.isnan(metrics["final_control_error"]) and math.isnan(metrics["max_joint_speed"])
    assert metrics["message"] == result.message
    written = write_run(result, str(tmp_path / "run"), planar)
    on_disk = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert on_disk["status"] == "singular" and on_disk["no_motion"] is True
    assert on_disk["final_control_error"] is None and written["samples"] == 0
    assert not (tmp_path / "run" / "figures").exists()  # nothing to draw
    again = pb.Result.load(tmp_path / "run")
    assert again.status == "singular" and json.dumps(again.metrics(), default=str) == json.dumps(
        metrics, default=str
    )


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_a_run_stopped_at_its_first_sample_reports_no_motion(planar, mode, compiled):
    sim = build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.6, duration=0.05, dq0=[2e3, 0, 0, 0],
                    mode=mode, record_every=10)
    sim.compiled_loop = compiled
    result = _run(sim)
    assert result.status == "diverged" and "initial joint speed dq0 = 2e+03" in result.message
    metrics = result.metrics()
    assert len(result) == 1 and metrics["no_motion"] and metrics["simulated_time"] == 0.0
    assert metrics["max_joint_speed"] == 2e3 and math.isfinite(metrics["final_control_error"])


@pytest.mark.parametrize("compiled", [True, False], ids=["compiled", "python"])
def test_a_stop_between_recorded_samples_is_recorded(planar, compiled):
    """record_every = 10, a kick at t = 0: the step where the run blew up is the last sample."""
    sim = build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.6, duration=0.05, record_every=10,
                    disturbance=lambda t: np.full(4, 1e7))
    sim.compiled_loop = compiled
    result = _run(sim)
    assert result.status == "diverged" and result.message.startswith("simulation diverged at t = 0.0010 s")
    assert list(result.t) == [0.0, 0.001] and not result.metrics()["no_motion"]
    assert result.metrics()["max_joint_speed"] == pytest.approx(np.max(np.abs(result.dq[-1])))


def test_cli_runs_that_stop_at_once_exit_1_with_a_folder_and_a_summary(tmp_path):
    for name, sets, samples in (("start", [FAST_START], 1), ("kick", KICK, 2)):
        out = tmp_path / name
        args = [a for s in ["simulation.duration=0.05", *sets] for a in ("--set", s)]
        proc = _cli("run", SIM1, "--out", str(out), "--no-figures", *args)
        assert proc.returncode == 1, proc.stderr
        assert proc.stderr.count("\n") == 1 and "run stopped early (diverged)" in proc.stderr
        assert "Traceback" not in proc.stderr and "internal error" not in proc.stderr
        metrics = json.loads((out / "paper_sim1_obstacle" / "metrics.json").read_text())
        assert metrics["status"] == "diverged" and metrics["samples"] == samples
        assert metrics["no_motion"] is (samples == 1)
        assert "diverged" in proc.stdout and ("no motion" in proc.stdout) is (samples == 1)


def test_batch_keeps_a_run_that_stops_at_once_and_does_not_redo_it(tmp_path):
    spec = {"base": SIM1, "set": {"simulation.duration": 0.05},
            "sweep": {"grid": {"robot.dq0": [[0, 0, 0, 0], [2000, 0, 0, 0]]}}}
    sweep = expand_sweep(spec, tmp_path)
    out = tmp_path / "out"
    first = run_batch(sweep, out, workers=1, figures=False)
    assert len(first.ran) == 2
    stopped = out / sweep.runs[1].folder
    metrics = json.loads((stopped / "metrics.json").read_text())
    assert metrics["status"] == "diverged" and metrics["no_motion"] is True
    again = run_batch(sweep, out, workers=1, figures=False)
    assert not again.ran and sorted(again.skipped) == sorted(r.folder for r in sweep.runs)


# ---------------------------------------------------------------------------- run-wide extrema
EXTREMA = ("max_joint_speed", "max_torque", "max_control_error", "max_estimation_error", "min_manipulability",
           "max_condition_number", "min_obstacle_distance", "max_tracking_error", "max_tracking_rotation_error")


def _sim1(every, mode="continuous"):
    return _experiment(SIM1, ["simulation.duration=1.5", f"simulation.record_every={every}",
                              f"simulation.mode={mode}", "simulation.dt=0.002"])


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_extrema_do_not_depend_on_record_every(mode, tmp_path):
    every_step, sparse = _sim1(1, mode), _sim1(25, mode)
    a, b = every_step.metrics(), sparse.metrics()
    assert len(sparse) < len(every_step) / 20
    for key in EXTREMA:
        assert b[key] == pytest.approx(a[key], rel=1e-12, abs=1e-15), key
    # ... while the samples alone would miss them (what the metrics read before).
    assert np.max(np.abs(sparse.dq)) < a["max_joint_speed"] - 1e-6
    # The saved result gives the same metrics.
    sparse.save(tmp_path)
    assert pb.Result.load(tmp_path).metrics() == b


def test_joint_limit_violations_between_samples_are_seen(panda):
    """A joint pushed through its limit and back between two samples is a violation."""
    upper = panda.model.upperPositionLimit[3]
    q0 = np.array(PANDA_Q0)
    q0[3] = upper - 0.01

    def push(t):
        tau = np.zeros(7)
        tau[3] = 200.0 if t < 0.01 else -400.0
        return tau

    def build(every):
        sim = build_run(panda, q0, duration=0.06, record_every=every, disturbance=push)
        sim.compiled_loop = False
        return _run(sim)

    dense, sparse = build(1), build(30)
    closest = np.min(dense["joint_limit_distance"])
    assert closest < 0.0 and np.min(sparse["joint_limit_distance"]) > closest
    for result in (dense, sparse):
        assert result.metrics()["min_joint_limit_distance"] == pytest.approx(closest, rel=1e-12)


def test_the_compiled_loop_tracks_the_extrema_the_python_loop_does(planar):
    def build():
        return build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.6, estimator="image", duration=0.2,
                         motion=pb.LineMotion([0.0, -0.2, 0.0], [0.0, 0.0, 0.5]), obstacles=[WALL], record_every=7,
                         objective=pb.PostureObjective(planar, np.array([0.6, 0.3, -0.2, 0.1])), secondary_gain=2.0)

    fast, slow = build(), build()
    slow.compiled_loop = False
    slow_result = _run(slow)
    a, b = _run(fast).run_extrema(), slow_result.run_extrema()
    assert a.keys() == b.keys() and a["evaluations"] == b["evaluations"] == 201
    for key in a:
        # The balance residual is a difference of terms ~V(0): compare it on that scale.
        atol = 1e-7 * slow_result.V[0] if key == "energy_balance_residual" else 1e-12
        np.testing.assert_allclose(a[key], b[key], rtol=1e-9, atol=atol, err_msg=key)


# ---------------------------------------------------------------------------- runaway energy
def test_no_false_divergence_when_the_arm_starts_at_the_reference():
    """V(0) ~ 1e-32 J and a plant 1 % heavier than the model: the unmodelled work is ~1e-5 J."""
    start_at_reference = ["simulation.duration=0.15", "target.initial_pose=null", "target.motion=null"]
    result = _experiment(PANDA, [*start_at_reference, "robot.plant_mass_scale=1.01"])
    assert result.status == "complete", result.message
    assert result.V[0] < 1e-20 and 1e-9 < np.max(result.V) < 1e-3


def test_a_real_divergence_is_still_caught_by_the_energy_test():
    """Without the inertia shaping the Panda's fast modes need dt << 1 ms (NOTES.md)."""
    result = _experiment(PANDA, ["simulation.duration=0.1", "controller.inertia_shaped_damping=false"])
    assert result.status == "diverged" and "ran away from V(0)" in result.message
    assert result.t[-1] < 0.08


def test_the_energy_floor_follows_the_arm_and_the_velocity_limit(planar):
    sim = build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.6, duration=0.01)
    slow = build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.6, duration=0.01, velocity_limit=10.0)
    M = planar.update(np.array(PLANAR_Q0), np.zeros(4)).M
    expected = 0.5 * np.linalg.eigvalsh(M)[-1] * 1e3**2 / 1e4
    assert sim.energy_floor() == pytest.approx(expected, rel=1e-12)
    assert slow.energy_floor() == pytest.approx(expected * 1e-4, rel=1e-12)


def test_a_start_above_the_speed_limit_says_so_not_reduce_dt(planar):
    """A stop at t = 0, before any step was integrated, blames the start, not dt or the gains."""
    for compiled in (True, False):
        sim = build_run(planar, PLANAR_Q0, optical_axis="-z", depth=0.6, duration=0.05, dq0=[2e3, 0, 0, 0])
        sim.compiled_loop = compiled
        with pytest.raises(pb.DivergenceError) as err:
            sim.run()
        message = str(err.value)
        assert "initial joint speed dq0 = 2e+03" in message and "robot.dq0" in message
        assert "dt" not in message.replace("dq0", "")
