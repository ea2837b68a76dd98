"""Plain test helpers and constants: paths, the paper's gains, the Panda's start, a state sampler, a run builder.

Fixtures live in ``conftest.py``; everything a test imports by name lives here.
"""

from __future__ import annotations

import os

import numpy as np
import pinocchio as pin

import pbvs_redundant as pb

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
PLANAR_URDF = os.path.join(ROOT, "urdf", "planar4.urdf")
SQUARE = [[0.05, 0.05, 0.0], [-0.05, 0.05, 0.0], [-0.05, -0.05, 0.0], [0.05, -0.05, 0.0]]
PAPER_K_C = np.array([2, 2, 1, 1, 1, 2]) * 100.0
PANDA_Q0 = np.array([0.0, -0.785, 0.0, -2.356, 0.0, 1.571, 0.785])
PANDA_FINGERS = ["panda_finger_joint1", "panda_finger_joint2"]


def random_state(robot, seed=0, speed=1.0):
    rng = np.random.default_rng(seed)
    q = pin.integrate(robot.model, pin.neutral(robot.model), rng.uniform(-1.5, 1.5, robot.nv))
    dq = speed * rng.standard_normal(robot.nv)
    return q, dq


def build_run(
    robot,
    q0,
    *,
    optical_axis="+z",
    depth=0.5,
    estimator="exact",
    null_space="dynamic",
    objective=None,
    secondary_gain=0.0,
    gains=None,
    object_offset=(0.02, -0.015, 0.01, 0.0, 0.0, 0.15),
    estimate_offset=(0.01, 0.01, 0.0, 0.0, 0.0, 0.05),
    duration=0.5,
    dt=1e-3,
    **kwargs,
):
    """A Simulation of ``robot`` holding a square target at ``depth`` along the optical axis."""
    sign = 1.0 if optical_axis == "+z" else -1.0
    camera = pb.PinholeCamera(0.01, optical_axis)
    reference = pb.make_pose([0, 0, sign * depth])
    planar_task = robot.m == 3
    o = np.array(object_offset, dtype=float)
    e = np.array(estimate_offset, dtype=float)
    if planar_task:  # keep initial errors in the task plane
        o[[2, 3, 4]] = 0.0
        e[[2, 3, 4]] = 0.0
    obj = pb.make_pose([o[0], o[1], sign * depth + o[2]], o[3:])
    est = pb.make_pose([e[0], e[1], sign * depth + e[2]], e[3:])
    if gains is None:
        gains = pb.Gains.create(robot.n, K_xi=20.0, K_c=PAPER_K_C, K_e=50.0, W_c=0.1, W_e=1.0)
    if estimator == "exact":
        estimator_obj = pb.ExactEstimator()
    else:
        estimator_obj = pb.ImageEstimator(camera, SQUARE, iterations=kwargs.pop("iterations", 0))
    controller = pb.PassivityController(robot, gains, reference, estimator_obj, null_space, objective, secondary_gain)
    return pb.Simulation(robot, controller, camera, SQUARE, q0, obj, est, duration=duration, dt=dt, **kwargs)
