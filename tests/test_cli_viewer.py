"""The viewer commands: ``run --html`` (animation.html, Result.to_html), ``view RESULT_DIR``,
and the tracking metrics every run writes."""

from __future__ import annotations

import base64
import json
import os
import re
import signal
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pytest

from pbvs_redundant.cli import main
from pbvs_redundant.visualization import external_references

pytest.importorskip("meshcat")

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM1 = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")
PANDA = os.path.join(ROOT, "configs", "panda_tracking.yaml")
URL = re.compile(r"meshcat viewer: (http://\S+)")


def run_cli(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


@pytest.fixture(scope="module")
def panda_run(tmp_path_factory):
    """A 0.3 s Panda run written with --html."""
    out = tmp_path_factory.mktemp("runs")
    args = ["--set", "simulation.duration=0.3", "--no-figures", "--quiet", "--html"]
    code = main(["run", PANDA, "--out", str(out), *args])
    return code, out / "panda_tracking"


def test_run_html_writes_an_offline_animation(panda_run):
    code, folder = panda_run
    assert code == 0
    html = (folder / "animation.html").read_text(encoding="utf-8")
    assert len(html) > 100_000  # the meshcat viewer and the Panda's meshes are inline
    assert external_references(html) == []
    commands = scene_commands(html)
    kinds = {c["type"] for c in commands}
    assert {"set_object", "set_animation"} <= kinds
    paths = {c["path"] for c in commands if c["type"] == "set_object"}
    assert any("/pbvs/robot" in p for p in paths) and any("/pbvs/target" in p for p in paths)


def scene_commands(html: str) -> list[dict]:
    """The meshcat commands a static page replays (as tests/test_visualization.py reads them)."""
    import umsgpack

    found = re.findall(r'fetch\("data:application/octet-binary;base64,([A-Za-z0-9+/=]+)"\)', html)
    return [umsgpack.unpackb(base64.b64decode(data)) for data in found]


def test_metrics_hold_the_tracking_outcomes(tmp_path, capsys):
    code, _, _ = run_cli(
        capsys, "run", SIM1, "--out", str(tmp_path), "--set", "simulation.duration=1.5",
        "--no-figures", "--quiet",
    )  # fmt: skip
    assert code == 0
    metrics = json.loads((tmp_path / "paper_sim1_obstacle" / "metrics.json").read_text())
    assert metrics["tracking_window"] == [1.0, 1.5]
    assert 0 < metrics["max_control_error_while_moving"] < metrics["max_control_error"]
    assert metrics["joint_limits_violated"] is False
    assert len(metrics["max_joint_torques"]) == 4
    for key in ("final_control_error", "final_estimation_error", "final_manipulability",
                "min_manipulability", "min_joint_limit_distance"):  # fmt: skip
        assert key in metrics


def test_html_without_meshcat_is_an_input_error(tmp_path, capsys, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "meshcat" else real(name, *a)
    )
    code, _, err = run_cli(capsys, "run", SIM1, "--out", str(tmp_path), "--html", "--quiet")
    assert code == 2 and "a dependency of pbvs_redundant" in err and "pip install -e '.[full]'" in err
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize(
    "args, message",
    [
        (["--host", "0.0.0.0"], "not a loopback address"),
        (["--speed", "0"], "--speed"),
        (["--port", "70000"], "--port"),
        (["--serve-for", "-1"], "--serve-for"),
    ],
)
def test_view_refuses_bad_options(panda_run, capsys, args, message):
    _, folder = panda_run
    code, _, err = run_cli(capsys, "view", str(folder), *args)
    assert code == 2 and message in err and err.count("\n") == 1


def test_view_needs_a_run_folder(tmp_path, capsys):
    code, _, err = run_cli(capsys, "view", str(tmp_path / "missing"))
    assert code == 2 and "no such result folder" in err
    code, _, err = run_cli(capsys, "view", str(tmp_path))
    assert code == 2 and "config.resolved.yaml" in err


def test_view_serves_on_loopback_and_stops(panda_run):
    """``view`` in a subprocess: the URL answers while it runs and not after Ctrl-C."""
    _, folder = panda_run
    proc = subprocess.Popen(
        [sys.executable, "-m", "pbvs_redundant", "view", str(folder), "--serve-for", "120"],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )
    try:
        url = None
        deadline = time.monotonic() + 90
        while url is None and time.monotonic() < deadline:
            line = proc.stdout.readline()
            if not line:
                break
            match = URL.search(line)
            url = match.group(1) if match else None
        assert url is not None, proc.stderr.read() if proc.poll() is not None else "no URL"
        assert url.startswith("http://127.0.0.1:")
        with urllib.request.urlopen(url, timeout=30) as page:
            assert page.status == 200
            assert b"meshcat" in page.read().lower()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        with pytest.raises((urllib.error.URLError, ConnectionError, OSError)):
            urllib.request.urlopen(url, timeout=5)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def test_view_serve_for_returns_on_its_own(panda_run, capsys):
    _, folder = panda_run
    started = time.monotonic()
    code, out, _ = run_cli(capsys, "view", str(folder), "--serve-for", "0.5", "--speed", "2")
    assert code == 0 and "http://127.0.0.1:" in out and "serving for 0.5 s" in out
    assert time.monotonic() - started < 60
