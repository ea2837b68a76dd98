"""The experiment schema: every shipped config validates and runs; bad ones name their key."""

from __future__ import annotations

import copy
import glob
import os
import re

import numpy as np
import pytest
import yaml

from pbvs_redundant.exceptions import ConfigError
from pbvs_redundant.experiments.build import build_experiment, simulate
from pbvs_redundant.experiments.config import (
    apply_overrides,
    dump_config,
    load_config,
    parse_override,
    recording_size,
    safe_name,
    validate_config,
)

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIGS = sorted(glob.glob(os.path.join(ROOT, "configs", "**", "*.yaml"), recursive=True))
# Sweep files (configs/sweep_*.yaml) are checked by tests/test_batch.py.
CONFIGS = [p for p in CONFIGS if not os.path.basename(p).startswith("sweep_")]
URDF = os.path.join(ROOT, "urdf", "planar4.urdf")

BASE = {
    "name": "unit",
    "robot": {
        "urdf": URDF,
        "camera_frame": "camera",
        "task_axes": ["vx", "vy", "wz"],
        "q0": [0.35, 0.52, 0.35, 0.0],
    },
    "camera": {"focal_length": 0.01, "optical_axis": "-z"},
    "target": {
        "motion": {
            "type": "line",
            "velocity": [0.0, -0.1, 0.0],
            "angular_velocity": [0, 0, 0.5],
            "duration": 1.0,
        }
    },
    "reference": {"position": [0, 0, -0.81]},
    "estimator": {"initial_pose": {"position": [0.01, 0.0, -0.81], "rpy": [0, 0, 0.02]}},
    "controller": {
        "K_xi": 20,
        "K_c": [200, 200, 100, 100, 100, 200],
        "K_e": 50,
        "W_c": 0.1,
        "W_e": 1.0,
    },
    "secondary": {"type": "posture", "gain": 2.0, "q_ref": [1.39, -1.57, -0.87, 0.0]},
    "obstacles": [{"type": "wall", "point": [1.8, 0.9, 0], "normal": [-1, 0, 0]}],
    "simulation": {"duration": 0.01, "dt": 0.001},
}
DELETE = object()


def changed(path: str, value) -> dict:
    """BASE with the dotted ``path`` set to ``value`` (DELETE removes it)."""
    raw = copy.deepcopy(BASE)
    keys = [int(k) if k.isdigit() else k for k in path.split(".")]
    node = raw
    for k in keys[:-1]:
        node = node[k] if isinstance(k, int) else node.setdefault(k, {})
    if value is DELETE:
        del node[keys[-1]]
    else:
        node[keys[-1]] = value
    return raw


@pytest.mark.parametrize("path", CONFIGS, ids=[os.path.relpath(p, ROOT) for p in CONFIGS])
def test_shipped_config_validates_builds_and_runs(path):
    config = load_config(path)
    assert config["name"]
    assert validate_config(config) == config  # idempotent: a loaded config is valid as is
    again = yaml.safe_load(dump_config(config))
    assert validate_config(again) == config  # config.resolved.yaml round-trips
    experiment = build_experiment(config)
    assert experiment.simulation.steps > 0
    result = simulate(config, ["simulation.duration=0.003"])
    assert result.complete and result.metadata["config"]["name"] == config["name"]


def test_configs_folder_is_not_empty():
    names = {os.path.basename(p) for p in CONFIGS}
    assert {"paper_sim1_obstacle.yaml", "paper_sim2_singularity.yaml"} <= names


