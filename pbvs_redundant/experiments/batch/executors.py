"""Where the runs of a batch execute: one run in a worker (``execute_run``), a local process
pool, or a Dask cluster; workers send the run's files back, only the batch writes DIR."""

from __future__ import annotations

import contextlib
import logging
import os
import tempfile
import uuid
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass

from ...exceptions import SimulationError
from ..config import ExperimentConfig
from ..folders import atomic_directory, write_run
from .sweep import BatchError, RunSpec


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

    The folder is what ``pbvs-redundant run`` writes (``folders.write_run``). Runs that
    stop early keep their recorded prefix; any other exception becomes ``error``.
    """
    try:
        from ..build import build_experiment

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


def write_folder(final: str, files: Mapping[str, bytes]) -> None:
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


def run_local(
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


class DaskExecutor:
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


