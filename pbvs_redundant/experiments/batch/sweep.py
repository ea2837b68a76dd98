"""The sweep grammar: a base config and the values to vary, expanded into validated runs.

See the package docstring of ``experiments.batch`` for the file format."""

from __future__ import annotations

import copy
import functools
import hashlib
import itertools
import json
import math
import os
import re
import sys
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from ...exceptions import ConfigError, PbvsError
from ...robot import file_digest
from ..config import ExperimentConfig, read_yaml, referenced_files, set_key_path, validate_config
from ..schema import _FLOAT_TEXT
from ..schema import describe as _short

SWEEP_KEYS = ("name", "description", "base", "set", "sweep", "seeds", "random", "summary")
DISTRIBUTIONS = ("normal", "uniform")
EXECUTORS = ("local", "dask")
#: Metrics plotted against each swept value when the sweep file names none.
DEFAULT_SUMMARY_METRICS = (
    "max_control_error",
    "final_control_error",
    "max_estimation_error",
    "max_torque",
)
#: Hex digits of the config hash in a run folder's name.
HASH_LENGTH = 10
#: Characters kept in a run label (others become "_").
_LABEL_CHARS = r"[^A-Za-z0-9_.,=+-]+"
_LABEL_LENGTH = 80

class BatchError(PbvsError, RuntimeError):
    """A batch that cannot start: the output folder is in use, or the executor is missing."""



# ---------------------------------------------------------------------------- the sweep
@dataclass(frozen=True)
class RunSpec:
    """One run of a sweep.

    Attributes:
        index: Position in the sweep (the rows of summary.csv follow it).
        values: Swept key path -> this run's value (grid keys, then zip keys).
        seed: The run's seed, or None for a sweep without ``seeds``.
        label: Readable name made from the values, e.g. ``K_xi=10_gain=2_seed=1``.
        digest: Short hash of the resolved config (``name``, ``description`` excluded) and
            of the files it points to (``config_digest``).
        config: The validated config as plain data (``ExperimentConfig.to_dict()``, what
            ``config.resolved.yaml`` holds: it pickles and dumps as it is); its ``name``
            is the folder name.
        blocks: The sweep blocks the run belongs to (a list of blocks under ``sweep``).
    """

    index: int
    values: dict[str, Any]
    seed: int | None
    label: str
    digest: str
    config: dict
    blocks: tuple[int, ...] = (0,)

    @property
    def folder(self) -> str:
        """The run folder's name in the batch output folder."""
        return f"{self.label}-{self.digest}"


@dataclass(frozen=True)
class Sweep:
    """A parsed, expanded and validated sweep.

    Attributes:
        name: The sweep's name.
        source: Where it came from (the sweep file, or ``"sweep"``), for messages.
        keys: The swept key paths, grid first, then zip.
        seeded: Whether the sweep has ``seeds``.
        runs: Every run, in sweep order.
        metrics: Metrics drawn in the summary plots.
        against: Swept keys the plots are drawn against (None: every swept key).
        blocks: (keys, groups) of each block of ``sweep``; groups are the keys that vary
            together (each grid key alone, each zip group).
    """

    name: str
    source: str
    keys: tuple[str, ...]
    seeded: bool
    runs: tuple[RunSpec, ...]
    metrics: tuple[str, ...] = DEFAULT_SUMMARY_METRICS
    against: tuple[str, ...] | None = None
    blocks: tuple[tuple[tuple[str, ...], tuple[tuple[str, ...], ...]], ...] = ()


def _fail(path: str, message: str) -> ConfigError:
    return ConfigError(f"{path}: {message}")


def _split_key(key, path: str) -> list[str | int]:
    if not isinstance(key, str) or not key.strip():
        raise _fail(path, f"expected a key path such as controller.K_c, got {key!r}")
    parts: list[str | int] = []
    for part in key.strip().split("."):
        if not part:
            raise _fail(path, f"empty key in the path {key!r}")
        parts.append(int(part) if part.isdigit() else part)
    if isinstance(parts[0], int):
        raise _fail(path, f"the key path {key!r} must start with a key name")
    return parts


