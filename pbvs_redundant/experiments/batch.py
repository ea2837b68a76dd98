"""Sweeps: many runs of one experiment, in worker processes or on a Dask cluster, resumable.

A sweep file (YAML) names a base experiment and the values to vary::

    name: gains                  # default: the sweep file's name without .yaml
    base: ../configs/paper_sim1_obstacle.yaml   # a config file (relative to this file)
                                 # or an inline config mapping
    set:                         # optional: fixed overrides for every run
      simulation.duration: 0.5
    sweep:
      grid:                      # cartesian product over key paths
        controller.K_xi: [10, 20]
        secondary.gain: [0, 2]
      zip:                       # lists of one length, advanced together (crossed with grid)
        target.motion.velocity: [[0, -0.1, 0], [0, -0.2, 0]]
        target.motion.duration: [5.0, 2.5]
    seeds: 3                     # or a list of integers [0, 4, 7]: each point once per
                                 # seed; a seed sets simulation.seed (the pixel noise)
    random:                      # and perturbs these resolved values (needs seeds)
      estimator.initial_pose.position: {normal: 0.01}   # + N(0, 0.01^2) on each entry
      estimator.initial_pose.rpy: {uniform: 0.05}       # + U(-0.05, 0.05) on each entry
    summary:
      metrics: [max_control_error, final_control_error] # plotted; summary.csv has them all
      against: [controller.K_xi]                        # plotted against (default: all)

``zip`` may also be a list of groups (each advanced on its own, the groups crossed), and
``sweep`` a list of blocks, each with its own grid and zip: the runs of all blocks, a
run that several blocks give (the base point of a one-factor-at-a-time study) run once.

Key paths are those of ``--set`` (``obstacles.0.point``). Grid, zip and ``set`` values
are applied to the base as written, before validation, so defaults that follow another
key (the estimate follows ``target.initial_pose``) follow the swept value too. A
``random`` item perturbs the *resolved* value (defaults filled in) with a draw from
``numpy.random.default_rng([seed, crc32(key path)])``: the same seed always gives the
same perturbation, and adding one random item does not change the others' draws.
Relative paths in swept values are relative to the base config's folder (the sweep
file's folder for an inline base). Every run's config is validated before anything runs;
the first error is a ``ConfigError`` naming the sweep entry and the config key path.

Each run is identified by a short hash of its resolved config (``name`` and
``description`` excluded) and of the bytes of the files it points to (the URDF), and
written to ``DIR/<label>-<hash>/`` exactly as ``pbvs-redundant run`` writes its folder
(``output.write_run``). Workers write the run into a private temporary folder and send
its files back; only the batch process writes into DIR, through
``output.atomic_directory``, so a folder under its final name is always complete,
whatever is interrupted or killed. Rerunning the batch skips every run whose folder
holds ``metrics.json`` and ``result.json`` (runs that diverged included: they are
deterministic outcomes), and redoes the others. A run that raises (a bug, a lost worker)
is recorded in ``summary.csv`` with its error and no folder, and is retried on resume.
"""

from __future__ import annotations

import contextlib
import copy
import csv
import functools
import glob
import hashlib
import io
import itertools
import json
import logging
import math
import os
import re
import shutil
import sys
import tempfile
import time
import uuid
import zlib
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..exceptions import ConfigError, PbvsError, ResultError, SimulationError
from ..robot import file_digest
from ..simulation.result import Result
from .config import ExperimentConfig, read_yaml, referenced_files, set_key_path, validate_config
from .folders import atomic_directory, check_output, write_run

__all__ = [
    "DEFAULT_SUMMARY_METRICS",
    "EXECUTORS",
    "BatchError",
    "BatchResult",
    "RunOutcome",
    "RunSpec",
    "Sweep",
    "execute_run",
    "expand_sweep",
    "load_sweep",
    "run_batch",
]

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
_FLOAT_TEXT = re.compile(r"^[-+]?(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$")
#: Files every run folder holds (``write_run`` writes them; the folder is renamed into
#: place once complete). A finished folder has all of them, readable (``_folder_problem``).
FINISHED_MARKERS = ("result.npz", "result.json", "metrics.json", "config.resolved.yaml")
LOCK_NAME = ".batch.lock"
SUMMARY_NAME = "summary.csv"
PLOTS_DIR = "summary"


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


def _get_path(node, key: str, where: str):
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


