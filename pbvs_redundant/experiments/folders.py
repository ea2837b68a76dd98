"""Result folders on disk: written in a hidden sibling folder and renamed when complete.

A folder that exists under its final name is always complete; a crash leaves only a
``.<name>.partial-*`` sibling behind. An existing empty folder (what ``mkdir`` or
``mktemp -d`` gives) is taken as the output; one with anything in it is replaced only with
``force``, and that holds at the final rename too: a folder that appeared while the run went
on is never replaced without ``force``; the new result is then kept beside it.
"""

from __future__ import annotations

import errno
import json
import math
import os
import shutil
import tempfile
from collections.abc import Mapping
from contextlib import contextmanager

import numpy as np

from ..exceptions import PbvsError
from ..simulation.result import Result, json_number
from .config import dump_config
from .l2_gain import l2_gain_metrics

__all__ = [
    "SETTLING_TIME",
    "OutputError",
    "OutputExistsError",
    "atomic_directory",
    "check_output",
    "tracking_metrics",
    "write_run",
]

#: Time left to the initial transient before the tracking error while moving counts [s].
SETTLING_TIME = 1.0


class OutputError(PbvsError, OSError):
    """The output folder cannot be written."""


class OutputExistsError(OutputError, FileExistsError):
    """The output folder exists and ``--force`` was not given."""


def check_output(final: str | os.PathLike, force: bool = False) -> str:
    """The absolute path of ``final`` if it can be written (checked before any work).

    An existing empty folder counts as free. Raises OutputExistsError if ``final`` holds
    anything (and not ``force``) or is not a folder, OutputError if a path component is
    longer than the file system allows or the nearest existing parent is not a writable
    folder.
    """
    final = os.path.abspath(os.fspath(final))
    _check_name_lengths(final)
    if os.path.exists(final) and not os.path.isdir(final):
        raise OutputExistsError(f"{final}: exists and is not a folder")
    if not force and not _is_free(final):
        raise OutputExistsError(f"{final}: the output folder exists and is not empty; use --force to replace it")
    parent = os.path.dirname(final)
    while not os.path.exists(parent):
        parent = os.path.dirname(parent)
    if not os.path.isdir(parent) or not os.access(parent, os.W_OK | os.X_OK):
        raise OutputError(f"{final}: cannot create it, {parent} is not a writable folder")
    return final


def _is_free(path: str) -> bool:
    """Whether nothing is at ``path``, or only an empty folder."""
    if not os.path.lexists(path):
        return True
    return os.path.isdir(path) and not os.path.islink(path) and not os.listdir(path)


def _check_name_lengths(path: str) -> None:
    """Refuse a path the file system cannot hold, before anything is created."""
    existing = path
    while not os.path.exists(existing):
        existing = os.path.dirname(existing)
    try:
        name_max = os.pathconf(existing, "PC_NAME_MAX")
        path_max = os.pathconf(existing, "PC_PATH_MAX")
    except (OSError, ValueError, AttributeError):  # not every platform or file system says
        name_max, path_max = 255, 4096
    for part in path.split(os.sep):
        if len(os.fsencode(part)) > name_max:
            raise OutputError(
                f"{path}: the folder name {part[:40]!r}... has {len(os.fsencode(part))} bytes; "
                f"this file system allows at most {name_max}"
            )
    if len(os.fsencode(path)) >= path_max:
        raise OutputError(f"{path[:60]}...: the path has {len(os.fsencode(path))} bytes; at most {path_max - 1}")


def _kept_name(final: str) -> str:
    """The first free ``<final>-2``, ``<final>-3``, ... for a result that cannot take ``final``."""
    k = 2
    while os.path.lexists(f"{final}-{k}"):
        k += 1
    return f"{final}-{k}"


@contextmanager
def atomic_directory(final: str | os.PathLike, force: bool = False):
    """Yield a fresh staging folder; on success it becomes ``final``.

    ``final`` may be absent or an empty folder; one that holds anything is replaced only if
    ``force``, also when it appeared while the body ran: then the staging folder is kept as
    ``<final>-2`` (or the next free number) and OutputExistsError says where. On an exception
    the staging folder is removed, with the parent folders this call created, and ``final``
    is left as it was.
    """
    final = check_output(final, force)
    parent = os.path.dirname(final)
    created = _missing_ancestors(parent)
    os.makedirs(parent, exist_ok=True)
    staging = tempfile.mkdtemp(prefix=f".{os.path.basename(final)}.partial-", dir=parent)
    os.chmod(staging, 0o777 & ~_umask())  # mkdtemp makes it private; results are ordinary folders
    try:
        yield staging
    except BaseException:
        shutil.rmtree(staging, ignore_errors=True)
        for folder in created:  # deepest first; only if still empty
            try:
                os.rmdir(folder)
            except OSError:
                break
        raise
    if not force:
        _rename_no_replace(staging, final)
        return
    old = None
    if os.path.lexists(final):
        old = tempfile.mkdtemp(prefix=f".{os.path.basename(final)}.old-", dir=parent)
        os.rmdir(old)
        os.replace(final, old)
    os.replace(staging, final)
    if old is not None:
        shutil.rmtree(old, ignore_errors=True)


def _rename_no_replace(staging: str, final: str) -> None:
    """``staging`` -> ``final`` unless something other than an empty folder is at ``final``.

    rename(2) replaces an empty folder and fails on one with entries, atomically; so the
    check and the move are one step. A refused result is kept under a visible name.
    """
    try:
        os.rename(staging, final)
        return
    except OSError as exc:
        if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST, errno.ENOTDIR, errno.EISDIR):
            raise
    kept = _kept_name(final)
    os.rename(staging, kept)
    raise OutputExistsError(
        f"{final}: appeared while the run went on and is not empty, so it was not replaced "
        f"(use --force to replace it); this run's result is in {kept}"
    )


