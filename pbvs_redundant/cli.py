"""The command line ``pbvs-redundant``: run, validate and reproduce experiments; print their schema.

Exit codes: 0 success; 1 a run that stopped early (diverged, singular) or a reproduction
whose outcomes do not all hold; 2 an input error (bad config, bad YAML, missing file,
existing output folder), reported on one line of stderr with nothing written; 130 when
interrupted. ``--debug`` shows the traceback instead.

Each subcommand is one ``_add_<name>(subparsers)`` function that registers its parser and
sets ``handler``; adding a command (``view RESULT_DIR``) is one more such function in
``COMMANDS``. ``run`` writes its folder through ``_write_outputs``, where extra outputs
(``--html``) plug in.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import threading
import traceback
from collections.abc import Sequence

from .exceptions import PbvsError, SimulationError
from .experiments.config import load_config, safe_name

__all__ = ["COMMANDS", "build_parser", "main"]

PROG = "pbvs-redundant"
EXIT_OK, EXIT_FAILED, EXIT_INPUT, EXIT_INTERRUPTED = 0, 1, 2, 130


class InputError(Exception):
    """A problem with what the user gave, found before anything ran or was written."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line usage errors (exit code 2), as for every other input error."""

    def error(self, message):
        self.exit(EXIT_INPUT, f"{self.prog}: error: {message} (see --help)\n")


def _add_overrides(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--set",
        metavar="KEY.PATH=VALUE",
        action="append",
        default=[],
        dest="overrides",
        help="override a config value (YAML syntax), e.g. --set simulation.duration=0.5; repeatable",
    )


def _add_common(parser: argparse.ArgumentParser) -> None:
    # SUPPRESS keeps a --debug given before the subcommand from being reset after it.
    parser.add_argument(
        "--debug",
        action="store_true",
        default=argparse.SUPPRESS,
        help="show tracebacks instead of one-line errors",
    )


# ---------------------------------------------------------------------------- run
def _add_run(sub) -> None:
    p = sub.add_parser(
        "run",
        help="run one experiment and write its result folder",
        description="Run the experiment CONFIG and write DIR/<name>/: result.npz, "
        "result.json, metrics.json, config.resolved.yaml, figures/*.png.",
    )
    p.add_argument("config", metavar="CONFIG", help="experiment YAML file")
    p.add_argument(
        "--out",
        metavar="DIR",
        default="results",
        help="PARENT folder: the result goes into DIR/<name>/ (<name> from the config); DIR may "
        "exist, DIR/<name> may be absent or empty (default: results)",
    )
    _add_overrides(p)
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary line")
    p.add_argument("--force", action="store_true", help="replace an existing result folder")
    p.add_argument("--no-figures", action="store_true", help="skip figures/*.png")
    p.add_argument(
        "--html",
        action="store_true",
        help="also write animation.html, a self-contained meshcat animation of the run "
        "that opens offline",
    )
    p.add_argument(
        "--video",
        action="store_true",
        help="also write camera.mp4, what the rendered camera saw with the detected corners drawn "
        "(needs camera.model: rendered)",
    )
    _add_common(p)
    p.set_defaults(handler=_cmd_run)


def _write_outputs(args, result, robot, directory: str, experiment=None) -> dict:
    """Everything ``run`` writes into the (staging) result folder."""
    from .experiments.folders import write_run

    metrics = write_run(result, directory, robot, figures=not args.no_figures)
    if getattr(args, "html", False) and experiment is not None:
        _write_html(result, experiment, os.path.join(directory, "animation.html"))
    if getattr(args, "video", False) and experiment is not None:
        from .visualization.video import VIDEO_NAME, write_video

        view = experiment.simulation.view
        if view.frames:
            write_video(view.frames, os.path.join(directory, VIDEO_NAME), experiment.simulation.sampled_camera.rate)
    return metrics


def _write_html(result, experiment, path: str) -> str:
    """``animation.html`` of a run, with the experiment's walls (their sizes included)."""
    from .visualization import export_html

    return export_html(
        experiment.robot,
        result,
        experiment.camera,
        experiment.simulation.points,
        experiment.controller.reference_pose,
        experiment.obstacles,
        path=path,
    )