def _short(value) -> str:
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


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
    from ..simulation.result import Result
    from .folders import SETTLING_TIME, tracking_metrics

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
            "images": 1, "usable_images": 1, "longest_image_gap": 0.0}  # fmt: skip
    result = Result(arrays, meta)
    after = result.metrics(after=motion["duration"])
    timed = [m for m in after if m not in result.metrics()]
    written = {**after, **tracking_metrics(result)}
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


def load_sweep(path: str | os.PathLike) -> Sweep:
    """Read and expand a sweep file; every run's config is validated (a ``ConfigError`` if not)."""
    path = os.fspath(path)
    raw = read_yaml(path)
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
                value = _get_path(config, key, where)
                _set_path(config, key, _perturb(value, kind, scale, seed, key, where), where)
            config = validate_config(config, config_dir).to_dict()
    except ConfigError as exc:
        if str(exc).startswith(("random.", "set.", "sweep.")):
            raise
        raise blame(exc) from None
    digest = config_digest(config)
    config["name"] = f"{label}-{digest}"
    return RunSpec(index, values, seed, label, digest, config)


# ---------------------------------------------------------------------------- one run
@dataclass(frozen=True)
class RunOutcome:
    """What a worker sends back for one run.

    Attributes:
        status: The result's status (``complete``, ``diverged``, ``singular``), or
            ``error`` when the run raised before it had a result.
        message: Why it stopped early or failed ("" when complete).
        metrics: The metrics written to metrics.json (empty on ``error``).
        files: The run folder's files, relative path -> bytes (None on ``error``).
    """

    status: str
    message: str
    metrics: dict
    files: dict[str, bytes] | None


def execute_run(config: ExperimentConfig | Mapping, figures: bool = True) -> RunOutcome:
    """Build, run and write one experiment in a temporary folder; return its files.

    The folder is what ``pbvs-redundant run`` writes (``output.write_run``). Runs that
    stop early keep their recorded prefix; any other exception becomes ``error``.
    """
    try:
        from .build import build_experiment

        experiment = build_experiment(config)
        try:
            result = experiment.run()
        except SimulationError as exc:
            if exc.result is None:
                raise
            result = exc.result
        with tempfile.TemporaryDirectory(prefix="pbvs-batch-") as tmp:
            metrics = write_run(result, tmp, experiment.robot, figures=figures)
            files = {}
            for root, _, names in os.walk(tmp):
                for fname in names:
                    full = os.path.join(root, fname)
                    with open(full, "rb") as fh:
                        files[os.path.relpath(full, tmp)] = fh.read()
        return RunOutcome(result.status, result.message, metrics, files)
    except Exception as exc:  # recorded in the summary; the other runs go on
        return RunOutcome("error", f"{type(exc).__name__}: {_one_line(exc)}", {}, None)


def _one_line(text) -> str:
    return " ".join(str(text).split())


def _error(message: str) -> RunOutcome:
    return RunOutcome("error", message, {}, None)


def _write_folder(final: str, files: Mapping[str, bytes]) -> None:
    with atomic_directory(final, force=True) as staging:
        for rel, data in files.items():
            if os.path.isabs(rel) or ".." in rel.split(os.sep):
                raise BatchError(f"refusing to write {rel!r} outside the run folder")
            path = os.path.join(staging, rel)
            os.makedirs(os.path.dirname(path), exist_ok=True)
            with open(path, "wb") as fh:
                fh.write(data)


# ---------------------------------------------------------------------------- executors
Runner = Callable[[Mapping, bool], RunOutcome]
Done = Callable[[RunSpec, RunOutcome], None]


def _stop_pool(pool: ProcessPoolExecutor) -> None:
    """Cancel what is queued and end the workers now, without waiting for their runs."""
    # Runs in flight would otherwise go on for minutes; their output is discarded (only
    # this process writes into the batch folder), so the workers can simply be ended.
    # They are waited for: forked workers share the batch folder's lock. (shutdown()
    # forgets the processes, so they are taken first.)
    procs = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.terminate()
    for proc in procs:
        with contextlib.suppress(Exception):
            proc.join(5.0)
            if proc.is_alive():
                proc.kill()
                proc.join(1.0)


