"""ControlOutput (control/output.py): the packed array, its layout, the field views, from_fields."""

import math

import numpy as np
import pytest
from helpers import random_state

from pbvs_redundant.control.extended_space import extended_task_space
from pbvs_redundant.control.output import ControlOutput

VECTORS_6 = ("estimator_input", "estimate_velocity", "control_error", "estimation_error")
VECTORS_N = (
    "torque",
    "velocity_error",
    "desired_velocity",
    "desired_acceleration",
    "desired_joint_velocity",
    "joint_velocity_error",
)
#: Vectors stored past the head (not recorded per sample): q_d_ddot, which the adaptive law reads.
VECTORS_N_UNRECORDED = ("desired_joint_acceleration",)
SCALARS = ("dissipation", "kinetic_storage", "control_storage", "objective_value")


@pytest.fixture(scope="module")
def step(planar6):
    """A state of the planar six-link arm (n = 6, m = 3, r = 3), its extended space, and fields
    whose every entry is a different number."""
    q, dq = random_state(planar6, 8)
    state = planar6.update(q, dq)
    ext = extended_task_space(state, planar6.axes, "dynamic")
    n = planar6.n
    fields, start = {}, 1.0
    for name in VECTORS_6 + VECTORS_N + VECTORS_N_UNRECORDED:
        size = 6 if name in VECTORS_6 else n
        fields[name] = start + np.arange(size)
        start += 100.0
    for name in SCALARS:
        fields[name] = start
        start += 1.0
    return state, ext, fields


def test_fields_read_back_what_was_packed(step):
    _, ext, fields = step
    out = ControlOutput.from_fields(extended=ext, **fields)
    assert (out.n, out.m) == (6, 3) and out.packed.shape == (ControlOutput.size(6, 3),)
    for name, value in fields.items():
        got = getattr(out, name)
        if np.ndim(value):
            assert isinstance(got, np.ndarray) and np.array_equal(got, value), name
        else:
            assert isinstance(got, float) and got == value, name
    # The null-space parts are the tails of x_ed_dot and xi_e (the last r = 3 entries).
    assert np.array_equal(out.null_space_velocity, fields["desired_velocity"][3:])
    assert np.array_equal(out.null_space_velocity_error, fields["velocity_error"][3:])
    assert out.extended is ext


def test_manipulability_and_condition_number_follow_from_the_singular_values(step):
    _, ext, fields = step
    s = ext.singular_values
    out = ControlOutput.from_fields(extended=ext, **fields)
    assert out.manipulability == pytest.approx(s[0] * s[1] * s[2], rel=1e-14)
    assert out.condition_number == pytest.approx(s.max() / s.min(), rel=1e-14)
    given = ControlOutput.from_fields(extended=ext, manipulability=0.5, condition_number=7.0, **fields)
    assert (given.manipulability, given.condition_number) == (0.5, 7.0)
    singular = ext._replace(singular_values=np.array([2.0, 1.0, 0.0]))
    assert ControlOutput.from_fields(extended=singular, **fields).condition_number == math.inf


def test_values_given_for_the_null_space_tails_are_not_stored(step):
    _, ext, fields = step
    out = ControlOutput.from_fields(extended=ext, null_space_velocity=np.full(3, -9.0), **fields)
    assert np.array_equal(out.null_space_velocity, fields["desired_velocity"][3:])


def test_a_missing_field_is_named(step):
    _, ext, fields = step
    partial = {k: v for k, v in fields.items() if k != "control_storage"}
    with pytest.raises(TypeError, match="ControlOutput.from_fields is missing 'control_storage'"):
        ControlOutput.from_fields(extended=ext, **partial)


def test_array_fields_are_views_of_the_packed_array(step):
    _, ext, fields = step
    out = ControlOutput.from_fields(extended=ext, **fields)
    torque = out.torque
    assert np.shares_memory(torque, out.packed)
    out.packed[:] = 0.0
    assert np.all(torque == 0.0) and out.dissipation == 0.0