def _check_viewer_dependency(option: str) -> None:
    import importlib.util

    if importlib.util.find_spec("meshcat") is None:  # a dependency of the package: a broken install
        raise InputError(
            f"{option} needs meshcat, a dependency of pbvs_redundant that is missing from this "
            "environment: reinstall with pip install -e '.[full]'"
        )


def _cmd_run(args) -> int:
    from .experiments.build import build_experiment
    from .experiments.folders import atomic_directory, check_output

    try:
        config = load_config(args.config, args.overrides)
        final = os.path.join(args.out, safe_name(config.name))
        check_output(final, args.force)
        experiment = build_experiment(config)
    except PbvsError as exc:
        raise InputError(str(exc)) from exc
    if getattr(args, "html", False):
        _check_viewer_dependency("--html")
    if getattr(args, "video", False):
        if experiment.simulation.view is None:
            raise InputError("--video shows what the rendered camera saw: it needs camera.model: rendered")
        experiment.simulation.view.keep_frames = True
    status, message = EXIT_OK, ""
    with atomic_directory(final, args.force) as staging:
        try:
            result = experiment.run(progress=not args.quiet)
        except SimulationError as exc:
            if exc.result is None:
                raise
            result, status, message = exc.result, EXIT_FAILED, str(exc)
        except KeyboardInterrupt as exc:  # Ctrl-C or SIGTERM: keep the prefix, marked
            result = getattr(exc, "result", None)
            if result is None or len(result) == 0:
                raise
            status, message = EXIT_INTERRUPTED, str(exc)
        metrics = _write_outputs(args, result, experiment.robot, staging, experiment)
    if not args.quiet:
        print(_summary_line(final, result.status, metrics))
    if status != EXIT_OK:
        what = "no motion, nothing recorded" if not len(result) else (
            "no motion" if metrics.get("no_motion") else "partial result"
        )
        print(f"{PROG}: run stopped early ({result.status}): {message}; {what} in {final}", file=sys.stderr)
        return status
    return EXIT_OK


def _summary_line(final: str, status: str, metrics: dict) -> str:
    """The one line ``run`` prints: status, time simulated, final errors, distances, images."""
    head = (
        f"{final}: {status}, {metrics.get('simulated_time', 0.0):g} s simulated in "
        f"{metrics.get('wall_time', 0.0):.1f} s; "
    )
    if metrics.get("samples", 0) == 0:
        body = "no motion, no sample recorded"
    else:
        body = (
            ("no motion; " if metrics.get("no_motion") else "")
            + f"final |e_c| = {_number(metrics.get('final_control_error'), '.2e')}, "
            f"|e_e| = {_number(metrics.get('final_estimation_error'), '.2e')}"
        )
        if "min_obstacle_distance" in metrics:
            body += f", min obstacle distance {_number(metrics['min_obstacle_distance'], '+.4f')} m"
    if "usable_images" in metrics:
        body += (
            f"; {metrics['usable_images']} of {metrics.get('images', 0)} images usable, "
            f"longest gap {_number(metrics.get('longest_image_gap'), '.3f')} s"
        )
    if "median_feature_error_px" in metrics:
        body += f"; marker corners off by {_number(metrics['median_feature_error_px'], '.3f')} px (median)"
    if metrics.get("max_contact_force"):
        body += f"; contact force up to {_number(metrics['max_contact_force'], '.3g')} N"
    if metrics.get("saturated_fraction"):
        body += f"; torque saturated at {100 * metrics['saturated_fraction']:.1f} % of the control instants"
    return head + body


def _number(value, spec: str) -> str:
    """``value`` formatted, or "n/a" for a value the run never computed (None or NaN)."""
    if value is None or value != value:
        return "n/a"
    return format(value, spec)


