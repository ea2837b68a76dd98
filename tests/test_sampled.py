"""The sampled-data mode: the camera's schedule, latency, noise and lost features, the loop."""

from __future__ import annotations

import json
import os

import numpy as np
import pinocchio as pin
import pytest

import pbvs_redundant as pb
from pbvs_redundant.cli import main
from pbvs_redundant.exceptions import ConfigError, FeatureLossError
from pbvs_redundant.experiments.build import build_experiment, build_motion, build_plant
from pbvs_redundant.experiments.config import load_config
from pbvs_redundant.simulation.sampled import SampledCamera

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM1 = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")
SQUARE = np.array([[0.05, 0.05, 0.0], [-0.05, 0.05, 0.0], [-0.05, -0.05, 0.0], [0.05, -0.05, 0.0]])
SAMPLED = ["simulation.mode=sampled"]


def run(overrides, duration=0.3):
    experiment = build_experiment(
        load_config(SIM1, [f"simulation.duration={duration}", *overrides])
    )
    try:
        return experiment.run()
    except pb.SimulationError as exc:
        return exc.result


def test_sampled_mode_at_the_step_rate_follows_the_continuous_run():
    """Zero-order hold at 1 kHz with a 1 kHz camera stays within ~1 % of the continuous law."""
    a = run([])
    b = run(SAMPLED)
    assert b.complete and b.metadata["mode"] == "sampled" and len(a) == len(b)
    scale = np.max(np.abs(a.e_c))
    assert np.max(np.abs(a.e_c - b.e_c)) < 0.02 * scale
    assert np.max(np.abs(a.q - b.q)) < 5e-3
    assert b.metadata["images"] == len(b) and b.metadata["unusable_images"] == 0
    assert np.all(b.image_age == 0.0) and np.all(b.visible_features == 4)
    np.testing.assert_allclose(b.features_measured[-1], b.features[-1], atol=1e-12)


def test_pixel_noise_is_seeded():
    noisy = [*SAMPLED, "camera.pixel_noise=2e-6"]
    a, b = run([*noisy, "simulation.seed=3"], 0.05), run([*noisy, "simulation.seed=3"], 0.05)
    c = run([*noisy, "simulation.seed=4"], 0.05)
    np.testing.assert_array_equal(a.q, b.q)
    assert not np.array_equal(a.features_measured, c.features_measured)
    assert 0 < np.std(a.features_measured[1:] - a.features[1:]) < 4e-6


def test_sampled_keys_are_refused_in_the_continuous_mode():
    with pytest.raises(ConfigError, match=r"^camera.rate: acts only with simulation.mode: sampled"):
        load_config(SIM1, ["camera.rate=30"])
    with pytest.raises(ConfigError, match=r"^simulation.control_period: expected a whole multiple"):
        load_config(SIM1, [*SAMPLED, "simulation.control_period=0.0015"])
    with pytest.raises(ConfigError, match=r"^camera.pixel_noise: needs estimator.type: image"):
        load_config(SIM1, [*SAMPLED, "camera.pixel_noise=1e-6", "estimator.type=exact"])
    cfg = load_config(SIM1, [*SAMPLED, "simulation.dt=0.0005"])
    assert cfg["simulation"]["control_period"] == 0.0005  # defaults to dt


def _camera(**kwargs):
    cam = pb.PinholeCamera(0.01, "+z", kwargs.pop("image_size", None))
    return SampledCamera(cam, SQUARE, **kwargs)


def test_images_arrive_after_their_latency_at_their_rate():
    cam = _camera(rate=100.0, latency=0.025)
    g_co, g_wc = pb.make_pose([0, 0, 0.5]), pin.SE3.Identity()
    cam.reset(g_wc * g_co)
    taken = []
    for i in range(60):  # a 1 ms grid
        t = i * 1e-3
        if cam.due(t, 1e-3):
            cam.capture(t, g_co, g_wc)
            taken.append(round(t, 6))
        if cam.update(t, g_wc, g_co):
            assert cam.current.capture_time == pytest.approx(t - 0.025, abs=1e-9)
    assert taken == [0.0, 0.01, 0.02, 0.03, 0.04, 0.05]
    assert cam.images == 4 and cam.image_age(0.059) == pytest.approx(0.029)
    # Before the first image the prediction is the initial estimate.
    fresh = _camera(rate=100.0, latency=0.025)
    estimate = pb.make_pose([0.01, 0, 0.5])
    fresh.reset(g_wc * estimate)
    assert fresh.predicted_pose(g_wc, estimate).isApprox(estimate)


