"""Output folders as a user meets them: empty folders taken, results never replaced by surprise."""

from __future__ import annotations

import glob
import json
import math
import os
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml

from pbvs_redundant import Result
from pbvs_redundant.experiments.folders import (
    SETTLING_TIME,
    OutputError,
    OutputExistsError,
    atomic_directory,
    check_output,
    tracking_metrics,
    write_run,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM1 = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")
NAME = "paper_sim1_obstacle"


def cli(*argv, cwd=None, timeout=300):
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "MPLBACKEND": "Agg"}
    return subprocess.run(
        [sys.executable, "-m", "pbvs_redundant", *argv],
        capture_output=True,
        text=True,
        env=env,
        cwd=cwd or ROOT,
        timeout=timeout,
    )


def test_no_arguments_lists_the_commands():
    proc = cli()
    assert proc.returncode == 0, proc.stderr
    assert "the following arguments are required" not in proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    listed = [line.split()[0] for line in lines if line.startswith("  ")]
    assert listed == ["run", "validate", "reproduce", "batch", "view", "schema"]
    for line in lines:
        if line.startswith("  "):
            assert len(line.split()) > 2, line  # each command says what it does


def test_run_takes_an_existing_empty_result_folder(tmp_path):
    (tmp_path / NAME).mkdir()
    proc = cli("run", SIM1, "--out", str(tmp_path), "--set", "simulation.duration=0.05", "--quiet", "--no-figures")
    assert proc.returncode == 0, proc.stderr
    assert Result.load(tmp_path / NAME).t[-1] == pytest.approx(0.05)
    assert sorted(os.listdir(tmp_path)) == [NAME]


def test_a_folder_with_anything_in_it_is_refused_and_kept(tmp_path):
    (tmp_path / NAME).mkdir()
    (tmp_path / NAME / ".hidden").write_text("mine")
    proc = cli("run", SIM1, "--out", str(tmp_path), "--set", "simulation.duration=0.05", "--quiet")
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "not empty" in proc.stderr and "--force" in proc.stderr
    assert os.listdir(tmp_path / NAME) == [".hidden"]


def test_a_folder_that_appears_during_the_run_is_not_replaced(tmp_path):
    """The check before the run and the rename after it: the rename itself refuses."""
    env = {**os.environ, "PYTHONWARNINGS": "ignore", "MPLBACKEND": "Agg"}
    args = [sys.executable, "-m", "pbvs_redundant", "run", SIM1, "--out", str(tmp_path)]
    args += ["--set", "simulation.duration=10", "--quiet", "--no-figures"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=ROOT)
    deadline = time.monotonic() + 120
    while not glob.glob(str(tmp_path / f".{NAME}.partial-*")):
        assert proc.poll() is None and time.monotonic() < deadline, "the run never started"
        time.sleep(0.01)
    (tmp_path / NAME).mkdir()  # another run, or the user, got there first
    (tmp_path / NAME / "theirs.txt").write_text("not yours")
    _, err = proc.communicate(timeout=300)
    assert proc.returncode == 1
    assert err.count("\n") == 1 and "appeared while the run went on" in err
    assert os.listdir(tmp_path / NAME) == ["theirs.txt"]
    kept = tmp_path / f"{NAME}-2"
    assert str(kept) in err
    assert Result.load(kept).t[-1] == pytest.approx(10.0)  # nothing computed is lost


def test_the_race_with_force_replaces(tmp_path):
    final = tmp_path / "out"
    with atomic_directory(final, force=True) as staging:
        final.mkdir()
        (final / "old.txt").write_text("old")
        with open(os.path.join(staging, "new.txt"), "w") as fh:
            fh.write("new")
    assert os.listdir(final) == ["new.txt"]


def test_the_race_without_force_keeps_both(tmp_path):
    final = tmp_path / "out"
    (tmp_path / "out-2").mkdir()  # the first free number is taken
    with pytest.raises(OutputExistsError, match="out-3"):
        with atomic_directory(final) as staging:
            final.mkdir()
            (final / "old.txt").write_text("old")
            with open(os.path.join(staging, "new.txt"), "w") as fh:
                fh.write("new")
    assert os.listdir(final) == ["old.txt"]
    assert os.listdir(tmp_path / "out-3") == ["new.txt"]


def test_parent_folders_are_not_left_behind_when_the_work_fails(tmp_path):
    final = tmp_path / "a" / "b" / "run"
    with pytest.raises(RuntimeError):
        with atomic_directory(final):
            assert (tmp_path / "a" / "b").is_dir()
            raise RuntimeError("the run failed")
    assert os.listdir(tmp_path) == []