# ---------------------------------------------------------------------------- validate
def _add_validate(sub) -> None:
    p = sub.add_parser(
        "validate",
        help="check an experiment file without running it",
        description="Validate CONFIG and build every object of the run, without running it. "
        "A sweep file (configs/sweep_*.yaml) is expanded and every run's config validated, "
        "as batch does before it runs anything.",
    )
    p.add_argument("config", metavar="CONFIG", help="experiment (or sweep) YAML file")
    _add_overrides(p)
    _add_common(p)
    p.set_defaults(handler=_cmd_validate)


def _cmd_validate(args) -> int:
    from .experiments.build import build_experiment
    from .experiments.config import read_yaml

    try:
        raw = read_yaml(args.config)
        if "sweep" in raw and "robot" not in raw:  # a sweep file (configs/sweep_*.yaml)
            return _validate_sweep(args, raw)
        experiment = build_experiment(load_config(args.config, args.overrides, data=raw))
    except PbvsError as exc:
        raise InputError(str(exc)) from exc
    robot, sim = experiment.robot, experiment.simulation
    print(
        f"{args.config}: valid ({experiment.config.name}: {robot.name}, "
        f"n = {robot.n}, m = {robot.m}, "
        f"r = {robot.r}; {sim.steps} steps of {sim.dt:g} s)"
    )
    return EXIT_OK


def _validate_sweep(args, raw: dict) -> int:
    """``validate`` of a sweep file (``raw``, as read): every run's config, as ``batch`` checks them."""
    from .experiments.batch import describe, load_sweep

    if args.overrides:
        raise InputError(f"--set: {args.config} is a sweep file; put fixed overrides in its set: mapping")
    sweep = load_sweep(args.config, raw)
    print(f"{args.config}: valid sweep ({describe(sweep)}); run it with {PROG} batch")
    return EXIT_OK


# ---------------------------------------------------------------------------- reproduce
def _add_reproduce(sub) -> None:
    p = sub.add_parser(
        "reproduce",
        help="run the paper's simulations and write figures and report.md",
        description="Run Sim. I (K_2nd = 0, 2) and Sim. II (K_2nd = 0, 50) of Section IV and "
        "write each run, Figs. 4-7 and report.md with the measured outcomes.",
    )
    p.add_argument(
        "--out",
        metavar="DIR",
        default="reproduction",
        help="the output folder ITSELF: it may be absent or empty (default: reproduction)",
    )
    p.add_argument(
        "--quick", action="store_true", help="shortened runs for a fast look (not the paper's)"
    )
    p.add_argument("--force", action="store_true", help="replace an existing output folder")
    p.add_argument(
        "--jobs", type=int, default=None, metavar="N", help="parallel runs (default: one per core)"
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    _add_common(p)
    p.set_defaults(handler=_cmd_reproduce)


def _cmd_reproduce(args) -> int:
    from .experiments.folders import check_output
    from .experiments.reproduce import reproduce

    if args.jobs is not None and args.jobs < 1:
        raise InputError(f"--jobs: expected a positive number of processes, got {args.jobs}")
    try:
        check_output(args.out, args.force)
    except PbvsError as exc:
        raise InputError(str(exc)) from exc

    def log(line):
        if not args.quiet:
            print(line, file=sys.stderr, flush=True)

    try:
        rep = reproduce(args.out, quick=args.quick, force=args.force, jobs=args.jobs, log=log)
    except SimulationError as exc:
        print(f"{PROG}: a reproduction run stopped early: {exc}", file=sys.stderr)
        return EXIT_FAILED
    required = [c for c in rep.checks if c.required]
    failed = [c for c in required if not c.passed]
    for c in rep.checks:
        if not c.passed:
            kind = "required outcome" if c.required else "additional check"
            print(f"{PROG}: {kind} does not hold: {c.outcome}: {c.measured}", file=sys.stderr)
    if not args.quiet:
        print(
            f"{os.path.join(rep.directory, 'report.md')}: "
            f"{len(required) - len(failed)}/{len(required)} required outcomes hold"
        )
    return EXIT_FAILED if failed else EXIT_OK


#: Subcommand registrars, in --help order.
COMMANDS = [_add_run, _add_validate, _add_reproduce]


# ---------------------------------------------------------------------------- batch
def _add_batch(sub) -> None:
    p = sub.add_parser(
        "batch",
        help="run a sweep of experiments in parallel; rerun to resume",
        description="Expand SWEEP (a base config and the values to vary, see "
        "docs/batch.md), validate every run, then run those not finished in DIR: each in "
        "DIR/<label>-<hash>/ as `run` writes it, then DIR/summary.csv and DIR/summary/*.png. "
        "Running the same command again skips finished runs and redoes the rest.",
    )
    p.add_argument("sweep", metavar="SWEEP", help="sweep YAML file")
    p.add_argument(
        "--out", metavar="DIR", required=True, help="the batch folder ITSELF (created, or resumed if it exists)"
    )
    p.add_argument(
        "--workers",
        type=int,
        default=None,
        metavar="N",
        help="worker processes (default: one per core)",
    )
    p.add_argument(
        "--executor",
        choices=("local", "dask"),
        default="local",
        help="local: a process pool; dask: a Dask LocalCluster, or --scheduler (default: local)",
    )
    p.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="Dask scheduler tcp://HOST:PORT (default: a LocalCluster on 127.0.0.1)",
    )
    p.add_argument("--force", action="store_true", help="rerun finished runs too")
    p.add_argument("--no-figures", action="store_true", help="skip each run's figures/*.png")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary line")
    _add_common(p)
    p.set_defaults(handler=_cmd_batch)


