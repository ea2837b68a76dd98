"""Sweeps: expansion and validation, a 4-run batch, resume after interruption, Dask."""

from __future__ import annotations

import copy
import csv
import glob
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest
import yaml
from test_config import BASE

from pbvs_redundant import Result
from pbvs_redundant.cli import main
from pbvs_redundant.exceptions import ConfigError
from pbvs_redundant.experiments.batch import (
    FINISHED_MARKERS,
    execute_run,
    expand_sweep,
    load_sweep,
    metric_names,
    run_batch,
)
from pbvs_redundant.experiments.build import simulate
from pbvs_redundant.experiments.config import safe_name

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM1 = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")
URDF = os.path.join(ROOT, "urdf", "planar4.urdf")
#: 4 runs of 0.2 s; K_xi = 3000 diverges at once at dt = 1 ms (a failed run).
SWEEP = {
    "base": SIM1,
    "set": {"simulation.duration": 0.2},
    "sweep": {"grid": {"secondary.gain": [0, 2], "controller.K_xi": [10, 3000]}},
}
#: 4 seeds of one point: each seed shifts the initial estimate in the image plane.
SEEDED = {
    "base": SIM1,
    "set": {"simulation.duration": 0.6},
    "seeds": 4,
    "random": {"estimator.initial_pose.position": {"normal": [0.002, 0.002, 0.0]}},
}
#: Columns that differ between two executions of the same runs.
VOLATILE = ("wall_time",)


def write_sweep(directory, spec, name="sweep.yaml"):
    path = os.path.join(directory, name)
    with open(path, "w") as fh:
        yaml.safe_dump(spec, fh, sort_keys=False)
    return path


def rows(path):
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def run_folders(out):
    names = os.listdir(out)
    return sorted(
        n for n in names if os.path.isdir(os.path.join(out, n)) and n[0] != "." and "-" in n
    )


def stamps(out):
    """(inode, mtime) of each run folder's metrics.json: changes if a run is redone."""
    out_stamps = {}
    for name in run_folders(out):
        path = os.path.join(out, name, "metrics.json")
        if os.path.isfile(path):
            st = os.stat(path)
            out_stamps[name] = (st.st_ino, st.st_mtime_ns)
    return out_stamps


def comparable(summary):
    return [{k: v for k, v in r.items() if k not in VOLATILE} for r in summary]


@pytest.fixture(scope="module")
def local_batch(tmp_path_factory):
    """The 4-run sweep through the CLI with 2 local workers, figures included."""
    tmp = tmp_path_factory.mktemp("batch")
    sweep = write_sweep(str(tmp), SWEEP)
    out = tmp / "out"
    start = time.perf_counter()
    code = main(["batch", sweep, "--out", str(out), "--workers", "2", "--quiet"])
    return code, sweep, out, time.perf_counter() - start


# ---------------------------------------------------------------------------- the sweep
def test_grid_zip_and_seeds_expand_to_validated_runs(tmp_path):
    spec = {
        "base": SIM1,
        "set": {"simulation.duration": 0.1},
        "sweep": {
            "grid": {"secondary.gain": [0, 2], "controller.K_xi": [10, 20, 30]},
            "zip": {
                "target.motion.velocity": [[0, -0.1, 0], [0, -0.2, 0]],
                "target.motion.duration": [5.0, 2.5],
            },
        },
        "seeds": [0, 7],
        "random": {"estimator.initial_pose.rpy": {"uniform": [0, 0, 0.02]}},
    }
    sweep = expand_sweep(spec, tmp_path)
    assert len(sweep.runs) == 2 * 3 * 2 * 2
    assert sweep.keys == (
        "secondary.gain",
        "controller.K_xi",
        "target.motion.velocity",
        "target.motion.duration",
    )
    assert len({r.digest for r in sweep.runs}) == len(sweep.runs)
    first = sweep.runs[0]
    assert first.label == "gain=0_K_xi=10_velocity=0,-0.1,0_duration=5_seed=0"
    assert first.folder == f"{first.label}-{first.digest}" and len(first.digest) == 10
    cfg = first.config
    assert cfg["simulation"]["duration"] == 0.1 and cfg["controller"]["K_xi"] == 10.0
    assert cfg["target"]["motion"]["velocity"] == [0.0, -0.1, 0.0]
    # zip advances together: the second zip row pairs -0.2 with 2.5 s.
    second = sweep.runs[2]
    assert second.values["target.motion.velocity"] == [0, -0.2, 0]
    assert second.values["target.motion.duration"] == 2.5
    # A seed perturbs only the yaw of the resolved estimate, within +-0.02, reproducibly.
    rpy = [r.config["estimator"]["initial_pose"]["rpy"] for r in sweep.runs[:2]]
    assert rpy[0][:2] == [0.0, 0.0] and abs(rpy[0][2] - 0.05) <= 0.02
    assert rpy[0] != rpy[1]
    again = expand_sweep(spec, tmp_path)
    assert [r.digest for r in again.runs] == [r.digest for r in sweep.runs]