def test_paper_values_in_shipped_configs():
    for name in ("paper_sim1_obstacle", "paper_sim2_singularity"):
        c = load_config(os.path.join(ROOT, "configs", f"{name}.yaml"))
        ctrl = c["controller"]
        assert (
            ctrl["K_xi"] == 20 and ctrl["K_e"] == 50 and ctrl["W_c"] == 0.1 and ctrl["W_e"] == 1.0
        )
        assert ctrl["K_c"] == [200, 200, 100, 100, 100, 200]
        assert c["reference"]["position"] == [0, 0, -0.81] and c["reference"]["rpy"] == [0, 0, 0]
        assert c["robot"]["task_axes"] == ["vx", "vy", "wz"] and c["camera"]["optical_axis"] == "-z"
        motion = c["target"]["motion"]
        assert motion["type"] == "line" and motion["duration"] == 5.0
        assert motion["angular_velocity"] == [0, 0, 0.5]
        assert c["simulation"]["duration"] == 10.0 and c["simulation"]["dt"] == 0.001
        assert c["target"]["initial_pose"] == c["reference"]  # default: g_co(0) = g_d
        assert (
            c["estimator"]["initial_pose"] != c["target"]["initial_pose"]
        )  # a nonzero initial error


def test_defaults_are_filled():
    raw = {
        "robot": {
            "urdf": URDF,
            "camera_frame": "camera",
            "q0": [0, 0.5, 0.5, 0],
            "task_axes": ["vx", "vy", "wz"],
        },
        "reference": {"position": [0, 0, -0.5]},
    }
    c = validate_config(raw)
    assert c["target"]["initial_pose"] == {"position": [0, 0, -0.5], "rpy": [0.0, 0.0, 0.0]}
    assert c["estimator"]["initial_pose"] == c["target"]["initial_pose"]
    assert c["estimator"]["type"] == "image" and c["controller"]["nullspace"] == "dynamic"
    assert c["robot"]["dq0"] == [0.0] * 4 and c["robot"]["gravity"] == [0.0, 0.0, -9.81]
    assert c["secondary"] == {"type": "none", "gain": 0.0}
    assert c["obstacles"] == [] and c["disturbance"] == {"type": "none"}
    assert c["simulation"] == {
        "duration": 1.0,
        "dt": 1e-3,
        "record_every": 1,
        "mode": "continuous",
        "control_period": None,
        "seed": 0,
        "feature_loss_timeout": 0.1,
    }
    assert c["controller"]["type"] == "passivity" and c["robot"]["plant_mass_scale"] == 1.0


def test_paths_are_relative_to_the_config_file(tmp_path):
    sub = tmp_path / "deep"
    sub.mkdir()
    raw = copy.deepcopy(BASE)
    raw["robot"]["urdf"] = os.path.relpath(URDF, sub)
    (sub / "exp.yaml").write_text(yaml.safe_dump(raw))
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)  # must not matter
        c = load_config(sub / "exp.yaml")
    finally:
        os.chdir(cwd)
    assert c["robot"]["urdf"] == URDF


def test_name_defaults_to_the_file_name(tmp_path):
    raw = copy.deepcopy(BASE)
    del raw["name"]
    (tmp_path / "my_run.yaml").write_text(yaml.safe_dump(raw))
    assert load_config(tmp_path / "my_run.yaml")["name"] == "my_run"


def test_yaml11_exponent_numbers_are_numbers(tmp_path):
    text = yaml.safe_dump(BASE).replace("dt: 0.001", "dt: 1e-3")
    assert "dt: 1e-3" in text
    (tmp_path / "e.yaml").write_text(text)
    assert load_config(tmp_path / "e.yaml")["simulation"]["dt"] == 1e-3


def test_overrides():
    assert parse_override("simulation.dt=1e-3") == (["simulation", "dt"], "1e-3")
    assert parse_override("robot.q0=[0, 1, 2, 3]") == (["robot", "q0"], [0, 1, 2, 3])
    raw = apply_overrides(
        BASE, ["obstacles.0.point=[1.5, 0, 0]", "secondary.gain=0", "estimator.iterations=2"]
    )
    assert raw["obstacles"][0]["point"] == [1.5, 0, 0]
    assert raw["secondary"]["gain"] == 0 and raw["estimator"]["iterations"] == 2
    assert BASE["secondary"]["gain"] == 2.0  # the input is not modified
    c = validate_config(apply_overrides(BASE, ["simulation.dt=1e-4"]))
    assert c["simulation"]["dt"] == 1e-4