def test_lost_features_are_dropped_and_recorded():
    cam = _camera(rate=1000.0, image_size=[0.004, 0.004])
    g_wc = pin.SE3.Identity()
    cam.reset(g_wc * pb.make_pose([0, 0, 0.5]))
    cam.capture(0.0, pb.make_pose([0.15, 0.0, 0.5]), g_wc)  # points 0, 3 leave at x > 0.2 m
    lost = [(e["point"], e["reason"]) for e in cam.events if e["event"] == "lost"]
    assert lost == [(0, "outside the image"), (3, "outside the image")]
    # Turned by 100 degrees about y: the side x = +0.05 m goes behind the camera.
    other = _camera(rate=1000.0)
    other.reset(g_wc * pb.make_pose([0, 0, 0.5]))
    tilted = pin.SE3(pin.rpy.rpyToMatrix(0, np.deg2rad(100), 0), np.array([0, 0, 0.03]))
    other.capture(0.0, tilted, g_wc)
    lost = [(e["point"], e["reason"]) for e in other.events if e["event"] == "lost"]
    assert lost == [(0, "behind the camera"), (3, "behind the camera")]
    first = cam.queue[0]
    assert not first.usable and np.isnan(first.features[0]).all()
    assert not np.isnan(first.features[1]).any()
    assert not cam.update(0.0, g_wc, pb.make_pose([0, 0, 0.5]))
    assert cam.lost_for(0.05) == pytest.approx(0.05)


def test_a_target_leaving_the_image_stops_cleanly_with_the_prefix(tmp_path, capsys):
    overrides = [
        *SAMPLED,
        "camera.image_size=[0.0018,0.0018]",  # the square fills most of it at g_d
        "controller.K_c=5",  # slow tracking: the moving target runs out of the image
        "simulation.feature_loss_timeout=0.05",
    ]
    experiment = build_experiment(load_config(SIM1, ["simulation.duration=1", *overrides]))
    with pytest.raises(FeatureLossError, match="fewer than 4 of the 4 feature points") as info:
        experiment.run()
    result = info.value.result
    assert result.status == "target_lost" and 100 < len(result) < 1000
    events = result.metadata["events"]
    assert events[0]["event"] == "lost" and events[0]["reason"] == "outside the image"
    assert result.t[-1] - events[0]["t"] == pytest.approx(0.051, abs=2e-3)
    assert result.visible_features[-1] < 4

    args = ["run", SIM1, "--out", str(tmp_path), "--quiet", "--no-figures"]
    sets = [arg for o in ["simulation.duration=1", *overrides] for arg in ("--set", o)]
    code = main([*args, *sets])
    assert code == 1 and "target_lost" in capsys.readouterr().err
    metrics = json.loads((tmp_path / "paper_sim1_obstacle" / "metrics.json").read_text())
    assert metrics["status"] == "target_lost"


def test_time_scale_plays_the_path_faster():
    spec = {
        "type": "line",
        "velocity": [0, 0.04, 0.02],
        "angular_velocity": [0.06, 0, 0.06],
        "duration": 5.0,
    }
    base, fast = build_motion(spec), build_motion({**spec, "time_scale": 4.0})
    start = pb.make_pose([0.4, 0, 0.6], [0.1, 0.2, 0.3])
    for t in (0.0, 0.3, 1.0, 1.25, 2.0):
        assert fast.pose(t, start).isApprox(base.pose(4.0 * t, start), 1e-12)
    np.testing.assert_allclose(fast.body_velocity(0.3, start), 4.0 * base.body_velocity(1.2, start))
    assert fast.duration == 1.25


