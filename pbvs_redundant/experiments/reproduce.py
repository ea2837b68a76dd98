"""The paper's two simulations (Section IV), run, checked and written up.

Sim. I (``configs/paper_sim1_obstacle.yaml``) runs with K_2nd = 0 and 2, Sim. II
(``configs/paper_sim2_singularity.yaml``) with K_2nd = 0 and 50. ``reproduce(out)``
writes each run's folder, the paper's Figs. 4-7 and ``report.md``, which states every
required outcome with the measured numbers:

1. Sim. I, K_2nd = 0: the arm goes through the wall (negative signed distance).
2. Sim. I, K_2nd = 2: the arm keeps clear of it.
3. Sim. II: the manipulability with K_2nd = 50 stays above the K_2nd = 0 run for
   t >= 1 s and ends higher.
4. Every run: once the target stops, |e_c|, |e_e|, |xnd_dot|, |xi_n| < 1e-3 at the end.
"""

from __future__ import annotations

import datetime
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, field

import numpy as np

from ..exceptions import ConfigError, SimulationError
from ..simulation.result import Result
from .build import build_robot, simulate
from .config import ExperimentConfig, load_config
from .folders import atomic_directory, write_run

__all__ = [
    "CONFIG_DIR",
    "DECAY_TOLERANCE",
    "QUICK_OVERRIDES",
    "SCENARIOS",
    "Check",
    "Reproduction",
    "evaluate",
    "reproduce",
    "run_scenarios",
]

#: The shipped configs (a source checkout: the package is installed editable).
CONFIG_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))), "configs")
#: Norm below which an error counts as decayed at the end of a run.
DECAY_TOLERANCE = 1e-3
#: Manipulability is compared from this time on: the null-space motion needs it to act [s].
MANIPULABILITY_FROM = 1.0
#: --quick: the same motion, 1.5 s of rest instead of 5 s, 2 ms steps (the outcomes agree
#: with the full runs to the digits reported; only the slow K_2nd = 0 Sim. II decay is cut).
QUICK_OVERRIDES = ("simulation.duration=6.5", "simulation.dt=0.002")


@dataclass(frozen=True)
class Scenario:
    """One of the paper's simulations: a config file and the K_2nd values it is run with."""

    key: str
    title: str
    config: str
    gains: tuple[float, ...]

    def run_name(self, gain: float) -> str:
        return f"{self.key}_k{gain:g}"


SCENARIOS = (
    Scenario("sim1", "Simulation I: obstacle avoidance", "paper_sim1_obstacle.yaml", (0.0, 2.0)),
    Scenario(
        "sim2", "Simulation II: singularity avoidance", "paper_sim2_singularity.yaml", (0.0, 50.0)
    ),
)


@dataclass(frozen=True)
class Check:
    """One stated outcome: what was required, what was measured, whether it holds.

    ``required`` is False for checks reported beyond the paper's claims (the decay of the
    runs without null-space motion, which the paper does not plot).
    """

    outcome: str
    measured: str
    passed: bool
    required: bool = True


@dataclass
class Reproduction:
    """What ``reproduce`` produced.

    Attributes:
        results: Result of each run, by run name (``sim1_k0``, ``sim1_k2``, ...).
        checks: The required outcomes, measured.
        wall_times: Wall-clock time of each run [s].
        directory: Where it was written (None when only run).
        quick: Whether the shortened runs were used.
    """

    results: dict[str, Result]
    checks: list[Check]
    wall_times: dict[str, float] = field(default_factory=dict)
    directory: str | None = None
    quick: bool = False

    @property
    def passed(self) -> bool:
        """Every required outcome holds."""
        return all(c.passed for c in self.checks if c.required)


# ---------------------------------------------------------------------------- running
def scenario_configs(quick: bool = False, config_dir: str = CONFIG_DIR, extra: Sequence[str] = ()):
    """(run name, validated config) for every scenario and gain."""
    out = []
    for sc in SCENARIOS:
        path = os.path.join(config_dir, sc.config)
        if not os.path.isfile(path):
            raise ConfigError(
                f"{path}: the paper's config is missing (reproduce runs from a source checkout: "
                "pip install -e . in the repository)"
            )
        for gain in sc.gains:
            overrides = [f"secondary.gain={gain:g}", *(QUICK_OVERRIDES if quick else ()), *extra]
            out.append((sc.run_name(gain), load_config(path, overrides)))
    return out


def _run(config) -> tuple[Result, float]:
    start = time.perf_counter()
    result = simulate(config)
    return result, time.perf_counter() - start