def test_the_layout_tiles_the_packed_array(step):
    """Every stored quantity has its own slice; together they cover [0, size) once, the
    vectors and scalars first (the head a recorder copies)."""
    lay = ControlOutput.layout(6, 3)
    stored = {
        k: v for k, v in lay.items() if k not in ("size", "head", "null_space_velocity", "null_space_velocity_error")
    }
    spans = sorted((a, b) for a, b, _ in stored.values())
    assert spans[0][0] == 0 and spans[-1][1] == lay["size"][1] == ControlOutput.size(6, 3)
    assert all(prev[1] == nxt[0] for prev, nxt in zip(spans[:-1], spans[1:], strict=True))  # contiguous, no overlap
    for name, (a, b, shape) in stored.items():
        assert b - a == (1 if shape is None else int(np.prod(shape))), name
    head = lay["head"][1]
    for name in VECTORS_6 + VECTORS_N + SCALARS + ("manipulability", "condition_number"):
        assert lay[name][1] <= head, name
    for name in VECTORS_N_UNRECORDED:
        assert lay[name][0] >= head, name
    assert lay["jacobian"][2] == (6, 6) and lay["basis"][2] == (3, 6) and lay["singular_values"][2] == (3,)
    assert ControlOutput.layout(6, 3) is ControlOutput.layout(6, 3)  # built once per (n, m)
    assert ControlOutput.size(7, 6) != ControlOutput.size(6, 3)


def test_the_extended_space_is_rebuilt_from_the_packed_array(step):
    """A recorder or the compiled step hands over only ``packed``: J_e, J_e^-1, Z and their rates
    come back, and d/dt J_e^-1 = -J_e^-1 J_e_dot J_e^-1 (16) matches the analytic one."""
    _, ext, fields = step
    packed = ControlOutput.from_fields(extended=ext, **fields).packed.copy()
    back = ControlOutput(packed, 6, 3).extended
    for name in ("jacobian", "jacobian_rate", "inverse", "basis", "basis_rate", "singular_values"):
        assert np.array_equal(getattr(back, name), getattr(ext, name)), name
    assert back.m == 3
    assert np.allclose(back.inverse_rate, ext.inverse_rate, atol=1e-10 * np.abs(ext.inverse_rate).max())


def test_pending_null_space_rows_are_formed_from_M_and_C(step):
    """With ``rate_pending`` set, the J_n_dot rows are formed on demand from M and C in
    ``packed`` (dynamic J_n, r > 1); they equal the analytic rate."""
    state, ext, fields = step
    lay = ControlOutput.layout(6, 3)
    packed = ControlOutput.from_fields(extended=ext, **fields).packed.copy()
    a, b, _ = lay["jacobian_rate"]
    packed[a:b].reshape(6, 6)[3:] = np.nan  # the step leaves these rows out
    packed[lay["inertia"][0] : lay["inertia"][1]] = state.M.reshape(-1)
    packed[lay["coriolis"][0] : lay["coriolis"][1]] = state.C.reshape(-1)
    packed[lay["rate_pending"][0]] = 1.0
    back = ControlOutput(packed, 6, 3).extended
    scale = np.abs(ext.jacobian_rate).max()
    assert np.allclose(back.jacobian_rate, ext.jacobian_rate, rtol=0, atol=1e-12 * scale)
    assert np.all(np.isnan(packed[a:b].reshape(6, 6)[3:]))  # formed in a copy, packed untouched


def test_wrap_is_the_constructor_with_the_layout_at_hand(step):
    _, ext, fields = step
    packed = ControlOutput.from_fields(extended=ext, **fields).packed
    out = ControlOutput.wrap(packed, 6, 3, ControlOutput.layout(6, 3))
    assert out.packed is packed and np.array_equal(out.torque, fields["torque"])
    assert out._asdict().keys() == set(ControlOutput._fields)
    assert repr(out).startswith("ControlOutput(n=6, m=3, torque=[")
