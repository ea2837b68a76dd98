"""Damaged result folders: ``Result.load`` says which file is wrong and how, and ``view``
turns that into one line with exit code 2 (never an internal error)."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import zipfile

import numpy as np
import pytest

import pbvs_redundant as pb
from pbvs_redundant import Result, ResultError

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SIM1 = os.path.join(ROOT, "configs", "paper_sim1_obstacle.yaml")
N = 7


def small_result(status="diverged", message="diverged at t = 0.006 s") -> Result:
    t = np.linspace(0.0, 0.006, N)
    arrays = {"t": t, "q": np.outer(t, [1.0, 2.0, 3.0]), "g_co": np.tile(np.eye(4), (N, 1, 1))}
    return Result(arrays, {"name": "small", "dt": 1e-3}, status, message)


@pytest.fixture
def saved(tmp_path):
    folder = tmp_path / "run"
    small_result().save(folder)
    return folder


def test_a_saved_result_loads_back_as_it_was(saved):
    loaded = Result.load(saved)
    original = small_result()
    assert sorted(loaded.keys()) == sorted(original.keys())
    for key in original.keys():
        np.testing.assert_array_equal(loaded[key], original[key])
    assert (loaded.status, loaded.message) == ("diverged", "diverged at t = 0.006 s")
    assert loaded.metadata == {"name": "small", "dt": 1e-3}


def _truncate(path, keep):
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])


def _flip_member_bytes(path):
    """Damage the compressed data of the first member (its CRC no longer matches)."""
    data = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as archive:
        info = archive.infolist()[0]
    start = info.header_offset + 30 + len(info.filename) + len(info.extra)
    for i in range(start + 5, start + 5 + min(20, info.compress_size - 10)):
        data[i] ^= 0xFF
    path.write_bytes(bytes(data))


def _save_arrays(path, **arrays):
    with open(path, "wb") as fh:
        np.savez(fh, **arrays)


DAMAGE = {
    "npz missing": (lambda d: (d / "result.npz").unlink(), "result.npz: missing"),
    "npz empty": (lambda d: (d / "result.npz").write_bytes(b""), "result.npz: cannot be read"),
    "npz truncated to 90%": (
        lambda d: _truncate(d / "result.npz", 0.9),
        "result.npz: cannot be read, the file is truncated or corrupt (BadZipFile",
    ),
    "npz truncated to 10%": (
        lambda d: _truncate(d / "result.npz", 0.1),
        "result.npz: cannot be read",
    ),
    "npz member corrupt": (
        lambda d: _flip_member_bytes(d / "result.npz"),
        "result.npz: cannot be read",
    ),
    "npz zero-filled": (
        lambda d: (d / "result.npz").write_bytes(bytes(len((d / "result.npz").read_bytes()))),
        "result.npz: cannot be read",
    ),
    "npz is one array": (
        lambda d: np.save(open(d / "result.npz", "wb"), np.zeros(N)),
        "result.npz: not an .npz archive",
    ),
    "npz without t": (
        lambda d: _save_arrays(d / "result.npz", q=np.zeros((N, 3))),
        "result.npz: expected the sample times t (N,), found no array t",
    ),
    "npz arrays of other lengths": (
        lambda d: _save_arrays(d / "result.npz", t=np.zeros(N), q=np.zeros((N - 2, 3))),
        "result.npz: array 'q' has shape (5, 3), expected 7 samples",
    ),
    "json missing": (
        lambda d: (d / "result.json").unlink(),
        "result.json: missing; a result folder holds result.npz and result.json",
    ),
    "json truncated": (
        lambda d: _truncate(d / "result.json", 0.5),
        "result.json: not valid JSON, the file is truncated or corrupt",
    ),
    "json not text": (
        lambda d: (d / "result.json").write_bytes(b"\xff\xfe\x00{"),
        "result.json: not valid JSON",
    ),
    "json a list": (
        lambda d: (d / "result.json").write_text("[1, 2]"),
        "result.json: expected an object with status, message and metadata, got list",
    ),
    "json without status": (
        lambda d: (d / "result.json").write_text('{"message": "", "metadata": {}}'),
        "result.json: status None is not one of complete, diverged",
    ),
    "json unknown status": (
        lambda d: (d / "result.json").write_text('{"status": "done"}'),
        "result.json: status 'done' is not one of",
    ),
    "json metadata a list": (
        lambda d: (d / "result.json").write_text('{"status": "complete", "metadata": [1]}'),
        "result.json: metadata must be an object, got list",
    ),
}


@pytest.mark.parametrize("damage", list(DAMAGE))
def test_a_damaged_folder_names_the_file_and_what_is_wrong(saved, damage):
    spoil, expected = DAMAGE[damage]
    spoil(saved)
    with pytest.raises(ResultError) as info:
        Result.load(saved)
    message = str(info.value)
    assert expected in message, message
    assert message.startswith(str(saved / expected.split(":")[0]))
    assert "\n" not in message
    assert isinstance(info.value, pb.PbvsError) and isinstance(info.value, ValueError)


def test_a_folder_without_result_json_never_loads_as_complete(tmp_path):
    """What a crash between save's two renames leaves: arrays, no status."""
    folder = tmp_path / "run"
    small_result(status="complete", message="").save(folder)
    (folder / "result.json").unlink()
    with pytest.raises(ResultError, match="not completely written"):
        Result.load(folder)


def test_a_missing_folder_is_a_result_error(tmp_path):
    with pytest.raises(ResultError, match="no such result folder"):
        Result.load(tmp_path / "nowhere")
    (tmp_path / "file").write_text("x")
    with pytest.raises(ResultError, match="no such result folder"):
        Result.load(tmp_path / "file")


# ---------------------------------------------------------------------------- view
@pytest.fixture(scope="module")
def run_folder(tmp_path_factory):
    """A real 0.05 s run folder written by the CLI."""
    out = tmp_path_factory.mktemp("runs")
    cmd = [sys.executable, "-m", "pbvs_redundant", "run", SIM1, "--out", str(out)]
    cmd += ["--set", "simulation.duration=0.05", "--no-figures", "--quiet"]
    subprocess.run(cmd, check=True, capture_output=True, timeout=300)
    return out / "paper_sim1_obstacle"


@pytest.mark.parametrize(
    "damage", ["npz truncated to 90%", "npz missing", "json missing", "json truncated"]
)
def test_view_of_a_damaged_folder_is_one_line_and_exit_2(run_folder, tmp_path, damage):
    pytest.importorskip("meshcat")
    folder = tmp_path / "copy"
    shutil.copytree(run_folder, folder)
    spoil, expected = DAMAGE[damage]
    spoil(folder)
    proc = subprocess.run(
        [sys.executable, "-m", "pbvs_redundant", "view", str(folder), "--serve-for", "1"],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.startswith("pbvs-redundant: error: ") and proc.stderr.count("\n") == 1
    assert expected in proc.stderr and str(folder) in proc.stderr
    assert "internal error" not in proc.stderr and proc.stdout == ""
