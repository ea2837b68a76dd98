"""The command line: a short run end to end, validate, input errors, existing folders."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys

import pytest
import yaml

from pbvs_redundant import Result
from pbvs_redundant.cli import main
from pbvs_redundant.exceptions import DivergenceError
from pbvs_redundant.experiments.build import Experiment
from pbvs_redundant.experiments.config import validate_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM1 = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")
SHORT = ["--set", "simulation.duration=0.2"]
#: Arrays the issue requires in result.npz (min_obstacle_distance: with obstacles).
REQUIRED_ARRAYS = (
    "t q dq tau e_c e_e xi_e xnd_dot xi_n V dissipation dissipated supply manipulability "
    "g_co g_co_est features features_est min_obstacle_distance"
).split()


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def entries(path):
    return sorted(os.listdir(path)) if os.path.isdir(path) else []


@pytest.fixture(scope="module")
def short_run(tmp_path_factory):
    """One 0.2 s run of Sim. I through ``main``, shared by the checks on its folder."""
    out = tmp_path_factory.mktemp("runs")
    code = main(["run", SIM1, "--out", str(out), *SHORT, "--quiet"])
    return code, out, out / "paper_sim1_obstacle"


def test_run_writes_a_complete_folder(short_run):
    code, out, folder = short_run
    assert code == 0
    assert entries(out) == ["paper_sim1_obstacle"]  # no staging folder left behind
    names = set(entries(folder))
    assert {"result.npz", "result.json", "metrics.json", "config.resolved.yaml", "figures"} <= names
    figures = entries(folder / "figures")
    for name in (
        "joint_positions",
        "joint_torques",
        "control_error",
        "estimation_error",
        "null_space_velocity",
        "null_space_error",
        "energy",
        "manipulability",
        "obstacle_distance",
        "arm",
    ):
        assert f"{name}.png" in figures
    result = Result.load(folder)
    for key in REQUIRED_ARRAYS:
        assert key in result, key
    assert result.g_co.shape[1:] == (4, 4) and result.features.shape[1:] == (4, 2)
    assert abs(result.t[-1] - 0.2) < 1e-12 and len(result) == 201  # every step recorded
    assert result.metadata["config"]["simulation"]["duration"] == 0.2
    metrics = json.loads((folder / "metrics.json").read_text())
    for key in (
        "final_control_error",
        "final_estimation_error",
        "max_V_increase",
        "energy_balance_residual",
        "min_obstacle_distance",
        "wall_time",
    ):
        assert isinstance(metrics[key], float), key
    assert metrics["status"] == "complete" and metrics["max_V_increase"] <= 1e-9


def test_resolved_config_reproduces_the_run(short_run, capsys):
    _, _, folder = short_run
    resolved = yaml.safe_load((folder / "config.resolved.yaml").read_text())
    assert validate_config(resolved) == resolved
    code, out, err = run_cli(capsys, "validate", str(folder / "config.resolved.yaml"))
    assert code == 0 and "valid" in out and err == ""


def test_existing_folder_is_kept_without_force(short_run, capsys):
    _, out, folder = short_run
    before = (folder / "result.npz").stat().st_mtime_ns
    code, stdout, err = run_cli(capsys, "run", SIM1, "--out", str(out), *SHORT, "--quiet")
    assert code == 2
    assert err.count("\n") == 1 and "exists" in err and "--force" in err
    assert (folder / "result.npz").stat().st_mtime_ns == before
    assert entries(out) == ["paper_sim1_obstacle"]


def test_force_replaces_the_folder(tmp_path, capsys):
    args = [
        "run",
        SIM1,
        "--out",
        str(tmp_path),
        "--set",
        "simulation.duration=0.05",
        "--quiet",
        "--no-figures",
    ]
    assert run_cli(capsys, *args)[0] == 0
    marker = tmp_path / "paper_sim1_obstacle" / "stale.txt"
    marker.write_text("old")
    code, _, err = run_cli(
        capsys, *args[:5], "simulation.duration=0.1", "--quiet", "--no-figures", "--force"
    )
    assert code == 0 and err == ""
    assert not marker.exists()
    assert Result.load(tmp_path / "paper_sim1_obstacle").t[-1] == pytest.approx(0.1)
    assert entries(tmp_path) == ["paper_sim1_obstacle"]


def test_summary_line_without_quiet(tmp_path, capsys):
    code, out, err = run_cli(
        capsys,
        "run",
        SIM1,
        "--out",
        str(tmp_path),
        "--set",
        "simulation.duration=0.02",
        "--no-figures",
    )
    assert code == 0
    assert "complete" in out and "min obstacle distance" in out


BAD_RUNS = [
    (["--set", "controller.K_c=[1, 2, 3, 4, 5]"], "controller.K_c: expected 6 numbers, got 5"),
    (["--set", "controller.bogus=1"], "controller.bogus: unknown key"),
    (["--set", "robot.q0=[0, 0]"], "robot.q0: expected 4 numbers for planar4, got 2"),
    (["--set", "simulation.dt=-1"], "simulation.dt: expected a positive number"),
    (["--set", "estimator.initial_pose.position=[0, 0, -0.7]"], "estimator.initial_pose: "),
    (["--set", "target.motion.type=teleport"], "target.motion.type: 'teleport' is not one of"),
    (["--set", "oops"], "--set oops: expected key.path=value"),
]


@pytest.mark.parametrize("extra, message", BAD_RUNS, ids=[m.split(":")[0] for _, m in BAD_RUNS])
def test_bad_config_exits_2_with_one_line_and_writes_nothing(tmp_path, capsys, extra, message):
    out = tmp_path / "out"
    code, stdout, err = run_cli(capsys, "run", SIM1, "--out", str(out), *extra)
    assert code == 2
    assert err.count("\n") == 1, err
    assert err.startswith(f"pbvs-redundant: error: {message}"), err
    assert "Traceback" not in err and stdout == ""
    assert not out.exists()


def test_bad_files_exit_2(tmp_path, capsys):
    broken = tmp_path / "broken.yaml"
    broken.write_text("robot: {urdf: x.urdf\nname: [\n")
    missing = tmp_path / "none.yaml"
    for path, message in ((broken, "not valid YAML"), (missing, "no such config file")):
        for argv in (["run", str(path), "--out", str(tmp_path / "o")], ["validate", str(path)]):
            code, _, err = run_cli(capsys, *argv)
            assert code == 2 and err.count("\n") == 1 and message in err, err
    assert not (tmp_path / "o").exists()


def test_validate(capsys, tmp_path):
    code, out, err = run_cli(capsys, "validate", SIM1)
    assert code == 0 and "valid" in out and "n = 4, m = 3, r = 1" in out and err == ""
    code, out, err = run_cli(capsys, "validate", SIM1, "--set", "secondary.q_ref=[1, 2]")
    assert code == 2 and err.startswith(
        "pbvs-redundant: error: secondary.q_ref: expected 4 numbers"
    )
    assert entries(tmp_path) == []


def test_validate_a_sweep_file(capsys, tmp_path):
    """The shipped sweep files validate (every run's config), not 'base: unknown key'."""
    sweep = os.path.join(ROOT, "configs", "sweep_target_speed.yaml")
    code, out, err = run_cli(capsys, "validate", sweep)
    assert code == 0 and "valid sweep" in out and "24 runs" in out and err == "", (out, err)
    bad = tmp_path / "bad_sweep.yaml"
    bad.write_text(f"base: {SIM1}\nsweep: {{grid: {{controller.K_xi: [10, 20]}}}}\nsummary: {{metrics: [max_torqe]}}\n")
    code, out, err = run_cli(capsys, "validate", str(bad))
    assert code == 2 and out == "" and err.count("\n") == 1, err
    assert "summary.metrics[0]: 'max_torqe' is not a metric; valid metrics:" in err
    code, _, err = run_cli(capsys, "validate", sweep, "--set", "controller.K_xi=5")
    assert code == 2 and err.startswith("pbvs-redundant: error: --set:") and "set: mapping" in err
    assert sorted(os.listdir(tmp_path)) == ["bad_sweep.yaml"]


def test_debug_shows_the_traceback(capsys):
    code, _, err = run_cli(capsys, "--debug", "validate", SIM1, "--set", "controller.K_e=0")
    assert code == 2 and "Traceback" in err and "controller.K_e" in err
    code, _, err = run_cli(capsys, "validate", SIM1, "--set", "controller.K_e=0", "--debug")
    assert code == 2 and "Traceback" in err


def test_usage_errors_are_one_line(capsys):
    for argv in (["bogus"], ["run"], ["run", SIM1, "--no-such-flag"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1, err


def test_name_cannot_leave_the_output_folder(tmp_path, capsys):
    out = tmp_path / "out"
    code, _, err = run_cli(
        capsys,
        "run",
        SIM1,
        "--out",
        str(out),
        "--set",
        "name=../../escape",
        "--set",
        "simulation.duration=0.01",
        "--quiet",
        "--no-figures",
    )
    assert code == 0, err
    assert entries(out) == ["escape"]
    assert sorted(entries(tmp_path)) == ["out"]


def test_interrupted_run_leaves_nothing(tmp_path, capsys, monkeypatch):
    def interrupted(self, progress=False):
        raise KeyboardInterrupt

    monkeypatch.setattr(Experiment, "run", interrupted)
    code, _, err = run_cli(capsys, "run", SIM1, "--out", str(tmp_path), *SHORT, "--quiet")
    assert code == 130 and "interrupted" in err
    assert entries(tmp_path) == []


def test_diverged_run_keeps_its_prefix_and_exits_1(tmp_path, capsys, monkeypatch):
    original = Experiment.run

    def diverging(self, progress=False):
        result = original(self, progress=False)
        result.status = "diverged"
        raise DivergenceError("simulation diverged at t = 0.05 s: test", result=result)

    monkeypatch.setattr(Experiment, "run", diverging)
    code, _, err = run_cli(
        capsys,
        "run",
        SIM1,
        "--out",
        str(tmp_path),
        "--set",
        "simulation.duration=0.05",
        "--quiet",
        "--no-figures",
    )
    assert code == 1 and err.count("\n") == 1 and "diverged" in err
    metrics = json.loads((tmp_path / "paper_sim1_obstacle" / "metrics.json").read_text())
    assert metrics["status"] == "diverged"


def test_entry_point_in_a_subprocess(tmp_path):
    env = {**os.environ, "PYTHONWARNINGS": "ignore"}
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "pbvs_redundant",
            "validate",
            SIM1,
            "--set",
            "controller.K_c=[1,2,3,4,5]",
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=tmp_path,
        timeout=120,
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "pbvs-redundant: error: controller.K_c: expected 6 numbers, got 5"
    ]
    script = shutil.which("pbvs-redundant")
    if script:
        proc = subprocess.run([script, "--help"], capture_output=True, text=True, timeout=120)
        assert proc.returncode == 0 and "reproduce" in proc.stdout and "validate" in proc.stdout


def test_unwritable_output_is_an_input_error(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    code, _, err = run_cli(capsys, "run", SIM1, "--out", str(blocker / "sub"), *SHORT, "--quiet")
    assert code == 2 and err.count("\n") == 1 and "not a writable folder" in err


@pytest.mark.parametrize("signum", ["SIGTERM", "SIGINT"])
def test_signal_keeps_the_prefix_marked_interrupted(tmp_path, signum):
    """A real signal mid-run: exit 130, and the folder holds the recorded prefix, marked."""
    import signal
    import time

    proc = subprocess.Popen(
        [sys.executable, "-m", "pbvs_redundant", "run", SIM1, "--out", str(tmp_path), "--quiet",
         "--no-figures", "--set", "simulation.duration=60"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    deadline = time.monotonic() + 120.0
    while not os.listdir(tmp_path) and time.monotonic() < deadline:  # the staging folder: running
        time.sleep(0.1)
    time.sleep(2.0)  # some simulated time
    proc.send_signal(getattr(signal, signum))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    folders = entries(tmp_path)
    assert folders == ["paper_sim1_obstacle"], folders  # no staging folder left behind
    run_dir = tmp_path / folders[0]
    result = Result.load(run_dir)
    assert result.status == "interrupted" and 0 < result.t[-1] < 60.0
    metrics = json.loads((run_dir / "metrics.json").read_text())
    assert metrics["status"] == "interrupted"
    assert "interrupted" in err