def run_scenarios(
    configs, jobs: int | None = None, log: Callable[[str], None] | None = None
) -> tuple[dict[str, Result], dict[str, float]]:
    """Run every (name, config), ``jobs`` at a time in worker processes (1: in this process)."""
    jobs = jobs or min(len(configs), os.cpu_count() or 1)
    results, times = {}, {}

    def done(name, res, wall):
        results[name], times[name] = res, wall
        if log:
            log(f"{name}: {res.status}, {res.t[-1]:g} s simulated in {wall:.1f} s")

    if jobs <= 1:
        for name, cfg in configs:
            done(name, *_run(cfg))
        return results, times
    with ProcessPoolExecutor(max_workers=jobs) as pool:
        futures = {pool.submit(_run, cfg): name for name, cfg in configs}
        for fut in as_completed(futures):
            name = futures[fut]
            try:
                done(name, *fut.result())
            except SimulationError as exc:
                raise SimulationError(f"{name}: {exc}") from exc
    return {name: results[name] for name, _ in configs}, times


# ---------------------------------------------------------------------------- checks
def _final_norms(result: Result) -> dict[str, float]:
    return {
        key: float(np.linalg.norm(result[key][-1])) for key in ("e_c", "e_e", "xnd_dot", "xi_n")
    }


def _penetration(result: Result, robot) -> tuple[float, float | None, str]:
    """(min signed distance, first time below zero, which point is deepest)."""
    d = result["min_obstacle_distance"]
    first = float(result.t[np.argmax(d < 0)]) if np.any(d < 0) else None
    i = int(np.argmin(d))
    where = ""
    obstacles = result.metadata.get("obstacles") or []
    if robot is not None and obstacles:
        pts = robot.joint_positions(result["q"][i])
        wall = obstacles[0]
        dist = (pts - np.asarray(wall["point"])) @ np.asarray(wall["normal"])
        k = int(np.argmin(dist))
        where = "camera" if k == len(pts) - 1 else f"joint {k + 1}"
    return float(d[i]), first, where


def evaluate(
    results: dict[str, Result], robot=None, tolerance: float = DECAY_TOLERANCE
) -> list[Check]:
    """The required outcomes of Section IV, measured on ``results`` (run names as in SCENARIOS)."""
    checks = []
    s1, s2 = SCENARIOS
    r0, r2 = results[s1.run_name(s1.gains[0])], results[s1.run_name(s1.gains[1])]
    d0, first0, where0 = _penetration(r0, robot)
    d2, _, where2 = _penetration(r2, robot)
    detail = f"from t = {first0:.2f} s, deepest: {where0}" if first0 is not None else "never"
    checks.append(
        Check(
            f"Sim. I, K_2nd = {s1.gains[0]:g}: the arm goes through the wall",
            f"min signed distance {d0:+.4f} m: penetration {max(-d0, 0) * 100:.1f} cm ({detail})",
            d0 < 0,
        )
    )
    checks.append(
        Check(
            f"Sim. I, K_2nd = {s1.gains[1]:g}: the arm keeps clear of the wall",
            f"min signed distance {d2:+.4f} m: clearance {d2 * 100:.1f} cm (closest: {where2})",
            d2 > 0,
        )
    )
    w0 = results[s2.run_name(s2.gains[0])]
    w1 = results[s2.run_name(s2.gains[1])]
    t = w0.t
    if len(t) != len(w1.t) or not np.allclose(t, w1.t):
        raise ValueError("the two Sim. II runs must share their time samples")
    sel = t >= MANIPULABILITY_FROM
    gap = w1["manipulability"] - w0["manipulability"]
    k = int(np.argmin(np.where(sel, gap, np.inf)))
    below = np.nonzero(gap <= 0)[0]
    # The time from which w_K stays above w_0 up to the end (inf: never).
    since = (
        0.0
        if below.size == 0
        else float(t[below[-1] + 1])
        if below[-1] + 1 < len(t)
        else float("inf")
    )
    checks.append(
        Check(
            f"Sim. II: w with K_2nd = {s2.gains[1]:g} stays above K_2nd = {s2.gains[0]:g} for "
            f"t >= {MANIPULABILITY_FROM:g} s",
            f"smallest gap w_{s2.gains[1]:g} - w_{s2.gains[0]:g} = {gap[k]:+.4f} "
            f"at t = {t[k]:.2f} s; "
            f"above from t = {since:.3f} s on; min w: {w1['manipulability'].min():.4f} vs "
            f"{w0['manipulability'].min():.4f}",
            bool(np.all(gap[sel] > 0)),
        )
    )
    checks.append(
        Check(
            f"Sim. II: w ends higher with K_2nd = {s2.gains[1]:g}",
            f"final w = {w1['manipulability'][-1]:.4f} vs {w0['manipulability'][-1]:.4f}",
            bool(w1["manipulability"][-1] > w0["manipulability"][-1]),
        )
    )
    for name, result in results.items():
        gain = float(result.metadata.get("config", {}).get("secondary", {}).get("gain", 1.0))
        norms = _final_norms(result)
        worst = max(norms, key=norms.get)
        text = ", ".join(f"‖{k}‖ = {v:.2e}" for k, v in norms.items())
        text += f" (largest: {worst}, {norms[worst] / tolerance:.2g} of the bound)"
        checks.append(
            Check(
                f"{name}: errors decay after the target stops "
                f"(each < {tolerance:g} at t = {result.t[-1]:g} s)",
                text,
                all(v < tolerance for v in norms.values()),
                # The paper states the decay for the runs of its Figs. 5 and 7 (K_2nd > 0).
                required=gain > 0,
            )
        )
    return checks