def _run_local(
    specs: Sequence[RunSpec], workers: int, figures: bool, runner: Runner, done: Done
) -> None:
    """A process pool with at most ``workers`` runs in flight.

    A dead worker breaks the whole pool; the runs that were in flight then are retried
    one at a time in a fresh pool, so that only a run that kills its worker on its own
    is recorded as failed, and the others go on.
    """
    pending = deque(specs)
    suspects: deque[RunSpec] = deque()
    while pending or suspects:
        solo = bool(suspects)
        queue = suspects if solo else pending
        size = 1 if solo else max(1, min(workers, len(pending)))
        pool = ProcessPoolExecutor(max_workers=size)
        inflight: dict = {}
        broken = False
        try:
            while (queue and not broken) or inflight:
                while queue and not broken and len(inflight) < size:
                    spec = queue.popleft()
                    inflight[pool.submit(runner, spec.config, figures)] = spec
                finished, _ = wait(list(inflight), return_when=FIRST_COMPLETED)
                for fut in finished:
                    spec = inflight.pop(fut)
                    try:
                        outcome = fut.result()
                    except BrokenProcessPool:
                        broken = True
                        if solo:
                            done(spec, _error("the worker process died during this run"))
                        else:
                            suspects.append(spec)
                        continue
                    except Exception as exc:
                        outcome = _error(f"{type(exc).__name__}: {_one_line(exc)}")
                    done(spec, outcome)
        except BaseException:
            _stop_pool(pool)
            raise
        if broken:
            _stop_pool(pool)
        else:
            pool.shutdown(wait=True)


class _Dask:
    """A Dask client: a LocalCluster (processes on 127.0.0.1, no dashboard) or a scheduler."""

    def __init__(self, workers: int, scheduler: str | None):
        try:
            from distributed import Client, LocalCluster
        except ImportError as exc:
            raise BatchError(
                "--executor dask needs the distributed package: pip install 'pbvs_redundant[batch]'"
            ) from exc
        self.cluster = None
        try:
            if scheduler is None:
                self.cluster = LocalCluster(
                    n_workers=workers,
                    threads_per_worker=1,
                    processes=True,
                    host="127.0.0.1",
                    dashboard_address=None,
                    silence_logs=logging.ERROR,
                )
                self.client = Client(self.cluster)
            else:
                self.client = Client(scheduler, timeout="20s")
        except (OSError, TimeoutError) as exc:
            self.close()
            where = scheduler or "a LocalCluster"
            raise BatchError(f"cannot start the Dask client on {where}: {_one_line(exc)}") from exc

    def run(self, specs: Sequence[RunSpec], figures: bool, runner: Runner, done: Done) -> None:
        from distributed import as_completed

        token = uuid.uuid4().hex[:8]
        futures = {
            self.client.submit(runner, s.config, figures, key=f"pbvs-{s.digest}-{token}"): s
            for s in specs
        }
        try:
            for fut in as_completed(list(futures)):
                spec = futures[fut]
                try:
                    outcome = fut.result()
                except Exception as exc:  # KilledWorker after Dask's own retries, ...
                    outcome = _error(f"{type(exc).__name__}: {_one_line(exc)}")
                done(spec, outcome)
        finally:
            with contextlib.suppress(Exception):
                self.client.cancel(list(futures))

    def close(self) -> None:
        client = getattr(self, "client", None)
        if client is not None:
            with contextlib.suppress(Exception):
                client.close()
        if self.cluster is not None:
            with contextlib.suppress(Exception):
                self.cluster.close()


# ---------------------------------------------------------------------------- the batch
@dataclass
class BatchResult:
    """What ``run_batch`` did.

    Attributes:
        directory: The batch output folder.
        rows: One summary row per run, in sweep order (what summary.csv holds).
        ran: Folder names of the runs executed now.
        skipped: Folder names of runs found finished and not rerun.
        plots: Paths of the summary plots.
    """

    directory: str
    rows: list[dict]
    ran: list[str] = field(default_factory=list)
    skipped: list[str] = field(default_factory=list)
    plots: list[str] = field(default_factory=list)

    @property
    def failed(self) -> list[dict]:
        """Rows of runs that did not complete (diverged, singular, error, pending)."""
        return [r for r in self.rows if r["status"] != "complete"]


def _finished_folder(out: str, digest: str, broken: list[str]) -> tuple[str, Result, dict] | None:
    """The intact folder of the run ``digest`` in ``out``, its result and metrics, or None.

    A folder of the run that is not intact (a file of ``FINISHED_MARKERS`` missing,
    unreadable or corrupt) does not count as finished: ``broken`` gets a line naming it
    and what is wrong, and the run is rerun (its new folder replaces it).
    """
    for path in sorted(glob.glob(os.path.join(glob.escape(out), f"*-{digest}"))):
        name = os.path.basename(path)
        if name.startswith(".") or not os.path.isdir(path):
            continue
        try:
            missing = [m for m in FINISHED_MARKERS if not os.path.isfile(os.path.join(path, m))]
            if missing:
                raise ResultError(f"{', '.join(missing)} missing")
            result = Result.load(path)
            metrics = _read_metrics(path)
        except ResultError as exc:
            problem = str(exc).replace(path + os.sep, "")
            broken.append(f"{name}: not intact ({problem}); running it again")
            continue
        return path, result, metrics
    return None