def _set_path(node: dict, key: str, value, where: str) -> None:
    """``node[key.path] = value`` on a raw config, creating missing mappings (as ``--set``)."""
    parts = _split_key(key, where)
    try:
        set_key_path(node, parts, value)
    except ConfigError as exc:
        raise _fail(where, f"{exc} of the base config") from None


def get_path(node, key: str, where: str):
    for part in _split_key(key, where):
        try:
            node = node[part]
        except (KeyError, IndexError, TypeError):
            raise _fail(where, f"{key} is not a key of the resolved config") from None
    return node


def _mapping(value, path: str) -> dict:
    if not isinstance(value, Mapping):
        raise _fail(path, f"expected a mapping, got {_short(value)}")
    return dict(value)


def _value_lists(raw, path: str) -> dict[str, list]:
    table = _mapping(raw, path)
    out = {}
    for key, values in table.items():
        where = f"{path}.{key}"
        _split_key(key, where)
        if not isinstance(values, list) or not values:
            raise _fail(where, f"expected a non-empty list of values, got {_short(values)}")
        out[key.strip()] = [_as_number(v) for v in values]
    return out


def _as_number(value):
    """A number PyYAML left as text (``1e-3``, ``1.0e6``: YAML 1.1) as a float; else as is."""
    if isinstance(value, str) and _FLOAT_TEXT.match(value.strip()):
        return float(value)
    if isinstance(value, list):
        return [_as_number(v) for v in value]
    return value


def _seeds(raw, path: str = "seeds") -> list[int] | None:
    if raw is None:
        return None
    if isinstance(raw, bool):
        raise _fail(path, f"expected a count or a list of integers, got {raw!r}")
    if isinstance(raw, int):
        if raw < 1:
            raise _fail(path, f"expected a positive count of seeds, got {raw}")
        return list(range(raw))
    if not isinstance(raw, list) or not raw:
        raise _fail(path, f"expected a count or a non-empty list of integers, got {_short(raw)}")
    for i, s in enumerate(raw):
        if isinstance(s, bool) or not isinstance(s, int) or s < 0:
            raise _fail(f"{path}[{i}]", f"expected an integer >= 0, got {s!r}")
    if len(set(raw)) != len(raw):
        raise _fail(path, f"seeds must be distinct, got {raw}")
    return list(raw)


def _random_items(raw, path: str = "random") -> dict[str, tuple[str, Any]]:
    items = {}
    for key, spec in _mapping(raw, path).items():
        where = f"{path}.{key}"
        _split_key(key, where)
        spec = _mapping(spec, where)
        if len(spec) != 1 or next(iter(spec)) not in DISTRIBUTIONS:
            raise _fail(
                where,
                f"expected one of {{normal: sigma}}, {{uniform: half_width}}, got {_short(spec)}",
            )
        kind, scale = next(iter(spec.items()))
        scales = scale if isinstance(scale, list) else [scale]
        for s in scales:
            if isinstance(s, bool) or not isinstance(s, (int, float)) or not s >= 0:
                raise _fail(f"{where}.{kind}", f"expected a number >= 0 (or a list), got {s!r}")
            if isinstance(s, int) and s > sys.float_info.max:
                raise _fail(f"{where}.{kind}", f"the integer {_short(s)} is beyond a float's range")
            if not math.isfinite(s):
                raise _fail(f"{where}.{kind}", f"expected a finite number, got {s!r}")
        items[key.strip()] = (kind, scale)
    return items


