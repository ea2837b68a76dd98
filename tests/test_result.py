"""Result (simulation/result.py): access, metrics and extrema of a hand-built result, save/load."""

import math

import numpy as np
import pinocchio as pin
import pytest

import pbvs_redundant as pb
from pbvs_redundant import Result

T = np.array([0.0, 0.1, 0.2, 0.3, 0.4])
#: The reference pose g_d, turned so that the tracking error must be read in its frame.
REFERENCE = pb.make_pose([0.1, -0.2, 0.5], [0.0, 0.0, 0.7])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def hand_result(**metadata) -> Result:
    """Five samples with round numbers; the expected metrics below are worked out by hand."""
    k = np.arange(5.0)
    e_c = np.outer(1.0 - k / 4.0, [3.0, 4.0, 0.0, 0.0, 0.0, 0.0])  # |e_c| = 5, 3.75, 2.5, 1.25, 0
    e_e_true = np.outer(1.0 - k / 4.0, [0.0, 0.0, 0.6, 0.8, 0.0, 0.0])  # |e_e| = 1, ..., 0
    # g_co = g_d E_k with E_k = (Rz(0.1 k), (0.01 k, 0, 0)): tracking errors 0.01 k [m] and 0.1 k [rad].
    g_co = np.stack([(REFERENCE * pin.SE3(_rz(0.1 * i), np.array([0.01 * i, 0.0, 0.0]))).homogeneous for i in k])
    arrays = {
        "t": T,
        "q": np.outer(k, [0.1, 0.2, 0.3]),
        "dq": np.array([[0.0, 1.0, -2.5], [0.5, 0.0, 0.0], [1.0, 1.0, 1.0], [0.0, 0.0, 0.0], [0.2, 0.0, 0.1]]),
        "tau": np.array([[1.0, -7.0, 0.0], [2.0, 3.0, -4.0], [0.0, 0.0, 0.0], [-3.0, 1.0, 0.5], [0.0, 0.0, 1.0]]),
        "e_c": e_c,
        "e_e": e_e_true + 1e-3,
        "e_e_true": e_e_true,
        "xi_e": np.zeros((5, 3)),
        "xnd_dot": np.full((5, 1), 0.25),
        "xi_n": np.zeros((5, 1)),
        "V": np.array([1.0, 0.8, 0.85, 0.5, 0.4]),
        "dissipated": np.array([0.0, 0.2, 0.3, 0.55, 0.61]),
        "supplied": np.array([0.0, 0.0, 0.15, 0.05, 0.0]),
        "manipulability": np.array([0.3, 0.2, 0.25, 0.4, 0.5]),
        "condition_number": np.array([2.0, 5.0, 3.0, 4.0, 3.0]),
        "g_co": g_co,
        "min_obstacle_distance": np.array([0.3, 0.1, 0.2, 0.25, 0.3]),
        "joint_limit_distance": np.array([0.5, 0.4, -0.01, 0.2, 0.3]),
    }
    return Result(arrays, {"robot": "hand", "reference_pose": REFERENCE.homogeneous, **metadata})


def test_arrays_by_key_and_by_attribute():
    res = hand_result()
    assert res.q is res["q"] and res.t is res.arrays["t"]
    assert "V" in res and "nope" not in res and len(res) == 5
    assert set(res) == set(res.keys()) == set(res.arrays)
    with pytest.raises(KeyError, match=r"'nope' is not a recorded array; arrays: \['V', 'condition_number'"):
        res["nope"]
    with pytest.raises(AttributeError):
        res.nope  # noqa: B018
    assert res.complete and repr(res) == "Result(t = 0..0.4 s, 5 samples, status='complete')"


def test_an_unknown_status_is_refused():
    with pytest.raises(ValueError, match=r"status 'crashed' is not one of \('complete', 'diverged'"):
        Result({"t": T}, status="crashed")
    assert not Result({"t": T}, status="diverged").complete


