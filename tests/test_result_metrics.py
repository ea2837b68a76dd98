"""Result.metrics at any scale: a run that starts at rest on the reference has V(0) ~ 0."""

from __future__ import annotations

import os

import pytest

import pbvs_redundant as pb

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TRACKING = os.path.join(ROOT, "configs", "panda_tracking.yaml")


def test_relative_energy_residual_is_meaningful_when_the_run_starts_on_the_reference():
    at_rest = ["simulation.duration=0.2", "target.initial_pose=null", "estimator.initial_pose=null"]
    m = pb.simulate(TRACKING, at_rest).metrics()
    assert m["V0"] < 1e-20  # nothing stored at t = 0: all the energy comes from the moving target
    assert m["energy_balance_residual"] < 1e-6
    # relative to the energy that flowed (not to V(0): that ratio was 1e27)
    assert 0 < m["relative_energy_balance_residual"] < 1e-2


def test_relative_energy_residual_of_a_run_with_initial_errors():
    r = pb.simulate(TRACKING, ["simulation.duration=0.2"])
    m = r.metrics()
    assert m["V0"] > 1e-6
    largest = max(m["V0"], float(max(abs(r["dissipated"]))), float(max(abs(r["supplied"]))))
    assert m["relative_energy_balance_residual"] == m["energy_balance_residual"] / largest
    assert m["relative_energy_balance_residual"] < 2e-2  # RK4 at the Panda's 1 ms: 0.8 %, as before


def test_saving_over_an_older_result_never_pairs_new_arrays_with_old_metadata(tmp_path, monkeypatch):
    old = pb.simulate(TRACKING, ["simulation.duration=0.01"])
    old.save(tmp_path)
    new = pb.simulate(TRACKING, ["simulation.duration=0.02"])
    real_replace = os.replace

    def crash_before_the_json(src, dst):
        if dst.endswith("result.json"):
            raise OSError("the machine went down")
        real_replace(src, dst)

    monkeypatch.setattr(os, "replace", crash_before_the_json)
    try:
        new.save(tmp_path)
    except OSError:
        pass
    monkeypatch.setattr(os, "replace", real_replace)
    with pytest.raises(pb.ResultError, match="not completely written"):
        pb.Result.load(tmp_path)