def _perturb(value, kind: str, scale, seed: int, key: str, where: str):
    rng = np.random.default_rng([seed, zlib.crc32(key.encode())])
    scalar = not isinstance(value, list)
    arr = np.atleast_1d(np.asarray(value, dtype=float)) if _numeric(value) else None
    if arr is None or arr.ndim != 1:
        raise _fail(where, f"can only perturb a number or a list of numbers, got {_short(value)}")
    scale = np.broadcast_to(np.asarray(scale, dtype=float), arr.shape) if _numeric(scale) else None
    if scale is None or (np.ndim(scale) and scale.shape != arr.shape):
        raise _fail(where, f"expected one scale or {arr.size} scales")
    if kind == "normal":
        drawn = arr + scale * rng.standard_normal(arr.shape)
    else:
        drawn = arr + scale * rng.uniform(-1.0, 1.0, arr.shape)
    out = [float(x) for x in drawn]
    return out[0] if scalar else out


def _numeric(value) -> bool:
    if isinstance(value, bool):
        return False
    if isinstance(value, (int, float)):
        return True
    return isinstance(value, list) and all(
        isinstance(v, (int, float)) and not isinstance(v, bool) for v in value
    )


def _format(value) -> str:
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return ",".join(_format(v) for v in value)
    if isinstance(value, Mapping):
        return ",".join(f"{k}={_format(v)}" for k, v in value.items())
    return str(value)


def _short_names(keys: Sequence[str]) -> dict[str, str]:
    """The last named part of each key path (with its list index), or the path if ambiguous."""

    def tail(key):
        parts = key.split(".")
        k = len(parts) - 1
        while k > 0 and parts[k].isdigit():
            k -= 1
        return ".".join(parts[k:])

    shorts = {key: tail(key) for key in keys}
    counts: dict[str, int] = {}
    for s in shorts.values():
        counts[s] = counts.get(s, 0) + 1
    return {key: (s if counts[s] == 1 else key) for key, s in shorts.items()}


def _label(values: Mapping[str, Any], seed: int | None, shorts: Mapping[str, str]) -> str:
    parts = [f"{shorts[k]}={_format(v)}" for k, v in values.items()]
    if seed is not None:
        parts.append(f"seed={seed}")
    text = re.sub(_LABEL_CHARS, "_", "_".join(parts)).strip("._-") or "base"
    return text[:_LABEL_LENGTH]


def config_digest(config: ExperimentConfig | Mapping) -> str:
    """Short hash of a resolved config and of the files it points to [hex].

    Covers the config (``name`` and ``description`` left out) and the bytes of every file
    it references (``config.referenced_files``: the URDF), so that editing a link mass
    in the URDF makes the run a new one on resume.
    """
    if isinstance(config, ExperimentConfig):
        config = config.to_dict()
    body = {k: v for k, v in config.items() if k not in ("name", "description")}
    files = {}
    for key, path in referenced_files(config).items():
        try:
            files[key] = file_digest(path)
        except OSError as exc:
            raise _fail(key, f"cannot read {path!r} ({exc.strerror or exc})") from None
    if files:
        body["referenced_files"] = files
    text = json.dumps(body, sort_keys=True, separators=(",", ":"), default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:HASH_LENGTH]