@pytest.mark.parametrize(
    "override, message",
    [
        ("simulation.dt", "--set simulation.dt: expected key.path=value"),
        ("=3", "--set =3: empty key"),
        ("0.dt=3", "--set 0.dt=3: the path must start with a key name"),
        (
            "obstacles.5.point=[0, 0, 0]",
            "--set obstacles.5.point=[0, 0, 0]: obstacles.5 is not an existing",
        ),
        ("robot.q0=[1, 2", "--set robot.q0=[1, 2: the value does not parse as YAML"),
    ],
)
def test_bad_overrides(override, message):
    with pytest.raises(ConfigError) as err:
        apply_overrides(BASE, [override])
    assert str(err.value).startswith(message)


BAD = [
    # (key path, value, message the error starts with)
    ("controller.K_c", [1, 2, 3, 4, 5], "controller.K_c: expected 6 numbers, got 5"),
    ("controller.K_c", "abc", "controller.K_c: expected a number, got 'abc'"),
    ("controller.K_xi", 0, "controller.K_xi: expected a positive number, got 0"),
    (
        "controller.K_xi",
        [1, 2, 3],
        "controller.K_xi: expected a number or 4 numbers for planar4, got 3",
    ),
    ("controller.K_e", -50, "controller.K_e: expected a positive number"),
    ("controller.W_c", [0.1, float("nan")], "controller.W_c[1]: expected a finite number, got NaN"),
    ("controller.W_e", [1, 1, 1], "controller.W_e: expected 2 numbers, got 3"),
    ("controller.K_x", 1, "controller.K_x: unknown key; valid keys here: type, nullspace, K_xi"),
    ("controller.nullspace", "qr", "controller.nullspace: 'qr' is not one of dynamic, svd"),
    (
        "controller.condition_limit",
        float("inf"),
        "controller.condition_limit: expected a finite number",
    ),
    (
        "controller.inertia_shaped_damping",
        "yes",
        "controller.inertia_shaped_damping: expected true or false",
    ),
    ("controller", [1, 2], "controller: expected a mapping"),
    ("bogus", 1, "bogus: unknown key; valid top-level keys"),
    ("name", 3, "name: expected text"),
    ("robot.q0", [0, 0, 0], "robot.q0: expected 4 numbers for planar4, got 3"),
    ("robot.q0", [0, 0, float("inf"), 0], "robot.q0[2]: expected a finite number, got inf"),
    ("robot.q0", DELETE, "robot.q0: required key is missing"),
    ("robot.q0", True, "robot.q0: expected a list of numbers, got True"),
    ("robot.dq0", [0, 0, 0], "robot.dq0: expected 4 numbers for planar4, got 3"),
    ("robot.urdf", "missing.urdf", "robot.urdf: file"),
    ("robot.example_robot_data", "panda", "robot: give exactly one of urdf"),
    ("robot.task_axes", ["vx", "vq"], "robot.task_axes[1]: 'vq' is not one of"),
    ("robot.task_axes", ["vx", "vx"], "robot.task_axes: expected distinct axes"),
    ("robot.base_joint", "hinge", "robot.base_joint: 'hinge' is not one of px"),
    ("robot.gravity", [0, 0], "robot.gravity: expected 3 numbers, got 2"),
    ("robot.locked_joints", "joint1", "robot.locked_joints: expected a list of names"),
    ("camera.optical_axis", "z", "camera.optical_axis: 'z' is not one of +z, -z"),
    ("camera.focal_length", 0, "camera.focal_length: expected a positive number"),
    ("camera.image_size", [1], "camera.image_size: expected 2 numbers, got 1"),
    ("camera.fov", 1, "camera.fov: unknown key"),
    ("target.points", [[0, 0, 0]] * 3, "target.points: expected a list of at least 4 points"),
    (
        "target.points",
        [[0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]],
        "target.points[0]: expected 3 numbers, got 2",
    ),
    (
        "target.motion.type",
        "spiral",
        "target.motion.type: 'spiral' is not one of static, line, circle",
    ),
    ("target.motion.velocity", DELETE, "target.motion.velocity: required key is missing"),
    ("target.motion.velocity", [0, 1], "target.motion.velocity: expected 3 numbers, got 2"),
    ("target.motion.duration", 0, "target.motion.duration: expected a positive number"),
    ("target.motion.radius", 1, "target.motion.radius: unknown key"),
    ("target.initial_pose.position", [0, 0], "target.initial_pose.position: expected 3 numbers"),
    ("target.initial_pose.quaternion", [0, 0, 0, 1], "target.initial_pose.quaternion: unknown key"),
    ("reference", DELETE, "reference: required key is missing"),
    ("reference.position", "down", "reference.position: expected 3 numbers, got 'down'"),
    ("estimator.type", "kalman", "estimator.type: 'kalman' is not one of image, exact"),
    ("estimator.iterations", 1.5, "estimator.iterations: expected an integer, got 1.5"),
    ("estimator.iterations", -1, "estimator.iterations: expected a number >= 0"),
    ("secondary.type", "speed", "secondary.type: 'speed' is not one of none, posture"),
    ("secondary.q_ref", DELETE, "secondary.q_ref: required key is missing"),
    ("secondary.q_ref", [0, 0, 0], "secondary.q_ref: expected 4 numbers for planar4, got 3"),
    ("secondary.gain", -1, "secondary.gain: expected a number >= 0"),
    ("secondary.gain", DELETE, "secondary.gain: required key is missing"),
    ("secondary.margin", 0.1, "secondary.margin: unknown key"),
    ("secondary.direction", "up", "secondary.direction: 'up' is not one of projected, paper"),
    ("obstacles", {"type": "wall"}, "obstacles: expected a list of obstacles"),
    ("obstacles.0.normal", [0, 0, 0], "obstacles[0].normal: expected a nonzero vector"),
    ("obstacles.0.type", "sphere", "obstacles[0].type: 'sphere' is not one of wall"),
    ("obstacles.0.point", DELETE, "obstacles[0].point: required key is missing"),
    ("obstacles.0.colour", "red", "obstacles[0].colour: unknown key"),
    ("disturbance", {"type": "noise"}, "disturbance.type: 'noise' is not one of none, constant"),
    (
        "disturbance",
        {"type": "sinusoid", "amplitude": 1},
        "disturbance.frequency: required key is missing",
    ),
    (
        "disturbance",
        {"type": "constant", "amplitude": [1, 2]},
        "disturbance.amplitude: expected a number or 4 numbers for planar4, got 2",
    ),
    (
        "disturbance",
        {"type": "step", "amplitude": 1, "start": 2, "end": 1},
        "disturbance.end: expected a time after",
    ),
    (
        "disturbance",
        {"type": "constant", "amplitude": 1, "frequency": 2},
        "disturbance.frequency: unknown key",
    ),
    ("simulation.dt", 0, "simulation.dt: expected a positive number, got 0"),
    ("simulation.dt", 2.0, "simulation.dt: the step 2.0 s is longer than the duration"),
    ("simulation.dt", "fast", "simulation.dt: expected a number, got 'fast'"),
    ("simulation.record_every", 0, "simulation.record_every: expected a positive number"),
    ("simulation.duration", True, "simulation.duration: expected a number, got True"),
    ("simulation.steps", 10, "simulation.steps: unknown key"),
    # Integers beyond a float (float() of them overflows; numpy makes them inf).
    ("controller.K_xi", 10**400, "controller.K_xi: the integer 1000"),
    ("controller.K_c", [1, 1, 1, 1, 1, -(10**309)], "controller.K_c[5]: the integer -1000"),
    ("simulation.seed", 10**400, "simulation.seed: the integer 1000"),
    ("controller.K_e", "1e400", "controller.K_e: expected a finite number, got inf"),
    # The run takes round(duration / dt) steps: another duration would end elsewhere.
    (
        "simulation.duration",
        0.0105,
        "simulation.duration: 0.0105 s is not a whole number of steps of simulation.dt = "
        "0.001 s (the run would end at 0.01 s); give a multiple of it, e.g. 0.01 or 0.011",
    ),
]


