"""One experiment as a YAML file: loading, overrides, validation and dumping.

``load_config(path)`` reads a file with ``parse_yaml`` (PyYAML's safe loader; a key
given twice is an error), applies ``--set``-style overrides, and validates it into an
``ExperimentConfig`` (the typed models of ``schema.py``) with every default filled in
and every path made absolute. Validation is idempotent: a loaded config, or its plain
data (``config.to_dict()``, ``config.resolved.yaml``), validates to itself.

Besides the models' own checks, validation checks what needs the robot model (the
sizes of q0, dq0, K_xi, K_d, q_ref and the disturbance amplitude) and the memory the
recording would take. Every error is a ``ConfigError`` whose message starts with the key
path, for example ``controller.K_c: expected 6 numbers, got 5``. The full reference is
``docs/configuration.md``.
"""

from __future__ import annotations

import copy
import json
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

import yaml
from pydantic import ValidationError

from ..exceptions import ConfigError, PbvsError
from ..robot import Robot, file_digest
from .schema import MARKER_CORNERS, ExperimentConfig, Section, config_error, describe, key_path

__all__ = [
    "ExperimentConfig",
    "as_config",
    "build_robot",
    "dump_config",
    "load_config",
    "parse_override",
    "safe_name",
    "validate_config",
]

_NAME_CHARS = re.compile(r"[^A-Za-z0-9_.-]+")


def _join(path: str, key) -> str:
    return key_path([path, key] if path else [key])


# ---------------------------------------------------------------------------- validation
def validate_config(
    raw, base_dir: str | os.PathLike | None = None, *, check_robot: bool = True
) -> ExperimentConfig:
    """The ``ExperimentConfig`` of ``raw``: defaults filled in and paths made absolute.

    Args:
        raw: The parsed YAML mapping, or a validated config (validated again).
        base_dir: Folder that relative paths (``robot.urdf``) are relative to; default cwd.
        check_robot: Load the robot model to check q0, dq0, K_xi, q_ref against it (and
            fill in ``robot.dq0``), and the recording against the memory.
    """
    base_dir = os.path.abspath(os.fspath(base_dir) if base_dir is not None else os.getcwd())
    if isinstance(raw, Section):
        raw = raw.to_dict()
    try:
        config = ExperimentConfig.model_validate(raw, context={"base_dir": base_dir})
    except ValidationError as exc:
        raise config_error(exc) from None
    if check_robot:
        config = _check_against_robot(config)
    return config


#: Robots built for validation, by robot section and URDF content: only their sizes and name
#: are read, so one Robot serves every config of a sweep over one arm.
_CHECK_ROBOTS: dict[str, Robot] = {}
_CHECK_ROBOTS_SIZE = 4


def _robot_for_checks(config: ExperimentConfig) -> Robot:
    """``build_robot(config)``, cached: only its sizes and name are read by the checks."""
    spec = config.robot.model_dump(mode="json", exclude={"q0", "dq0", "plant_mass_scale"})
    stamp = file_digest(spec["urdf"]) if spec.get("urdf") else None
    key = json.dumps([spec, stamp], sort_keys=True, default=str)
    robot = _CHECK_ROBOTS.get(key)
    if robot is None:
        robot = build_robot(config)
        if len(_CHECK_ROBOTS) >= _CHECK_ROBOTS_SIZE:
            _CHECK_ROBOTS.pop(next(iter(_CHECK_ROBOTS)))
        _CHECK_ROBOTS[key] = robot
    return robot


def build_robot(config: ExperimentConfig) -> Robot:
    """The robot of ``config.robot`` (a URDF file or an example-robot-data name)."""
    if not isinstance(config, ExperimentConfig):
        config = validate_config(config, check_robot=False)
    spec = config.robot
    kwargs = dict(
        base_joint=spec.base_joint,
        task_axes=spec.task_axes,
        locked_joints=spec.locked_joints,
        gravity=spec.gravity,
    )
    with wrap_errors("robot"):
        if spec.urdf:
            return Robot.from_urdf(spec.urdf, spec.camera_frame, **kwargs)
        return Robot.from_example_robot_data(spec.example_robot_data, spec.camera_frame, **kwargs)


def _check_against_robot(config: ExperimentConfig) -> ExperimentConfig:
    """Checks that need the robot model: q0, dq0, K_xi, K_d, q_ref and disturbance sizes,
    and the memory of the recording; ``robot.dq0`` defaults to zeros of n."""
    robot = _robot_for_checks(config)
    nq, nv, name = robot.nq, robot.nv, robot.name
    sizes = f"{nq} numbers" if nq == nv else f"{nq} configuration entries or {nv} joint angles"

    def check_q(key, value):
        if len(value) not in (nq, nv):
            raise ConfigError(f"{key}: expected {sizes} for {name}, got {len(value)}")

    def check_n(key, value):
        if isinstance(value, list) and len(value) != nv:
            raise ConfigError(f"{key}: expected a number or {nv} numbers for {name}, got {len(value)}")

    check_q("robot.q0", config.robot.q0)
    if config.robot.dq0 is None:
        robot_spec = config.robot.model_copy(update={"dq0": [0.0] * nv})
        config = config.model_copy(update={"robot": robot_spec})
    elif len(config.robot.dq0) != nv:
        raise ConfigError(f"robot.dq0: expected {nv} numbers for {name}, got {len(config.robot.dq0)}")
    check_n("controller.K_xi", config.controller.K_xi)
    check_n("controller.K_d", config.controller.K_d)
    sec = config.secondary
    if sec.type == "posture":
        check_q("secondary.q_ref", sec.q_ref)
    if sec.type != "none" and sec.gain > 0 and robot.r == 0:
        raise ConfigError(f"secondary.gain: {name} has no redundancy (r = 0) for a secondary objective")
    if config.disturbance.type != "none":
        check_n("disturbance.amplitude", config.disturbance.amplitude)
    _check_memory(config, robot)
    return config


