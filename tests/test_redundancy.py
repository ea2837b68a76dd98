"""Degrees of redundancy r = 0 (non-redundant, reference [4]) and r = 3, in the plane and in 3D."""

import numpy as np
import pytest
from helpers import build_run

import pbvs_redundant as pb

SPATIAL_GAINS = dict(K_xi=20.0, K_c=[40, 40, 40, 10, 10, 10], K_e=20.0, W_c=1.0, W_e=1.0, inertia_shaped=True)


def _norm(a):
    return np.linalg.norm(a, axis=1)


def _check(res, tol_identity=1e-6, shrink=1e-2):
    residual = np.max(np.abs(res.energy_residual)) / res.V[0]
    assert residual <= tol_identity, f"energy residual {residual:.3g} V(0)"
    assert np.max(np.diff(res.V)) <= 1e-12 * res.V[0]
    for key in ["e_c", "e_e_true"]:
        e = _norm(res[key])
        assert e[-1] <= shrink * e[0], f"{key} went from {e[0]:.3g} to {e[-1]:.3g}"
    return residual


def test_ur5_without_redundancy():
    robot = pb.Robot.from_example_robot_data("ur5", "tool0")
    assert robot.r == 0
    sim = build_run(
        robot,
        [0.3, -1.2, 1.4, -1.5, -1.4, 0.2],
        gains=pb.Gains.create(6, **SPATIAL_GAINS),
        duration=1.2,
        dt=5e-4,
        record_every=10,
    )
    res = sim.run()
    _check(res)
    assert res.xnd_dot.shape == (len(res.t), 0)


@pytest.mark.parametrize("null_space", ["dynamic", "svd"])
def test_planar_six_links_r3(planar6, null_space):
    assert planar6.r == 3
    sim = build_run(
        planar6,
        [0.3, 0.4, 0.3, 0.4, 0.3, 0.2],
        optical_axis="-z",
        null_space=null_space,
        gains=pb.Gains.create(
            6, K_xi=20.0, K_c=[200, 200, 100, 100, 100, 200], K_e=50.0, W_c=0.1, W_e=1.0, inertia_shaped=True
        ),
        objective=pb.PostureObjective(planar6, [0.6, 0.1, 0.6, 0.1, 0.6, 0.0]),
        secondary_gain=1.0,
        duration=2.0,
        dt=1e-3,
        record_every=10,
    )
    res = sim.run()
    _check(res, shrink=2e-2)
    # The null-space motion acts and settles: the posture objective improves.
    assert res.objective[-1] > res.objective[0]
    assert np.linalg.norm(res.xi_n[-1]) < 1e-2 * np.max(np.linalg.norm(res.xi_n, axis=1))


def test_spatial_chain_nine_joints_r3(chain9):
    assert chain9.r == 3
    sim = build_run(
        chain9,
        [0.2, 0.3, -0.2, 0.4, 0.3, -0.3, 0.5, 0.2, 0.1],
        gains=pb.Gains.create(9, **SPATIAL_GAINS),
        objective=pb.PostureObjective(chain9, [0.4, 0.1, 0.0, 0.6, 0.1, -0.5, 0.3, 0.4, 0.0]),
        secondary_gain=1.0,
        duration=1.2,
        dt=5e-4,
        record_every=10,
    )
    res = sim.run()
    _check(res)
    assert res.objective[-1] > res.objective[0]