def test_an_over_long_folder_name_is_an_input_error(tmp_path):
    long_out = tmp_path / ("x" * 300)
    proc = cli("run", SIM1, "--out", str(long_out), "--set", "simulation.duration=0.05", "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "at most 255" in proc.stderr
    assert os.listdir(tmp_path) == []
    with pytest.raises(OutputError, match="300 bytes"):
        check_output(tmp_path / "ok" / ("y" * 300))


def test_help_says_which_out_is_a_parent_and_which_the_folder_itself():
    run, reproduce, batch = (cli(command, "--help").stdout for command in ("run", "reproduce", "batch"))
    assert "PARENT folder" in run and "DIR/<name>" in run
    assert "ITSELF" in " ".join(reproduce.split()) and "ITSELF" in " ".join(batch.split())


# ------------------------------------------------------------------ tracking_metrics, write_run
def _tracking_result(motion, joint_limit_distance=(0.3, 0.2, 0.1, 0.2, 0.3), **metadata):
    """Samples at t = 0, 0.5, ..., 2.0 s with |e_c| = 5, 4, 3, 2, 1 and known torques."""
    t = np.linspace(0.0, 2.0, 5)
    e_c = np.zeros((5, 6))
    e_c[:, 0], e_c[:, 1] = 0.6 * np.arange(5.0, 0.0, -1.0), 0.8 * np.arange(5.0, 0.0, -1.0)
    arrays = {
        "t": t,
        "e_c": e_c,
        "tau": np.array([[1.0, -2.0], [0.5, 4.0], [-3.0, 0.0], [0.0, 1.0], [0.0, 0.0]]),
        "joint_limit_distance": np.array(joint_limit_distance),
        "dq": np.zeros((5, 2)),
        "xi_e": np.zeros((5, 2)),
        "xnd_dot": np.zeros((5, 0)),
        "xi_n": np.zeros((5, 0)),
        "e_e": np.zeros((5, 6)),
        "e_e_true": np.zeros((5, 6)),
        **{key: np.ones(5) for key in ("V", "dissipated", "supplied", "manipulability", "condition_number")},
    }
    return Result(arrays, {"config": {"target": {"motion": motion}}, **metadata})


def test_tracking_metrics_window_ends_when_a_time_scaled_target_stops():
    """A line of duration 3 s played twice as fast stops at 1.5 s: the window is [1, 1.5],
    samples t = 1.0 and 1.5 with |e_c| = 3 and 2."""
    out = tracking_metrics(_tracking_result({"type": "line", "duration": 3.0, "time_scale": 2.0}))
    assert out["tracking_window"] == [SETTLING_TIME, 1.5] and out["max_control_error_while_moving"] == 3.0
    assert out["joint_limits_violated"] is False and out["max_joint_torques"] == [3.0, 4.0]


def test_tracking_metrics_of_a_target_that_never_stops_and_of_a_static_one():
    moving = tracking_metrics(_tracking_result({"type": "circle", "duration": None}), settling_time=1.5)
    assert moving == tracking_metrics(_tracking_result({"type": "circle"}), settling_time=1.5)
    assert moving["tracking_window"] == [1.5, 2.0] and moving["max_control_error_while_moving"] == 2.0
    static = tracking_metrics(_tracking_result({"type": "static"}))
    assert "tracking_window" not in static and "max_control_error_while_moving" not in static
    violated = tracking_metrics(_tracking_result({"type": "static"}, joint_limit_distance=[0.1, -1e-4, 0.1, 0.1, 0.1]))
    assert violated["joint_limits_violated"] is True


def test_write_run_writes_json_safe_metrics_and_the_result(tmp_path):
    result = _tracking_result(
        {"type": "line", "duration": 1.0},
        name="hand",
        extrema={
            "evaluations": 5,
            "time": 2.0,
            "max_control_error": 5.0,
            "max_condition_number": "inf",
            "min_manipulability": None,
            "max_joint_torques": [3.0, 4.0],
        },
    )
    folder = tmp_path / "run"
    written = write_run(result, str(folder), figures=False)
    on_disk = json.loads((folder / "metrics.json").read_text())
    assert on_disk == written and on_disk["name"] == "hand"
    assert on_disk["max_condition_number"] == "inf" and on_disk["min_manipulability"] is None  # no NaN in JSON
    assert on_disk["max_control_error_after_1s"] == 3.0  # the samples after the target stopped: t = 1.0 s on
    assert on_disk["tracking_window"] == [1.0, 1.0] and on_disk["max_joint_torques"] == [3.0, 4.0]
    resolved = yaml.safe_load((folder / "config.resolved.yaml").read_text())
    assert resolved == {"target": {"motion": {"type": "line", "duration": 1.0}}}
    assert sorted(os.listdir(folder)) == ["config.resolved.yaml", "metrics.json", "result.json", "result.npz"]
    assert math.isclose(Result.load(folder)["e_c"][0, 1], 4.0)
