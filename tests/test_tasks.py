import numpy as np
import pinocchio as pin
import pytest
from helpers import PANDA_FINGERS, random_state

import pbvs_redundant as pb
from pbvs_redundant.tasks import manipulability


def _fd_gradient(robot, f, q, eps=1e-6):
    g = np.empty(robot.nv)
    for i in range(robot.nv):
        e = np.zeros(robot.nv)
        e[i] = eps
        g[i] = (f(pin.integrate(robot.model, q, e)) - f(pin.integrate(robot.model, q, -e))) / (2 * eps)
    return g


@pytest.fixture(scope="module")
def kinova():
    return pb.Robot.from_example_robot_data("kinova", "j2s6s200_end_effector", task_axes=None)


@pytest.fixture(scope="module")
def rail():
    return pb.Robot.from_example_robot_data("panda", "panda_hand_tcp", locked_joints=PANDA_FINGERS, base_joint="px")


@pytest.mark.parametrize("robot_name", ["planar", "panda", "planar6", "chain9", "kinova", "rail"])
def test_manipulability_gradient_matches_finite_difference(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    obj = pb.ManipulabilityObjective(robot)
    for seed in range(3):
        q, dq = random_state(robot, 20 + seed)
        h = obj.gradient(robot.update(q, dq))
        fd = _fd_gradient(robot, lambda x: manipulability(robot.frame_jacobian(x)[robot.axes]), q)
        assert np.allclose(h, fd, atol=1e-7 * max(1.0, np.abs(fd).max()))


@pytest.mark.parametrize("robot_name", ["planar", "panda", "chain9"])
def test_gradient_rates_match_finite_difference(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    q, dq = random_state(robot, 30)
    limits = pb.JointLimitObjective(robot, margin=0.4)
    for obj in [pb.ManipulabilityObjective(robot), limits, pb.PostureObjective(robot, robot.neutral())]:
        s = robot.update(q, dq)
        rate = obj.gradient_rate(s, obj.gradient(s))
        eps = 1e-6
        fd = (
            obj.gradient_at(pin.integrate(robot.model, q, eps * dq))
            - obj.gradient_at(pin.integrate(robot.model, q, -eps * dq))
        ) / (2 * eps)
        assert np.allclose(rate, fd, atol=1e-6 * max(1.0, np.abs(fd).max())), obj.name


def test_joint_limit_potential_gradient_and_shape(panda):
    obj = pb.JointLimitObjective(panda, margin=0.2)
    lo, hi = obj.lower, obj.upper
    mid = 0.5 * (lo + hi)
    s = panda.update(mid, np.zeros(7))
    assert obj.value(s) == 0.0 and np.allclose(obj.gradient(s), 0.0)
    near = mid.copy()
    near[3] = hi[3] - 0.05 * (hi[3] - lo[3])
    h = obj.gradient(panda.update(near, np.zeros(7)))
    assert h[3] < 0 and np.count_nonzero(h) == 1  # pushes joint 4 away from its upper limit
    fd = _fd_gradient(panda, lambda x: obj.value(panda.update(x, np.zeros(7))), near)
    assert np.allclose(h, fd, atol=1e-6)


def test_posture_gradient_is_reference_minus_q(planar):
    ref = np.array([1.39, -1.57, -0.87, 0.0])
    obj = pb.PostureObjective(planar, ref)
    q = np.array([0.35, 0.52, 0.35, 0.0])
    assert np.allclose(obj.gradient(planar.update(q, np.zeros(4))), ref - q)


def test_custom_objective_by_value_and_gradient(planar):
    ref = np.array([0.2, 0.1, -0.3, 0.4])
    by_value = pb.CustomObjective(planar, value=lambda q: -0.5 * np.sum((q - ref) ** 2))
    by_grad = pb.CustomObjective(planar, gradient=lambda q: ref - q, hessian=lambda q: -np.eye(4))
    q, dq = random_state(planar, 3)
    s = planar.update(q, dq)
    assert np.allclose(by_value.gradient(s), ref - q, atol=1e-8)
    assert np.allclose(by_grad.gradient_rate(s, by_grad.gradient(s)), -dq)
    assert np.allclose(by_value.gradient_rate(s, by_value.gradient(s)), -dq, atol=1e-4)  # nested differences
