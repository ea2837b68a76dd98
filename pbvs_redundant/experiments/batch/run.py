"""``run_batch``: expand, skip what is finished, execute the rest, write the summary and plots."""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable

from ...exceptions import PbvsError
from ..folders import check_output
from .executors import DaskExecutor, Runner, RunOutcome, execute_run, run_local, write_folder
from .store import (
    PLOTS_DIR,
    SUMMARY_NAME,
    BatchResult,
    clean_stale,
    finished_folder,
    locked,
    summary_row,
    write_summary,
)
from .sweep import EXECUTORS, BatchError, RunSpec, Sweep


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

    with locked(out):
        clean_stale(out, sweep.runs)
        rows: dict[int, dict] = {}
        result = BatchResult(out, [])
        todo = []
        broken: list[str] = []
        for spec in sweep.runs:
            found = None if force else finished_folder(out, spec.digest, broken)
            if found is None:
                todo.append(spec)
                continue
            folder, finished, metrics = found
            name = os.path.basename(folder)
            # The status is result.json's (what Result.load reads), not a metrics default.
            rows[spec.index] = summary_row(
                sweep, spec, name, finished.status, finished.message, metrics
            )
            result.skipped.append(name)
        for line in broken:  # before any run starts: these folders are about to be replaced
            if log is not None:
                log(line)
            else:
                print(f"pbvs-redundant: {line}", file=sys.stderr, flush=True)

        dask = DaskExecutor(workers, scheduler) if executor == "dask" and todo else None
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
                    write_folder(os.path.join(out, spec.folder), outcome.files)
                except (OSError, PbvsError) as exc:
                    status, message, name = "error", f"writing the run folder: {exc}", ""
            rows[spec.index] = summary_row(sweep, spec, name, status, message, outcome.metrics)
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
                    run_local(todo, workers, figures, runner, done)
        finally:
            if dask is not None:
                dask.close()
            if bar is not None:
                bar.close()
            for spec in sweep.runs:
                if spec.index not in rows:
                    rows[spec.index] = summary_row(sweep, spec, "", "pending", "not run yet", {})
            result.rows = [rows[i] for i in sorted(rows)]
            write_summary(result.rows, os.path.join(out, SUMMARY_NAME))
        if log is not None:
            log(f"{len(result.ran)} runs in {time.perf_counter() - started:.1f} s")
        from ..plots import sweep_figures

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
