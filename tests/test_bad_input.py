"""Every bad input of issue [robust] through the command line: exit 2, one line that names
the value and its key path, nothing written."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import pytest
import yaml
from test_config import BASE, DELETE, changed

from pbvs_redundant.cli import main

NO_INERTIA_URDF = """<?xml version="1.0"?>
<robot name="massless">
  <link name="base"/>
  <joint name="j1" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="l1"/>
  <joint name="j2" type="revolute"><parent link="l1"/><child link="camera"/>
    <origin xyz="1 0 0"/><axis xyz="0 0 1"/><limit lower="-3" upper="3" effort="1" velocity="1"/></joint>
  <link name="camera"/>
</robot>
"""

CASES = {
    # name: (mutation of the base config, or raw text, expected fragment of the message)
    "malformed yaml": ("name: [unclosed\n", "not valid YAML"),
    "unknown key": (("controller.K_x", 1), "controller.K_x: unknown key"),
    "q0 wrong length": (("robot.q0", [0, 0]), "robot.q0: expected 4 numbers"),
    "gain count": (("controller.K_c", [1, 2, 3, 4, 5]), "controller.K_c: expected 6 numbers, got 5"),
    "zero gain": (("controller.K_xi", 0), "controller.K_xi: expected a positive number"),
    "negative weight": (("controller.W_c", [-0.1, 0.1]), "controller.W_c"),
    "nan": (("controller.K_e", float("nan")), "controller.K_e"),
    "inf in q0": (("robot.q0", [0, 0, float("inf"), 0]), "robot.q0[2]"),
    "missing urdf": (("robot.urdf", "/nonexistent/arm.urdf"), "robot.urdf"),
    "urdf does not parse": (("robot.urdf", "@BROKEN"), "robot"),
    "links without inertia": (("robot.urdf", "@MASSLESS"), "robot"),
    "unknown camera frame": (("robot.camera_frame", "eye"), "camera frame \"eye\" is not a frame"),
    "unknown locked joint": (("robot.locked_joints", ["elbow"]), "locked joint \"elbow\""),
    "r < 0": (("robot.task_axes", ["vx", "vy", "vz", "wx", "wy", "wz"]), "robot"),
    "three points": (("target.points", [[0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]), "target.points"),
    "collinear points": (("target.points", [[0, 0, 0], [0.1, 0, 0], [0.2, 0, 0], [0.3, 0, 0]]), "collinear"),
    "coinciding points": (("target.points", [[0, 0, 0], [0, 0, 0], [0.1, 0, 0], [0, 0.1, 0]]), "coincide"),
    "target behind camera": (("target.initial_pose.position", [0, 0, 0.81]), "behind the camera"),
    "target outside image": (("camera.image_size", [0.0005, 0.0005]), "outside the image"),
    "dt not positive": (("simulation.dt", -0.001), "simulation.dt"),
    "dt above duration": (("simulation.dt", 1.0), "simulation.dt"),
    "duplicate key": (
        yaml.safe_dump(BASE).replace("  K_xi: 20\n", "  K_xi: 20\n  K_xi: 30\n"),
        "controller.K_xi: duplicate key at lines",
    ),
    "integer beyond a float": (("controller.K_xi", 10**400), "controller.K_xi: the integer"),
    "duration not whole steps": (
        ("simulation.duration", 0.0105),
        "simulation.duration: 0.0105 s is not a whole number of steps of simulation.dt",
    ),
    "recording beyond the memory": (
        ("simulation.duration", 1e6),
        "simulation.duration: 1e+06 s at simulation.dt = 0.001 s, simulation.record_every = 1",
    ),
}
assert "K_xi: 30" in CASES["duplicate key"][0]


def _write_case(tmp_path, spec):
    path = tmp_path / "case.yaml"
    if isinstance(spec, str):
        path.write_text(spec)
        return path
    key, value = spec
    if value == "@BROKEN":
        (tmp_path / "broken.urdf").write_text("<robot name='x'><link")
        value = str(tmp_path / "broken.urdf")
    elif value == "@MASSLESS":
        (tmp_path / "massless.urdf").write_text(NO_INERTIA_URDF)
        value = str(tmp_path / "massless.urdf")
    raw = changed(key, value) if value is not DELETE else changed(key, DELETE)
    if key.startswith("robot.urdf") and "massless" in str(value):
        raw["robot"]["q0"], raw["robot"]["task_axes"] = [0.1, 0.2], ["vx", "wz"]
        raw["secondary"] = {"type": "none"}
        raw["controller"]["K_xi"] = 20
    path.write_text(yaml.safe_dump(raw))
    return path


@pytest.mark.parametrize("case", sorted(CASES))
def test_bad_input_exits_2_with_one_line_and_writes_nothing(case, tmp_path, capsys):
    spec, fragment = CASES[case]
    path = _write_case(tmp_path, spec)
    out_dir = tmp_path / "out"
    code = main(["run", str(path), "--out", str(out_dir), "--quiet", "--no-figures"])
    captured = capsys.readouterr()
    err = captured.err.strip()
    assert code == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err
    assert fragment in err, err
    assert not out_dir.exists() or os.listdir(out_dir) == []


def test_a_folder_given_as_config_is_named_a_folder(tmp_path, capsys):
    for argv in (["validate", str(tmp_path)], ["run", str(tmp_path), "--out", str(tmp_path / "o")]):
        code = main(argv)
        out, err = capsys.readouterr()
        assert code == 2 and out == "" and err.count("\n") == 1, err
        assert f"{tmp_path}: is a folder; expected a config YAML file" in err, err
    assert os.listdir(tmp_path) == []


def test_validate_refuses_what_would_not_fit_in_memory(tmp_path):
    """The issue's case: validate passed it, and run died allocating 760 GiB."""
    path = _write_case(tmp_path, ("simulation.duration", 1e6))
    proc = subprocess.run(
        [sys.executable, "-m", "pbvs_redundant", "validate", str(path)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    err = proc.stderr.strip()
    assert proc.returncode == 2 and len(err.splitlines()) == 1, err
    for key in ("simulation.duration", "simulation.dt", "simulation.record_every"):
        assert key in err, err
    assert re.search(r"about [0-9.]+ (GiB|TiB): more than 50% of the [0-9.]+ \w+ of memory", err), err
    assert proc.stdout == ""


def test_unwritable_and_existing_output_folders(tmp_path, capsys):
    path = _write_case(tmp_path, ("simulation.duration", 0.01))
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    assert main(["run", str(path), "--out", str(blocker), "--quiet", "--no-figures"]) == 2
    assert "file" in capsys.readouterr().err
    out = tmp_path / "out"
    assert main(["run", str(path), "--out", str(out), "--quiet", "--no-figures"]) == 0
    before = sorted(os.listdir(out / BASE["name"]))
    assert main(["run", str(path), "--out", str(out), "--quiet", "--no-figures"]) == 2
    assert "--force" in capsys.readouterr().err
    assert sorted(os.listdir(out / BASE["name"])) == before


if __name__ == "__main__":  # print what a user sees for each case (for the docs)
    import contextlib
    import io
    import tempfile
    from pathlib import Path

    for case in sorted(CASES):
        with tempfile.TemporaryDirectory() as d:
            path = _write_case(Path(d), CASES[case][0])
            err = io.StringIO()
            with contextlib.redirect_stderr(err):
                code = main(["run", str(path), "--out", os.path.join(d, "out"), "--quiet", "--no-figures"])
            print(f"| {case} | {code} | `{err.getvalue().strip().replace(d, '...')}` |")


def test_shipped_files_carry_no_absolute_paths():
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    import glob

    files = glob.glob(os.path.join(root, "urdf", "*.urdf")) + glob.glob(os.path.join(root, "configs", "*.yaml"))
    files += glob.glob(os.path.join(root, "notebooks", "*.ipynb"))
    assert files
    for path in files:
        text = open(path).read()
        for marker in ("/root/", "/home/", "/work/", "/tmp/", "C:\\\\"):
            assert marker not in text, f"{path} holds an absolute path ({marker})"


def test_sources_use_safe_yaml_and_no_eval():
    root = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "pbvs_redundant")
    import glob
    import re

    for path in glob.glob(os.path.join(root, "**", "*.py"), recursive=True):
        text = open(path).read()
        assert not re.search(r"yaml\.load\(|yaml\.unsafe_load|\beval\(|\bexec\(", text), path
