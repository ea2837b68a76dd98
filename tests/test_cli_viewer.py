"""The viewer commands: ``run --html`` (animation.html, visualization.export_html), ``view RESULT_DIR``,
and the tracking metrics every run writes."""

from __future__ import annotations

import base64
import json
import os
import re
import signal
import socket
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


# ---------------------------------------------------------------------------- view: the server
def _view(folder, *args):
    """``view`` as a user starts it, in a subprocess with pipes."""
    return subprocess.Popen(
        [sys.executable, "-m", "pbvs_redundant", "view", str(folder), *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONWARNINGS": "ignore"},
    )


def _wait_for_url(proc, timeout=90.0) -> str:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line:
            break
        match = URL.search(line)
        if match:
            return match.group(1)
    raise AssertionError(proc.stderr.read() if proc.poll() is not None else "no URL")


def _listening(host: str, port: int) -> bool:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family) as sock:
        sock.settimeout(1.0)
        return sock.connect_ex((host, port)) == 0


def _busy_port():
    """A socket listening on a free port of 127.0.0.1, and that port."""
    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen()
    return sock, sock.getsockname()[1]


def _has_ipv6_loopback() -> bool:
    try:
        with socket.socket(socket.AF_INET6) as sock:
            sock.bind(("::1", 0))
        return True
    except OSError:
        return False


def _meshcat_server_of(pid: int) -> int:
    """The pid of the meshcat server that process ``pid`` started (Linux /proc)."""
    with open(f"/proc/{pid}/task/{pid}/children") as fh:
        children = [int(c) for c in fh.read().split()]
    for child in children:
        with open(f"/proc/{child}/cmdline", "rb") as fh:
            if b"server_process.py" in fh.read():
                return child
    raise AssertionError(f"process {pid} has no meshcat server among {children}")


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie holds no sockets: not running)."""
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGHUP], ids=["SIGKILL", "SIGHUP"])
def test_the_server_stops_when_view_is_killed(panda_run, sig):
    """However ``view`` dies, its meshcat server exits within seconds, closing its port."""
    _, folder = panda_run
    proc = _view(folder)
    server = None
    try:
        url = _wait_for_url(proc)
        port = int(re.search(r":(\d+)/", url).group(1))
        server = _meshcat_server_of(proc.pid)
        assert _listening("127.0.0.1", port) and _running(server)
        proc.send_signal(sig)
        assert proc.wait(timeout=10) == -sig
        deadline = time.monotonic() + 5.0
        while _running(server) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not _running(server), f"the server (pid {server}) outlived view's {sig!r}"
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        if server is not None and _running(server):  # a failed test leaves no server behind
            os.kill(server, signal.SIGKILL)
        proc.stdout.close()
        proc.stderr.close()


def test_a_port_in_use_is_an_input_error_naming_it(panda_run):
    _, folder = panda_run
    busy, port = _busy_port()
    with busy:
        proc = subprocess.run(
            [sys.executable, "-m", "pbvs_redundant", "view", str(folder), "--port", str(port)],
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr == (
        f"pbvs-redundant: error: --port: port {port} on 127.0.0.1 is in use (Address already "
        "in use): choose another port, or none to take the first free one from 7000\n"
    )
    assert proc.stdout == ""


@pytest.mark.skipif(not _has_ipv6_loopback(), reason="this machine has no IPv6 loopback")
def test_view_serves_on_the_ipv6_loopback(panda_run):
    _, folder = panda_run
    proc = _view(folder, "--host", "::1", "--serve-for", "120")
    try:
        url = _wait_for_url(proc)
        assert url.startswith("http://[::1]:"), url
        with urllib.request.urlopen(url, timeout=30) as page:
            assert b"meshcat" in page.read().lower()
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=30) == 0
        assert not _listening("::1", int(re.search(r":(\d+)/", url).group(1)))
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def test_view_refuses_a_speed_with_too_many_frames(panda_run):
    """The bound comes from the frame count: duration x fps / MAX_ANIMATION_FRAMES."""
    from pbvs_redundant.visualization.scene import MAX_ANIMATION_FRAMES

    _, folder = panda_run
    proc = subprocess.run(
        [sys.executable, "-m", "pbvs_redundant", "view", str(folder), "--speed", "1e-9"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert proc.stderr.startswith("pbvs-redundant: error: --speed 1e-09 makes 9000000001 ")
    assert f"more than the {MAX_ANIMATION_FRAMES} an animation can hold" in proc.stderr
    slowest = float(re.search(r"expected a --speed >= (\S+)$", proc.stderr).group(1))
    assert slowest == pytest.approx(0.3 * 30 / MAX_ANIMATION_FRAMES, rel=2e-3)