@functools.lru_cache(maxsize=1)
def metric_names() -> tuple[tuple[str, ...], str]:
    """(the numeric metrics a run writes to metrics.json, the form of the one named by a time).

    Derived from the code that writes them (``Result.metrics`` and
    ``output.tracking_metrics``, as ``write_run`` calls them), on a small made-up result
    that has every optional series (walls, joint limits, a moving target, a sampled camera) so that every
    metric that some run can have is there. Lists and flags are left out: they are not
    plotted.
    """
    from ...simulation.result import SAMPLED_METRICS, Result
    from ..folders import SETTLING_TIME, tracking_metrics
    from ..l2_gain import HEADLINE_METRICS

    t = np.linspace(0.0, 4.0 * SETTLING_TIME, 5)
    k, n, r = len(t), 3, 1
    ones = lambda *shape: np.ones((k, *shape))  # noqa: E731
    arrays = {
        "t": t, "q": ones(n), "dq": ones(n), "tau": ones(n), "xi_e": ones(n),
        "e_c": ones(6), "e_e": ones(6), "e_e_true": ones(6), "xnd_dot": ones(r), "xi_n": ones(r),
        "V": ones(), "dissipated": ones(), "supplied": ones(), "manipulability": ones(),
        "condition_number": ones(), "g_co": np.tile(np.eye(4), (k, 1, 1)),
        "min_obstacle_distance": ones(), "joint_limit_distance": ones(),
    }  # fmt: skip
    motion = {"type": "line", "duration": 2.0 * SETTLING_TIME, "time_scale": 1.0}
    # The sampled mode's camera counts too (images, usable_images, longest_image_gap).
    meta = {"reference_pose": np.eye(4).tolist(), "wall_time": 1.0,
            "config": {"target": {"motion": motion}},
            "images": 1, "usable_images": 1, "longest_image_gap": 0.0,
            # The plant's and the rendered camera's (the sampled loop's metadata).
            **{name: 0.0 for name in SAMPLED_METRICS}}  # fmt: skip
    result = Result(arrays, meta)
    after = result.metrics(after=motion["duration"])
    timed = [m for m in after if m not in result.metrics()]
    written = {**after, **tracking_metrics(result), **{name: 0.0 for name in HEADLINE_METRICS}}
    names = tuple(
        sorted(
            m
            for m, v in written.items()
            if m not in timed and isinstance(v, (int, float)) and not isinstance(v, bool)
        )
    )
    form = timed[0].replace(f"{motion['duration']:g}s", "<t>s") if timed else ""
    return names, form


def _check_metrics(metrics, path: str = "summary.metrics") -> list[str]:
    if not isinstance(metrics, list) or not all(isinstance(m, str) for m in metrics):
        raise _fail(path, f"expected a list of metric names, got {_short(metrics)}")
    names, form = metric_names()
    timed = re.compile(re.escape(form).replace(re.escape("<t>"), r"[0-9.e+-]+") + "$")
    for i, m in enumerate(metrics):
        if m not in names and not (form and timed.match(m)):
            valid = ", ".join(names) + (f", {form}" if form else "")
            raise _fail(f"{path}[{i}]", f"{m!r} is not a metric; valid metrics: {valid}")
    return metrics


def load_sweep(path: str | os.PathLike, data: Mapping | None = None) -> Sweep:
    """Read and expand a sweep file; every run's config is validated (a ``ConfigError`` if not).

    ``data``: the file's mapping when it was read already (``read_yaml(path)``).
    """
    path = os.fspath(path)
    raw = read_yaml(path) if data is None else data
    name = os.path.splitext(os.path.basename(path))[0]
    return expand_sweep(raw, os.path.dirname(os.path.abspath(path)), name=name, source=path)


def expand_sweep(
    raw: Mapping,
    base_dir: str | os.PathLike | None = None,
    *,
    name: str = "sweep",
    source: str = "sweep",
) -> Sweep:
    """Expand a parsed sweep mapping into validated runs.

    Args:
        raw: The sweep (the keys of the module docstring).
        base_dir: Folder a ``base`` path is relative to (default: the working folder).
        name: Default sweep name.
        source: Prefix of error messages (the sweep file).
    """
    try:
        return _expand(raw, base_dir, name, source)
    except ConfigError as exc:
        raise ConfigError(f"{source}: {exc}") from None