# ---------------------------------------------------------------------------- YAML and overrides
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
            f"{describe(overrides)}; pass a list, e.g. [{describe(overrides)}]"
        )
    if isinstance(overrides, Mapping) or not isinstance(overrides, Iterable):
        raise ConfigError(
            f"overrides: expected a list of key.path=value strings, got {describe(overrides)}"
        )
    out = list(overrides)
    for i, text in enumerate(out):
        if not isinstance(text, str):
            raise ConfigError(f"overrides[{i}]: expected a key.path=value string, got {describe(text)}")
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
    if os.path.isdir(path):
        raise ConfigError(f"{path}: is a folder; expected a config YAML file (e.g. configs/panda_tracking.yaml)")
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
    path: str | os.PathLike,
    overrides: Iterable[str] | None = None,
    *,
    check_robot: bool = True,
    data: dict | None = None,
) -> ExperimentConfig:
    """Read, override and validate one experiment file.

    Args:
        path: The YAML file; relative paths inside it are relative to its folder.
        overrides: ``"key.path=value"`` strings (values parsed as YAML), applied before
            validation, e.g. ``["simulation.duration=0.5", "secondary.gain=0"]``.
        check_robot: Load the robot model to check sizes against it.
        data: The file's mapping when it was read already (``read_yaml(path)``); it is
            not read again.

    Returns:
        The validated ``ExperimentConfig``, defaults filled in. ``name`` defaults to the
        file name without extension.
    """
    path = os.fspath(path)
    raw = read_yaml(path) if data is None else dict(data)
    raw.setdefault("name", os.path.splitext(os.path.basename(path))[0])
    raw = apply_overrides(raw, overrides)
    return validate_config(raw, os.path.dirname(os.path.abspath(path)), check_robot=check_robot)


def as_config(config, overrides: Iterable[str] | None = None) -> ExperimentConfig:
    """A validated config from a path, a raw mapping or an already validated config
    (with overrides validated again, as they apply to its plain data; without, only the
    checks against the robot are run, which a config made with ``check_robot=False`` lacks)."""
    if isinstance(config, (str, os.PathLike)):
        return load_config(config, overrides)
    if isinstance(config, ExperimentConfig):
        if not check_overrides(overrides):  # the models' checks are idempotent: not again
            return _check_against_robot(config)
        config = config.to_dict()
    if isinstance(config, Mapping):
        return validate_config(apply_overrides(dict(config), overrides))
    raise ConfigError(f"config: expected a file path or a mapping, got {type(config).__name__}")


def dump_config(config: ExperimentConfig, path: str | os.PathLike | None = None) -> str:
    """The config (validated, or its plain data) as YAML text (``config.resolved.yaml``);
    written to ``path`` if given."""
    if isinstance(config, Section):
        config = config.to_dict()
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


# ---------------------------------------------------------------------------- files
#: Keys whose value is a file the run reads (validation makes them absolute). Meshes a
#: URDF names are only drawn, never simulated, so they are not among them.
FILE_KEYS = ("robot.urdf",)


def referenced_files(config: ExperimentConfig) -> dict[str, str]:
    """Key path -> path of each file a validated config (or its plain data) points to
    (``FILE_KEYS``)."""
    if isinstance(config, Section):
        config = config.to_dict()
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
    from ..control.layout import output_layout as layout
    from ..simulation.recorder import record_columns

    sim = config.simulation
    step = sim.control_period if sim.mode == "sampled" else sim.dt
    samples = round(sim.duration / step) // sim.record_every + 2
    k = MARKER_CORNERS if config.target.points is None else len(config.target.points)
    walls = len(config.obstacles)
    row = record_columns(robot.nq, robot.nv, layout(robot.n, robot.m)["head"][1])["head"][1]
    floats = row + 6 + 2 * (2 * k) + 1  # + e_e_true, features(_est), joint-limit distance
    if walls:
        floats += 3 * (robot.model.njoints - 1) + walls + 1  # joint origins, distances, min
    if sim.mode == "sampled":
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


def _check_memory(config: ExperimentConfig, robot: Robot) -> None:
    available = available_memory()
    if not available:
        return
    samples, floats, needed = recording_size(config, robot)
    limit = MEMORY_FRACTION * available
    if needed > limit:
        sim = config.simulation
        step = (
            f"simulation.control_period = {sim.control_period:g} s"
            if sim.mode == "sampled"
            else f"simulation.dt = {sim.dt:g} s"
        )
        raise ConfigError(
            f"simulation.duration: {sim.duration:g} s at {step}, simulation.record_every = "
            f"{sim.record_every} records {samples:,} samples of {floats} numbers, about "
            f"{_bytes(needed)}: more than {MEMORY_FRACTION:.0%} of the {_bytes(available)} of "
            "memory available; shorten simulation.duration or raise simulation.dt or "
            "simulation.record_every"
        )


def _bytes(n: float) -> str:
    for unit in ("B", "KiB", "MiB", "GiB", "TiB", "PiB"):
        if n < 1024 or unit == "PiB":
            return f"{n:.3g} {unit}" if unit != "B" else f"{int(n)} B"
        n /= 1024
    return f"{n:.3g} EiB"
