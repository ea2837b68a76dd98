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
(``folders.write_run``). Workers write the run into a private temporary folder and send
its files back; only the batch process writes into DIR, through
``folders.atomic_directory``, so a folder under its final name is always complete,
whatever is interrupted or killed. Rerunning the batch skips every run whose folder is
intact (``FINISHED_MARKERS`` there and readable; runs that diverged included: they are
deterministic outcomes), and redoes the others. A run that raises (a bug, a lost worker)
is recorded in ``summary.csv`` with its error and no folder, and is retried on resume.
"""

from .executors import RunOutcome, execute_run
from .run import describe, run_batch
from .store import FINISHED_MARKERS, BatchResult, read_summary, write_summary
from .sweep import (
    DEFAULT_SUMMARY_METRICS,
    EXECUTORS,
    BatchError,
    RunSpec,
    Sweep,
    config_digest,
    expand_sweep,
    load_sweep,
    metric_names,
)

__all__ = [
    "DEFAULT_SUMMARY_METRICS",
    "EXECUTORS",
    "FINISHED_MARKERS",
    "BatchError",
    "BatchResult",
    "RunOutcome",
    "RunSpec",
    "Sweep",
    "config_digest",
    "describe",
    "execute_run",
    "expand_sweep",
    "load_sweep",
    "metric_names",
    "read_summary",
    "run_batch",
    "write_summary",
]