@pytest.mark.parametrize("path, value, message", BAD, ids=[f"{p}={v!r}"[:60] for p, v, _ in BAD])
def test_bad_config_names_the_key_path(path, value, message):
    with pytest.raises(ConfigError) as err:
        validate_config(changed(path, value))
    assert str(err.value).startswith(message), str(err.value)
    assert "\n" not in str(err.value)


def test_inertia_shaped_damping_takes_a_scalar():
    raw = changed("controller.inertia_shaped_damping", True)
    raw["controller"]["K_xi"] = [20, 20, 20, 20]
    with pytest.raises(
        ConfigError, match=r"^controller\.K_xi: inertia_shaped_damping takes one scalar"
    ):
        validate_config(raw)
    raw["controller"]["K_xi"] = 5
    assert build_experiment(raw).gains.inertia_shaped


BAD_BUILD = [
    # Found while building the run (the core's checks), reported under the section's key.
    ("estimator.initial_pose.position", [0.01, 0.0, -0.7], "estimator.initial_pose: "),
    ("target.initial_pose.position", [0.0, 0.0, 0.81], "target.initial_pose: "),
    ("robot.camera_frame", "eye", "robot: "),
    ("robot.task_axes", ["vx", "vy"], "robot: "),
]


@pytest.mark.parametrize("path, value, message", BAD_BUILD, ids=[p for p, _, _ in BAD_BUILD])
def test_build_errors_name_the_section(path, value, message):
    with pytest.raises(ConfigError) as err:
        build_experiment(changed(path, value))
    assert str(err.value).startswith(message), str(err.value)