def _cmd_batch(args) -> int:
    from .experiments.batch import describe, load_sweep, run_batch

    try:
        sweep = load_sweep(args.sweep)
    except PbvsError as exc:
        raise InputError(str(exc)) from exc
    if not args.quiet:
        print(describe(sweep), file=sys.stderr, flush=True)
    try:
        res = run_batch(
            sweep,
            args.out,
            workers=args.workers,
            executor=args.executor,
            scheduler=args.scheduler,
            force=args.force,
            figures=not args.no_figures,
            progress=not args.quiet,
        )
    except KeyboardInterrupt:
        print(
            f"{PROG}: batch interrupted; finished runs are kept in {args.out} "
            "(summary.csv lists them); run the same command again to resume",
            file=sys.stderr,
        )
        return EXIT_INTERRUPTED
    except PbvsError as exc:  # raised only before any run started
        raise InputError(str(exc)) from exc
    for row in res.failed[:10]:
        print(f"{PROG}: {row['label']}: {row['status']}: {row['message']}", file=sys.stderr)
    if len(res.failed) > 10:
        print(f"{PROG}: ... and {len(res.failed) - 10} more (see summary.csv)", file=sys.stderr)
    if not args.quiet:
        print(
            f"{os.path.join(res.directory, 'summary.csv')}: {len(res.rows)} runs "
            f"({len(res.ran)} ran now, {len(res.skipped)} already finished); "
            f"{len(res.rows) - len(res.failed)} complete, {len(res.failed)} not complete"
        )
    return EXIT_FAILED if res.failed else EXIT_OK


COMMANDS.append(_add_batch)


# ---------------------------------------------------------------------------- view
def _add_view(sub) -> None:
    p = sub.add_parser(
        "view",
        help="play a result folder in a meshcat viewer served on 127.0.0.1",
        description="Serve the run in RESULT_DIR (written by run, reproduce or batch) on a "
        "loopback address and print the URL; a browser opening it plays the motion at "
        "--speed x real time, with play/pause and a time slider under Open Controls > "
        "Animations. The robot, camera, target and g_d are rebuilt from the folder's "
        "config.resolved.yaml. Ctrl-C stops the server.",
    )
    p.add_argument("result_dir", metavar="RESULT_DIR", help="a run's result folder")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="loopback address to listen on (default 127.0.0.1; the server has no "
        "authentication, so only 127.0.0.1, ::1 or localhost are accepted)",
    )
    p.add_argument(
        "--port",
        type=int,
        default=None,
        metavar="N",
        help="web port (default: first free from 7000)",
    )
    p.add_argument(
        "--speed",
        type=float,
        default=1.0,
        metavar="S",
        help="playback speed, 1 = real time (default 1)",
    )
    p.add_argument("--open", action="store_true", help="also open the URL in the default browser")
    p.add_argument(
        "--serve-for",
        type=float,
        default=None,
        metavar="SECONDS",
        help="stop the server after SECONDS (default: serve until Ctrl-C)",
    )
    _add_common(p)
    p.set_defaults(handler=_cmd_view)