@contextlib.contextmanager
def _locked(out: str):
    """Hold an exclusive lock on the batch folder (two batches must not share one)."""
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no lock
        yield
        return
    fh = open(os.path.join(out, LOCK_NAME), "a+")
    try:
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            raise BatchError(f"{out}: another batch is running in this folder") from None
        yield
    finally:
        fh.close()


def _clean_stale(out: str, specs: Sequence[RunSpec]) -> None:
    """Remove staging folders a killed batch left behind for this sweep's runs."""
    for spec in specs:
        for kind in ("partial", "old"):
            pattern = os.path.join(glob.escape(out), f".{glob.escape(spec.folder)}.{kind}-*")
            for path in glob.glob(pattern):
                shutil.rmtree(path, ignore_errors=True)


def _row(
    sweep: Sweep, spec: RunSpec, folder: str, status: str, message: str, metrics: Mapping
) -> dict:
    row: dict[str, Any] = {"run": folder, "label": spec.label, "hash": spec.digest}
    for key in sweep.keys:  # the swept value, or the resolved one where a block left it
        row[key] = spec.values[key] if key in spec.values else _get_path(spec.config, key, key)
    if sweep.seeded:
        row["seed"] = spec.seed
    row["status"] = status
    row["message"] = message
    for key, value in metrics.items():
        if key not in ("name", "status", "message"):
            row[key] = value
    return row


def _read_metrics(folder: str) -> dict:
    """The metrics.json of a run folder; ResultError if it is missing, not JSON or not an object."""
    path = os.path.join(folder, "metrics.json")
    try:
        with open(path, encoding="utf-8") as fh:
            metrics = json.load(fh)
    except (OSError, ValueError) as exc:  # JSONDecodeError, UnicodeDecodeError
        raise ResultError(f"{path}: cannot be read as JSON ({exc})") from None
    if not isinstance(metrics, dict):
        raise ResultError(f"{path}: expected an object of metrics, got {type(metrics).__name__}")
    return metrics


def write_summary(rows: Sequence[Mapping], path: str) -> str:
    """summary.csv: one row per run; lists as JSON text; written to a temporary name first."""
    columns: list[str] = []
    for row in rows:
        for key in row:
            if key not in columns:
                columns.append(key)
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fieldnames=columns, lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _cell(row.get(k)) for k in columns})
    tmp = f"{path}.partial"
    with open(tmp, "w", encoding="utf-8", newline="") as fh:
        fh.write(buf.getvalue())
    os.replace(tmp, path)
    return path


def _cell(value):
    if value is None:
        return ""
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value)
    if isinstance(value, float):
        return repr(value)
    return value


def read_summary(path: str | os.PathLike) -> list[dict]:
    """The rows of a summary.csv (as text)."""
    with open(os.fspath(path), encoding="utf-8", newline="") as fh:
        return list(csv.DictReader(fh))