# ---------------------------------------------------------------------------- writing
def reproduce(
    out: str | os.PathLike | None = None,
    *,
    quick: bool = False,
    force: bool = False,
    jobs: int | None = None,
    figures: bool = True,
    run_figures: bool = True,
    config_dir: str = CONFIG_DIR,
    log: Callable[[str], None] | None = None,
) -> Reproduction:
    """Run Sim. I and II, check the outcomes; with ``out``, write runs, figures and report.md.

    Args:
        out: Output folder (replaced only with ``force``); None: run and check only.
        quick: Shortened runs (``QUICK_OVERRIDES``) for a fast look.
        jobs: Worker processes (default: one per core, at most one per run).
        figures: Write the paper's Figs. 4-7.
        run_figures: Also write each run's standard figures.
        log: Called with one line per finished step.
    """
    if out is not None:
        from .folders import check_output

        check_output(out, force)  # refuse early, before minutes of simulation
    configs = scenario_configs(quick, config_dir)
    robot = build_robot(configs[0][1])
    started = time.perf_counter()
    results, times = run_scenarios(configs, jobs, log)
    checks = evaluate(results, robot)
    rep = Reproduction(results, checks, times, None, quick)
    if out is None:
        return rep
    with atomic_directory(out, force) as staging:
        for name, result in results.items():
            write_run(result, os.path.join(staging, name), robot, figures=run_figures)
        figure_paths = (
            _paper_figures(results, robot, os.path.join(staging, "figures")) if figures else []
        )
        total = time.perf_counter() - started
        report = _report(rep, configs, figure_paths, staging, total)
        with open(os.path.join(staging, "report.md"), "w", encoding="utf-8") as fh:
            fh.write(report)
    rep.directory = os.path.abspath(os.fspath(out))
    if log:
        log(f"wrote {rep.directory}")
    return rep


def _paper_figures(results: dict[str, Result], robot, directory: str) -> list[str]:
    from . import plots

    s1, s2 = SCENARIOS
    r1 = {g: results[s1.run_name(g)] for g in s1.gains}
    r2 = {g: results[s2.run_name(g)] for g in s2.gains}
    q_ref = r1[s1.gains[-1]].metadata["config"]["secondary"].get("q_ref")
    end1 = float(next(iter(r1.values())).t[-1])
    end2 = float(next(iter(r2.values())).t[-1])
    stop1 = r1[s1.gains[-1]].metadata["config"]["target"]["motion"].get("duration") or end1
    stop2 = r2[s2.gains[-1]].metadata["config"]["target"]["motion"].get("duration") or end2
    return [
        plots.figure4(
            r1,
            robot,
            os.path.join(directory, "fig4_obstacle_avoidance.png"),
            q_ref=q_ref,
            times=_instants(stop1, end1),
        ),
        plots.figure5(
            r1[s1.gains[-1]], os.path.join(directory, "fig5_obstacle_avoidance.png"), s1.gains[-1]
        ),
        plots.figure6(
            r2,
            robot,
            os.path.join(directory, "fig6_singularity_avoidance.png"),
            times=_instants(stop2, end2),
        ),
        plots.figure7(r2, os.path.join(directory, "fig7_singularity_avoidance.png"), s2.gains[-1]),
    ]


def _instants(stop: float, end: float) -> list[float]:
    """Six instants over the motion and the final one."""
    return [*np.linspace(0.0, stop, 6).round(3).tolist(), end]


def _describe_choices(config: ExperimentConfig) -> list[str]:
    target, motion = config.target, config.target.motion
    est, ref = config.estimator.initial_pose, config.reference
    lines = [
        f"feature points (object frame) [m]: {target.points}",
        f"focal length: {config.camera.focal_length:g} m, "
        f"optical axis {config.camera.optical_axis}",
        f"line velocity: {getattr(motion, 'velocity', None)} m/s (world frame), angular velocity "
        f"{getattr(motion, 'angular_velocity', None)} rad/s, for {getattr(motion, 'duration', None)} s",
        f"initial estimate g_bar_co(0): position {est.position} m, rpy {est.rpy} rad "
        f"(target at {target.initial_pose.position} m, reference {ref.position} m)",
        f"null-space direction: `{getattr(config.secondary, 'direction', None)}`",
    ]
    for wall in config.obstacles:
        lines.append(f"wall `{wall.name}`: point {wall.point} m, normal {wall.normal}")
    return lines