def _missing_ancestors(folder: str) -> list[str]:
    """The folders up to ``folder`` that do not exist yet, deepest first."""
    missing = []
    while not os.path.exists(folder):
        missing.append(folder)
        folder = os.path.dirname(folder)
    return missing


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _json_safe(value):
    if isinstance(value, float) and not math.isfinite(value):
        return json_number(value)
    if isinstance(value, dict):
        return {k: _json_safe(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_json_safe(v) for v in value]
    return value


def write_run(result: Result, directory: str, robot=None, figures: bool = True) -> dict:
    """Write one run into ``directory``: result.npz/.json, metrics.json, config.resolved.yaml,
    figures/ (none for a run that stopped before its first sample: there is nothing to draw).

    Returns the metrics written.
    """
    os.makedirs(directory, exist_ok=True)
    result.save(directory)
    metrics = result.metrics(after=_after_motion(result))
    metrics.update(tracking_metrics(result))
    # The L2-gain bound of the storage (docs/theory.md): a disturbance or a moving target only.
    metrics.update(l2_gain_metrics(result, robot))
    metrics = _json_safe(metrics)
    metrics["name"] = result.metadata.get("name", "")
    with open(os.path.join(directory, "metrics.json"), "w", encoding="utf-8") as fh:
        json.dump(metrics, fh, indent=2)
        fh.write("\n")
    config = result.metadata.get("config")
    if config is not None:
        dump_config(config, os.path.join(directory, "config.resolved.yaml"))
    if figures and len(result):
        from .plots import run_figures

        run_figures(result, os.path.join(directory, "figures"), robot)
    return metrics


#: "At rest": the last this many seconds of a run whose target stopped before them [s].
REST_WINDOW = 1.0


def tracking_metrics(result: Result, settling_time: float = SETTLING_TIME) -> dict:
    """The outcomes a tracking run is judged by, beyond ``Result.metrics``.

    Keys: ``max_control_error_while_moving`` (max |e_c| for settling_time <= t <= the time
    the target stops, or the end for a target that never stops; absent for a static target
    or a run too short for the window) with its ``tracking_window`` [s], and the true
    tracking error over that window (``max_/rms_tracking_error_while_moving`` [m],
    ``max_/rms_tracking_rotation_error_while_moving`` [rad]) and over the last
    ``REST_WINDOW`` s once the target has stopped (``..._at_rest``);
    ``joint_limits_violated`` (a limited joint left its range at some integration step;
    only for robots with joint limits); ``max_joint_torques`` (max |tau_i| per joint over
    every step [N m or N]). A run with no samples has only these two (from what it computed).
    """
    t = np.asarray(result["t"])
    out: dict = {}
    extrema = result.run_extrema()
    motion = _motion(result)
    if motion.get("type", "static") != "static":
        true_errors = result.tracking_errors()  # once, for both windows
        stop = _stop_time(motion)
        end = float(t[-1]) if len(t) else 0.0
        stop = end if stop is None else min(float(stop), end)
        moving = (t >= settling_time) & (t <= stop)
        if np.any(moving):
            errors = np.linalg.norm(np.asarray(result["e_c"])[moving], axis=1)
            out["max_control_error_while_moving"] = float(np.max(errors))
            out["tracking_window"] = [float(settling_time), stop]
            out.update(_true_errors(true_errors, moving, "while_moving"))
        rest = (t > stop) & (t >= end - REST_WINDOW)
        if stop < end - REST_WINDOW and np.any(rest):
            out.update(_true_errors(true_errors, rest, "at_rest"))
    if "joint_limit_distance" in result:
        closest = extrema.get("min_joint_limit_distance", float("nan"))
        out["joint_limits_violated"] = bool(closest < 0.0) if closest == closest else None  # None: not known
    torques = extrema.get("max_joint_torques")
    if torques and not all(v != v for v in torques):
        out["max_joint_torques"] = [float(v) for v in torques]
    return out


def _true_errors(errors, window: np.ndarray, label: str) -> dict:
    """Peak and RMS of the true tracking error g_d^-1 g_co (``Result.tracking_errors``:
    position [m], angle [rad]; None without a reference) over the samples of ``window``,
    keyed ``..._<label>``."""
    if errors is None:
        return {}
    out = {}
    for name, values in zip(("tracking_error", "tracking_rotation_error"), errors, strict=True):
        values = values[window]
        out[f"max_{name}_{label}"] = float(np.max(values))
        out[f"rms_{name}_{label}"] = float(np.sqrt(np.mean(values**2)))
    return out


def _after_motion(result: Result):
    """The time the target stops, for the metric ``max_control_error_after_<t>s``."""
    duration = _stop_time(_motion(result))
    if duration is not None and len(result["t"]) and duration < result["t"][-1]:
        return float(duration)
    return None


def _motion(result: Result) -> dict:
    """``target.motion`` of the config the result carries ({} without one)."""
    config = result.metadata.get("config") or {}
    return (config.get("target") or {}).get("motion") or {}


def _stop_time(motion: Mapping) -> float | None:
    """When the target of ``motion`` (plain data) stops [s], or None if it never does.

    A motion played ``time_scale`` times faster stops that much sooner (``build_motion``).
    """
    duration = motion.get("duration")
    return None if duration is None else duration / motion.get("time_scale", 1.0)