def run_batch(
    sweep: Sweep,
    out: str | os.PathLike,
    *,
    workers: int | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    force: bool = False,
    figures: bool = True,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
    runner: Runner = execute_run,
) -> BatchResult:
    """Run every run of ``sweep`` not already finished in ``out``; write summary.csv and plots.

    Args:
        sweep: From ``load_sweep``.
        out: The batch folder (created; reused to resume).
        workers: Worker processes (default ``os.cpu_count()``); for Dask, LocalCluster workers.
        executor: ``local`` (a process pool) or ``dask``.
        scheduler: A Dask scheduler address (``tcp://host:8786``); None: a LocalCluster.
            The cluster's workers need this package installed.
        force: Rerun finished runs too (their folders are replaced when the new one is done).
        figures: Write each run's figures/*.png.
        progress: A tqdm bar over the runs on stderr.
        log: Called with one line per run as it finishes, and first with one line per
            run folder that is not intact (a file missing, truncated or corrupt), which
            is rerun; without ``log`` those lines go to stderr.
        runner: The function that executes one run in a worker (``execute_run``).

    Raises:
        BatchError: Before any run starts: the folder is locked or unwritable, the
            executor cannot start. Failures of single runs are recorded, not raised.
        KeyboardInterrupt: After writing the summary of what finished (others ``pending``).
    """
    if executor not in EXECUTORS:
        raise BatchError(f"executor {executor!r} is not one of {', '.join(EXECUTORS)}")
    if scheduler is not None:
        if executor != "dask":
            raise BatchError("a scheduler address needs --executor dask")
        if not scheduler.startswith(("tcp://", "tls://")):
            raise BatchError(f"scheduler {scheduler!r}: expected an address tcp://HOST:PORT")
        if workers is not None:
            raise BatchError("--workers sets the local pool or LocalCluster, not a scheduler's")
    if workers is not None and workers < 1:
        raise BatchError(f"workers: expected a positive number of processes, got {workers}")
    workers = workers or os.cpu_count() or 1
    out = os.path.abspath(os.fspath(out))
    try:
        check_output(out, force=True)
    except PbvsError as exc:
        raise BatchError(str(exc)) from None
    os.makedirs(out, exist_ok=True)
    if not os.access(out, os.W_OK | os.X_OK):
        raise BatchError(f"{out}: the batch folder is not writable")

    with _locked(out):
        _clean_stale(out, sweep.runs)
        rows: dict[int, dict] = {}
        result = BatchResult(out, [])
        todo = []
        broken: list[str] = []
        for spec in sweep.runs:
            found = None if force else _finished_folder(out, spec.digest, broken)
            if found is None:
                todo.append(spec)
                continue
            folder, finished, metrics = found
            name = os.path.basename(folder)
            # The status is result.json's (what Result.load reads), not a metrics default.
            rows[spec.index] = _row(
                sweep, spec, name, finished.status, finished.message, metrics
            )
            result.skipped.append(name)
        for line in broken:  # before any run starts: these folders are about to be replaced
            if log is not None:
                log(line)
            else:
                print(f"pbvs-redundant: {line}", file=sys.stderr, flush=True)

        dask = _Dask(workers, scheduler) if executor == "dask" and todo else None
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(
                total=len(sweep.runs),
                initial=len(result.skipped),
                unit="run",
                desc=sweep.name,
                leave=True,
                dynamic_ncols=True,
            )
        failures = 0

        def done(spec: RunSpec, outcome: RunOutcome) -> None:
            nonlocal failures
            status, message = outcome.status, outcome.message
            name = spec.folder if outcome.files is not None else ""
            if outcome.files is not None:
                try:
                    _write_folder(os.path.join(out, spec.folder), outcome.files)
                except (OSError, PbvsError) as exc:
                    status, message, name = "error", f"writing the run folder: {exc}", ""
            rows[spec.index] = _row(sweep, spec, name, status, message, outcome.metrics)
            result.ran.append(spec.folder)
            if status != "complete":
                failures += 1
            if bar is not None:
                bar.set_postfix_str(f"not complete: {failures}", refresh=False)
                bar.update(1)
            if log is not None:
                log(f"{spec.folder}: {status}" + (f" ({message})" if message else ""))

        started = time.perf_counter()
        try:
            if todo:
                if dask is not None:
                    dask.run(todo, figures, runner, done)
                else:
                    _run_local(todo, workers, figures, runner, done)
        finally:
            if dask is not None:
                dask.close()
            if bar is not None:
                bar.close()
            for spec in sweep.runs:
                if spec.index not in rows:
                    rows[spec.index] = _row(sweep, spec, "", "pending", "not run yet", {})
            result.rows = [rows[i] for i in sorted(rows)]
            write_summary(result.rows, os.path.join(out, SUMMARY_NAME))
        if log is not None:
            log(f"{len(result.ran)} runs in {time.perf_counter() - started:.1f} s")
        from .plots import sweep_figures

        for key in _plot_keys(sweep):
            # Against a key: the runs of the blocks that sweep it, grouped by their keys.
            blocks = [j for j, (keys, _) in enumerate(sweep.blocks) if key in keys]
            groups = [g for j in blocks for g in sweep.blocks[j][1]]
            members = [
                row
                for spec, row in zip(sweep.runs, result.rows, strict=True)
                if not blocks or set(spec.blocks) & set(blocks)
            ]
            result.plots += sweep_figures(
                members, [key], sweep.metrics, os.path.join(out, PLOTS_DIR), groups=groups
            )
    return result


def _plot_keys(sweep: Sweep) -> list[str]:
    if sweep.against is not None:
        return list(sweep.against)
    return list(sweep.keys) or (["seed"] if sweep.seeded else [])


def describe(sweep: Sweep) -> str:
    """One line about a sweep: runs, swept keys, seeds."""
    keys = ", ".join(sweep.keys) or "nothing swept"
    seeds = f", {len({r.seed for r in sweep.runs})} seeds" if sweep.seeded else ""
    return f"{sweep.name}: {len(sweep.runs)} runs ({keys}{seeds})"