def test_energy_residual_is_the_balance_of_the_storage():
    """V(t) - V(0) + int nu^T K nu - int supply: zero but for the last sample's 0.01 J."""
    assert np.allclose(hand_result().energy_residual, [0.0, 0.0, 0.0, 0.0, 0.01])
    assert hand_result().energy_residual.dtype == float


def test_tracking_errors_are_read_in_the_reference_frame():
    position, angle = hand_result().tracking_errors()
    assert np.allclose(position, 0.01 * np.arange(5), rtol=0, atol=1e-15)
    # atan2(sin, cos) of the rotation: exact at zero too (arccos of the trace gave ~2e-8 there)
    assert np.allclose(angle, 0.1 * np.arange(5), rtol=0, atol=1e-15)
    assert angle[0] == 0.0
    assert Result(hand_result().arrays).tracking_errors() is None  # no reference pose, no tracking error


def test_extrema_from_the_samples():
    ext = hand_result().run_extrema()
    assert ext["evaluations"] == 5 and ext["time"] == 0.4
    assert ext["max_joint_speed"] == 2.5 and ext["max_control_error"] == 5.0
    assert ext["max_estimation_error"] == pytest.approx(1.0)
    assert ext["min_manipulability"] == 0.2 and ext["max_condition_number"] == 5.0
    assert ext["max_V_increase"] == pytest.approx(0.05)
    assert ext["energy_balance_residual"] == pytest.approx(0.01)
    assert ext["max_joint_torques"] == [3.0, 7.0, 4.0]
    assert ext["max_tracking_error"] == pytest.approx(0.04) and ext["max_tracking_rotation_error"] == pytest.approx(0.4)
    assert ext["min_obstacle_distance"] == 0.1 and ext["min_joint_limit_distance"] == -0.01


def test_metrics_of_the_hand_built_result():
    m = hand_result(wall_time=1.5).metrics(after=0.25)
    assert (m["status"], m["samples"], m["final_time"], m["simulated_time"]) == ("complete", 5, 0.4, 0.4)
    assert m["no_motion"] is False
    assert m["final_control_error"] == 0.0 and m["max_control_error"] == 5.0
    assert m["final_estimation_error"] == pytest.approx(1e-3 * math.sqrt(6))
    assert m["final_null_space_velocity"] == 0.25 and m["final_velocity_error"] == 0.0
    assert m["V0"] == 1.0 and m["max_V_increase"] == pytest.approx(0.05)
    # Relative to the largest energy of the balance: V(0) = 1 J here.
    assert m["relative_energy_balance_residual"] == pytest.approx(0.01)
    assert m["min_manipulability"] == 0.2 and m["final_manipulability"] == 0.5
    assert m["max_torque"] == 7.0 and m["max_joint_speed"] == 2.5 and m["max_condition_number"] == 5.0
    assert m["max_control_error_after_0.25s"] == 1.25  # samples at t = 0.3, 0.4
    assert m["rms_tracking_error"] == pytest.approx(0.01 * math.sqrt(np.mean(np.arange(5.0) ** 2)))
    assert m["final_tracking_rotation_error"] == pytest.approx(0.4)
    assert m["min_obstacle_distance"] == 0.1 and m["min_joint_limit_distance"] == -0.01
    assert m["wall_time"] == 1.5 and "message" not in m


def test_the_relative_residual_scales_by_the_energy_that_flowed_when_V0_is_small():
    res = hand_result()
    res.arrays["V"] = res["V"] - 1.0 + 1e-12  # V(0) ~ 0; the dissipated 0.61 J is now the largest
    res.arrays["dissipated"] = res["dissipated"] + 1.0  # shifts every residual by 1 J
    m = res.metrics()
    assert m["energy_balance_residual"] == pytest.approx(1.01)
    assert m["relative_energy_balance_residual"] == pytest.approx(1.01 / 1.61)