def _expand(raw, base_dir, default_name: str, source: str) -> Sweep:
    base_dir = os.path.abspath(os.fspath(base_dir) if base_dir is not None else os.getcwd())
    top = _mapping(raw, "sweep file")
    for key in top:
        if key not in SWEEP_KEYS:
            raise _fail(str(key), f"unknown key; valid sweep keys: {', '.join(SWEEP_KEYS)}")
    if top.get("base") is None:
        raise _fail("base", "required key is missing (a config file or an inline config)")
    name = top.get("name") or default_name
    if not isinstance(name, str):
        raise _fail("name", f"expected text, got {_short(name)}")

    base = top["base"]
    if isinstance(base, str):
        base_path = os.path.normpath(os.path.join(base_dir, os.path.expanduser(base)))
        try:
            base_raw = read_yaml(base_path)
        except ConfigError as exc:
            raise _fail("base", str(exc)) from None
        base_raw.setdefault("name", os.path.splitext(os.path.basename(base_path))[0])
        config_dir = os.path.dirname(base_path)
    elif isinstance(base, Mapping):
        base_raw, config_dir = dict(base), base_dir
    else:
        raise _fail("base", f"expected a config file path or an inline config, got {_short(base)}")

    fixed = _mapping(top.get("set") or {}, "set")
    raw_sweep = top.get("sweep") or {}
    if isinstance(raw_sweep, list):
        blocks = [_block(b, f"sweep[{j}]") for j, b in enumerate(raw_sweep)]
    else:
        blocks = [_block(raw_sweep, "sweep")]
    seeds = _seeds(top.get("seeds"))
    random_items = _random_items(top.get("random") or {})
    if random_items and seeds is None:
        raise _fail("random", "needs seeds: (a count or a list) to draw from")
    if seeds is not None:
        for block in blocks:
            if "simulation.seed" in block.keys:
                raise _fail(
                    f"{block.origin['simulation.seed']}.simulation.seed", "is set by seeds:"
                )
    summary = _mapping(top.get("summary") or {}, "summary")
    for key in summary:
        if key not in ("metrics", "against"):
            raise _fail(f"summary.{key}", "unknown key; valid keys here: metrics, against")
    metrics = _check_metrics(summary.get("metrics", list(DEFAULT_SUMMARY_METRICS)))

    keys: tuple[str, ...] = ()
    for block in blocks:
        keys += tuple(k for k in block.keys if k not in keys)
    shorts = _short_names(keys)
    found: dict[str, tuple[RunSpec, set[int]]] = {}
    for j, block in enumerate(blocks):
        in_block: dict[str, RunSpec] = {}
        for rows in itertools.product(*block.axes):
            chosen = {k: iv for row in rows for k, iv in row.items()}
            chosen = {k: chosen[k] for k in block.keys}
            for seed in seeds if seeds is not None else [None]:
                spec = _make_run(
                    len(found),
                    base_raw,
                    config_dir,
                    fixed,
                    chosen,
                    block.origin,
                    seed,
                    random_items,
                    shorts,
                )
                other = in_block.get(spec.digest)
                if other is not None:
                    raise _fail(
                        "sweep",
                        f"runs {other.label!r} and {spec.label!r} resolve to the same config "
                        f"(hash {spec.digest}); drop the duplicate values",
                    )
                in_block[spec.digest] = spec
                # A run that several blocks share (the nominal point of a one-factor-at-a-
                # time study) is run once and belongs to each of them.
                if spec.digest in found:
                    found[spec.digest][1].add(j)
                else:
                    found[spec.digest] = (spec, {j})
    runs = tuple(replace(spec, blocks=tuple(sorted(js))) for spec, js in found.values())
    against = summary.get("against")
    if against is not None:
        if not isinstance(against, list) or not all(k in keys for k in against):
            valid = ", ".join(keys)
            raise _fail("summary.against", f"expected swept keys ({valid}), got {against}")
        against = tuple(against)
    return Sweep(
        name,
        source,
        keys,
        seeds is not None,
        runs,
        tuple(metrics),
        against,
        tuple((b.keys, b.groups) for b in blocks),
    )


@dataclass(frozen=True)
class _Block:
    """One block of ``sweep``: its keys, the axes a run takes one row of, and origins."""

    keys: tuple[str, ...]
    groups: tuple[tuple[str, ...], ...]
    axes: list
    origin: dict[str, str]