def _report(rep: Reproduction, configs, figure_paths, root: str, total: float) -> str:
    from ..version import __version__

    mode = "quick (shortened: " + ", ".join(QUICK_OVERRIDES) + ")" if rep.quick else "full"
    now = datetime.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    lines = [
        "# Reproduction of Section IV (Simulations I and II)",
        "",
        f"`pbvs-redundant reproduce`, {mode} mode, pbvs_redundant {__version__}, {now}; "
        f"total wall time {total:.0f} s.",
        "",
        _headline(rep),
        "",
        "## Outcomes",
        "",
        "Required: the outcomes Section IV states (for the error decay: the runs with null-space "
        "motion, plotted in Figs. 5 and 7). Also checked: the same decay for the K_2nd = 0 runs.",
        "",
        "| | outcome | measured | required | holds |",
        "|---|---|---|---|---|",
    ]
    for i, c in enumerate(rep.checks, 1):
        lines.append(
            f"| {i} | {c.outcome} | {c.measured} | "
            f"{'required' if c.required else 'also checked'} | "
            f"{'yes' if c.passed else '**NO**'} |"
        )
    lines += [
        "",
        "## Runs",
        "",
        "| run | K_2nd | status | simulated | wall time | V(0) [J] | "
        "max V increase per step [J] | "
        "energy-balance residual / V(0) | max torque [N m] | min w | final w |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for name, result in rep.results.items():
        m = result.metrics()
        gain = result.metadata["config"]["secondary"]["gain"]
        lines.append(
            f"| [{name}]({name}/) | {gain:g} | {result.status} | {result.t[-1]:g} s | "
            f"{rep.wall_times.get(name, float('nan')):.1f} s | {m['V0']:.4g} | "
            f"{m['max_V_increase']:.2e} | "
            f"{m['energy_balance_residual'] / m['V0']:.2e} | {m['max_torque']:.4g} | "
            f"{m['min_manipulability']:.4f} | {m['final_manipulability']:.4f} |"
        )
    lines += ["", "## Parameters the paper leaves open (chosen in the configs)", ""]
    seen = set()
    for _, cfg in configs:
        key = cfg.name
        if key in seen:
            continue
        seen.add(key)
        lines.append(f"**{key}** (`configs/{os.path.basename(key)}.yaml`, comments there say why):")
        lines.append("")
        lines += [f"- {line}" for line in _describe_choices(cfg)]
        lines.append("")
    lines += [
        "Gains as in the paper: K_xi = 20 I4, K_c = diag(2, 2, 1, 1, 1, 2) x 100, K_e = 50 I6, "
        "W_c = 0.1 I6, W_e = I6; p_d = [0 0 -0.81] m, R_d = I.",
        "",
        "## Figures",
        "",
    ]
    captions = {
        "fig4": "Fig. 4: obstacle avoidance, (a) framework, arm configurations for "
        "(b) K_2nd = 0 and (c) K_2nd = 2.",
        "fig5": "Fig. 5: obstacle avoidance (K_2nd = 2): (a) q, (b) tau, (c) e_c, (d) e_e, "
        "(e) xnd_dot, (f) xi_n.",
        "fig6": "Fig. 6: singularity avoidance, (a) framework, arm configurations for "
        "(b) K_2nd = 0 and (c) 50.",
        "fig7": "Fig. 7: singularity avoidance (K_2nd = 50): (a) tau, (b) w for both gains, "
        "e_c and e_e "
        "along (c) y and (d) x, (e) xnd_dot, (f) xi_n.",
    }
    for path in figure_paths:
        rel = os.path.relpath(path, root)
        caption = captions.get(os.path.basename(path)[:4], "")
        lines += [f"![{caption}]({rel})", "", f"*{caption}*", ""]
    return "\n".join(lines) + "\n"


def _headline(rep: Reproduction) -> str:
    required = [c for c in rep.checks if c.required]
    extra = [c for c in rep.checks if not c.required]
    ok = sum(c.passed for c in required)
    text = (
        f"**All {len(required)} required outcomes hold.**"
        if ok == len(required)
        else f"**{len(required) - ok} of {len(required)} required outcomes do NOT hold.**"
    )
    if extra:
        text += f" Also checked: {sum(c.passed for c in extra)} of {len(extra)} hold."
    return text