def test_stored_extrema_override_the_samples_and_decode_nan_and_inf():
    """The loops track extrema over every step; JSON stores NaN as None and inf as "inf"."""
    stored = {
        "evaluations": 40.0,
        "time": 0.41,
        "max_control_error": 9.0,
        "min_manipulability": None,
        "max_condition_number": "inf",
        "max_joint_torques": [1.0, None, "-inf"],
    }
    res = hand_result(extrema=stored)
    ext = res.run_extrema()
    assert ext["evaluations"] == 40 and isinstance(ext["evaluations"], int)
    assert math.isnan(ext["min_manipulability"]) and ext["max_condition_number"] == math.inf
    assert ext["max_joint_torques"][0] == 1.0 and math.isnan(ext["max_joint_torques"][1])
    assert ext["max_joint_torques"][2] == -math.inf
    m = res.metrics()
    assert m["max_control_error"] == 9.0 and m["simulated_time"] == 0.41  # not the samples' 5.0 and 0.4
    assert m["final_control_error"] == 0.0  # final values are the last sample's
    assert m["max_torque"] == 1.0  # the largest known torque, NaN ignored


def test_a_result_without_samples_has_nan_metrics_and_no_motion():
    empty = Result(
        {key: value[:0] for key, value in hand_result().arrays.items()},
        status="singular",
        message="cond(J_b) too large at t = 0",
    )
    m = empty.metrics()
    assert m["samples"] == 0 and m["no_motion"] is True and m["simulated_time"] == 0.0
    for key in ("final_control_error", "V0", "max_control_error", "final_manipulability", "max_torque"):
        assert math.isnan(m[key]), key
    assert m["status"] == "singular" and m["message"] == "cond(J_b) too large at t = 0"
    assert empty.energy_residual.shape == (0,)


def test_no_motion_is_about_the_first_step_not_the_samples():
    moved = hand_result(extrema={"evaluations": 3, "time": 0.003})
    assert moved.no_motion is False
    assert hand_result(extrema={"evaluations": 1, "time": 0.0}).no_motion is True
    assert hand_result(extrema={"evaluations": 0}).no_motion is True


def test_save_and_load_keep_arrays_status_metadata_and_metrics(tmp_path):
    res = hand_result(
        gains=np.array([1.0, 2.0]),
        dt=np.float64(1e-3),
        steps=np.int64(400),
        extrema={"evaluations": 5, "time": 0.4, "max_control_error": None, "max_condition_number": "inf"},
    )
    res.status, res.message = "interrupted", "interrupted at t = 0.4000 s"
    assert res.save(tmp_path / "run") == str(tmp_path / "run")
    back = Result.load(tmp_path / "run")
    assert sorted(back.keys()) == sorted(res.keys())
    for key in res.keys():
        assert back[key].dtype == res[key].dtype and np.array_equal(back[key], res[key]), key
    assert (back.status, back.message) == ("interrupted", "interrupted at t = 0.4000 s")
    # numpy values in the metadata come back as JSON numbers and lists
    assert back.metadata["gains"] == [1.0, 2.0] and back.metadata["dt"] == 1e-3 and back.metadata["steps"] == 400
    assert back.metadata["reference_pose"] == REFERENCE.homogeneous.tolist()
    before, after = res.metrics(), back.metrics()
    assert before.keys() == after.keys()
    for key, value in before.items():
        same = value == after[key] or (isinstance(value, float) and math.isnan(value) and math.isnan(after[key]))
        assert same, (key, value, after[key])
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == ["result.json", "result.npz"]


def test_save_replaces_an_older_result_in_the_same_folder(tmp_path):
    hand_result().save(tmp_path)
    shorter = Result({"t": T[:2], "V": np.ones(2)}, {"robot": "second"}, "diverged", "diverged at t = 0.1 s")
    shorter.save(tmp_path)
    back = Result.load(tmp_path)
    assert sorted(back.keys()) == ["V", "t"] and back.metadata == {"robot": "second"} and back.status == "diverged"
