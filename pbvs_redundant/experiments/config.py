"""One experiment as a YAML file: a validated schema, defaults, overrides and dumping.

``load_config(path)`` reads a file with ``parse_yaml`` (PyYAML's safe loader; a key
given twice is an error), applies ``--set``-style overrides, and returns a plain dict
(``ExperimentConfig``) with every default filled in and every path made absolute.
Validation is idempotent: a loaded config validates to itself, so it can be passed
around, dumped (``config.resolved.yaml``) and validated again.

Every error is a ``ConfigError`` whose message starts with the key path, for example
``controller.K_c: expected 6 numbers, got 5``. The full reference is
``docs/configuration.md``.
"""

from __future__ import annotations

import copy
import datetime
import json
import math
import os
import re
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from typing import Any

import yaml

from ..exceptions import ConfigError, PbvsError
from ..robot import Robot, file_digest

__all__ = [
    "ExperimentConfig",
    "build_robot",
    "dump_config",
    "load_config",
    "parse_override",
    "safe_name",
    "validate_config",
]

#: A validated experiment: a plain dict with the top-level sections below.
ExperimentConfig = dict

TOP_LEVEL_KEYS = (
    "name",
    "description",
    "robot",
    "camera",
    "target",
    "reference",
    "estimator",
    "controller",
    "secondary",
    "obstacles",
    "disturbance",
    "simulation",
)
AXES = ("vx", "vy", "vz", "wx", "wy", "wz")
BASE_JOINTS = ("px", "py", "pz", "rx", "ry", "rz", "planar", "free_flyer")
OPTICAL_AXES = ("+z", "-z")
ESTIMATORS = ("image", "exact")
NULL_SPACES = ("dynamic", "svd")
SECONDARY_TYPES = ("none", "posture", "manipulability", "joint_limits")
SECONDARY_DIRECTIONS = ("projected", "paper")
MOTION_TYPES = ("static", "line", "circle")
OBSTACLE_TYPES = ("wall",)
DISTURBANCE_TYPES = ("none", "constant", "sinusoid", "step")
CONTROLLER_TYPES = ("passivity", "kinematic_pbvs")
SIMULATION_MODES = ("continuous", "sampled")

#: Feature points used when ``target.points`` is omitted: a 0.1 m square [m].
DEFAULT_POINTS = [[0.05, 0.05, 0.0], [-0.05, 0.05, 0.0], [-0.05, -0.05, 0.0], [0.05, -0.05, 0.0]]

# PyYAML follows YAML 1.1, where "1e-3" (no dot) is a string, not a float. Numbers written
# that way are accepted; anything else that is not a number is refused.
_FLOAT_TEXT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
_NAME_CHARS = re.compile(r"[^A-Za-z0-9_.-]+")
_FLOAT_MAX = sys.float_info.max


# ---------------------------------------------------------------------------- primitives
def _fail(path: str, message: str) -> ConfigError:
    return ConfigError(f"{path}: {message}")


