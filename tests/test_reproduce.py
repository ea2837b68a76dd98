"""The paper's Section IV outcomes, asserted on the shortened (--quick) reproduction.

The quick runs use the same configs and target motion as the full ones, with 1.5 s of rest
after the target stops (instead of 5 s) and 2 ms steps (instead of 1 ms). The full runs
(``pbvs-redundant reproduce``) give the numbers in ``report.md``; these assert the same
outcomes with margins.
"""

from __future__ import annotations

import os

import numpy as np
import pytest

from pbvs_redundant.experiments.folders import OutputExistsError
from pbvs_redundant.experiments.reproduce import DECAY_TOLERANCE, SCENARIOS, evaluate, reproduce


@pytest.fixture(scope="module")
def rep(tmp_path_factory):
    # An existing empty folder (what mkdir or mktemp -d gives) is taken as the output.
    out = tmp_path_factory.mktemp("repro") / "reproduction"
    out.mkdir()
    return reproduce(out, quick=True, run_figures=False)


def test_every_run_completes(rep):
    assert set(rep.results) == {"sim1_k0", "sim1_k2", "sim2_k0", "sim2_k50"}
    for name, result in rep.results.items():
        assert result.complete, (name, result.message)
        assert result.t[-1] == pytest.approx(6.5)
        # passivity along the run: V never grows, the energy balance closes
        assert np.max(np.diff(result.V)) < 1e-9
        assert np.max(np.abs(result.energy_residual)) < 1e-4 * result.V[0]


def test_required_outcomes_hold(rep):
    failed = [(c.outcome, c.measured) for c in rep.checks if c.required and not c.passed]
    assert not failed
    assert rep.passed


def test_wall_penetration_without_null_space_motion(rep):
    d = rep.results["sim1_k0"].min_obstacle_distance
    assert d[0] > 0.05  # starts clear of the wall
    assert d.min() < -0.10  # then goes more than 10 cm through it (17.6 cm in the full run)


def test_wall_clearance_with_posture_objective(rep):
    d = rep.results["sim1_k2"].min_obstacle_distance
    assert d.min() > 0.05  # 8.9 cm in the full run


def test_manipulability_higher_with_singularity_avoidance(rep):
    r0, r50 = rep.results["sim2_k0"], rep.results["sim2_k50"]
    t = r0.t
    gap = r50.manipulability - r0.manipulability
    assert np.all(gap[t >= 1.0] > 0.1)
    assert r50.manipulability[-1] > r0.manipulability[-1] + 0.2
    assert (
        r0.manipulability.min() < 0.2 < r50.manipulability.min()
    )  # K_2nd = 0 nears the singularity


@pytest.mark.parametrize("name", ["sim1_k2", "sim2_k50"])
def test_errors_decay_after_the_target_stops(rep, name):
    result = rep.results[name]
    stop = result.metadata["config"]["target"]["motion"]["duration"]
    moving = result.t < stop
    for key in ("e_c", "e_e", "xnd_dot", "xi_n"):
        norms = np.linalg.norm(result[key], axis=1)
        assert norms[-1] < DECAY_TOLERANCE, key
        if key in ("e_c", "e_e"):
            assert norms[-1] < 0.01 * norms[moving][-1], key  # decays, not just small


def test_sim2_without_null_space_motion_decays_slowly(rep):
    # Reported, not required: the folded arm decays with a ~4 s time constant, so 1.5 s of
    # rest are not enough for 1e-3 (the full run reaches 7e-4 at t = 10 s).
    result = rep.results["sim2_k0"]
    e = np.linalg.norm(result.e_c, axis=1)
    stop = np.searchsorted(result.t, 5.0)
    assert e[-1] < 0.1 * e[stop - 1]


def test_written_folder(rep):
    root = rep.directory
    assert sorted(os.listdir(root)) == [
        "figures",
        "report.md",
        "sim1_k0",
        "sim1_k2",
        "sim2_k0",
        "sim2_k50",
    ]
    for name in rep.results:
        for f in ("result.npz", "result.json", "metrics.json", "config.resolved.yaml"):
            assert os.path.isfile(os.path.join(root, name, f)), (name, f)
    figures = sorted(os.listdir(os.path.join(root, "figures")))
    assert figures == [
        "fig4_obstacle_avoidance.png",
        "fig5_obstacle_avoidance.png",
        "fig6_singularity_avoidance.png",
        "fig7_singularity_avoidance.png",
    ]
    report = open(os.path.join(root, "report.md"), encoding="utf-8").read()
    assert "All 6 required outcomes hold" in report
    d0 = rep.results["sim1_k0"].min_obstacle_distance.min()
    d2 = rep.results["sim1_k2"].min_obstacle_distance.min()
    assert f"{d0:+.4f} m" in report and f"{d2:+.4f} m" in report
    w = rep.results["sim2_k50"].manipulability[-1]
    assert f"{w:.4f}" in report
    assert "quick" in report and "wall `wall`: point [1.8, 0.9, 0.0]" in report


def test_evaluate_detects_failures(rep):
    swapped = dict(rep.results)
    swapped["sim1_k0"], swapped["sim1_k2"] = rep.results["sim1_k2"], rep.results["sim1_k0"]
    swapped["sim2_k0"], swapped["sim2_k50"] = rep.results["sim2_k50"], rep.results["sim2_k0"]
    checks = evaluate(swapped)
    assert [c.passed for c in checks[:4]] == [False, False, False, False]


def test_reproduction_fills_the_empty_folder_it_was_given(rep):
    assert os.path.isfile(os.path.join(rep.directory, "report.md"))
    siblings = os.listdir(os.path.dirname(rep.directory))
    assert siblings == [os.path.basename(rep.directory)]  # no staging folder left behind


def test_existing_output_refused_before_running(tmp_path):
    (tmp_path / "exists").mkdir()
    (tmp_path / "exists" / "notes.txt").write_text("kept")
    with pytest.raises(OutputExistsError):
        reproduce(tmp_path / "exists", quick=True)
    assert (tmp_path / "exists" / "notes.txt").read_text() == "kept"


def test_scenarios_match_the_paper():
    assert [(s.key, s.gains) for s in SCENARIOS] == [("sim1", (0.0, 2.0)), ("sim2", (0.0, 50.0))]
