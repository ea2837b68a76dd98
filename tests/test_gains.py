"""Gains (gains.py): shapes, broadcasting, refusals, the weights W_c / W_e, and inertia shaping."""

import dataclasses

import numpy as np
import pytest
from helpers import random_state

import pbvs_redundant as pb


def test_scalars_broadcast_to_the_documented_shapes():
    gains = pb.Gains.create(7, K_xi=20.0, K_c=100.0, K_e=50.0, W_c=0.1, W_e=1.0)
    assert gains.velocity.shape == (7,) and np.all(gains.velocity == 20.0)
    assert gains.control.shape == (6,) and np.all(gains.control == 100.0)
    assert gains.estimation.shape == (6,) and np.all(gains.estimation == 50.0)
    assert gains.control_weight.shape == (2,) and np.all(gains.control_weight == 0.1)
    assert gains.estimation_weight.shape == (2,) and np.all(gains.estimation_weight == 1.0)
    assert gains.inertia_shaped is False


def test_the_paper_values_are_the_defaults():
    gains = pb.Gains.create(4)
    assert np.all(gains.velocity == 20.0) and np.all(gains.control == 100.0) and np.all(gains.estimation == 50.0)
    assert np.all(gains.control_weight == 0.1) and np.all(gains.estimation_weight == 1.0)


def test_diagonals_are_kept_in_order_and_weights_expand_to_six():
    gains = pb.Gains.create(
        3, K_xi=[1, 2, 3], K_c=[1, 2, 3, 4, 5, 6], K_e=[6, 5, 4, 3, 2, 1], W_c=[0.5, 2.0], W_e=[3.0, 0.25]
    )
    assert gains.velocity.tolist() == [1.0, 2.0, 3.0] and gains.velocity.dtype == float
    assert gains.control.tolist() == [1, 2, 3, 4, 5, 6] and gains.estimation.tolist() == [6, 5, 4, 3, 2, 1]
    # W = diag(w_p I_3, w_r I_3): position weight first, rotation weight second.
    assert gains.W_c.tolist() == [0.5, 0.5, 0.5, 2.0, 2.0, 2.0]
    assert gains.W_e.tolist() == [3.0, 3.0, 3.0, 0.25, 0.25, 0.25]


def test_a_one_entry_list_is_a_scalar_and_a_column_is_flattened():
    gains = pb.Gains.create(2, K_xi=[4.0], K_c=np.full((6, 1), 3.0))
    assert gains.velocity.tolist() == [4.0, 4.0] and gains.control.shape == (6,)


def test_gains_are_frozen():
    gains = pb.Gains.create(4)
    with pytest.raises(dataclasses.FrozenInstanceError):
        gains.velocity = np.ones(4)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        (dict(K_xi=[1, 0, 1, 1]), r"^K_xi: every entry must be positive \(positive definite gain\), got \[1.0, 0.0"),
        (dict(K_c=-1.0), r"^K_c: every entry must be positive .* got \[-1.0, -1.0"),
        (dict(K_e=[1, 1, 1, 1, 1, -1e-9]), "^K_e: every entry must be positive"),
        (dict(W_c=[0.1, 0.0]), r"^W_c: every entry must be positive .* got \[0.1, 0.0\]"),
        (dict(W_e=[1.0, np.nan]), r"^W_e: non-finite entries \[1.0, nan\]"),
        (dict(K_xi=np.inf), "^K_xi: non-finite entries"),
        (dict(K_xi=[1, 2, 3]), "^K_xi: expected a scalar or 4 numbers, got 3"),
        (dict(K_c=[1, 2, 3, 4, 5, 6, 7]), "^K_c: expected a scalar or 6 numbers, got 7"),
        (dict(W_e=[1, 2, 3]), "^W_e: expected a scalar or 2 numbers, got 3"),
        (dict(K_xi=[1, 2, 3, 4], inertia_shaped=True), "^K_xi: inertia-shaped damping K_xi = k M_e takes one scalar k"),
    ],
)
def test_refusals_name_the_gain_and_what_would_be_valid(kwargs, match):
    with pytest.raises(pb.GainError, match=match) as info:
        pb.Gains.create(4, **kwargs)
    assert isinstance(info.value, ValueError) and isinstance(info.value, pb.PbvsError)


def _torques(robot, gains, q, dq):
    ctrl = pb.PassivityController(robot, gains, pb.make_pose([0, 0, -0.81]), pb.ExactEstimator())
    state = robot.update(q, dq)
    out = ctrl.compute(state, pb.make_pose([0.02, -0.01, -0.8], [0, 0, 0.1]), pb.make_pose([0.01, 0, -0.8]))
    return state, out


def test_inertia_shaped_damping_is_k_times_the_extended_inertia(planar):
    """tau = ... - J_e^T K_xi xi_e with K_xi = k M_e: changing k by dk changes tau by
    -dk J_e^T M_e xi_e = -dk M (dq - q_d_dot), and nothing else."""
    q, dq = random_state(planar, 5, speed=0.5)
    state, low = _torques(planar, pb.Gains.create(4, K_xi=10.0, inertia_shaped=True), q, dq)
    _, high = _torques(planar, pb.Gains.create(4, K_xi=30.0, inertia_shaped=True), q, dq)
    ext = low.extended
    M_e = ext.extended_inertia(state)
    expected = -20.0 * ext.jacobian.T @ M_e @ low.velocity_error
    assert np.allclose(high.torque - low.torque, expected, atol=1e-9 * np.abs(expected).max())
    assert np.allclose(expected, -20.0 * state.M @ low.joint_velocity_error, atol=1e-9 * np.abs(expected).max())
    assert np.allclose(high.velocity_error, low.velocity_error)  # the gain damps xi_e, it does not define it


def test_constant_damping_is_the_diagonal_in_extended_coordinates(planar):
    """K_xi = diag(k): changing it by d changes tau by -J_e^T diag(d) xi_e."""
    q, dq = random_state(planar, 6, speed=0.5)
    _, low = _torques(planar, pb.Gains.create(4, K_xi=[10.0, 10.0, 10.0, 10.0]), q, dq)
    _, high = _torques(planar, pb.Gains.create(4, K_xi=[12.0, 15.0, 10.0, 30.0]), q, dq)
    expected = -low.extended.jacobian.T @ (np.array([2.0, 5.0, 0.0, 20.0]) * low.velocity_error)
    assert np.allclose(high.torque - low.torque, expected, atol=1e-9 * np.abs(expected).max())