def test_file_level_errors(tmp_path):
    with pytest.raises(ConfigError, match="no such config file"):
        load_config(tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("robot: [1, 2\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: not valid YAML .* line"):
        load_config(bad)
    empty = tmp_path / "empty.yaml"
    empty.write_text("# nothing\n")
    with pytest.raises(ConfigError, match="the file is empty"):
        load_config(empty)
    listed = tmp_path / "list.yaml"
    listed.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="expected a mapping"):
        load_config(listed)
    unsafe = tmp_path / "unsafe.yaml"
    unsafe.write_text("name: !!python/object/apply:os.system ['echo hi']\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_config(unsafe)


def test_disturbance_and_motions_build():
    raw = changed(
        "disturbance",
        {"type": "sinusoid", "amplitude": [1, 0, 0, 0], "frequency": 2.0, "start": 0.5, "end": 1.0},
    )
    exp = build_experiment(raw)
    assert exp.disturbance(0.0).tolist() == [0, 0, 0, 0]
    assert abs(exp.disturbance(0.5 + 0.125)[0] - 1.0) < 1e-12
    step = build_experiment(
        changed("disturbance", {"type": "step", "amplitude": 2.0, "start": 0.3})
    )
    assert (
        step.disturbance(0.2).tolist() == [0, 0, 0, 0]
        and step.disturbance(0.4).tolist() == [2.0] * 4
    )
    circle = build_experiment(
        changed("target.motion", {"type": "circle", "radius": 0.1, "angular_rate": 1.0})
    )
    assert type(circle.motion).__name__ == "CircleMotion"
    static = build_experiment(changed("target.motion", {"type": "static"}))
    assert type(static.motion).__name__ == "StaticMotion"


@pytest.mark.parametrize(
    "name, safe",
    [
        ("paper_sim1", "paper_sim1"),
        ("../../etc/passwd", "etc_passwd"),
        ("/abs/path", "abs_path"),
        ("..", "experiment"),
        ("a b:c", "a_b_c"),
        ("", "experiment"),
        (".hidden", "hidden"),
    ],
)
def test_safe_name(name, safe):
    assert safe_name(name) == safe
    assert os.sep not in safe_name(name)


def test_a_duration_of_whole_steps_ends_where_it_says():
    # 0.003 / 0.001 is 2.9999999999999996 in floats: still three steps.
    result = simulate(changed("simulation.duration", 0.003))
    assert result["t"][-1] == pytest.approx(0.003, abs=1e-12)
    sampled = ["simulation.mode=sampled", "simulation.control_period=0.002"]
    with pytest.raises(ConfigError) as err:
        validate_config(apply_overrides(changed("simulation.duration", 0.011), sampled))
    assert str(err.value).startswith(
        "simulation.duration: 0.011 s is not a whole number of steps of "
        "simulation.control_period = 0.002 s (the run would end at 0.012 s)"
    )
    result = simulate(apply_overrides(changed("simulation.duration", 0.012), sampled))
    assert result["t"][-1] == pytest.approx(0.012, abs=1e-12)


def _result_bytes(result) -> int:
    """Bytes of the distinct buffers a result's arrays live in (views counted once)."""
    seen, total = set(), 0
    for array in result.arrays.values():
        root = array
        while isinstance(root.base, np.ndarray):
            root = root.base
        if id(root) not in seen:
            seen.add(id(root))
            total += root.nbytes
    return total


@pytest.mark.parametrize(
    "overrides",
    [
        ["simulation.duration=0.3"],
        ["simulation.duration=0.3", "obstacles=[]", "simulation.record_every=3"],
        ["simulation.duration=0.3", "simulation.mode=sampled", "simulation.control_period=0.002"],
    ],
    ids=["walls", "no walls, every 3rd", "sampled"],
)
def test_the_recording_estimate_matches_a_real_run(overrides):
    config = validate_config(apply_overrides(BASE, overrides))
    experiment = build_experiment(config)
    samples, floats, estimate = recording_size(config, experiment.robot)
    result = experiment.run()
    real = _result_bytes(result)
    assert abs(samples - len(result)) <= 2  # the recorder keeps two spare rows
    assert real / 1.5 <= estimate <= 1.5 * real, (estimate, real)


def test_a_recording_beyond_the_memory_is_refused_naming_the_keys(monkeypatch):
    from pbvs_redundant.experiments import config as config_module

    config = validate_config(changed("simulation.duration", 1.0))
    _, _, needed = recording_size(config, build_experiment(config).robot)
    monkeypatch.setattr(config_module, "available_memory", lambda: int(needed / 0.5) + 1024)
    assert validate_config(changed("simulation.duration", 1.0))["simulation"]["duration"] == 1.0
    with pytest.raises(ConfigError) as err:
        validate_config(changed("simulation.duration", 2.0))
    text = str(err.value)
    assert text.startswith("simulation.duration: 2 s at simulation.dt = 0.001 s, ")
    assert re.search(
        r"simulation\.record_every = 1 records 2,002 samples of \d+ numbers, about [0-9.]+ MiB: "
        r"more than 50% of the [0-9.]+ MiB of memory available; shorten simulation\.duration",
        text,
    ), text
    # A larger record_every makes the same duration fit.
    fits = apply_overrides(changed("simulation.duration", 2.0), ["simulation.record_every=2"])
    assert validate_config(fits)["simulation"]["record_every"] == 2


@pytest.mark.parametrize(
    "overrides, message",
    [
        ("simulation.dt=1e-3", "overrides: expected a list of key.path=value strings, got the text"),
        (b"simulation.dt=1e-3", "overrides: expected a list of key.path=value strings, got the text"),
        ({"simulation.dt": 1e-3}, "overrides: expected a list of key.path=value strings, got {"),
        (["simulation.dt=1e-3", 3], "overrides[1]: expected a key.path=value string, got 3"),
    ],
)
def test_overrides_must_be_a_list_of_strings(tmp_path, overrides, message):
    path = tmp_path / "unit.yaml"
    path.write_text(yaml.safe_dump(BASE))
    for call in (
        lambda: load_config(path, overrides=overrides),
        lambda: build_experiment(BASE, overrides),
        lambda: simulate(str(path), overrides),
    ):
        with pytest.raises(ConfigError) as err:
            call()
        assert str(err.value).startswith(message), str(err.value)
    # A list (or a tuple, or a generator) is taken.
    assert load_config(path, ("simulation.dt=0.0005",))["simulation"]["dt"] == 0.0005
    assert load_config(path, (t for t in ["secondary.gain=0"]))["secondary"]["gain"] == 0
