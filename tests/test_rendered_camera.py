"""The rendered camera end to end: MuJoCo renders, OpenCV detects, the loop closes on the corners.

Short runs at 320x240 (the pixel size doubled, so the field of view is the 640x480 one):
a run that completes with every marker found and sub-pixel corners, the per-image record
saved and loaded, an occluder that hides the marker and a loop that recovers, and every bad
input of the rendered camera refused before anything is written.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from helpers import ROOT

from pbvs_redundant.cli import main
from pbvs_redundant.exceptions import ConfigError
from pbvs_redundant.experiments.build import build_experiment
from pbvs_redundant.simulation.result import Result
from pbvs_redundant.vision.gl import RenderingError, check_gl

CAMERA = os.path.join(ROOT, "configs", "panda_mujoco_camera.yaml")
OCCLUSION = os.path.join(ROOT, "configs", "panda_mujoco_occlusion.yaml")
SMALL = ["camera.resolution=[320,240]", "camera.pixel_size=2.75e-5"]


@pytest.fixture(scope="module", autouse=True)
def _needs_gl():
    try:
        check_gl()
    except RenderingError as exc:
        pytest.skip(f"no offscreen OpenGL here: {exc}")


def _run(config, *overrides):
    experiment = build_experiment(config, [*SMALL, *overrides])
    return experiment, experiment.run()


def test_a_rendered_run_closes_the_loop_on_detected_corners(tmp_path):
    _, result = _run(CAMERA, "simulation.duration=0.5")
    metrics = result.metrics()
    assert result.status == "complete"
    assert metrics["detection_rate"] == 1.0
    assert metrics["median_feature_error_px"] < 0.3 and metrics["max_feature_error_px"] < 1.0
    images = len(result["frame_time"])
    assert images == 16  # 30 Hz over 0.5 s, the first at t = 0
    assert result["frame_features"].shape == result["frame_ideal_features"].shape == (images, 4, 2)
    assert result.metadata["camera_model"] == "rendered" and result.metadata["plant_engine"] == "mujoco"
    result.save(tmp_path)
    loaded = Result.load(tmp_path)
    assert np.array_equal(loaded["frame_detected"], result["frame_detected"])
    assert loaded.metrics()["detection_rate"] == 1.0


def test_the_rendered_camera_works_on_the_pinocchio_plant_too():
    _, result = _run(CAMERA, "simulation.duration=0.2", "plant.engine=pinocchio")
    assert result.status == "complete" and result.metadata["plant_engine"] == "pinocchio"
    assert result.metrics()["detection_rate"] == 1.0


def test_an_occluder_hides_the_marker_and_the_loop_recovers():
    """The board crosses the line of sight at rest: images are lost, the estimate is carried by
    the encoders (no jump), and the marker is found again after it."""
    experiment, result = _run(
        OCCLUSION,
        "simulation.duration=1.5",
        "target.motion={type: static}",
        "occluders=[{size: [0.12, 0.12, 0.01], depth: 0.25, start: 0.3, end: 0.9}]",
        "camera.lighting=[]",
    )
    assert result.status == "complete"
    found, times = result["frame_detected"], result["frame_time"]
    lost = times[~found]
    assert lost.size >= 3 and 0.3 <= lost.min() and lost.max() <= 0.9
    assert found[times > 0.9].all() and found[times < 0.3].all()
    events = [e["event"] for e in result.metadata["events"]]
    assert "lost" in events and "regained" in events
    assert result.metrics()["longest_image_gap"] >= 0.1
    # No jump: once the start transient is over (t >= 0.3 s), through the loss and the first
    # image after it, the estimate moves by less than 0.5 mm per control period (measured:
    # 2e-5 to 1.3e-4 m, against 1.4e-3 m in the first 0.1 s), and the true tracking error
    # stays below 2 mm while the marker is hidden.
    t = result["t"]
    step = np.linalg.norm(np.diff(result["g_co_est"][:, :3, 3], axis=0), axis=1)
    assert step[t[1:] >= 0.3].max() < 5e-4
    position, _ = result.tracking_errors()
    assert position[(t >= lost.min()) & (t <= lost.max() + 0.1)].max() < 2e-3
    assert result.metrics()["final_tracking_error"] < 2e-3


def test_a_loss_longer_than_the_timeout_stops_with_the_prefix():
    experiment = build_experiment(
        OCCLUSION,
        [
            *SMALL,
            "simulation.duration=1.5",
            "target.motion={type: static}",
            "camera.lighting=[]",
            "occluders=[{size: [0.4, 0.4, 0.01], depth: 0.2, start: 0.3, end: 1.5,"
            " start_offset: [0, 0], end_offset: [0, 0]}]",
        ],
    )
    with pytest.raises(Exception) as info:
        experiment.run()
    assert info.value.result.status == "target_lost"
    assert "marker" in str(info.value)


def test_bad_marker_inputs_name_their_keys():
    with pytest.raises(ConfigError, match=r"target\.marker\.family.*tag99h1.*tag36h11"):
        build_experiment(CAMERA, [*SMALL, "target.marker.family=tag99h1"])
    with pytest.raises(ConfigError, match=r"target\.marker\.id"):
        build_experiment(CAMERA, [*SMALL, "target.marker.id=100000"])
    with pytest.raises(ConfigError, match=r"target\.marker: the rendered camera finds a fiducial"):
        build_experiment(
            CAMERA,
            [
                *SMALL,
                "target.marker=null",
                "target.points=[[0.05,0.05,0],[-0.05,0.05,0],[-0.05,-0.05,0],[0.05,-0.05,0]]",
            ],
        )
    with pytest.raises(ConfigError, match=r"target\.points: the marker's four corners are the feature points"):
        build_experiment(
            CAMERA, [*SMALL, "target.points=[[0.05,0.05,0],[-0.05,0.05,0],[-0.05,-0.05,0],[0.05,-0.05,0]]"]
        )
    with pytest.raises(ConfigError, match=r"camera\.exposure_noise: acts only with camera\.model: rendered"):
        build_experiment(CAMERA, ["camera.model=ideal", "camera.exposure_noise=1"])


def test_a_marker_not_seen_from_q0_is_exit_2_and_nothing_is_written(tmp_path, capsys):
    # 4 m away the 0.1 m tag is 18 px across at 320x240: too small for the detector.
    code = main(
        [
            "run",
            CAMERA,
            "--out",
            str(tmp_path / "out"),
            "--quiet",
            *[f"--set={o}" for o in SMALL],
            "--set=target.initial_pose={position: [0, 0, 4.0]}",
            "--set=estimator.initial_pose={position: [0, 0, 4.0]}",
        ]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert "target.marker: the marker is not detected in the image rendered at q0" in err
    assert not (tmp_path / "out").exists()


def test_no_usable_gl_is_exit_2_naming_mujoco_gl(tmp_path):
    env = dict(os.environ, MUJOCO_GL="no-such-backend")
    run = subprocess.run(
        [sys.executable, "-m", "pbvs_redundant", "run", CAMERA, "--out", str(tmp_path / "out"), "--quiet"],
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert run.returncode == 2, run.stderr
    lines = run.stderr.strip().splitlines()
    assert len(lines) == 1 and "MUJOCO_GL" in lines[0] and "libegl1" in lines[0] and "libosmesa6" in lines[0]
    assert not (tmp_path / "out").exists()


def test_run_video_writes_what_the_camera_saw(tmp_path):
    code = main(
        [
            "run",
            CAMERA,
            "--out",
            str(tmp_path),
            "--quiet",
            "--no-figures",
            "--video",
            *[f"--set={o}" for o in SMALL],
            "--set=simulation.duration=0.3",
        ]
    )
    assert code == 0
    video = tmp_path / "panda_mujoco_camera" / "camera.mp4"
    import cv2

    capture = cv2.VideoCapture(str(video))
    assert capture.get(cv2.CAP_PROP_FRAME_COUNT) == 10
    assert (capture.get(cv2.CAP_PROP_FRAME_WIDTH), capture.get(cv2.CAP_PROP_FRAME_HEIGHT)) == (320, 240)
    metrics = json.loads((tmp_path / "panda_mujoco_camera" / "metrics.json").read_text())
    assert metrics["detection_rate"] == 1.0


def test_video_needs_the_rendered_camera(tmp_path, capsys):
    code = main(
        ["run", os.path.join(ROOT, "configs", "panda_mujoco.yaml"), "--out", str(tmp_path), "--video", "--quiet"]
    )
    assert code == 2 and "--video" in capsys.readouterr().err


def test_each_run_frees_its_gl_context_and_a_second_run_is_the_same():
    experiment = build_experiment(CAMERA, [*SMALL, "simulation.duration=0.2"])
    first = experiment.run()
    assert experiment.simulation.view.renderer is None  # closed after the run
    second = experiment.run()
    assert np.array_equal(first["q"], second["q"])
    assert np.array_equal(first["frame_features"], second["frame_features"])
