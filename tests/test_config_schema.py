"""The typed config: docs generated from the models, the JSON Schema (``pbvs-redundant
schema``), attribute access with the mapping interface kept, plain data in results, and
key paths through the models of a ``type``."""

from __future__ import annotations

import copy
import glob
import json
import os

import pytest
from test_config import BASE, changed

from pbvs_redundant.camera import OPTICAL_AXES
from pbvs_redundant.cli import main
from pbvs_redundant.control.estimator import ESTIMATOR_TYPES
from pbvs_redundant.control.null_space import NULL_SPACE_METHODS
from pbvs_redundant.control.passivity import SECONDARY_DIRECTIONS
from pbvs_redundant.exceptions import ConfigError
from pbvs_redundant.experiments.build import build_motion, simulate
from pbvs_redundant.experiments.config import dump_config, load_config, parse_yaml, validate_config
from pbvs_redundant.experiments.config_docs import TABLES, markdown_table, update_doc
from pbvs_redundant.experiments.schema import ExperimentConfig, json_schema
from pbvs_redundant.robot import BASE_JOINTS
from pbvs_redundant.simulation.continuous import SIMULATION_MODES
from pbvs_redundant.target import MOTION_TYPES

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
DOC = os.path.join(ROOT, "docs", "configuration.md")
CONFIGS = sorted(
    p
    for p in glob.glob(os.path.join(ROOT, "configs", "**", "*.yaml"), recursive=True)
    if not os.path.basename(p).startswith("sweep_")
)


# ---------------------------------------------------------------------------- the doc
def test_the_doc_tables_are_the_ones_the_models_give():
    text = open(DOC, encoding="utf-8").read()
    for name in TABLES:
        assert text.count(f"<!-- keys:{name} -->") == 1, f"docs/configuration.md lacks the table {name}"
    assert update_doc(text) == text, (
        "docs/configuration.md and the models of experiments/schema.py differ: run "
        "python -m pbvs_redundant.experiments.config_docs docs/configuration.md"
    )


def test_a_drifted_table_is_rewritten():
    text = open(DOC, encoding="utf-8").read()
    drifted = text.replace("| `K_xi` | number or n numbers | `20` |", "| `K_xi` | number | `10` |")
    assert drifted != text and update_doc(drifted) == text


def test_every_key_of_a_model_has_a_row_with_its_meaning():
    table = markdown_table("controller")
    for key in ("type", "nullspace", "K_xi", "K_c", "K_e", "W_c", "W_e", "inertia_shaped_damping", "K_d"):
        row = next(line for line in table.splitlines() if line.startswith(f"| `{key}` |"))
        assert len([c for c in row.split(" | ") if c.strip(" |")]) == 4, row
    motion = markdown_table("target.motion")
    assert "| `velocity` | 3 numbers | **required** (`line`) |" in motion
    assert "| `radius` | positive number | **required** (`circle`) |" in motion


# ---------------------------------------------------------------------------- JSON Schema
def test_the_schema_command_prints_the_json_schema(capsys, tmp_path):
    assert main(["schema"]) == 0
    printed = capsys.readouterr().out
    schema = json.loads(printed)
    assert list(schema["properties"]) == list(ExperimentConfig.model_fields)
    assert schema["required"] == ["robot", "reference"] and schema["additionalProperties"] is False
    out = tmp_path / "config.schema.json"
    assert main(["schema", "--out", str(out)]) == 0
    assert out.read_text() == printed and capsys.readouterr().out == ""


