"""Property-based tests of the config loader: valid configs load; any mutation is either
valid or rejected with a ConfigError that names a key -- never another exception."""

from __future__ import annotations

import copy

import numpy as np
from helpers import PLANAR_URDF
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from pbvs_redundant.exceptions import ConfigError
from pbvs_redundant.experiments.config import validate_config

BASE = {
    "name": "prop",
    "robot": {"urdf": PLANAR_URDF, "camera_frame": "camera", "task_axes": ["vx", "vy", "wz"],
              "q0": [0.35, 0.52, 0.35, 0.0]},
    "camera": {"focal_length": 0.01, "optical_axis": "-z"},
    "target": {"motion": {"type": "line", "velocity": [0.0, -0.1, 0.0], "angular_velocity": [0, 0, 0.5],
                          "duration": 1.0}},
    "reference": {"position": [0, 0, -0.81]},
    "estimator": {"type": "image", "initial_pose": {"position": [0.01, 0.0, -0.81], "rpy": [0, 0, 0.02]}},
    "controller": {"nullspace": "dynamic", "K_xi": 20, "K_c": [200, 200, 100, 100, 100, 200], "K_e": 50,
                   "W_c": 0.1, "W_e": 1.0},
    "secondary": {"type": "posture", "gain": 2.0, "q_ref": [1.39, -1.57, -0.87, 0.0]},
    "obstacles": [{"type": "wall", "point": [1.8, 0.9, 0], "normal": [-1, 0, 0]}],
    "simulation": {"duration": 0.05, "dt": 0.001},
}


def _paths(node, prefix=()):
    """Every key path of a nested dict/list config."""
    if isinstance(node, dict):
        for k, v in node.items():
            yield (*prefix, k)
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield (*prefix, i)
            yield from _paths(v, (*prefix, i))


PATHS = list(_paths(BASE))

junk = st.recursive(
    st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=True, allow_infinity=True)
    | st.text(max_size=8),
    lambda children: st.lists(children, max_size=7) | st.dictionaries(st.text(max_size=6), children, max_size=3),
    max_leaves=10,
)


def _set(raw, path, value):
    node = raw
    for k in path[:-1]:
        node = node[k]
    node[path[-1]] = value


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.sampled_from(PATHS), junk)
def test_mutations_are_valid_or_config_errors(path, value):
    raw = copy.deepcopy(BASE)
    _set(raw, path, value)
    try:
        validate_config(raw, check_robot=True)
    except ConfigError as exc:
        message = str(exc)
        assert message and ":" in message  # "key.path: what is wrong"
    # any other exception type fails the test


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.floats(0.1, 500.0), min_size=6, max_size=6),
    st.floats(0.1, 100.0),
    st.floats(0.01, 10.0),
    st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4),
    st.sampled_from(["dynamic", "svd"]),
    st.sampled_from(["none", "posture", "manipulability", "joint_limits"]),
    st.floats(1e-4, 1e-2),
    st.integers(1, 500),
)
def test_random_valid_configs_load(K_c, K_xi, W, q0, nullspace, secondary, dt, steps):
    raw = copy.deepcopy(BASE)
    raw["controller"].update(K_c=K_c, K_xi=K_xi, W_c=[W, W / 2], nullspace=nullspace)
    raw["robot"]["q0"] = q0
    raw["secondary"] = {"type": secondary} if secondary == "none" else {"type": secondary, "gain": 1.0}
    if secondary == "posture":
        raw["secondary"]["q_ref"] = [0.0, 0.5, 0.0, 0.0]
    raw["simulation"]["dt"] = dt
    raw["simulation"]["duration"] = steps * dt  # a whole number of steps
    config = validate_config(raw)
    assert np.allclose(config["robot"]["q0"], q0)
    assert validate_config(config) == config