def _describe(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def _mapping(value, path: str) -> dict:
    if not isinstance(value, Mapping):
        raise _fail(path, f"expected a mapping of keys to values, got {_describe(value)}")
    for key in value:
        if not isinstance(key, str):
            raise _fail(path, f"keys must be text, got {_describe(key)}")
    return dict(value)


def _keys(mapping: dict, path: str, allowed: Sequence[str], required: Sequence[str] = ()) -> None:
    """Refuse unknown keys and report missing ones, naming the valid choices."""
    for key in mapping:
        if key not in allowed:
            raise _fail(_join(path, key), f"unknown key; valid keys here: {', '.join(allowed)}")
    for key in required:
        if key not in mapping or mapping[key] is None:
            raise _fail(_join(path, key), "required key is missing")


def _join(path: str, key) -> str:
    if isinstance(key, int):
        return f"{path}[{key}]"
    return f"{path}.{key}" if path else str(key)


def _number(
    value,
    path: str,
    *,
    positive: bool = False,
    nonnegative: bool = False,
    integer: bool = False,
    allow_inf: bool = False,
) -> float | int:
    if isinstance(value, bool) or value is None:
        raise _fail(path, f"expected a number, got {_describe(value)}")
    if isinstance(value, str):
        if not _FLOAT_TEXT.match(value.strip()):
            raise _fail(path, f"expected a number, got {_describe(value)}")
        value = float(value)
    if not isinstance(value, (int, float)):
        raise _fail(path, f"expected a number, got {_describe(value)}")
    value = float(value) if not isinstance(value, int) else value
    if isinstance(value, int) and not -_FLOAT_MAX <= value <= _FLOAT_MAX:
        # float() of such an integer is an OverflowError, and numpy makes it inf.
        raise _fail(
            path,
            f"the integer {_describe(value)} ({len(str(abs(value)))} digits) is beyond the "
            f"range of a float (magnitude up to {_FLOAT_MAX:.3g})",
        )
    if isinstance(value, float) and math.isnan(value):
        raise _fail(path, "expected a finite number, got NaN")
    if isinstance(value, float) and math.isinf(value) and not allow_inf:
        raise _fail(path, f"expected a finite number, got {value}")
    if integer:
        if isinstance(value, float) and not value.is_integer():
            raise _fail(path, f"expected an integer, got {value}")
        value = int(value)
    if positive and not value > 0:
        raise _fail(path, f"expected a positive number, got {value}")
    if nonnegative and not value >= 0:
        raise _fail(path, f"expected a number >= 0, got {value}")
    return value if integer else float(value)


def _vector(
    value,
    path: str,
    size: int | None = None,
    *,
    scalar: bool = False,
    positive: bool = False,
    nonnegative: bool = False,
    what: str = "numbers",
) -> float | list[float]:
    """A list of ``size`` finite numbers (or one number when ``scalar``)."""
    if scalar and not isinstance(value, (list, tuple)):
        return _number(value, path, positive=positive, nonnegative=nonnegative)
    if not isinstance(value, (list, tuple)):
        expect = f"a number or a list of {size} {what}" if scalar else _count(size, what)
        raise _fail(path, f"expected {expect}, got {_describe(value)}")
    if size is not None and len(value) != size:
        raise _fail(path, f"expected {size} {what}, got {len(value)}")
    return [
        _number(v, _join(path, i), positive=positive, nonnegative=nonnegative)
        for i, v in enumerate(value)
    ]


def _count(size, what):
    return f"a list of {what}" if size is None else f"{size} {what}"


def _text(value, path: str, choices: Sequence[str] | None = None) -> str:
    if isinstance(value, (datetime.date, datetime.time)):  # YAML read from elsewhere
        raise _fail(path, f"expected text, got the date {value}; quote it to make it text")
    if not isinstance(value, str):
        raise _fail(path, f"expected text, got {_describe(value)}")
    if choices is not None and value not in choices:
        raise _fail(path, f"{value!r} is not one of {', '.join(choices)}")
    return value


def _flag(value, path: str) -> bool:
    if not isinstance(value, bool):
        raise _fail(path, f"expected true or false, got {_describe(value)}")
    return value


def _optional(mapping: dict, key: str, default, check: Callable[[Any, str], Any], path: str):
    """mapping[key] checked, or ``default`` when absent or null."""
    value = mapping.get(key)
    if value is None:
        return copy.deepcopy(default)
    return check(value, _join(path, key))


def _pose(value, path: str) -> dict:
    pose = _mapping(value, path)
    _keys(pose, path, ("position", "rpy"), required=("position",))
    return {
        "position": _vector(pose["position"], _join(path, "position"), 3),
        "rpy": _optional(pose, "rpy", [0.0, 0.0, 0.0], lambda v, p: _vector(v, p, 3), path),
    }


def _text_list(value, path: str) -> list[str]:
    if not isinstance(value, (list, tuple)):
        raise _fail(path, f"expected a list of names, got {_describe(value)}")
    return [_text(v, _join(path, i)) for i, v in enumerate(value)]


# ---------------------------------------------------------------------------- sections
def _robot(raw, path: str, base_dir: str) -> dict:
    robot = _mapping(raw, path)
    _keys(
        robot,
        path,
        (
            "urdf",
            "example_robot_data",
            "camera_frame",
            "base_joint",
            "locked_joints",
            "task_axes",
            "gravity",
            "q0",
            "dq0",
            "plant_mass_scale",
        ),
        required=("camera_frame", "q0"),
    )
    has_urdf = robot.get("urdf") is not None
    has_erd = robot.get("example_robot_data") is not None
    if has_urdf == has_erd:
        raise _fail(path, "give exactly one of urdf (a file) or example_robot_data (a robot name)")
    out: dict[str, Any] = {}
    if has_urdf:
        urdf = _text(robot["urdf"], _join(path, "urdf"))
        urdf = os.path.normpath(os.path.join(base_dir, os.path.expanduser(urdf)))
        if not os.path.isfile(urdf):
            raise _fail(_join(path, "urdf"), f"file {urdf!r} does not exist")
        out["urdf"] = urdf
    else:
        out["example_robot_data"] = _text(
            robot["example_robot_data"], _join(path, "example_robot_data")
        )
    out["camera_frame"] = _text(robot["camera_frame"], _join(path, "camera_frame"))
    out["base_joint"] = _optional(
        robot, "base_joint", None, lambda v, p: _text(v, p, BASE_JOINTS), path
    )
    out["locked_joints"] = _optional(robot, "locked_joints", [], _text_list, path)
    axes = _optional(robot, "task_axes", list(AXES), _text_list, path)
    for i, axis in enumerate(axes):
        _text(axis, _join(_join(path, "task_axes"), i), AXES)
    if len(set(axes)) != len(axes) or not axes:
        raise _fail(
            _join(path, "task_axes"), f"expected distinct axes among {', '.join(AXES)}, got {axes}"
        )
    out["task_axes"] = [a for a in AXES if a in axes]
    out["gravity"] = _optional(
        robot, "gravity", [0.0, 0.0, -9.81], lambda v, p: _vector(v, p, 3), path
    )
    out["q0"] = _vector(robot["q0"], _join(path, "q0"))
    out["dq0"] = _optional(robot, "dq0", None, lambda v, p: _vector(v, p), path)
    # The plant's inertias (mass, first and second moments) times this; the controller
    # keeps the nominal model: 1.2 is a plant 20 % heavier than the controller believes.
    out["plant_mass_scale"] = _optional(
        robot, "plant_mass_scale", 1.0, lambda v, p: _number(v, p, positive=True), path
    )
    return out


def _camera(raw, path: str) -> dict:
    camera = _mapping(raw, path)
    _keys(
        camera,
        path,
        (
            "focal_length",
            "optical_axis",
            "image_size",
            "rate",
            "latency",
            "pixel_noise",
            "latency_compensation",
        ),
    )
    nonnegative = lambda v, p: _number(v, p, nonnegative=True)  # noqa: E731
    return {
        "focal_length": _optional(
            camera, "focal_length", 0.01, lambda v, p: _number(v, p, positive=True), path
        ),
        "optical_axis": _optional(
            camera, "optical_axis", "+z", lambda v, p: _text(v, p, OPTICAL_AXES), path
        ),
        "image_size": _optional(
            camera, "image_size", None, lambda v, p: _vector(v, p, 2, positive=True), path
        ),
        # Sampled mode only (checked in _check_modes): images per second, delay [s], and
        # the standard deviation of Gaussian noise on each image coordinate [m].
        "rate": _optional(camera, "rate", None, lambda v, p: _number(v, p, positive=True), path),
        "latency": _optional(camera, "latency", 0.0, nonnegative, path),
        "pixel_noise": _optional(camera, "pixel_noise", 0.0, nonnegative, path),
        "latency_compensation": _optional(camera, "latency_compensation", False, _flag, path),
    }


def _points(value, path: str) -> list[list[float]]:
    if not isinstance(value, (list, tuple)) or len(value) < 4:
        n = len(value) if isinstance(value, (list, tuple)) else _describe(value)
        raise _fail(path, f"expected a list of at least 4 points [x, y, z], got {n}")
    return [_vector(p, _join(path, i), 3) for i, p in enumerate(value)]


def _duration(value, path: str):
    return _number(value, path, positive=True)


def _motion(raw, path: str) -> dict:
    motion = _mapping(raw, path)
    kind = _text(motion.get("type", "static"), _join(path, "type"), MOTION_TYPES)
    vec3 = lambda v, p: _vector(v, p, 3)  # noqa: E731
    if kind == "static":
        _keys(motion, path, ("type",))
        return {"type": "static"}
    if kind == "line":
        _keys(
            motion,
            path,
            ("type", "velocity", "angular_velocity", "duration", "time_scale"),
            required=("velocity",),
        )
        return {
            "type": "line",
            "velocity": vec3(motion["velocity"], _join(path, "velocity")),
            "angular_velocity": _optional(motion, "angular_velocity", [0.0, 0.0, 0.0], vec3, path),
            "duration": _optional(motion, "duration", None, _duration, path),
            "time_scale": _optional(motion, "time_scale", 1.0, _duration, path),
        }
    _keys(
        motion,
        path,
        (
            "type",
            "radius",
            "angular_rate",
            "axis",
            "start_direction",
            "spin",
            "duration",
            "time_scale",
        ),
        required=("radius", "angular_rate"),
    )
    out = {
        "type": "circle",
        "radius": _number(motion["radius"], _join(path, "radius"), positive=True),
        "angular_rate": _number(motion["angular_rate"], _join(path, "angular_rate")),
        "axis": _optional(motion, "axis", [0.0, 0.0, 1.0], vec3, path),
        "start_direction": _optional(motion, "start_direction", None, vec3, path),
        "spin": _optional(motion, "spin", [0.0, 0.0, 0.0], vec3, path),
        "duration": _optional(motion, "duration", None, _duration, path),
        "time_scale": _optional(motion, "time_scale", 1.0, _duration, path),
    }
    if sum(a * a for a in out["axis"]) == 0.0:
        raise _fail(_join(path, "axis"), "expected a nonzero vector")
    return out


def _target(raw, path: str, reference: dict) -> dict:
    target = _mapping(raw, path)
    _keys(target, path, ("points", "initial_pose", "motion"))
    return {
        "points": _optional(target, "points", DEFAULT_POINTS, _points, path),
        "initial_pose": _optional(target, "initial_pose", reference, _pose, path),
        "motion": _optional(target, "motion", {"type": "static"}, _motion, path),
    }


def _estimator(raw, path: str, initial: dict) -> dict:
    est = _mapping(raw, path)
    _keys(est, path, ("type", "iterations", "initial_pose"))
    return {
        "type": _optional(est, "type", "image", lambda v, p: _text(v, p, ESTIMATORS), path),
        "iterations": _optional(
            est, "iterations", 0, lambda v, p: _number(v, p, integer=True, nonnegative=True), path
        ),
        "initial_pose": _optional(est, "initial_pose", initial, _pose, path),
    }


def _controller(raw, path: str) -> dict:
    ctrl = _mapping(raw, path)
    _keys(
        ctrl,
        path,
        (
            "nullspace",
            "K_xi",
            "K_c",
            "K_e",
            "W_c",
            "W_e",
            "inertia_shaped_damping",
            "condition_limit",
            "type",
            "K_d",
        ),
    )

    def gain(size):
        return lambda v, p: _vector(v, p, size, scalar=True, positive=True)

    out = {
        "type": _optional(
            ctrl, "type", "passivity", lambda v, p: _text(v, p, CONTROLLER_TYPES), path
        ),
        "nullspace": _optional(
            ctrl, "nullspace", "dynamic", lambda v, p: _text(v, p, NULL_SPACES), path
        ),
        # K_xi's length is checked against the robot in _check_against_robot.
        "K_xi": _optional(ctrl, "K_xi", 20.0, gain(None), path),
        "K_c": _optional(ctrl, "K_c", 100.0, gain(6), path),
        "K_e": _optional(ctrl, "K_e", 50.0, gain(6), path),
        "W_c": _optional(ctrl, "W_c", 0.1, gain(2), path),
        "W_e": _optional(ctrl, "W_e", 1.0, gain(2), path),
        "inertia_shaped_damping": _optional(ctrl, "inertia_shaped_damping", False, _flag, path),
        "condition_limit": _optional(
            ctrl, "condition_limit", 1e6, lambda v, p: _number(v, p, positive=True), path
        ),
        # kinematic_pbvs: joint velocity-servo bandwidth k [1/s], K_d = k diag(M(q0)).
        "K_d": _optional(ctrl, "K_d", 50.0, gain(None), path),
    }
    if out["inertia_shaped_damping"] and isinstance(out["K_xi"], list):
        raise _fail(_join(path, "K_xi"), "inertia_shaped_damping takes one scalar k (K_xi = k M_e)")
    return out


def _secondary(raw, path: str) -> dict:
    sec = _mapping(raw, path)
    kind = _text(sec.get("type", "none"), _join(path, "type"), SECONDARY_TYPES)
    extra = {"posture": ("q_ref",), "joint_limits": ("margin",)}.get(kind, ())
    # K_2nd = 0 is allowed: it is the paper's run without null-space motion.
    if kind == "none":
        _keys(sec, path, ("type", "gain"))
        gain = _optional(sec, "gain", 0.0, lambda v, p: _number(v, p, nonnegative=True), path)
        return {"type": "none", "gain": gain}
    _keys(
        sec,
        path,
        ("type", "gain", "direction", *extra),
        required=("gain", *extra[:1]) if kind == "posture" else ("gain",),
    )
    out = {
        "type": kind,
        "gain": _number(sec["gain"], _join(path, "gain"), nonnegative=True),
        "direction": _optional(
            sec, "direction", "projected", lambda v, p: _text(v, p, SECONDARY_DIRECTIONS), path
        ),
    }
    if kind == "posture":
        out["q_ref"] = _vector(sec["q_ref"], _join(path, "q_ref"))
    if kind == "joint_limits":
        margin = _optional(sec, "margin", 0.1, lambda v, p: _number(v, p, positive=True), path)
        if margin > 0.5:
            raise _fail(
                _join(path, "margin"),
                f"expected a fraction of the joint range in (0, 0.5], got {margin}",
            )
        out["margin"] = margin
    return out


def _obstacles(raw, path: str) -> list[dict]:
    if not isinstance(raw, (list, tuple)):
        raise _fail(path, f"expected a list of obstacles, got {_describe(raw)}")
    out = []
    for i, item in enumerate(raw):
        p = _join(path, i)
        obs = _mapping(item, p)
        _text(obs.get("type", "wall"), _join(p, "type"), OBSTACLE_TYPES)
        _keys(obs, p, ("type", "point", "normal", "name", "size"), required=("point", "normal"))
        normal = _vector(obs["normal"], _join(p, "normal"), 3)
        if sum(a * a for a in normal) == 0.0:
            raise _fail(_join(p, "normal"), "expected a nonzero vector")
        out.append(
            {
                "type": "wall",
                "point": _vector(obs["point"], _join(p, "point"), 3),
                "normal": normal,
                "name": _optional(obs, "name", f"wall{i}" if len(raw) > 1 else "wall", _text, p),
                "size": _optional(
                    obs, "size", [2.0, 2.0], lambda v, q: _vector(v, q, 2, positive=True), p
                ),
            }
        )
    names = [o["name"] for o in out]
    if len(set(names)) != len(names):
        raise _fail(path, f"obstacle names must be distinct, got {names}")
    return out


def _disturbance(raw, path: str) -> dict:
    dist = _mapping(raw, path)
    kind = _text(dist.get("type", "none"), _join(path, "type"), DISTURBANCE_TYPES)
    if kind == "none":
        _keys(dist, path, ("type",))
        return {"type": "none"}
    allowed = ("type", "amplitude", "start", "end") + (
        ("frequency", "phase") if kind == "sinusoid" else ()
    )
    required = (
        ("amplitude", "frequency")
        if kind == "sinusoid"
        else ("amplitude", "start")
        if kind == "step"
        else ("amplitude",)
    )
    _keys(dist, path, allowed, required=required)
    out = {
        "type": kind,
        # Length n is checked against the robot in _check_against_robot.
        "amplitude": _vector(dist["amplitude"], _join(path, "amplitude"), None, scalar=True),
        "start": _optional(dist, "start", 0.0, lambda v, p: _number(v, p, nonnegative=True), path),
        "end": _optional(dist, "end", None, lambda v, p: _number(v, p, positive=True), path),
    }
    if kind == "sinusoid":
        out["frequency"] = _number(dist["frequency"], _join(path, "frequency"), positive=True)
        out["phase"] = _optional(dist, "phase", 0.0, _number, path)
    if out["end"] is not None and out["end"] <= out["start"]:
        raise _fail(
            _join(path, "end"), f"expected a time after start = {out['start']} s, got {out['end']}"
        )
    return out


def _simulation(raw, path: str) -> dict:
    sim = _mapping(raw, path)
    _keys(
        sim,
        path,
        (
            "duration",
            "dt",
            "record_every",
            "mode",
            "control_period",
            "seed",
            "feature_loss_timeout",
        ),
    )
    out = {
        "duration": _optional(
            sim, "duration", 1.0, lambda v, p: _number(v, p, positive=True), path
        ),
        "dt": _optional(sim, "dt", 1e-3, lambda v, p: _number(v, p, positive=True), path),
        "record_every": _optional(
            sim, "record_every", 1, lambda v, p: _number(v, p, integer=True, positive=True), path
        ),
        "mode": _optional(
            sim, "mode", "continuous", lambda v, p: _text(v, p, SIMULATION_MODES), path
        ),
        "control_period": _optional(
            sim, "control_period", None, lambda v, p: _number(v, p, positive=True), path
        ),
        "seed": _optional(
            sim, "seed", 0, lambda v, p: _number(v, p, integer=True, nonnegative=True), path
        ),
        "feature_loss_timeout": _optional(
            sim, "feature_loss_timeout", 0.1, lambda v, p: _number(v, p, nonnegative=True), path
        ),
    }
    if out["dt"] > out["duration"]:
        raise _fail(
            _join(path, "dt"),
            f"the step {out['dt']} s is longer than the duration {out['duration']} s",
        )
    _whole_steps(out["duration"], out["dt"], "simulation.dt")
    return out


def _whole_steps(duration: float, step: float, step_key: str) -> int:
    """round(duration / step), refused unless the duration is that many steps.

    The run takes that many steps (``Simulation.steps``): another duration would end it
    at another time than the one written, without a word.
    """
    steps = round(duration / step)
    if abs(steps * step - duration) > 1e-9 * duration:
        below, above = max(1, math.floor(duration / step)), math.floor(duration / step) + 1
        raise _fail(
            "simulation.duration",
            f"{duration:.12g} s is not a whole number of steps of {step_key} = {step:.12g} s "
            f"(the run would end at {steps * step:.12g} s); give a multiple of it, "
            f"e.g. {below * step:.12g} or {above * step:.12g}",
        )
    return steps


def _check_modes(cfg: dict) -> None:
    """Keys that only act in the sampled mode are refused in the continuous one."""
    sim, cam = cfg["simulation"], cfg["camera"]
    if sim["mode"] == "continuous":
        for key, default in (
            ("rate", None),
            ("latency", 0.0),
            ("pixel_noise", 0.0),
            ("latency_compensation", False),
        ):
            if cam[key] != default:
                raise _fail(f"camera.{key}", "acts only with simulation.mode: sampled")
        if sim["control_period"] is not None:
            raise _fail(
                "simulation.control_period",
                "acts only with simulation.mode: sampled (continuous: the law at every RK4 stage)",
            )
        return
    dt = sim["dt"]
    period = sim["control_period"] if sim["control_period"] is not None else dt
    steps = round(period / dt)
    if steps < 1 or abs(steps * dt - period) > 1e-9 * period:
        raise _fail(
            "simulation.control_period",
            f"expected a whole multiple of simulation.dt = {dt:g} s, got {period:g} s",
        )
    if period > sim["duration"]:
        raise _fail(
            "simulation.control_period",
            f"the period {period:g} s is longer than the duration {sim['duration']:g} s",
        )
    _whole_steps(sim["duration"], period, "simulation.control_period")
    sim["control_period"] = period
    if cam["pixel_noise"] > 0 and cfg["estimator"]["type"] != "image":
        raise _fail("camera.pixel_noise", "needs estimator.type: image (features to add it to)")


# ---------------------------------------------------------------------------- robot checks
def _check_against_robot(cfg: dict) -> None:
    """Checks that need the robot model: q0, dq0, K_xi, q_ref and disturbance sizes."""
    robot = _robot_for_checks(cfg)
    nq, nv = robot.nq, robot.nv
    sizes = f"{nq} numbers" if nq == nv else f"{nq} configuration entries or {nv} joint angles"

    def check_q(key_path, value):
        if len(value) not in (nq, nv):
            raise _fail(key_path, f"expected {sizes} for {robot.name}, got {len(value)}")

    check_q("robot.q0", cfg["robot"]["q0"])
    if cfg["robot"]["dq0"] is None:
        cfg["robot"]["dq0"] = [0.0] * nv
    elif len(cfg["robot"]["dq0"]) != nv:
        raise _fail(
            "robot.dq0", f"expected {nv} numbers for {robot.name}, got {len(cfg['robot']['dq0'])}"
        )
    k_xi = cfg["controller"]["K_xi"]
    if isinstance(k_xi, list) and len(k_xi) != nv:
        raise _fail(
            "controller.K_xi",
            f"expected a number or {nv} numbers for {robot.name}, got {len(k_xi)}",
        )
    k_d = cfg["controller"]["K_d"]
    if isinstance(k_d, list) and len(k_d) != nv:
        raise _fail(
            "controller.K_d",
            f"expected a number or {nv} numbers for {robot.name}, got {len(k_d)}",
        )
    sec = cfg["secondary"]
    if sec["type"] == "posture":
        check_q("secondary.q_ref", sec["q_ref"])
    if sec["type"] != "none" and sec["gain"] > 0 and robot.r == 0:
        raise _fail(
            "secondary.gain", f"{robot.name} has no redundancy (r = 0) for a secondary objective"
        )
    dist = cfg["disturbance"]
    if (
        dist["type"] != "none"
        and isinstance(dist["amplitude"], list)
        and len(dist["amplitude"]) != nv
    ):
        raise _fail(
            "disturbance.amplitude",
            f"expected a number or {nv} numbers for {robot.name}, got {len(dist['amplitude'])}",
        )
    _check_memory(cfg, robot)


# ---------------------------------------------------------------------------- files
#: Keys whose value is a file the run reads (validation makes them absolute). Meshes a
#: URDF names are only drawn, never simulated, so they are not among them.
FILE_KEYS = ("robot.urdf",)


def referenced_files(config: ExperimentConfig) -> dict[str, str]:
    """Key path -> path of each file a validated config points to (``FILE_KEYS``)."""
    out = {}
    for key in FILE_KEYS:
        node = config
        for part in key.split("."):
            node = node.get(part) if isinstance(node, Mapping) else None
        if node:
            out[key] = node
    return out


# ---------------------------------------------------------------------------- memory
#: A run is refused when its recording needs more than this fraction of the memory
#: available: the rest is for the run's working arrays, the figures and everything else.
MEMORY_FRACTION = 0.5


def recording_size(config: ExperimentConfig, robot: Robot) -> tuple[int, int, int]:
    """(samples, floats per sample, bytes) of the arrays a run of ``config`` holds at its end.

    Samples: the recorder's rows (``steps // record_every + 2``; a step is ``dt``, or the
    control period in the sampled mode). Per sample: the recorder's row
    (``simulation.recorder.record_columns``), the joint origins with obstacles, and the series
    derived from them when the result is made (true e_e, both image feature sets, wall and
    joint-limit distances, the sampled camera's records).
    """
    from ..control.output import layout
    from ..simulation.recorder import record_columns

    sim = config["simulation"]
    step = sim["control_period"] if sim["mode"] == "sampled" else sim["dt"]
    samples = round(sim["duration"] / step) // sim["record_every"] + 2
    k = len(config["target"]["points"])
    walls = len(config["obstacles"])
    row = record_columns(robot.nq, robot.nv, layout(robot.n, robot.m)["head"][1])["head"][1]
    floats = row + 6 + 2 * (2 * k) + 1  # + e_e_true, features(_est), joint-limit distance
    if walls:
        floats += 3 * (robot.model.njoints - 1) + walls + 1  # joint origins, distances, min
    if sim["mode"] == "sampled":
        floats += 2 + 2 * k  # visible_features, image_age, features_measured
    return samples, floats, samples * floats * 8


def available_memory() -> int | None:
    """Bytes of memory available to a new run (MemAvailable, else the physical memory)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None


def _check_memory(cfg: dict, robot: Robot) -> None:
    available = available_memory()
    if not available:
        return
    samples, floats, needed = recording_size(cfg, robot)
    limit = MEMORY_FRACTION * available
    if needed > limit:
        sim = cfg["simulation"]
        step = (
            f"simulation.control_period = {sim['control_period']:g} s"
            if sim["mode"] == "sampled"
            else f"simulation.dt = {sim['dt']:g} s"
        )
        raise _fail(
            "simulation.duration",
            f"{sim['duration']:g} s at {step}, simulation.record_every = {sim['record_every']} "
            f"records {samples:,} samples of {floats} numbers, about {_bytes(needed)}: more "
            f"than {MEMORY_FRACTION:.0%} of the {_bytes(available)} of memory available; "
            "shorten simulation.duration or raise simulation.dt or simulation.record_every",
        )


def _bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} EiB"


#: Robots built for validation, by robot section and URDF content: only their sizes and name
#: are read, so one Robot serves every config of a sweep over one arm.
_CHECK_ROBOTS: dict[str, Robot] = {}
_CHECK_ROBOTS_SIZE = 4


def _robot_for_checks(cfg: dict) -> Robot:
    """``build_robot(cfg)``, cached: only its sizes and name are read by the checks."""
    spec = {k: v for k, v in cfg["robot"].items() if k not in ("q0", "dq0", "plant_mass_scale")}
    stamp = file_digest(spec["urdf"]) if spec.get("urdf") else None
    key = json.dumps([spec, stamp], sort_keys=True, default=str)
    robot = _CHECK_ROBOTS.get(key)
    if robot is None:
        robot = build_robot(cfg)
        if len(_CHECK_ROBOTS) >= _CHECK_ROBOTS_SIZE:
            _CHECK_ROBOTS.pop(next(iter(_CHECK_ROBOTS)))
        _CHECK_ROBOTS[key] = robot
    return robot


def build_robot(config: ExperimentConfig) -> Robot:
    """The robot of ``config["robot"]`` (a URDF file or an example-robot-data name)."""
    spec = config["robot"]
    kwargs = dict(
        base_joint=spec["base_joint"],
        task_axes=spec["task_axes"],
        locked_joints=spec["locked_joints"],
        gravity=spec["gravity"],
    )
    with wrap_errors("robot"):
        if spec.get("urdf"):
            return Robot.from_urdf(spec["urdf"], spec["camera_frame"], **kwargs)
        return Robot.from_example_robot_data(
            spec["example_robot_data"], spec["camera_frame"], **kwargs
        )


# ---------------------------------------------------------------------------- public API
def validate_config(
    raw, base_dir: str | os.PathLike | None = None, *, check_robot: bool = True
) -> ExperimentConfig:
    """A validated copy of ``raw`` with defaults filled in and paths made absolute.

    Args:
        raw: The parsed YAML mapping.
        base_dir: Folder that relative paths (``robot.urdf``) are relative to; default cwd.
        check_robot: Load the robot model to check q0, dq0, K_xi, q_ref against it.
    """
    base_dir = os.path.abspath(os.fspath(base_dir) if base_dir is not None else os.getcwd())
    top = _mapping(raw, "config")
    for key in top:
        if key not in TOP_LEVEL_KEYS:
            raise _fail(key, f"unknown key; valid top-level keys: {', '.join(TOP_LEVEL_KEYS)}")
    for key in ("robot", "reference"):
        if top.get(key) is None:
            raise _fail(key, "required key is missing")
    cfg: dict[str, Any] = {}
    cfg["name"] = _optional(top, "name", "experiment", _text, "")
    cfg["description"] = _optional(top, "description", "", _text, "")
    cfg["robot"] = _robot(top["robot"], "robot", base_dir)
    cfg["camera"] = _camera(top.get("camera") or {}, "camera")
    cfg["reference"] = _pose(top["reference"], "reference")
    cfg["target"] = _target(top.get("target") or {}, "target", cfg["reference"])
    cfg["estimator"] = _estimator(
        top.get("estimator") or {}, "estimator", cfg["target"]["initial_pose"]
    )
    cfg["controller"] = _controller(top.get("controller") or {}, "controller")
    cfg["secondary"] = _secondary(top.get("secondary") or {}, "secondary")
    cfg["obstacles"] = _obstacles(top.get("obstacles") or [], "obstacles")
    cfg["disturbance"] = _disturbance(top.get("disturbance") or {}, "disturbance")
    cfg["simulation"] = _simulation(top.get("simulation") or {}, "simulation")
    _check_modes(cfg)
    if check_robot:
        _check_against_robot(cfg)
    return cfg


def parse_override(text: str) -> tuple[list[str | int], Any]:
    """``"a.b.0.c=value"`` as (["a", "b", 0, "c"], value); the value is read as YAML."""
    if "=" not in text:
        raise ConfigError(f"--set {text}: expected key.path=value")
    key, _, value = text.partition("=")
    key = key.strip()
    parts: list[str | int] = []
    for part in key.split("."):
        if not part:
            raise ConfigError(f"--set {text}: empty key in the path {key!r}")
        parts.append(int(part) if part.isdigit() else part)
    if isinstance(parts[0], int):
        raise ConfigError(f"--set {text}: the path must start with a key name")
    try:
        parsed = parse_yaml(value, root=key) if value.strip() else None
    except ConfigError as exc:
        problem = str(exc)
        if problem.startswith("not valid YAML "):
            problem = "the value does not parse as YAML " + problem.removeprefix("not valid YAML ")
        raise ConfigError(f"--set {text}: {problem}") from None
    return parts, parsed


def set_key_path(node, parts: Sequence[str | int], value) -> None:
    """``node[parts] = value`` on a raw config, creating missing mappings on the way.

    Raises ConfigError naming the dotted path where the walk cannot go on (a list index
    that does not exist, or a step into something that is not a mapping); callers prefix it.
    """
    for depth, part in enumerate(parts):
        where = ".".join(str(p) for p in parts[: depth + 1])
        if isinstance(part, int):
            if not isinstance(node, list) or not -len(node) <= part < len(node):
                raise ConfigError(f"{where} is not an existing list index")
        elif not isinstance(node, dict):
            raise ConfigError(f"{where} is not inside a mapping")
        if depth == len(parts) - 1:
            node[part] = value
        elif isinstance(part, int):
            node = node[part]
        else:
            if not isinstance(node.get(part), (dict, list)):
                node[part] = {}
            node = node[part]


def check_overrides(overrides) -> list[str]:
    """``overrides`` as a list of ``key.path=value`` strings, or a ConfigError.

    A single string is refused rather than read as one override: iterating it would give
    one "override" per character, and a list says plainly that there can be several.
    """
    if overrides is None:
        return []
    if isinstance(overrides, (str, bytes)):
        raise ConfigError(
            f"overrides: expected a list of key.path=value strings, got the text "
            f"{_describe(overrides)}; pass a list, e.g. [{_describe(overrides)}]"
        )
    if isinstance(overrides, Mapping) or not isinstance(overrides, Iterable):
        raise ConfigError(
            f"overrides: expected a list of key.path=value strings, got {_describe(overrides)}"
        )
    out = list(overrides)
    for i, text in enumerate(out):
        if not isinstance(text, str):
            raise ConfigError(f"overrides[{i}]: expected a key.path=value string, got {_describe(text)}")
    return out


def apply_overrides(raw: dict, overrides: Iterable[str] | None) -> dict:
    """A copy of ``raw`` with each ``key.path=value`` set (intermediate mappings created)."""
    out = copy.deepcopy(raw)
    for text in check_overrides(overrides):
        parts, value = parse_override(text)
        try:
            set_key_path(out, parts, value)
        except ConfigError as exc:
            raise ConfigError(f"--set {text}: {exc}") from None
    return out


def read_yaml(path: str | os.PathLike) -> dict:
    """The mapping in a YAML file (``parse_yaml``), or a one-line ConfigError."""
    path = os.fspath(path)
    if not os.path.isfile(path):
        raise ConfigError(f"{path}: no such config file")
    try:
        with open(path, encoding="utf-8") as fh:
            text = fh.read()
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{path}: cannot be read ({exc})") from None
    try:
        raw = parse_yaml(text)
    except ConfigError as exc:
        raise ConfigError(f"{path}: {exc}") from None
    if raw is None:
        raise ConfigError(f"{path}: the file is empty")
    if not isinstance(raw, dict):
        raise ConfigError(
            f"{path}: expected a mapping of sections at the top level, got {type(raw).__name__}"
        )
    return raw


class _StrictLoader(yaml.SafeLoader):
    """``yaml.SafeLoader`` that refuses a key given twice in one mapping and reads dates as text.

    PyYAML keeps the last of two equal keys without a word; here the dotted key path and
    both line numbers are reported. No key of a config or sweep takes a date, so a
    ``2024-01-01`` (a name, a description) stays the text it was written as.
    """

    yaml_implicit_resolvers = {
        first: [(tag, regexp) for tag, regexp in resolvers if tag != "tag:yaml.org,2002:timestamp"]
        for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()
    }

    #: The key path of the document's root (a ``--set`` value sits at its key).
    root = ""

    def construct_document(self, node):
        self._check_unique(node, self.root, set())
        return super().construct_document(node)

    def _check_unique(self, node, path: str, seen: set) -> None:
        if id(node) in seen:  # an alias of a node already walked (or a recursive one)
            return
        seen.add(id(node))
        if isinstance(node, yaml.SequenceNode):
            for i, item in enumerate(node.value):
                self._check_unique(item, _join(path, i), seen)
        elif isinstance(node, yaml.MappingNode):
            lines: dict = {}
            for key_node, value_node in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":  # "<<": merged keys may be overridden
                    continue
                key = self.construct_object(key_node, deep=True) if isinstance(
                    key_node, yaml.ScalarNode
                ) else None
                mark = key_node.start_mark
                where = _join(path, str(key))
                try:
                    first = lines.get(key)
                except TypeError:  # an unhashable key: refused later as "keys must be text"
                    first = None
                if first is not None:
                    at = (
                        f"line {mark.line + 1}, columns {first.column + 1} and {mark.column + 1}"
                        if first.line == mark.line
                        else f"lines {first.line + 1} and {mark.line + 1}"
                    )
                    raise ConfigError(
                        f"{where}: duplicate key at {at} (give each key once per mapping)"
                    )
                if key is not None:
                    lines[key] = mark
                self._check_unique(value_node, where, seen)


def parse_yaml(text: str, root: str = "") -> Any:
    """The data of one YAML document (safe types, dates as text, a repeated key refused).

    Every YAML the package reads (configs, sweeps and their bases, ``--set`` values) is
    read here. ``root``: the key path the document sits at, for messages.

    Raises ConfigError: ``"not valid YAML (problem at line L, column C)"``, or
    ``"<key path>: duplicate key at lines L1 and L2 ..."``.
    """
    loader = _StrictLoader(text)
    loader.root = root
    try:
        return loader.get_single_data()
    except yaml.YAMLError as exc:
        raise ConfigError(f"not valid YAML ({_yaml_problem(exc)})") from None
    finally:
        loader.dispose()


def load_config(
    path: str | os.PathLike, overrides: Iterable[str] | None = None, *, check_robot: bool = True
) -> ExperimentConfig:
    """Read, override and validate one experiment file.

    Args:
        path: The YAML file; relative paths inside it are relative to its folder.
        overrides: ``"key.path=value"`` strings (values parsed as YAML), applied before
            validation, e.g. ``["simulation.duration=0.5", "secondary.gain=0"]``.
        check_robot: Load the robot model to check sizes against it.

    Returns:
        The validated config: a plain dict, defaults filled in. ``name`` defaults to the
        file name without extension.
    """
    path = os.fspath(path)
    raw = read_yaml(path)
    raw.setdefault("name", os.path.splitext(os.path.basename(path))[0])
    raw = apply_overrides(raw, overrides)
    return validate_config(raw, os.path.dirname(os.path.abspath(path)), check_robot=check_robot)


def as_config(config, overrides: Iterable[str] | None = None) -> ExperimentConfig:
    """A validated config from a path, a raw mapping or an already validated config."""
    if isinstance(config, (str, os.PathLike)):
        return load_config(config, overrides)
    if isinstance(config, Mapping):
        return validate_config(apply_overrides(dict(config), overrides))
    raise ConfigError(f"config: expected a file path or a mapping, got {type(config).__name__}")


def dump_config(config: ExperimentConfig, path: str | os.PathLike | None = None) -> str:
    """The config as YAML text (``config.resolved.yaml``); written to ``path`` if given."""
    text = yaml.safe_dump(_plain(config), sort_keys=False, default_flow_style=None, width=100)
    if path is not None:
        with open(os.fspath(path), "w", encoding="utf-8") as fh:
            fh.write(text)
    return text


def safe_name(name: str) -> str:
    """``name`` reduced to a single safe folder name (letters, digits, ``_ . -``)."""
    cleaned = _NAME_CHARS.sub("_", str(name)).strip("._-")
    return cleaned[:100] or "experiment"


def _plain(value):
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "item"):  # numpy scalars
        return value.item()
    return value


def _yaml_problem(exc: yaml.YAMLError) -> str:
    mark = getattr(exc, "problem_mark", None)
    problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
    if mark is not None:
        return f"{problem} at line {mark.line + 1}, column {mark.column + 1}"
    return problem


def wrap_errors(path: str):
    """Context manager: re-raise a non-config PbvsError as a ConfigError under ``path``."""
    return _Wrap(path)


class _Wrap:
    def __init__(self, path: str):
        self.path = path

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        if exc is None or not isinstance(exc, PbvsError):
            return False
        if isinstance(exc, ConfigError) and str(exc).startswith(self.path):
            return False
        raise ConfigError(f"{self.path}: {exc}") from exc