def _block(raw, path: str) -> _Block:
    block = _mapping(raw, path)
    for key in block:
        if key not in ("grid", "zip"):
            raise _fail(f"{path}.{key}", "unknown key; valid keys here: grid, zip")
    grid = _value_lists(block.get("grid") or {}, f"{path}.grid")
    # zip: one mapping of lists advanced together, or a list of such groups (each group
    # advanced on its own, the groups crossed with each other and with the grid).
    raw_zip = block.get("zip") or {}
    groups = raw_zip if isinstance(raw_zip, list) else [raw_zip]
    zips: list[tuple[str, dict[str, list]]] = []
    for j, group in enumerate(groups):
        where = f"{path}.zip[{j}]" if isinstance(raw_zip, list) else f"{path}.zip"
        table = _value_lists(group, where)
        lengths = {len(v) for v in table.values()}
        if len(lengths) > 1:
            sizes = ", ".join(f"{k}: {len(v)}" for k, v in table.items())
            raise _fail(where, f"the lists must have one length, got {sizes}")
        if table:
            zips.append((where, table))
    origin = {k: f"{path}.grid" for k in grid}
    for where, table in zips:
        for key in table:
            if key in origin:
                raise _fail(f"{where}.{key}", "is swept twice (in grid or another zip group)")
            origin[key] = where
    # One axis per grid key and per zip group; a run takes one row of every axis.
    axes = [[{k: (i, v)} for i, v in enumerate(values)] for k, values in grid.items()]
    for _, table in zips:
        n = len(next(iter(table.values())))
        axes.append([{k: (i, table[k][i]) for k in table} for i in range(n)])
    keys = tuple(grid) + tuple(k for _, t in zips for k in t)
    groups = tuple((k,) for k in grid) + tuple(tuple(t) for _, t in zips)
    return _Block(keys, groups, axes, origin)


def _make_run(index, base_raw, config_dir, fixed, chosen, origin, seed, random_items, shorts):
    # Deep copies: values that are not plain JSON (a date in a mapping given from Python)
    # reach validation, which names their key.
    raw = copy.deepcopy(base_raw)
    for key, value in fixed.items():
        _set_path(raw, key, copy.deepcopy(value), f"set.{key}")
    for key, (i, value) in chosen.items():
        _set_path(raw, key, copy.deepcopy(value), f"{origin[key]}.{key}[{i}]")
    if seed is not None:  # a seed also seeds the simulation (the camera's pixel noise)
        _set_path(raw, "simulation.seed", seed, "seeds")
    values = {k: v for k, (_, v) in chosen.items()}
    label = _label(values, seed, shorts)

    def blame(exc: ConfigError) -> ConfigError:
        path = str(exc).split(":", 1)[0]
        for key, (i, value) in chosen.items():
            if path == key or path.startswith((key + ".", key + "[")):
                return _fail(f"{origin[key]}.{key}[{i}] = {_format(value)}", str(exc))
        for key in random_items:
            if path == key or path.startswith((key + ".", key + "[")):
                return _fail(f"random.{key} (seed {seed})", str(exc))
        for key in fixed:
            if path == key or path.startswith((key + ".", key + "[")):
                return _fail(f"set.{key}", str(exc))
        return _fail(f"run {index} ({label})", str(exc))

    try:
        config = validate_config(raw, config_dir).to_dict()
        if random_items:
            for key, (kind, scale) in random_items.items():
                where = f"random.{key}"
                value = get_path(config, key, where)
                _set_path(config, key, _perturb(value, kind, scale, seed, key, where), where)
            config = validate_config(config, config_dir).to_dict()
    except ConfigError as exc:
        if str(exc).startswith(("random.", "set.", "sweep.")):
            raise
        raise blame(exc) from None
    digest = config_digest(config)
    config["name"] = f"{label}-{digest}"
    return RunSpec(index, values, seed, label, digest, config)


