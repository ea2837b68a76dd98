"""The benchmark: its output structure in --quick mode, and that the timed step is the right one.

No timing is asserted: the machine is shared and timings are noisy.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from reference_step import reference_step

from pbvs_redundant import bench

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: The benchmark's command, and its former one (a wrapper that runs the same module).
COMMAND = [sys.executable, "-m", "pbvs_redundant.bench"]
SCRIPT = os.path.join(ROOT, "benchmarks", "bench.py")

FIELDS = [
    "torque",
    "estimator_input",
    "estimate_velocity",
    "control_error",
    "estimation_error",
    "velocity_error",
    "desired_velocity",
    "desired_acceleration",
]


@pytest.mark.parametrize("null_space", ["dynamic", "svd"])
@pytest.mark.parametrize("kind", ["planar", "panda"])
def test_optimized_step_equals_plain_numpy_step(kind, null_space):
    case = bench.make_case(kind, null_space)
    bench.step(case)  # commit a basis: the next step aligns to it, as in a running loop
    previous = case.controller._previous_basis
    case.dq = 1.3 * case.dq
    out = bench.step(case)
    ref = reference_step(case, previous)
    for field in FIELDS:
        a, b = getattr(out, field), ref[field]
        assert np.allclose(a, b, rtol=0.0, atol=1e-9 * max(1.0, np.abs(b).max())), field
    for field in ["inverse", "inverse_rate", "singular_values"]:
        a, b = getattr(out.extended, field), ref[field]
        assert np.allclose(a, b, rtol=0.0, atol=1e-9 * max(1.0, np.abs(b).max())), field
    assert np.allclose(ref["basis"], out.extended.basis, atol=1e-12)
    state = case.robot.update(case.q, case.dq)
    assert np.allclose(state.M_inv, ref["M_inv"], atol=1e-9 * np.abs(ref["M_inv"]).max())


def test_floor_runs_the_calls_of_the_update():
    case = bench.make_case("panda")
    bench.pinocchio_floor(case)
    state = case.robot.update(case.q, case.dq)
    # The floor leaves in data exactly what the update read.
    assert np.allclose(case.robot.data.C, state.C)
    assert np.allclose(case.robot.data.g, state.g)


@pytest.mark.slow
def test_quick_benchmark_writes_complete_results(tmp_path):
    out = tmp_path / "bench"
    proc = subprocess.run(
        [*COMMAND, "--quick", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "| case |" in proc.stdout
    for name in ["results.json", "results.md", "scaling.png"]:
        assert (out / name).is_file() and os.path.getsize(out / name) > 0, name
    res = json.loads((out / "results.json").read_text())
    assert res["mode"] == "quick"
    assert res["machine"]["cores"] >= 1 and res["machine"]["cpu"]
    assert all(v == "1" for v in res["machine"]["threads"].values())
    cases = {r["case"] for r in res["steps"]}
    assert cases == {"planar/dynamic", "planar/svd", "panda/dynamic", "panda/svd"}
    for r in res["steps"]:
        for key in ["step_us", "floor_us", "reference_us", "step_over_floor", "reference_over_step"]:
            assert np.isfinite(r[key]) and r[key] > 0, key
    assert [r["n"] for r in res["scaling"]] == list(bench.CHAIN_SIZES)
    assert all(r["r"] == r["n"] - r["m"] >= 0 for r in res["scaling"])
    assert res["scaling_ratio_n30_over_n7"] > 0
    sims = {r["name"]: r for r in res["simulations"]}
    assert set(sims) == {"sim1_like_planar", "panda_tracking", "sim1_like_planar (Python loop, compiled step)",
                         "sim1_like_planar (numpy code)"}
    assert all(r["status"] == "complete" and r["sim_s_per_wall_s"] > 0 for r in sims.values())
    compiled = bench.kernel.AVAILABLE
    loops = [sims[k]["loop"] for k in ("sim1_like_planar", "panda_tracking")]
    assert loops == ["compiled" if compiled else "python"] * 2
    assert res["memory"]["peak_rss_mib"] > 0 and res["memory"]["status"] == "complete"
    assert len(res["targets"]) == 10 and all(isinstance(t["met"], bool) for t in res["targets"])
    assert any("build_experiment" in t["target"] for t in res["targets"])  # robot loading (issue 11)
    _check_sim2real(res["sim2real"], quick=True)
    assert res["targets"][-3:-1] == res["sim2real"]["targets"]
    adaptive = res["adaptive"]  # the adaptive step against the step without (issue 15)
    assert res["targets"][-1:] == adaptive["targets"]
    for key in ("step_us", "numpy_step_us", "adaptive_payload_us", "adaptive_all_us", "regressor_us"):
        assert np.isfinite(adaptive[key]) and adaptive[key] > 0, key
    for r in res["steps"]:
        assert 0 < r["input_checks_us"] < r["step_us"]
    md = (out / "results.md").read_text()
    assert res["machine"]["cpu"] in md and "Targets" in md and "## sim2real" in md and "## Adaptive" in md
    assert all(md.count(t["target"]) == 1 for t in res["targets"])  # sim2real's in the one table


def _check_sim2real(section: dict, quick: bool) -> None:
    """The structure of the sim2real section: every run, or the ideal-camera ones and why not the rest."""
    assert section["simulated_s"] == bench.SIM2REAL_DURATION["quick" if quick else "full"]
    names = [r["name"] for r in section["runs"]]
    all_runs = [label for label, _, _ in bench.SIM2REAL_RUNS]
    if section["rendering_error"] is None:
        assert section["gl_backend"] and names == all_runs
        assert [f["resolution"] for f in section["frames"]] == ["320x240", "640x480"]
        for f in section["frames"]:
            assert 0 < f["render_ms"] and 0 < f["detect_ms"] and f["frame_ms"] > 0, f
            assert 0.0 <= f["detected"] <= 1.0
    else:  # no OpenGL context on this machine: the reason is kept instead of numbers
        assert names == all_runs[:2] and section["frames"] == []
    for r in section["runs"]:
        assert r["status"] == "complete", r
        assert r["mode"] == "sampled" and r["control_period"] == r["dt"] == 1e-3, r
        assert r["sim_s_per_wall_s"] > 0 and r["wall_us_per_step"] > 0
        assert r["plant"] == ("pinocchio" if r["name"].startswith("Pinocchio") else "mujoco")
        if r["resolution"] is None:
            assert r["camera"] == "ideal" and r["camera_rate_hz"] == 1000.0 and r["vision_share"] is None
        else:
            assert r["camera"] == "rendered" and r["camera_rate_hz"] == 30.0 and r["images"] > 0
            assert 0.0 <= r["detection_rate"] <= 1.0 and r["vision_share"] > 0
    assert section["mujoco_over_pinocchio_wall"] > 0
    assert len(section["targets"]) == 2 and all(isinstance(t["met"], bool) for t in section["targets"])


@pytest.mark.slow
def test_sim2real_only_writes_its_section_and_not_the_results(tmp_path):
    proc = subprocess.run(
        [*COMMAND, "--sim2real-only", "--quick", "--out", str(tmp_path)],
        capture_output=True, text=True, timeout=600,
    )
    assert proc.returncode == 0, proc.stderr
    assert "## sim2real" in proc.stdout and "| target | value | met |" in proc.stdout
    assert sorted(os.listdir(tmp_path)) == ["sim2real.json"]  # a partial run never writes results.md
    res = json.loads((tmp_path / "sim2real.json").read_text())
    assert res["mode"] == "quick" and all(v == "1" for v in res["machine"]["threads"].values())
    _check_sim2real(res["sim2real"], quick=True)


@pytest.mark.slow
@pytest.mark.filterwarnings("ignore:MuJoCo cannot read .dae meshes")
def test_sim2real_without_opengl_keeps_the_reason_instead_of_numbers(monkeypatch):
    from pbvs_redundant.vision import gl

    def no_gl():
        raise gl.RenderingError("no OpenGL renderer could start (tried egl: libEGL.so.1 not found)")

    monkeypatch.setattr(gl, "check_gl", no_gl)
    section = bench.bench_sim2real(quick=True)
    _check_sim2real(section, quick=True)
    assert section["rendering_error"].startswith("no OpenGL renderer could start")
    assert [t["met"] for t in section["targets"]][1] is False
    assert section["targets"][1]["value"] == "not measured (no OpenGL context)"
    text = "\n".join(bench._sim2real_lines(section))
    assert "Rendered camera not measured: no OpenGL renderer could start (tried egl" in text
    assert "One image at q0" not in text


def test_the_former_command_runs_the_module():
    proc = subprocess.run([sys.executable, SCRIPT, "--help"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "python -m pbvs_redundant.bench" in proc.stdout and "--sim2real-only" in proc.stdout
