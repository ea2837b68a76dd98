"""The simulation loop: recording, Lie-group integration, divergence and bad input."""

import numpy as np
import pytest
from helpers import PANDA_Q0, PAPER_K_C, SQUARE, build_run

import pbvs_redundant as pb


def test_records_every_required_array(planar):
    sim = build_run(planar, [0.35, 0.52, 0.35, 0.0], optical_axis="-z", depth=0.81, estimator="image",
                    duration=0.05, record_every=5, obstacles=[pb.Wall([0, 1.5, 0], [0, -1, 0])])
    res = sim.run()
    n = len(res.t)
    assert n == 11 and np.isclose(res.t[-1], 0.05)
    for key, shape in {
        "q": (4,), "dq": (4,), "tau": (4,), "e_c": (6,), "e_e": (6,), "xi_e": (4,), "xnd_dot": (1,),
        "xi_n": (1,), "V": (), "dissipation": (), "dissipated": (), "supply": (), "manipulability": (),
        "g_co": (4, 4), "g_co_est": (4, 4), "features": (4, 2), "features_est": (4, 2),
        "min_obstacle_distance": (),
    }.items():
        assert res[key].shape == (n, *shape), key
    assert res.complete and res.metrics()["samples"] == n
    assert np.allclose(res.g_co[:, 3, :], [0, 0, 0, 1])


def test_result_round_trip(planar, tmp_path):
    res = build_run(planar, [0.35, 0.52, 0.35, 0.0], optical_axis="-z", depth=0.81, duration=0.02).run()
    res.save(tmp_path / "run")
    back = pb.Result.load(tmp_path / "run")
    assert back.status == "complete" and set(back.keys()) == set(res.keys())
    assert np.array_equal(back["q"], res.q) and back.metadata["robot"] == "planar4"
    assert not list((tmp_path / "run").glob(".*partial"))


def test_divergence_stops_with_advice_and_keeps_the_prefix(panda):
    """The paper's planar gains on the Panda at dt = 1 ms: stiff modes blow up RK4 (NOTES)."""
    gains = pb.Gains.create(7, K_xi=20.0, K_c=PAPER_K_C, K_e=50.0, W_c=0.1, W_e=1.0)
    sim = build_run(panda, PANDA_Q0, gains=gains, duration=2.0, dt=1e-2)
    with pytest.raises(pb.DivergenceError, match=r"diverged at t = .* reduce simulation.dt") as info:
        sim.run()
    partial = info.value.result
    assert partial is not None and partial.status == "diverged" and 0 < len(partial.t) < 201
    assert np.all(np.isfinite(partial.q))


@pytest.mark.parametrize(
    "kwargs, error, match",
    [
        (dict(dt=0.0), pb.StateError, "dt must be a positive"),
        (dict(dt=2.0, duration=1.0), pb.StateError, "larger than the duration"),
        (dict(duration=np.nan), pb.StateError, "duration must be a positive"),
        (dict(record_every=0), pb.StateError, "record_every must be a positive integer"),
        (dict(q0=[0.1, 0.2]), pb.StateError, "q0 must have 4 entries"),
        (dict(dq0=[0, 0, np.inf, 0]), pb.StateError, "dq0 has non-finite entries"),
    ],
)
def test_bad_simulation_input(planar, kwargs, error, match):
    q0 = kwargs.pop("q0", [0.35, 0.52, 0.35, 0.0])
    with pytest.raises(error, match=match):
        build_run(planar, q0, optical_axis="-z", depth=0.81, **kwargs)


def test_target_behind_camera_and_out_of_plane_errors(planar):
    cam = pb.PinholeCamera(0.01, "-z")
    gains = pb.Gains.create(4)
    ctrl = pb.PassivityController(planar, gains, pb.make_pose([0, 0, -0.81]), pb.ExactEstimator())
    q0 = [0.35, 0.52, 0.35, 0.0]
    with pytest.raises(pb.CameraError, match="behind the camera"):
        pb.Simulation(planar, ctrl, cam, SQUARE, q0, pb.make_pose([0, 0, 0.81]))
    with pytest.raises(pb.ModelError, match="along the dropped axis vz"):
        pb.Simulation(planar, ctrl, cam, SQUARE, q0, pb.make_pose([0, 0, -0.7]))
    with pytest.raises(pb.ModelError, match="initial estimate .* dropped axis wx"):
        pb.Simulation(planar, ctrl, cam, SQUARE, q0, pb.make_pose([0, 0, -0.81]),
                      pb.make_pose([0, 0, -0.81], [0.1, 0, 0]))


def test_secondary_objective_changes_only_the_null_space(planar):
    """Same primary errors with and without K_2nd (decoupled null space, exact estimator)."""
    kw = dict(optical_axis="-z", depth=0.81, duration=0.3, record_every=10)
    objective = pb.PostureObjective(planar, [1.39, -1.57, -0.87, 0.0])
    a = build_run(planar, [0.35, 0.52, 0.35, 0.0], objective=objective, secondary_gain=0.0, **kw).run()
    b = build_run(planar, [0.35, 0.52, 0.35, 0.0], objective=objective, secondary_gain=2.0, **kw).run()
    assert not np.allclose(a.q, b.q, atol=1e-3)
    assert np.allclose(a.e_c, b.e_c, atol=2e-3 * np.abs(a.e_c).max())


def test_near_singularity_warns_once_then_stops_past_the_limit(planar):
    """cond(J_b) is recorded every step; a warning once past the warning level, with the time
    and the value; past the controller's limit the run stops with the prefix kept."""
    sim = build_run(planar, [0.35, 0.52, 0.35, 0.0], optical_axis="-z", depth=0.81, duration=0.05,
                    condition_warning=2.0)
    with pytest.warns(pb.SingularityWarning, match=r"near a singularity at t = 0.0000 s: cond\(J_b\) = "):
        res = sim.run()
    assert len(res.metadata["warnings"]) == 1 and np.all(res.condition_number > 2.0)
    sim.controller.condition_limit = float(np.max(res.condition_number)) * 0.999
    with pytest.raises(pb.SingularityError, match="exceeds the limit") as info, pytest.warns(pb.SingularityWarning):
        sim.run()
    assert info.value.result.status == "singular"


@pytest.mark.parametrize("mode", ["continuous", "sampled"])
def test_interrupt_keeps_the_recorded_prefix_in_both_modes(planar, mode):
    def disturbance(t):
        if t > 0.02:
            raise KeyboardInterrupt
        return np.zeros(4)

    extra = dict(mode="sampled", control_period=2e-3, camera_rate=500.0) if mode == "sampled" else {}
    sim = build_run(planar, [0.35, 0.52, 0.35, 0.0], optical_axis="-z", depth=0.81, estimator="image",
                    duration=0.1, disturbance=disturbance, **extra)
    with pytest.raises(KeyboardInterrupt) as info:
        sim.run()
    partial = info.value.result
    assert partial.status == "interrupted" and 0 < partial.t[-1] <= 0.03