@pytest.mark.parametrize(
    "change, expected",
    [
        (
            {"sweep": {"grid": {"controller.K_c": [100, [1, 2]]}}},
            "sweep.grid.controller.K_c[1] = 1,2: controller.K_c: expected 6 numbers, got 2",
        ),
        ({"sweep": {"grid": {"controller.K_xi": 10}}}, "sweep.grid.controller.K_xi: expected a"),
        (
            {"sweep": {"zip": {"secondary.gain": [0, 1], "controller.K_xi": [10]}}},
            "sweep.zip: the lists must have one length",
        ),
        ({"sweep": {"grid": {"controller.K_cc": [1]}}}, "controller.K_cc: unknown key"),
        ({"random": {"robot.q0": {"normal": 0.1}}}, "random: needs seeds"),
        ({"seeds": 2, "random": {"robot.q0": {"gauss": 0.1}}}, "random.robot.q0: expected one"),
        ({"sweeps": {}}, "sweeps: unknown key"),
        (
            {"summary": {"metrics": ["max_control_error", "max_contrl_error"]}},
            "summary.metrics[1]: 'max_contrl_error' is not a metric; valid metrics: V0, ",
        ),
        ({"summary": {"metrics": "max_torque"}}, "summary.metrics: expected a list of metric"),
        (
            {"seeds": 2, "random": {"robot.q0": {"normal": 10**400}}},
            "random.robot.q0.normal: the integer 1000",
        ),
    ],
)
def test_a_bad_sweep_is_one_line_with_the_key_path(tmp_path, capsys, change, expected):
    spec = {**SWEEP, **change}
    path = write_sweep(str(tmp_path), spec)
    out = tmp_path / "out"
    code = main(["batch", path, "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert expected in err, err
    assert err.count("\n") == 1 and err.startswith("pbvs-redundant: error: ")
    assert not out.exists()  # nothing written


# ---------------------------------------------------------------------------- running
def test_batch_writes_each_run_as_run_does_and_a_summary(local_batch, tmp_path, capsys):
    code, sweep_path, out, wall = local_batch
    assert code == 1  # two runs diverge
    sweep = load_sweep(sweep_path)
    folders = run_folders(out)
    assert folders == sorted(r.folder for r in sweep.runs)
    summary = rows(out / "summary.csv")
    assert [r["label"] for r in summary] == [r.label for r in sweep.runs]
    assert [r["secondary.gain"] for r in summary] == ["0", "0", "2", "2"]
    assert [r["status"] for r in summary] == ["complete", "diverged", "complete", "diverged"]
    assert "diverged at t = " in summary[1]["message"] and summary[0]["message"] == ""
    for key in ("max_control_error", "final_control_error", "energy_balance_residual"):
        assert all(r[key] for r in summary)
    assert sorted(os.listdir(out / "summary")) == ["controller.K_xi.png", "secondary.gain.png"]

    # The same config through `run` gives the same folder, file for file.
    run = sweep.runs[0]
    cfg_path = tmp_path / "one.yaml"
    cfg_path.write_text(yaml.safe_dump(run.config))
    assert main(["run", str(cfg_path), "--out", str(tmp_path), "--quiet"]) == 0
    single = tmp_path / safe_name(run.config["name"])

    def listing(root):
        return sorted(
            os.path.relpath(os.path.join(d, f), root) for d, _, fs in os.walk(root) for f in fs
        )

    assert listing(out / run.folder) == listing(single)
    a, b = Result.load(out / run.folder), Result.load(single)
    for key in a.keys():
        assert (a[key] == b[key]).all(), key
    capsys.readouterr()


def test_dask_local_cluster_gives_the_same_summary(local_batch, tmp_path):
    pytest.importorskip("distributed")
    _, sweep_path, out, _ = local_batch
    dask_out = tmp_path / "dask"
    res = run_batch(load_sweep(sweep_path), dask_out, workers=2, executor="dask", figures=False)
    assert len(res.ran) == 4 and not res.skipped
    assert comparable(rows(dask_out / "summary.csv")) == comparable(rows(out / "summary.csv"))


def _interrupt_on_third(config, figures=True):
    """A runner that stops the batch (as Ctrl-C would) when it reaches seed 2."""
    if config["name"].startswith("seed=2-"):
        raise KeyboardInterrupt
    return execute_run(config, figures)


def test_an_interrupted_batch_resumes_without_rerunning(tmp_path):
    sweep = expand_sweep(SEEDED, tmp_path)
    out = tmp_path / "out"
    with pytest.raises(KeyboardInterrupt):
        run_batch(sweep, out, workers=1, figures=False, runner=_interrupt_on_third)
    done = run_folders(out)
    assert done == sorted(r.folder for r in sweep.runs[:2])
    summary = rows(out / "summary.csv")
    assert [r["status"] for r in summary] == ["complete", "complete", "pending", "pending"]
    assert [r["run"] for r in summary[2:]] == ["", ""]
    # A folder without its markers (a half-written run from elsewhere) and a staging
    # folder left by a killed batch do not count as finished.
    half = out / sweep.runs[3].folder
    half.mkdir()
    (half / "result.npz").write_bytes(b"partial")
    stale = out / f".{sweep.runs[2].folder}.partial-x1"
    stale.mkdir()
    before = stamps(out)

    res = run_batch(sweep, out, workers=2, figures=False)
    assert sorted(res.ran) == sorted(r.folder for r in sweep.runs[2:])
    assert sorted(res.skipped) == done
    after = stamps(out)
    for name in done:
        assert after[name] == before[name], f"{name} was rerun"
    assert sorted(after) == sorted(r.folder for r in sweep.runs)
    assert not stale.exists()
    assert all((half / m).is_file() for m in FINISHED_MARKERS)
    assert [r["status"] for r in rows(out / "summary.csv")] == ["complete"] * 4
    # The seeds really differ: each run starts from another estimate.
    starts = {json.dumps(r.config["estimator"]["initial_pose"]) for r in sweep.runs}
    assert len(starts) == 4

    # Nothing is left to do: a third pass reruns nothing.
    res = run_batch(sweep, out, workers=2, figures=False)
    assert not res.ran and stamps(out) == after


def _die_once(config, figures=True):
    """A runner whose worker process dies (as if killed) the first time it meets seed 1."""
    marker = os.path.join(os.environ["PBVS_TEST_DIE_DIR"], "died")
    if config["name"].startswith("seed=1-") and not os.path.exists(marker):
        open(marker, "w").close()
        os._exit(9)
    return execute_run(config, figures)


def test_a_killed_worker_does_not_stop_the_others(tmp_path, monkeypatch):
    monkeypatch.setenv("PBVS_TEST_DIE_DIR", str(tmp_path))
    spec = {**SEEDED, "set": {"simulation.duration": 0.1}}
    sweep = expand_sweep(spec, tmp_path)
    out = tmp_path / "out"
    res = run_batch(sweep, out, workers=2, figures=False, runner=_die_once)
    assert (tmp_path / "died").exists()
    assert [r["status"] for r in res.rows] == ["complete"] * 4
    assert run_folders(out) == sorted(r.folder for r in sweep.runs)


def test_ctrl_c_on_the_command_line_leaves_only_finished_folders(tmp_path):
    """A real SIGINT to `pbvs-redundant batch`: exit 130, finished folders complete."""
    spec = {**SEEDED, "set": {"simulation.duration": 1.0}}
    path = write_sweep(str(tmp_path), spec)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "pbvs_redundant", "batch", path, "--out", str(out)]
    proc = subprocess.Popen(
        [*cmd, "--workers", "1", "--no-figures", "--quiet"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and not (out.exists() and run_folders(out)):
        time.sleep(0.05)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "run the same command again to resume" in err
    finished = run_folders(out)
    assert 1 <= len(finished) < 4
    for name in finished:
        assert all((out / name / m).is_file() for m in FINISHED_MARKERS)
    assert not [n for n in os.listdir(out) if ".partial-" in n]


def test_blocks_share_their_common_run_and_zip_groups_cross(tmp_path):
    spec = {
        "base": SIM1,
        "set": {"simulation.duration": 0.1},
        "sweep": [
            {"grid": {"secondary.gain": [0, 2]}},  # the base has gain 2 and K_xi 20
            {"grid": {"controller.K_xi": [20, 40]}},
            {"zip": [{"controller.K_e": [40, 60]}, {"target.motion.time_scale": [1, 2]}]},
        ],
        "seeds": [5],
    }
    sweep = expand_sweep(spec, tmp_path)
    blocks = [r.blocks for r in sweep.runs]
    # gain = 2 and K_xi = 20 are the same config: run once, in both blocks.
    assert blocks == [(0,), (0, 1), (1,), (2,), (2,), (2,), (2,)]
    assert [r.values for r in sweep.runs[:3]] == [
        {"secondary.gain": 0},
        {"secondary.gain": 2},
        {"controller.K_xi": 40},
    ]
    assert all(r.config["simulation"]["seed"] == 5 for r in sweep.runs)  # seeds seed the noise
    assert sweep.blocks[2][1] == (("controller.K_e",), ("target.motion.time_scale",))


SWEEPS = sorted(glob.glob(os.path.join(ROOT, "configs", "sweep_*.yaml")))


@pytest.mark.parametrize("path", SWEEPS, ids=[os.path.basename(p) for p in SWEEPS])
def test_shipped_sweeps_validate_and_run(path):
    sweep = load_sweep(path)  # every run's config validated
    assert len(sweep.runs) > 1 and sweep.against
    config = copy.deepcopy(sweep.runs[0].config)
    config["simulation"]["duration"] = 0.005
    assert simulate(config).complete


def test_summary_metrics_are_those_a_run_writes(local_batch, tmp_path):
    names, timed = metric_names()
    assert {"max_control_error", "max_tracking_error", "min_obstacle_distance"} <= set(names)
    assert {"images", "usable_images", "longest_image_gap"} <= set(names)  # the sampled mode's camera
    assert timed == "max_control_error_after_<t>s"
    # Every number in a real run's metrics.json is a valid name (none left out) ...
    _, sweep_path, out, _ = local_batch
    with open(out / load_sweep(sweep_path).runs[0].folder / "metrics.json") as fh:
        written = json.load(fh)
    numbers = [
        k for k, v in written.items() if isinstance(v, (int, float)) and not isinstance(v, bool)
    ]
    assert "max_control_error" in numbers and len(numbers) > 20
    spec = {**SWEEP, "summary": {"metrics": [*numbers, "max_control_error_after_5s"]}}
    assert expand_sweep(spec, tmp_path).metrics[-1] == "max_control_error_after_5s"
    # ... and a misspelled one lists them.
    with pytest.raises(ConfigError) as err:
        expand_sweep({**SWEEP, "summary": {"metrics": ["max_torq"]}}, tmp_path)
    assert "max_torque" in str(err.value) and "max_control_error_after_<t>s" in str(err.value)


def test_resume_reruns_the_runs_whose_urdf_changed(tmp_path):
    urdf = tmp_path / "arm.urdf"
    shutil.copy(URDF, urdf)
    base = {**BASE, "robot": {**BASE["robot"], "urdf": "arm.urdf"}}
    path = write_sweep(str(tmp_path), {"base": base, "sweep": {"grid": {"secondary.gain": [0, 2]}}})
    out = tmp_path / "out"
    first = load_sweep(path)
    assert len(run_batch(first, out, workers=1, figures=False).ran) == 2
    before = stamps(out)

    # Touched, same bytes: the same runs, nothing redone.
    os.utime(urdf, (time.time() + 60, time.time() + 60))
    again = load_sweep(path)
    assert [r.digest for r in again.runs] == [r.digest for r in first.runs]
    assert not run_batch(again, out, workers=1, figures=False).ran and stamps(out) == before

    # A link mass edited: every run is a new one, and it is run on resume.
    text = urdf.read_text()
    urdf.write_text(text.replace('<mass value="9.5"/>', '<mass value="12.0"/>', 1))
    edited = load_sweep(path)
    assert all(a.digest != b.digest for a, b in zip(edited.runs, first.runs, strict=True))
    res = run_batch(edited, out, workers=1, figures=False)
    assert sorted(res.ran) == sorted(r.folder for r in edited.runs) and not res.skipped
    summary = rows(out / "summary.csv")
    assert [r["hash"] for r in summary] == [r.digest for r in edited.runs]
    old = json.loads((out / first.runs[0].folder / "metrics.json").read_text())
    new = json.loads((out / edited.runs[0].folder / "metrics.json").read_text())
    assert new["max_torque"] != old["max_torque"]  # the new mass was simulated


# ---------------------------------------------------------------------------- resume: damage
def _spoil_npz(folder):
    path = os.path.join(folder, "result.npz")
    with open(path, "rb") as fh:
        data = fh.read()
    with open(path, "wb") as fh:
        fh.write(data[: len(data) // 2])


def _spoil_metrics(folder):
    with open(os.path.join(folder, "metrics.json"), "w") as fh:
        fh.write('{"status": "complete", "max_')


def _drop_npz(folder):
    os.remove(os.path.join(folder, "result.npz"))


def _drop_result_json(folder):
    os.remove(os.path.join(folder, "result.json"))


def test_resume_reruns_each_folder_that_is_not_intact(tmp_path):
    """A truncated result.npz, a broken metrics.json, a missing result.npz or result.json:
    each such run is rerun, with a line saying so; the intact ones are kept."""
    spec = {**SEEDED, "seeds": 5, "set": {"simulation.duration": 0.05}}
    sweep = expand_sweep(spec, tmp_path)
    out = tmp_path / "out"
    run_batch(sweep, out, workers=2, figures=False)
    damage = [_spoil_npz, _spoil_metrics, _drop_npz, _drop_result_json]
    for spec_, spoil in zip(sweep.runs, damage, strict=False):
        spoil(out / spec_.folder)
    before = stamps(out)
    lines = []
    res = run_batch(sweep, out, workers=2, figures=False, log=lines.append)
    damaged = [r.folder for r in sweep.runs[:4]]
    assert sorted(res.ran) == sorted(damaged) and res.skipped == [sweep.runs[4].folder]
    notes = [line for line in lines if "not intact" in line]
    assert len(notes) == 4, lines
    for name, what in zip(
        damaged,
        ["result.npz: cannot be read", "metrics.json: cannot be read as JSON",
         "result.npz missing", "result.json missing"],  # fmt: skip
        strict=True,
    ):
        (note,) = [n for n in notes if n.startswith(f"{name}: not intact (")]
        assert what in note and note.endswith("; running it again"), note
    assert lines.index(notes[-1]) < min(lines.index(f"{n}: complete") for n in damaged)
    after = stamps(out)
    assert after[sweep.runs[4].folder] == before[sweep.runs[4].folder]
    for name in damaged:
        Result.load(out / name)  # intact again
    assert [r["status"] for r in rows(out / "summary.csv")] == ["complete"] * 5


def test_the_command_line_says_which_folder_it_reruns(tmp_path):
    spec = {**SEEDED, "seeds": 2, "set": {"simulation.duration": 0.05}}
    path = write_sweep(str(tmp_path), spec)
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "pbvs_redundant", "batch", path, "--out", str(out)]
    cmd += ["--workers", "1", "--no-figures", "--quiet"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    (broken,) = [n for n in run_folders(out) if n.startswith("seed=1-")]
    _spoil_metrics(out / broken)
    proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith(
        f"pbvs-redundant: {broken}: not intact (metrics.json: cannot be read as JSON (Unterminated"
    )
    assert proc.stderr.endswith("); running it again\n")
    assert json.loads((out / broken / "metrics.json").read_text())["status"] == "complete"
