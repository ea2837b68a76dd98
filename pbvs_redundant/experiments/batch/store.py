"""The batch folder: finished run folders (intact or rerun), the lock, summary.csv."""

from __future__ import annotations

import contextlib
import csv
import glob
import io
import json
import os
import shutil
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from ...exceptions import ResultError
from ...simulation.result import Result
from .sweep import BatchError, RunSpec, Sweep, get_path

#: Files every run folder holds (``write_run`` writes them; the folder is renamed into
#: place once complete). A finished folder has all of them, readable (``_folder_problem``).
FINISHED_MARKERS = ("result.npz", "result.json", "metrics.json", "config.resolved.yaml")
LOCK_NAME = ".batch.lock"
SUMMARY_NAME = "summary.csv"
PLOTS_DIR = "summary"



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


def finished_folder(out: str, digest: str, broken: list[str]) -> tuple[str, Result, dict] | None:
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
def locked(out: str):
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


def clean_stale(out: str, specs: Sequence[RunSpec]) -> None:
    """Remove staging folders a killed batch left behind for this sweep's runs."""
    for spec in specs:
        for kind in ("partial", "old"):
            pattern = os.path.join(glob.escape(out), f".{glob.escape(spec.folder)}.{kind}-*")
            for path in glob.glob(pattern):
                shutil.rmtree(path, ignore_errors=True)


def summary_row(
    sweep: Sweep, spec: RunSpec, folder: str, status: str, message: str, metrics: Mapping
) -> dict:
    row: dict[str, Any] = {"run": folder, "label": spec.label, "hash": spec.digest}
    for key in sweep.keys:  # the swept value, or the resolved one where a block left it
        row[key] = spec.values[key] if key in spec.values else get_path(spec.config, key, key)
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