def test_plant_mass_scale_scales_the_dynamics(panda):
    plant = build_plant(panda, 1.2)
    q, dq = pin.neutral(panda.model), np.linspace(-0.5, 0.5, panda.nv)
    a, b = panda.update(q, dq), plant.update(q, dq)
    np.testing.assert_allclose(b.M, 1.2 * a.M, rtol=1e-12)
    np.testing.assert_allclose(b.g, 1.2 * a.g, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b.C, 1.2 * a.C, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b.body_jacobian_6d, a.body_jacobian_6d)
    assert build_plant(panda, 1.0) is None
    cfg = load_config(SIM1, ["simulation.duration=0.01", "robot.plant_mass_scale=1.2"])
    assert build_experiment(cfg).simulation.plant.total_mass() == pytest.approx(
        1.2 * build_experiment(cfg).robot.total_mass()
    )


@pytest.mark.parametrize(
    "extra, reason",
    [
        (["camera.latency=1"], "no image has arrived (camera.latency = 1 s"),  # longer than the run
        (["camera.pixel_noise=1"], "every pose fit failed (camera.pixel_noise = 1 m"),
    ],
    ids=["never-arrives", "fits-fail"],
)
def test_no_usable_image_counts_toward_the_feature_loss_timeout(extra, reason):
    result = run([*SAMPLED, *extra])
    assert result.status == "target_lost" and reason in result.message
    assert "no usable image for 0.101 s, longer than simulation.feature_loss_timeout = 0.1 s" in result.message
    metrics = result.metrics()
    assert metrics["usable_images"] == 0 and metrics["longest_image_gap"] == pytest.approx(0.101)
    # One image a control period; the last arrived at the instant the run stopped, unsampled.
    assert metrics["images"] == (0 if "latency" in extra[0] else len(result) + 1)


@pytest.mark.parametrize("extra, gap", [(["camera.latency=0.05"], 0.05), (["camera.rate=5"], 0.0)])
def test_a_late_or_slow_camera_within_the_timeout_completes(extra, gap):
    result = run([*SAMPLED, *extra])
    metrics = result.metrics()
    assert result.complete and metrics["usable_images"] == metrics["images"] > 0
    assert metrics["longest_image_gap"] == pytest.approx(gap, abs=1.5e-3)


def test_the_run_summary_reports_the_usable_images(tmp_path):
    import subprocess
    import sys

    sets = ["simulation.duration=0.1", *SAMPLED, "camera.latency=0.02"]
    proc = subprocess.run(
        [sys.executable, "-m", "pbvs_redundant", "run", SIM1, "--out", str(tmp_path), "--no-figures",
         *(a for s in sets for a in ("--set", s))],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    assert "complete, 0.1 s simulated" in proc.stdout
    # The gap runs from the capture of the image after the newest usable one: latency - 1 ms.
    assert "81 of 81 images usable, longest gap 0.019 s" in proc.stdout
    metrics = json.loads((tmp_path / "paper_sim1_obstacle" / "metrics.json").read_text())
    assert metrics["usable_images"] == 81 and metrics["longest_image_gap"] == pytest.approx(0.019)


@pytest.mark.parametrize("rate", [0.0, -30.0, float("inf"), "fast"])
def test_a_bad_camera_rate_is_a_state_error_naming_it(rate):
    # The package's error (as for camera_latency and pixel_noise), not a bare ValueError.
    with pytest.raises(pb.StateError, match=r"^camera_rate must be a positive number \[Hz\], got"):
        SampledCamera(pb.PinholeCamera(0.01), SQUARE, rate)


def test_the_compiled_pose_fit_gives_the_numpy_run():
    """The sampled camera fits poses with the compiled twin when the controller's step is
    compiled: the run is the numpy run to rounding (noise and a camera slower than the law)."""
    overrides = ["simulation.mode=sampled", "simulation.duration=0.3", "camera.rate=200", "camera.pixel_noise=7e-6"]
    runs = []
    for kernel in (True, False):
        experiment = build_experiment(SIM1, overrides)
        experiment.controller.use_kernel = kernel
        runs.append(experiment.run())
    assert np.max(np.abs(runs[0]["q"] - runs[1]["q"])) < 1e-9
    assert np.max(np.abs(runs[0]["g_co_est"] - runs[1]["g_co_est"])) < 1e-9