def _load_run_folder(directory: str):
    """The Result in ``directory`` and the Experiment rebuilt from its resolved config."""
    from .experiments.build import build_experiment
    from .simulation.result import Result

    if not os.path.isdir(directory):
        raise InputError(f"{directory}: no such result folder")
    config_path = os.path.join(directory, "config.resolved.yaml")
    if not os.path.isfile(config_path):
        raise InputError(
            f"{directory}: holds no config.resolved.yaml (is it a folder written by run?)"
        )
    try:
        result = Result.load(directory)  # ResultError names a missing or damaged file
        experiment = build_experiment(load_config(config_path))
    except PbvsError as exc:
        raise InputError(str(exc)) from exc
    if len(result) == 0:
        raise InputError(f"{directory}: the result holds no samples, there is nothing to play")
    return result, experiment


#: Frame rate of the animation ``view`` serves [1/s].
VIEW_FPS = 30.0


def _cmd_view(args) -> int:
    import time

    from .visualization.server_process import check_listen, check_loopback

    try:
        check_loopback(args.host)
    except ValueError as exc:
        raise InputError(f"--host: {exc}") from None
    if not args.speed > 0 or args.speed == float("inf"):
        raise InputError(f"--speed: expected a positive playback speed, got {args.speed:g}")
    if args.port is not None and not 0 < args.port < 65536:
        raise InputError(f"--port: expected a port number in 1..65535, got {args.port}")
    if args.serve_for is not None and not args.serve_for > 0:
        raise InputError(
            f"--serve-for: expected a positive number of seconds, got {args.serve_for:g}"
        )
    _check_viewer_dependency("view")
    # What the server would meet: an address this machine lacks, a port in use.
    try:
        check_listen(args.host)
    except ValueError as exc:
        raise InputError(f"--host: {exc}") from None
    if args.port is not None:
        try:
            check_listen(args.host, args.port)
        except ValueError as exc:
            raise InputError(f"--port: {exc}") from None
    result, experiment = _load_run_folder(args.result_dir)
    from .exceptions import ConfigError, StateError
    from .visualization import serve_result
    from .visualization.scene import animation_frames

    try:
        animation_frames(float(result.t[-1] - result.t[0]), VIEW_FPS, args.speed, "--speed")
    except ConfigError as exc:
        raise InputError(str(exc)) from None
    try:
        viewer = serve_result(
            result,
            experiment.robot,
            experiment.camera,
            experiment.simulation.points,
            experiment.controller.reference_pose,
            experiment.obstacles,
            host=args.host,
            port=args.port,
            fps=VIEW_FPS,
            speed=args.speed,
            open_browser=args.open,
            block=False,
        )
    except (ConfigError, StateError) as exc:  # a port taken since the check, a result of another arm
        raise InputError(str(exc)) from None
    try:
        if args.serve_for is None:
            print("  Ctrl-C stops the server")
        else:
            print(f"  serving for {args.serve_for:g} s")
        sys.stdout.flush()
        deadline = None if args.serve_for is None else time.monotonic() + args.serve_for
        while viewer.server is not None and viewer.server.alive:
            if deadline is not None and time.monotonic() >= deadline:
                break
            time.sleep(0.2)
    except KeyboardInterrupt:  # the normal way to stop: not an interrupted run
        pass
    finally:
        viewer.close()
    return EXIT_OK


COMMANDS.append(_add_view)


