"""Shared fixtures: the paper's planar arm, the Panda, generated chains.

Plain helpers and constants (``random_state``, ``build_run``, ``SQUARE``, ...) are in ``helpers.py``.
"""

from __future__ import annotations

import os

import helpers
import pytest

import pbvs_redundant as pb
from pbvs_redundant.chains import planar_chain_urdf, spatial_chain_urdf


@pytest.fixture(scope="session")
def planar():
    return pb.Robot.from_urdf(helpers.PLANAR_URDF, "camera", task_axes=["vx", "vy", "wz"])


@pytest.fixture(scope="session")
def panda():
    return pb.Robot.from_example_robot_data("panda", "panda_hand_tcp", locked_joints=helpers.PANDA_FINGERS)


@pytest.fixture(scope="session")
def planar6():
    return pb.Robot.from_urdf_string(planar_chain_urdf(6), "camera", task_axes=["vx", "vy", "wz"], name="planar6")


@pytest.fixture(scope="session")
def chain9():
    return pb.Robot.from_urdf_string(spatial_chain_urdf(9), "camera", name="chain9")


@pytest.fixture(scope="session", autouse=True)
def _compiled_kernels_in_the_cache():
    """Compile (or load) numba's kernels once, before any test: the command-line tests start
    fresh processes under a deadline, which must then load the cache, not compile into it
    (a minute on a clean clone). Runs Sim. I briefly in both loops (the compiled closed loop,
    and the sampled loop with its compiled pose fit)."""
    from pbvs_redundant.compiled.jit import AVAILABLE

    if not AVAILABLE:
        return
    from pbvs_redundant.experiments.build import simulate

    config = os.path.join(helpers.ROOT, "configs", "paper_sim1_obstacle.yaml")
    simulate(config, ["simulation.duration=0.01"])
    simulate(config, ["simulation.duration=0.01", "simulation.mode=sampled"])
