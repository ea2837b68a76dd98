"""The storage function (27): V(t) - V(0) + int nu^T K nu = int supply, to integration accuracy."""

import numpy as np
import pytest
from helpers import PANDA_Q0, build_run

import pbvs_redundant as pb

PLANAR_Q0 = [0.35, 0.52, 0.35, 0.0]
PLANAR_REF = [1.39, -1.57, -0.87, 0.0]


def _check_identity(result, tol=1e-6):
    V0 = result.V[0]
    residual = np.max(np.abs(result.energy_residual)) / V0
    assert residual <= tol, f"energy balance residual {residual:.3g} V(0)"
    return residual


def _check_monotone(result):
    assert np.max(np.diff(result.V)) <= 1e-12 * result.V[0], "V increased with w = 0"


@pytest.mark.parametrize("null_space", ["dynamic", "svd"])
def test_planar_identity_and_monotone_storage(planar, null_space):
    sim = build_run(
        planar, PLANAR_Q0, optical_axis="-z", depth=0.81, null_space=null_space,
        objective=pb.PostureObjective(planar, PLANAR_REF), secondary_gain=2.0, duration=1.0,
    )
    res = sim.run()
    _check_identity(res)
    _check_monotone(res)
    assert res.dissipated[-1] > 0.1 * res.V[0]


@pytest.mark.parametrize("null_space", ["dynamic", "svd"])
def test_panda_identity_and_monotone_storage(panda, null_space):
    gains = pb.Gains.create(7, K_xi=10.0, K_c=[40, 40, 40, 10, 10, 10], K_e=20.0, W_c=1.0, W_e=1.0)
    sim = build_run(
        panda, PANDA_Q0, null_space=null_space, gains=gains,
        objective=pb.JointLimitObjective(panda, margin=0.3), secondary_gain=1.0,
        duration=0.25, dt=2.5e-4,
    )
    res = sim.run()
    _check_identity(res)
    _check_monotone(res)


def test_panda_inertia_shaped_damping_keeps_the_identity(panda):
    gains = pb.Gains.create(7, K_xi=20.0, K_c=[40, 40, 40, 10, 10, 10], K_e=20.0, W_c=1.0, W_e=1.0, inertia_shaped=True)
    sim = build_run(panda, PANDA_Q0, gains=gains, objective=pb.ManipulabilityObjective(panda),
                    secondary_gain=0.5, duration=0.25, dt=5e-4)
    res = sim.run()
    _check_identity(res)
    _check_monotone(res)


def test_identity_with_disturbance_and_moving_target(planar):
    """With w != 0 the balance still closes once the supply u^T w is counted (Lemma 1).

    A smooth motion (circle): a line that stops has a velocity jump, and RK4 loses its order
    on the step that straddles it (residual ~1e-6 V(0) there instead of ~1e-8).
    """
    motion = pb.CircleMotion(0.1, 2.0, spin=[0, 0, 0.5])
    sim = build_run(
        planar, PLANAR_Q0, optical_axis="-z", depth=0.81, motion=motion,
        disturbance=lambda t: np.array([3.0, -2.0, 1.0, 0.5]) * np.sin(5 * t),
        objective=pb.PostureObjective(planar, PLANAR_REF), secondary_gain=2.0, duration=1.0,
    )
    res = sim.run()
    assert np.max(np.abs(res.supplied)) > 0.01 * res.V[0]  # the supply really acts
    _check_identity(res)


def test_continuous_joints_keep_the_identity():
    robot = pb.Robot.from_example_robot_data("kinova", "j2s6s200_end_effector")
    q0 = robot.check_configuration([0.3, 3.6, 1.4, -1.0, 1.2, 0.4])
    # The wrist inertias are tiny (eig(M) down to 8e-4 kg m^2): inertia-shaped damping keeps
    # the damping bandwidth at k = 20 rad/s in every direction.
    gains = pb.Gains.create(6, K_xi=20.0, K_c=[40, 40, 40, 10, 10, 10], K_e=20.0, W_c=1.0, W_e=1.0, inertia_shaped=True)
    sim = build_run(robot, q0, gains=gains, duration=0.3, dt=5e-4)
    res = sim.run()
    _check_identity(res)
    assert np.allclose(np.linalg.norm(res.q[:, [0, 1]], axis=1), 1.0)  # (cos, sin) stays on the circle