# ---------------------------------------------------------------------------- schema
def _add_schema(sub) -> None:
    p = sub.add_parser(
        "schema",
        help="print the JSON Schema of experiment files (for editors)",
        description="Print the JSON Schema of an experiment YAML file: every key, its type, "
        "default and meaning, as docs/configuration.md lists them. An editor with a YAML "
        "language server validates and completes a config that starts with the line "
        "'# yaml-language-server: $schema=<path of this schema>'.",
    )
    p.add_argument("--out", metavar="FILE", help="write the schema to FILE instead of printing it")
    _add_common(p)
    p.set_defaults(handler=_cmd_schema)


def _cmd_schema(args) -> int:
    import json

    from .experiments.schema import json_schema

    text = json.dumps(json_schema(), indent=2) + "\n"
    if args.out is None:
        sys.stdout.write(text)
        return EXIT_OK
    folder = os.path.dirname(os.path.abspath(args.out))
    if os.path.isdir(args.out) or not os.path.isdir(folder):
        raise InputError(f"--out {args.out}: expected a file path in an existing folder")
    partial = f"{args.out}.partial-{os.getpid()}"
    try:
        with open(partial, "w", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(partial, args.out)
    except OSError as exc:
        if os.path.exists(partial):
            os.remove(partial)
        raise InputError(f"--out {args.out}: cannot be written ({exc.strerror or exc})") from exc
    return EXIT_OK


COMMANDS.append(_add_schema)


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog=PROG,
        description="Passivity-based dynamic visual feedback control of "
        "kinematically redundant arms: experiments from YAML files.",
    )
    parser.add_argument(
        "--debug", action="store_true", help="show tracebacks instead of one-line errors"
    )
    from .version import __version__

    parser.add_argument("--version", action="version", version=f"%(prog)s {__version__}")
    sub = parser.add_subparsers(
        dest="command", metavar="COMMAND", required=True, parser_class=_Parser
    )
    for register in COMMANDS:
        register(sub)
    return parser


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def _terminate(signum, frame):
    raise KeyboardInterrupt(f"stopped by signal {signum}")


def short_usage(parser: argparse.ArgumentParser | None = None) -> str:
    """What ``pbvs-redundant`` alone prints: the commands, one line each."""
    parser = parser or build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    width = max(len(c.dest) for c in sub._choices_actions)
    lines = [
        f"usage: {PROG} COMMAND [options]",
        "",
        parser.description,
        "",
        "commands:",
        *(f"  {c.dest.ljust(width)}  {c.help}" for c in sub._choices_actions),
        "",
        f"'{PROG} COMMAND --help' explains one command; '{PROG} --help' lists the global options.",
    ]
    return "\n".join(lines) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; returns the exit code. SIGTERM is handled like Ctrl-C.

    With no arguments at all it prints ``short_usage`` and returns 0.
    """
    parser = build_parser()
    argv = sys.argv[1:] if argv is None else list(argv)
    if not argv:
        sys.stdout.write(short_usage(parser))
        return EXIT_OK
    args = parser.parse_args(argv)
    debug = getattr(args, "debug", False)
    previous = None
    if threading.current_thread() is threading.main_thread():
        previous = signal.signal(signal.SIGTERM, _terminate)
    try:
        return args.handler(args)
    except InputError as exc:
        if debug:
            traceback.print_exc()
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_INPUT
    except KeyboardInterrupt:
        print(f"{PROG}: interrupted; nothing was written", file=sys.stderr)
        return EXIT_INTERRUPTED
    except PbvsError as exc:
        if debug:
            traceback.print_exc()
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILED
    except OSError as exc:
        if debug:
            traceback.print_exc()
        print(f"{PROG}: error: {_one_line(exc)}", file=sys.stderr)
        return EXIT_FAILED
    except Exception as exc:  # a bug: say so on one line, the traceback with --debug
        if debug:
            raise
        print(
            f"{PROG}: internal error: {type(exc).__name__}: {_one_line(exc)} (rerun with --debug)",
            file=sys.stderr,
        )
        return EXIT_FAILED
    finally:
        if previous is not None:
            signal.signal(signal.SIGTERM, previous)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