def test_the_schema_command_refuses_an_output_it_cannot_write(capsys, tmp_path):
    missing = tmp_path / "no" / "schema.json"
    assert main(["schema", "--out", str(missing)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and "--out" in err and str(missing) in err
    assert not (tmp_path / "no").exists()
    assert main(["schema", "--out", str(tmp_path)]) == 2  # a folder
    assert os.listdir(tmp_path) == []


def _enum(schema: dict, section: str, key: str) -> list:
    node = schema["$defs"][section]["properties"][key]
    node = next((n for n in node.get("anyOf", [node]) if "enum" in n or "items" in n), node)
    return node["enum"] if "enum" in node else node["items"]["enum"]


def test_the_choices_are_the_modules_own():
    schema = json_schema()
    assert _enum(schema, "ControllerConfig", "nullspace") == list(NULL_SPACE_METHODS)
    assert _enum(schema, "PostureSecondary", "direction") == list(SECONDARY_DIRECTIONS)
    assert _enum(schema, "EstimatorConfig", "type") == list(ESTIMATOR_TYPES)
    assert _enum(schema, "CameraConfig", "optical_axis") == list(OPTICAL_AXES)
    assert _enum(schema, "RobotConfig", "base_joint") == list(BASE_JOINTS)
    assert _enum(schema, "SimulationConfig", "mode") == list(SIMULATION_MODES)
    motions = schema["$defs"]["TargetConfig"]["properties"]["motion"]["oneOf"]
    tags = [schema["$defs"][m["$ref"].rsplit("/", 1)[1]]["properties"]["type"]["const"] for m in motions]
    assert tags == list(MOTION_TYPES)


@pytest.fixture(scope="module")
def validator():
    jsonschema = pytest.importorskip("jsonschema")
    return jsonschema.Draft202012Validator(json_schema())


@pytest.mark.parametrize("path", CONFIGS, ids=[os.path.relpath(p, ROOT) for p in CONFIGS])
def test_shipped_and_resolved_configs_satisfy_the_json_schema(validator, path):
    with open(path, encoding="utf-8") as fh:
        raw = parse_yaml(fh.read())
    assert not list(validator.iter_errors(raw))
    assert not list(validator.iter_errors(parse_yaml(dump_config(load_config(path)))))


@pytest.mark.parametrize(
    "key, value",
    [
        ("controller.K_x", 1),  # unknown key
        ("controller.K_c", [1, 2, 3, 4, 5]),  # 6 numbers
        ("controller.K_xi", 0),  # positive
        ("controller.nullspace", "qr"),
        ("secondary.margin", 0.1),  # only joint_limits has a margin
        ("target.motion", {"type": "line"}),  # velocity required
        ("simulation.record_every", 1.5),
        ("obstacles.0.normal", [0, 0]),
    ],
)
def test_the_json_schema_refuses_what_validation_refuses(validator, key, value):
    raw = changed(key, value)
    with pytest.raises(ConfigError):
        validate_config(raw)
    assert list(validator.iter_errors(raw)), f"the JSON Schema takes {key} = {value!r}"


# ---------------------------------------------------------------------------- the models
def test_a_config_is_read_by_attribute_and_as_the_mapping_it_was():
    config = validate_config(BASE)
    assert config.controller.K_c == config["controller"]["K_c"] == [200.0, 200.0, 100.0, 100.0, 100.0, 200.0]
    assert config.secondary.q_ref == [1.39, -1.57, -0.87, 0.0] and config.obstacles[0].name == "wall"
    assert config.target.motion.velocity == [0.0, -0.1, 0.0]
    assert config == config.to_dict() and config["secondary"] == config.to_dict()["secondary"]
    assert "urdf" in config["robot"] and "example_robot_data" not in config["robot"]
    assert config.get("bogus") is None and config["secondary"].get("margin", 0.3) == 0.3
    with pytest.raises(KeyError):
        config["robot"]["example_robot_data"]
    with pytest.raises(ValueError):  # frozen: a changed copy is made by validating again
        config.name = "other"
    assert validate_config({**config.to_dict(), "name": "other"}).name == "other"


def test_results_and_resolved_files_hold_plain_data(tmp_path):
    config = validate_config(changed("simulation.duration", 0.003))
    result = simulate(config)
    stored = result.metadata["config"]
    assert type(stored) is dict and stored == config.to_dict()
    assert json.loads(json.dumps(stored)) == stored
    assert parse_yaml(dump_config(config)) == stored == parse_yaml(dump_config(stored))


@pytest.mark.parametrize(
    "key, value, message",
    [
        # Through the model a `type` picks, and lists inside it.
        ("target.motion", {"type": "circle", "radius": 0.1, "angular_rate": 1, "spin": [0, 0, float("nan")]},
         "target.motion.spin[2]: expected a finite number, got NaN"),
        ("secondary", {"type": "joint_limits", "gain": 1, "margin": 0.7},
         "secondary.margin: expected a fraction of the joint range in (0, 0.5], got 0.7"),
        ("secondary", {"type": "posture", "gain": 1, "q_ref": [0, 0, "x", 0]},
         "secondary.q_ref[2]: expected a number, got 'x'"),
        ("obstacles.1", {"point": [0, 0, 0], "normal": [1, 0, 0], "size": [1, -1]},
         "obstacles[1].size[1]: expected a positive number, got -1"),
        # A misspelt key is named rather than the key it was meant to be.
        ("target.motion", {"type": "line", "velocty": [0, 1, 0]},
         "target.motion.velocty: unknown key; valid keys here: type, velocity, angular_velocity, "
         "duration, time_scale"),
        # An unknown key is refused even when null (null means "the default" for known keys).
        ("controller.K_x", None, "controller.K_x: unknown key"),
        ("target.motion.type", None, "target.motion.type: expected text, got None"),
        ("reference.rpy", {"yaw": 1}, "reference.rpy: expected 3 numbers, got {'yaw': 1}"),
    ],
)
def test_key_paths_through_the_models(key, value, message):
    raw = changed("obstacles", BASE["obstacles"] * 2) if key.startswith("obstacles.1") else BASE
    raw = copy.deepcopy(raw)
    target, parts = raw, key.split(".")
    for part in parts[:-1]:
        target = target[int(part)] if part.isdigit() else target.setdefault(part, {})
    last = parts[-1]
    target[int(last) if last.isdigit() else last] = value
    with pytest.raises(ConfigError) as err:
        validate_config(raw)
    assert str(err.value).startswith(message), str(err.value)


def test_a_null_known_key_takes_its_default():
    config = validate_config(changed("controller.K_e", None))
    assert config.controller.K_e == 50.0


def test_build_motion_validates_a_mapping():
    assert build_motion({"type": "line", "velocity": [0, 1, 0]}).duration == float("inf")
    with pytest.raises(ConfigError, match=r"^target\.motion\.radius: expected a positive number, got 0"):
        build_motion({"type": "circle", "radius": 0, "angular_rate": 1})
