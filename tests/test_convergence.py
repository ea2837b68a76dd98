"""With the image-based estimator and a static target, e_c and e_e converge to zero."""

import numpy as np
import pytest
from helpers import PANDA_Q0, build_run

import pbvs_redundant as pb


@pytest.mark.parametrize("null_space", ["dynamic", "svd"])
def test_planar_image_estimator_converges(planar, null_space):
    sim = build_run(
        planar, [0.35, 0.52, 0.35, 0.0], optical_axis="-z", depth=0.81, estimator="image",
        null_space=null_space, objective=pb.PostureObjective(planar, [1.39, -1.57, -0.87, 0.0]),
        secondary_gain=2.0, duration=2.5, record_every=10,
    )
    res = sim.run()
    e_c, e_e = np.linalg.norm(res.e_c, axis=1), np.linalg.norm(res.e_e_true, axis=1)
    assert e_c[-1] < 0.06 * e_c[0] and e_e[-1] < 0.003 * e_e[0]
    # Still decaying at the end, not stuck: the last second shrinks both errors.
    late = res.t >= res.t[-1] - 1.0
    assert e_c[late][-1] < 0.9 * e_c[late][0] and e_e[late][-1] < 0.9 * e_e[late][0]
    # The image-based e_e agrees with the true one as both vanish.
    assert np.linalg.norm(res.e_e[-1] - res.e_e_true[-1]) < 1e-2 * e_e[0]


def test_panda_image_estimator_converges(panda):
    gains = pb.Gains.create(7, K_xi=20.0, K_c=[40, 40, 40, 10, 10, 10], K_e=20.0, W_c=1.0, W_e=1.0, inertia_shaped=True)
    sim = build_run(panda, PANDA_Q0, estimator="image", gains=gains,
                    objective=pb.JointLimitObjective(panda), secondary_gain=1.0,
                    duration=1.5, dt=1e-3, record_every=10)
    res = sim.run()
    e_c, e_e = np.linalg.norm(res.e_c, axis=1), np.linalg.norm(res.e_e_true, axis=1)
    assert e_c[-1] < 1e-3 * e_c[0] and e_e[-1] < 1e-3 * e_e[0]


def test_gauss_newton_estimator_matches_exact_run(planar):
    kw = dict(optical_axis="-z", depth=0.81, duration=0.3, record_every=10)
    exact = build_run(planar, [0.35, 0.52, 0.35, 0.0], estimator="exact", **kw).run()
    refined = build_run(planar, [0.35, 0.52, 0.35, 0.0], estimator="image", iterations=8, **kw).run()
    assert np.allclose(exact.q, refined.q, atol=1e-9)
