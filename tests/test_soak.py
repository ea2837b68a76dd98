"""Long run: 60 s of the Panda tracking a target that keeps moving on a circle."""

import os

import numpy as np
import pytest

from pbvs_redundant.experiments.build import simulate
from pbvs_redundant.experiments.config import load_config

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.slow
def test_panda_sixty_seconds_on_a_circle_stays_bounded():
    config = load_config(
        os.path.join(ROOT, "configs", "panda_tracking.yaml"),
        overrides=[
            "target.motion={type: circle, radius: 0.05, angular_rate: 0.6, axis: [1, 0, 0], spin: [0, 0, 0]}",
            "simulation.duration=60",
            "simulation.record_every=20",
        ],
    )
    res = simulate(config)
    assert res.complete and np.isclose(res.t[-1], 60.0)
    e_c = np.linalg.norm(res.e_c, axis=1)
    e_e = np.linalg.norm(res.e_e_true, axis=1)
    late = res.t >= 5.0
    first, last = res.t < 30.0, res.t >= 30.0
    # Bounded, and not growing: the second half is no worse than the first (steady tracking).
    assert e_c[late].max() < 0.02 and e_e[late].max() < 0.02
    assert e_c[last].max() <= 1.05 * e_c[first & late].max()
    assert res.V[late].max() <= 1.05 * res.V[first & late].max() + 1e-9
    assert np.all(np.isfinite(res.tau)) and np.abs(res.tau).max() < 200.0
    assert res.metrics()["min_joint_limit_distance"] > 0.0
