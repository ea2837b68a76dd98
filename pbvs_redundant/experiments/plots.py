"""Figures of a run and the paper's Figs. 4-7, drawn with matplotlib's Agg canvas.

Figures are made with ``matplotlib.figure.Figure`` directly (no pyplot), so nothing here
changes the global backend or leaks open figures; every function writes PNG files and
returns their paths. Arm drawings project ``Robot.joint_positions(q)`` on the x-y plane,
which is exact for the paper's planar arm.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence

import numpy as np
import pinocchio as pin
from matplotlib.figure import Figure

from ..simulation.result import Result

__all__ = [
    "draw_arm_sequence",
    "figure4",
    "figure5",
    "figure6",
    "figure7",
    "run_figures",
    "target_path",
]

AXIS_LABELS = {"vx": "x", "vy": "y", "vz": "z", "wx": "roll", "wy": "pitch", "wz": "yaw"}
#: Line styles for up to 7 joints or components, readable in grey print as in the paper.
STYLES = ["-", "--", "-.", ":", (0, (5, 1, 1, 1, 1, 1)), (0, (1, 2)), (0, (8, 2))]
COLORS = ["#1f3b73", "#c0392b", "#27864a", "#7d3c98", "#b9770e", "#2e86c1", "#555555"]
DPI = 130


def _figure(width=6.4, height=3.6) -> Figure:
    fig = Figure(figsize=(width, height), dpi=DPI, layout="constrained")
    return fig


def _save(fig: Figure, path: str) -> str:
    os.makedirs(os.path.dirname(os.path.abspath(path)), exist_ok=True)
    fig.savefig(path, dpi=DPI)
    return path


def _style(i: int) -> dict:
    return {
        "linestyle": STYLES[i % len(STYLES)],
        "color": COLORS[i % len(COLORS)],
        "linewidth": 1.3,
    }


def _finish(ax, ylabel: str, caption: str | None = None, legend: bool = True, xlabel="time [s]"):
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.grid(True, linewidth=0.4, alpha=0.5)
    if legend and ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="best", framealpha=0.8, handlelength=2.6)
    if caption:
        ax.set_title(caption, fontsize=9.5, loc="left")


def _task_components(result: Result) -> list[tuple[int, str]]:
    """(index into e_c/e_e, label) for the task axes of the run."""
    axes = result.metadata.get("task_axes") or list(AXIS_LABELS)
    names = ["vx", "vy", "vz", "wx", "wy", "wz"]
    labels = {
        "vx": "$p_x$",
        "vy": "$p_y$",
        "vz": "$p_z$",
        "wx": "$e_{R,x}$",
        "wy": "$e_{R,y}$",
        "wz": "$e_{R,z}$",
    }
    return [(names.index(a), labels[a]) for a in names if a in axes]


def _joint_labels(result: Result, n: int) -> list[str]:
    return [f"$q_{i + 1}$" for i in range(n)]


# ---------------------------------------------------------------------------- panels
def plot_joint_positions(ax, result: Result):
    q = result["q"]
    for i, label in enumerate(_joint_labels(result, q.shape[1])):
        ax.plot(result.t, q[:, i], label=label, **_style(i))
    return "joint position [rad]"


def plot_torques(ax, result: Result):
    tau = result["tau"]
    for i in range(tau.shape[1]):
        ax.plot(result.t, tau[:, i], label=rf"$\tau_{i + 1}$", **_style(i))
    return "joint torque [N m]"


def _plot_error(ax, result: Result, key: str, symbol: str):
    e = result[key]
    for k, (i, label) in enumerate(_task_components(result)):
        ax.plot(result.t, e[:, i], label=f"{label}", **_style(k))
    return f"{symbol}  [m], [-]"


def plot_control_error(ax, result: Result):
    return _plot_error(ax, result, "e_c", "$e_c$")


def plot_estimation_error(ax, result: Result):
    return _plot_error(ax, result, "e_e", "$e_e$")


def plot_null_velocity(ax, result: Result):
    x = result["xnd_dot"]
    for i in range(x.shape[1]):
        ax.plot(
            result.t,
            x[:, i],
            label=rf"$\dot x_{{nd,{i + 1}}}$" if x.shape[1] > 1 else None,
            **_style(i),
        )
    return r"$\dot x_{nd}$"


def plot_null_error(ax, result: Result):
    x = result["xi_n"]
    for i in range(x.shape[1]):
        ax.plot(
            result.t,
            x[:, i],
            label=rf"$\xi_{{n,{i + 1}}}$" if x.shape[1] > 1 else None,
            **_style(i),
        )
    return r"$\xi_n$"


def _zoom_after_peak(ax, t, values, after: float):
    """Clip a y-axis dominated by an initial transient; an inset shows the transient in full."""
    values = np.asarray(values).reshape(len(t), -1)
    sel = t >= after
    if not np.any(sel) or values.size == 0:
        return
    late = np.abs(values[sel]).max()
    early = np.abs(values).max()
    if not (late > 0 and early > 8 * late):
        return
    ax.set_ylim(-1.5 * late, 1.5 * late)
    inset = ax.inset_axes([0.56, 0.6, 0.41, 0.36])
    head = t <= after
    for i in range(values.shape[1]):
        inset.plot(t[head], values[head, i], **{**_style(i), "linewidth": 1.0})
    inset.tick_params(labelsize=6)
    inset.set_title(f"t < {after:g} s, full scale", fontsize=6.5, pad=2)
    inset.grid(True, linewidth=0.3, alpha=0.5)
    if ax.get_legend() is not None:
        ax.legend(fontsize=7, loc="lower right", framealpha=0.8, handlelength=2.6)


# ---------------------------------------------------------------------------- one run
def run_figures(result: Result, directory: str, robot=None) -> list[str]:
    """The standard figures of one run as PNG files in ``directory``.

    joint positions, torques, e_c, e_e, xnd_dot, xi_n, V with the energy balance,
    manipulability, obstacle distance (with obstacles) and, for a planar arm when
    ``robot`` is given, the arm drawn at several instants.
    """
    paths = []
    panels = [
        ("joint_positions", plot_joint_positions, "joint positions $q$"),
        ("joint_torques", plot_torques, r"joint torques $\tau$"),
        ("control_error", plot_control_error, "control error $e_c$ (task components)"),
        ("estimation_error", plot_estimation_error, "estimation error $e_e$ (task components)"),
    ]
    if result["xnd_dot"].size:
        panels += [
            (
                "null_space_velocity",
                plot_null_velocity,
                r"desired null-space velocity $\dot x_{nd}$",
            ),
            (
                "null_space_error",
                plot_null_error,
                r"null-motion error $\xi_n = \dot x_n - \dot x_{nd}$",
            ),
        ]
    for name, draw, title in panels:
        fig = _figure()
        ax = fig.add_subplot()
        ylabel = draw(ax, result)
        ax.set_title(title, fontsize=10)
        _finish(ax, ylabel)
        paths.append(_save(fig, os.path.join(directory, f"{name}.png")))
    paths.append(_energy_figure(result, os.path.join(directory, "energy.png")))
    fig = _figure()
    ax = fig.add_subplot()
    ax.plot(result.t, result["manipulability"], **_style(0))
    ax.set_title(r"manipulability $w = \sqrt{\det(J_b J_b^T)}$", fontsize=10)
    _finish(ax, "w", legend=False)
    paths.append(_save(fig, os.path.join(directory, "manipulability.png")))
    if "min_obstacle_distance" in result:
        fig = _figure()
        ax = fig.add_subplot()
        d = (
            result["obstacle_distance"]
            if "obstacle_distance" in result
            else result["min_obstacle_distance"][:, None]
        )
        names = [
            o.get("name", f"wall{i}") for i, o in enumerate(result.metadata.get("obstacles", []))
        ]
        for i in range(d.shape[1]):
            ax.plot(result.t, d[:, i], label=names[i] if i < len(names) else None, **_style(i))
        ax.axhline(0.0, color="k", linewidth=0.8)
        ax.fill_between(
            result.t,
            np.minimum(d.min(axis=1), 0.0),
            0.0,
            color="#c0392b",
            alpha=0.25,
            label="penetration",
        )
        ax.set_title(
            "signed distance of the arm to the obstacles (negative: through it)", fontsize=10
        )
        _finish(ax, "distance [m]")
        paths.append(_save(fig, os.path.join(directory, "obstacle_distance.png")))
    if "contact_force" in result and np.any(result["contact_force"] > 0.0):
        fig = _figure()
        ax = fig.add_subplot()
        ax.plot(result.t, result["contact_force"], **_style(0))
        ax.set_title("contact force of the walls on the arm (MuJoCo plant)", fontsize=10)
        _finish(ax, "|f| [N]", legend=False)
        paths.append(_save(fig, os.path.join(directory, "contact_force.png")))
    if "tau_applied" in result and result.metadata.get("saturated_fraction"):
        fig = _figure()
        ax = fig.add_subplot()
        labels = _joint_labels(result, result["tau"].shape[1])
        for i, label in enumerate(labels):
            ax.plot(result.t, result["tau"][:, i], alpha=0.4, **_style(i))
            ax.plot(result.t, result["tau_applied"][:, i], label=label, **_style(i))
        ax.set_title(r"commanded $\tau$ (faint) and applied torque (saturated)", fontsize=10)
        _finish(ax, "torque [N m]")
        paths.append(_save(fig, os.path.join(directory, "torque_saturation.png")))
    if "theta_hat" in result and len(result):
        paths.append(_parameter_figure(result, os.path.join(directory, "adapted_parameters.png")))
    if "frame_time" in result and len(result["frame_time"]):
        paths.append(_detection_figure(result, os.path.join(directory, "marker_detection.png")))
    if robot is not None and _is_planar(robot, result):
        fig = _figure(5.0, 5.0)
        ax = fig.add_subplot()
        obstacles = result.metadata.get("obstacles", [])
        draw_arm_sequence(ax, robot, result, _instants(result.t[-1], 7), obstacles=obstacles)
        _draw_obstacles(ax, obstacles)
        ax.set_title("arm configurations (x-y plane)", fontsize=10)
        ax.legend(fontsize=7, loc="best")
        paths.append(_save(fig, os.path.join(directory, "arm.png")))
    return paths


def _parameter_figure(result: Result, path: str) -> str:
    """Adaptive runs: each adapted link's mass and first moments, estimate (solid) against
    the plant's true value (dashed) and the model's (dotted)."""
    theta = result["theta_hat"]
    true = np.asarray(result.metadata["theta_true"], float)
    model = np.asarray(result.metadata["theta_model"], float)
    names = result.metadata.get("adapted_joints", [])
    per_link = 10
    fig = _figure(6.4, 4.6)
    axes = fig.subplots(2, 1, sharex=True)
    for i in range(theta.shape[1] // per_link):
        label = f"body of {names[i]}" if i < len(names) else f"body {i}"
        style = _style(i)
        color = style["color"]
        axes[0].plot(result.t, theta[:, per_link * i], color=color, linewidth=1.3, label=label)
        axes[0].axhline(true[per_link * i], color=color, linestyle="--", linewidth=0.8)
        axes[0].axhline(model[per_link * i], color=color, linestyle=":", linewidth=0.8)
        moments = theta[:, per_link * i + 1 : per_link * i + 4]
        axes[1].plot(result.t, np.linalg.norm(moments - true[per_link * i + 1 : per_link * i + 4], axis=1),
                     color=color, linewidth=1.3)
    axes[0].set_title("adapted masses: estimate (solid), plant (dashed), model (dotted)", fontsize=10)
    axes[0].set_ylabel("m [kg]")
    axes[0].legend(fontsize=7, loc="best")
    axes[1].set_title("first moments: |m c estimate - m c plant|", fontsize=10)
    _finish(axes[1], "[kg m]", legend=False)
    return _save(fig, path)


def _detection_figure(result: Result, path: str) -> str:
    """The rendered camera per image: each corner's distance to the pinhole projection of the
    true corner [px], and the images where the marker was not found."""
    t, found = result["frame_time"], result["frame_detected"].astype(bool)
    pixel = float(result.metadata.get("pixel_size", 1.0))
    error = np.linalg.norm(result["frame_features"] - result["frame_ideal_features"], axis=2) / pixel
    fig = _figure()
    ax = fig.add_subplot()
    for i in range(error.shape[1]):
        ax.plot(t[found], error[found, i], ".", markersize=3, label=f"corner {i}", color=COLORS[i % len(COLORS)])
    for lost in t[~found]:
        ax.axvline(lost, color="#c0392b", alpha=0.3, linewidth=1.0)
    ax.set_title(
        f"marker corners: detected vs ideal projection ({int(found.sum())} of {len(t)} images "
        "detected; red: not detected)",
        fontsize=9,
    )
    _finish(ax, "corner error [px]")
    return _save(fig, path)


def _energy_figure(result: Result, path: str) -> str:
    fig = _figure(6.4, 5.0)
    top, bottom = fig.subplots(2, 1, sharex=True)
    t, V = result.t, result["V"]
    top.plot(t, V, label="V(t), storage (27)", **_style(0))
    balance = V[0] - result["dissipated"] + result["supplied"]
    top.plot(
        t, balance, label="V(0) - int nu^T K nu + int supply", **{**_style(1), "linewidth": 1.0}
    )
    if np.all(V > 0):
        top.set_yscale("log")
    top.set_title("storage function and energy balance", fontsize=10)
    _finish(top, "V [J]", xlabel=None)
    bottom.plot(t, result.energy_residual, **_style(2))
    _finish(bottom, "residual [J]", legend=False)
    bottom.set_title(
        "V(t) - V(0) + dissipated - supplied (zero for the exact closed loop)", fontsize=9
    )
    return _save(fig, path)


# ---------------------------------------------------------------------------- arms
def _is_planar(robot, result: Result) -> bool:
    for q in (result["q"][0], result["q"][-1]):
        z = robot.joint_positions(q)[:, 2]
        if np.ptp(z) > 1e-6:
            return False
    return True


def _instants(t_end: float, count: int) -> list[float]:
    return list(np.linspace(0.0, t_end, count))


def _index(t: np.ndarray, when: float) -> int:
    return int(np.argmin(np.abs(t - when)))


def target_path(robot, result: Result, stride: int = 20) -> np.ndarray:
    """World positions (N', 3) of the target origin, from g_wc(q) g_co."""
    idx = np.arange(0, len(result.t), stride)
    if idx[-1] != len(result.t) - 1:
        idx = np.append(idx, len(result.t) - 1)
    out = []
    for i in idx:
        g_co = pin.SE3(result["g_co"][i])
        out.append((robot.camera_pose(result["q"][i]) * g_co).translation)
    return np.array(out)


def draw_arm(
    ax, robot, q, *, color="k", alpha=1.0, linestyle="-", label=None, linewidth=2.2, zorder=3
):
    """The arm at q projected on x-y: links, joints, and the camera at the tip."""
    p = robot.joint_positions(q)
    ax.plot(
        p[:, 0],
        p[:, 1],
        linestyle=linestyle,
        color=color,
        alpha=alpha,
        linewidth=linewidth,
        solid_capstyle="round",
        label=label,
        zorder=zorder,
    )
    ax.plot(
        p[:-1, 0],
        p[:-1, 1],
        "o",
        color=color,
        alpha=alpha,
        markersize=4.0,
        markerfacecolor="white",
        zorder=zorder + 1,
    )
    ax.plot(p[-1, 0], p[-1, 1], "s", color=color, alpha=alpha, markersize=4.5, zorder=zorder + 1)


def draw_arm_sequence(
    ax,
    robot,
    result: Result,
    times: Sequence[float],
    *,
    cmap_range=(0.25, 1.0),
    annotate: bool = True,
    obstacles: Sequence[Mapping] = (),
):
    """The arm at several instants, light (early) to dark (late), with the camera's path.

    Joints on the wrong side of an obstacle are marked red.
    """
    t = result.t
    cam = (
        result["camera_position"]
        if "camera_position" in result
        else np.array([robot.joint_positions(q)[-1] for q in result["q"][:: max(1, len(t) // 400)]])
    )
    ax.plot(
        cam[:, 0],
        cam[:, 1],
        color="#2e86c1",
        linewidth=1.0,
        linestyle="--",
        label="camera path",
        zorder=2,
    )
    lo, hi = cmap_range
    labelled: list[np.ndarray] = []
    marked = False
    for k, when in enumerate(times):
        i = _index(t, when)
        shade = lo + (hi - lo) * (k / max(1, len(times) - 1))
        grey = str(round(0.8 * (1.0 - shade), 3))
        draw_arm(ax, robot, result["q"][i], color=grey, label=None)
        pts = robot.joint_positions(result["q"][i])
        for wall in obstacles:
            inside = (pts - np.asarray(wall["point"])) @ np.asarray(wall["normal"]) < 0
            if np.any(inside):
                ax.plot(
                    pts[inside, 0],
                    pts[inside, 1],
                    "o",
                    color="#c0392b",
                    markersize=5.5,
                    zorder=6,
                    label="through the wall" if not marked else None,
                )
                marked = True
        tip = pts[-1][:2]
        if annotate and all(np.linalg.norm(tip - p) > 0.06 for p in labelled):
            labelled.append(tip)
            ax.annotate(
                f"{t[i]:.3g} s",
                tip,
                fontsize=6.5,
                color="#333333",
                xytext=(-5, 4),
                textcoords="offset points",
                ha="right",
            )
    ax.plot(0, 0, marker=(3, 0, 0), color="k", markersize=11, zorder=5)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, linewidth=0.4, alpha=0.5)


def _draw_obstacles(ax, obstacles: Sequence[Mapping], thickness: float = 0.06):
    for k, wall in enumerate(obstacles):
        p = np.asarray(wall["point"], float)[:2]
        n = np.asarray(wall["normal"], float)[:2]
        if np.linalg.norm(n) < 1e-9:
            continue  # a wall parallel to the drawing plane has no line to draw
        n = n / np.linalg.norm(n)
        d = np.array([-n[1], n[0]])
        half = 0.5 * float(wall.get("size", (2.0, 2.0))[0])
        a, b = p - half * d, p + half * d
        poly = np.array([a, b, b - thickness * n, a - thickness * n])
        ax.fill(
            poly[:, 0],
            poly[:, 1],
            facecolor="#d5d8dc",
            edgecolor="k",
            hatch="////",
            linewidth=0.8,
            label=wall.get("name", "wall") if k == 0 else None,
            zorder=1,
        )
        ax.plot([a[0], b[0]], [a[1], b[1]], color="k", linewidth=1.6, zorder=1)


def _framework(ax, robot, results: Mapping[float, Result], q_ref=None, obstacles=()):
    """Panel (a): start posture, reference posture, the target's path and the obstacle."""
    any_result = next(iter(results.values()))
    path = target_path(robot, any_result)
    ax.plot(path[:, 0], path[:, 1], color="#c0392b", linewidth=1.6, label="target path")
    ax.annotate(
        "",
        xy=path[-1, :2],
        xytext=path[max(0, len(path) // 2 - 1), :2],
        arrowprops={"arrowstyle": "->", "color": "#c0392b", "linewidth": 1.4},
    )
    draw_arm(ax, robot, any_result["q"][0], color="k", label="q0 (t = 0)")
    if q_ref is not None:
        draw_arm(
            ax,
            robot,
            robot.check_configuration(q_ref),
            color="#27864a",
            linestyle="--",
            label="q_ref",
        )
    _draw_obstacles(ax, obstacles)
    ax.plot(0, 0, marker=(3, 0, 0), color="k", markersize=11, zorder=5)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.grid(True, linewidth=0.4, alpha=0.5)
    ax.legend(fontsize=7, loc="best")


def _same_limits(axes):
    xs = [ax.get_xlim() for ax in axes]
    ys = [ax.get_ylim() for ax in axes]
    x = (min(a for a, _ in xs), max(b for _, b in xs))
    y = (min(a for a, _ in ys), max(b for _, b in ys))
    for ax in axes:
        ax.set_xlim(*x)
        ax.set_ylim(*y)


def _arm_panels(
    fig_title, robot, results: Mapping[float, Result], times, q_ref, obstacles, path, label
):
    fig = Figure(figsize=(12.0, 4.6), dpi=DPI, layout="constrained")
    axes = fig.subplots(1, 3)
    _framework(axes[0], robot, results, q_ref, obstacles)
    axes[0].set_title("(a) simulation framework", fontsize=10, loc="left")
    letters = "bc"
    for ax, (gain, result), letter in zip(axes[1:], results.items(), letters, strict=False):
        draw_arm_sequence(ax, robot, result, times, obstacles=obstacles)
        _draw_obstacles(ax, obstacles)
        ax.legend(fontsize=7, loc="upper left")
        extra = ""
        if obstacles and "min_obstacle_distance" in result:
            d = float(np.min(result["min_obstacle_distance"]))
            extra = f": penetration {-d * 100:.1f} cm" if d < 0 else f": clearance {d * 100:.1f} cm"
        elif "manipulability" in result:
            extra = f": min w = {np.min(result['manipulability']):.3f}"
        ax.set_title(f"({letter}) ${label}$ = {gain:g}{extra}", fontsize=10, loc="left")
    _same_limits(axes)
    x0, x1 = axes[0].get_xlim()
    y0, y1 = axes[0].get_ylim()
    fig.set_size_inches(12.0, float(np.clip(3.3 * (y1 - y0) / (x1 - x0) + 1.3, 3.2, 6.0)))
    fig.suptitle(fig_title, fontsize=11)
    return _save(fig, path)


def figure4(results: Mapping[float, Result], robot, path: str, q_ref=None, times=None) -> str:
    """Fig. 4: (a) framework, arm at several instants beside the wall for (b) K_2nd = 0, (c) 2."""
    first = next(iter(results.values()))
    obstacles = first.metadata.get("obstacles", [])
    times = times if times is not None else [0, 1, 2, 3, 4, 5, first.t[-1]]
    return _arm_panels(
        "Fig. 4  Obstacle avoidance", robot, results, times, q_ref, obstacles, path, "K_{2nd}"
    )


def figure6(results: Mapping[float, Result], robot, path: str, times=None) -> str:
    """Fig. 6: (a) framework, arm configurations for (b) K_2nd = 0 and (c) K_2nd = 50."""
    first = next(iter(results.values()))
    times = times if times is not None else [0, 1, 2, 3, 4, 5, first.t[-1]]
    return _arm_panels(
        "Fig. 6  Singularity avoidance", robot, results, times, None, [], path, "K_{2nd}"
    )


def _grid(title):
    fig = Figure(figsize=(11.0, 9.0), dpi=DPI, layout="constrained")
    axes = fig.subplots(3, 2).ravel()
    fig.suptitle(title, fontsize=11)
    return fig, axes


def figure5(result: Result, path: str, gain: float | None = None) -> str:
    """Fig. 5 (a)-(f) for one run: q, tau, e_c, e_e, xnd_dot, xi_n."""
    suffix = "" if gain is None else f" ($K_{{2nd}}$ = {gain:g})"
    fig, axes = _grid(f"Fig. 5  Obstacle avoidance{suffix}")
    draws = [
        (plot_joint_positions, "(a) joint position"),
        (plot_torques, "(b) joint torque"),
        (plot_control_error, "(c) control error $e_c$"),
        (plot_estimation_error, "(d) estimation error $e_e$"),
        (plot_null_velocity, r"(e) desired null-space velocity $\dot x_{nd}$"),
        (plot_null_error, r"(f) null-motion error $\xi_n$"),
    ]
    for ax, (draw, caption) in zip(axes, draws, strict=True):
        ylabel = draw(ax, result)
        _finish(ax, ylabel, caption)
    _zoom_after_peak(axes[1], result.t, result["tau"], 0.5)
    return _save(fig, path)


def figure7(results: Mapping[float, Result], path: str, gain: float | None = None) -> str:
    """Fig. 7 (a)-(f): tau, w for both gains, e_c/e_e along y and x, xnd_dot, xi_n."""
    gains = list(results)
    gain = gains[-1] if gain is None else gain
    main = results[gain]
    fig, axes = _grid(f"Fig. 7  Singularity avoidance ($K_{{2nd}}$ = {gain:g}; (b) both gains)")
    ylabel = plot_torques(axes[0], main)
    _finish(axes[0], ylabel, "(a) joint torque")
    _zoom_after_peak(axes[0], main.t, main["tau"], 0.5)
    for k, g in enumerate(gains):
        r = results[g]
        axes[1].plot(r.t, r["manipulability"], label=f"$K_{{2nd}}$ = {g:g}", **_style(k))
    _finish(axes[1], "manipulability $w$", "(b) manipulability measure $w$")
    for ax, i, name, letter in ((axes[2], 1, "y", "c"), (axes[3], 0, "x", "d")):
        ax.plot(main.t, main["e_c"][:, i], label=f"$e_{{c,{name}}}$ (control)", **_style(0))
        ax.plot(main.t, main["e_e"][:, i], label=f"$e_{{e,{name}}}$ (estimation)", **_style(1))
        _finish(
            ax, f"error along {name} [m]", f"({letter}) control and estimation error, {name}-axis"
        )
    ylabel = plot_null_velocity(axes[4], main)
    _finish(axes[4], ylabel, r"(e) desired null-space velocity $\dot x_{nd}$")
    _zoom_after_peak(axes[4], main.t, main["xnd_dot"], 0.5)
    ylabel = plot_null_error(axes[5], main)
    _finish(axes[5], ylabel, r"(f) null-motion error $\xi_n$")
    _zoom_after_peak(axes[5], main.t, main["xi_n"], 0.5)
    return _save(fig, path)


# ---------------------------------------------------------------------------- sweeps
def _number_or_none(value) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return None
    return float(value) if np.isfinite(value) else None


def _compact(value) -> str:
    if isinstance(value, float):
        return f"{value:g}"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_compact(v) for v in value) + "]"
    return str(value)


def sweep_figures(
    rows: Sequence[Mapping],
    keys: Sequence[str],
    metrics: Sequence[str],
    directory: str,
    groups: Sequence[Sequence[str]] = (),
) -> list[str]:
    """One PNG per key of ``keys``: each metric (a panel) against that key's values.

    Rows are summary.csv rows (``batch.run_batch``); ``groups`` lists the swept keys that
    vary together (a zip group), default each key alone. Each combination of the swept
    keys outside the plotted key's group is one line through the mean over seeds (every
    seed as a faint dot); runs that did not complete are red crosses at the value of
    their recorded prefix. Numeric keys spanning a factor >= 20 get a log axis, as do
    metrics spanning a factor >= 100.
    Returns the paths written (none when no metric is present).
    """
    present = [m for m in metrics if any(_number_or_none(r.get(m)) is not None for r in rows)]
    if not rows or not keys or not present:
        return []
    paths = []
    cols = min(len(present), 3)
    nrows = -(-len(present) // cols)
    for key in keys:
        values = [r.get(key) for r in rows]
        numeric = all(_number_or_none(v) is not None for v in values)
        categories: list[str] = []
        for v in values:
            if _compact(v) not in categories:
                categories.append(_compact(v))

        def x_of(row, numeric=numeric, categories=categories, key=key):
            v = row.get(key)
            return float(v) if numeric else float(categories.index(_compact(v)))

        swept = [k for g in groups for k in g] or list(keys)
        linked = next((set(g) for g in groups if key in g), {key})
        others = [k for k in swept if k not in linked and k != "seed"]
        series: dict[str, list[Mapping]] = {}
        for r in rows:
            label = ", ".join(f"{k.rsplit('.', 1)[-1]} = {_compact(r.get(k))}" for k in others)
            series.setdefault(label, []).append(r)
        fig = Figure(figsize=(4.3 * cols, 3.3 * nrows), dpi=DPI, layout="constrained")
        axes = np.atleast_1d(fig.subplots(nrows, cols)).ravel()
        seeded = any(r.get("seed") not in (None, "") for r in rows) and key != "seed"
        for ax, metric in zip(axes, present, strict=False):
            crossed = False
            for g, (label, members) in enumerate(series.items()):
                by_x: dict[float, list[float]] = {}
                bad = []
                for r in members:
                    y = _number_or_none(r.get(metric))
                    if y is None:
                        continue
                    if r.get("status") == "complete":
                        by_x.setdefault(x_of(r), []).append(y)
                    else:
                        bad.append((x_of(r), y))
                xs = sorted(by_x)
                style = _style(g)
                if xs:
                    ax.plot(
                        xs,
                        [float(np.mean(by_x[x])) for x in xs],
                        marker="o",
                        markersize=3.5,
                        label=label or None,
                        **style,
                    )
                    if seeded:
                        px = [x for x in xs for _ in by_x[x]]
                        py = [y for x in xs for y in by_x[x]]
                        ax.scatter(px, py, s=8, alpha=0.35, color=style["color"])
                if bad:
                    ax.scatter(
                        [b[0] for b in bad],
                        [b[1] for b in bad],
                        marker="x",
                        s=30,
                        color="#c0392b",
                        zorder=5,
                        label=None if crossed else "not complete",
                    )
                    crossed = True
            xv = [x_of(r) for r in rows]
            if numeric and min(xv) > 0 and max(xv) >= 20 * min(xv):
                ax.set_xscale("log")
            if not numeric:
                ax.set_xticks(
                    range(len(categories)), labels=categories, rotation=25, fontsize=7, ha="right"
                )
            yv = [_number_or_none(r.get(metric)) for r in rows]
            yv = [y for y in yv if y is not None]
            if yv and min(yv) > 0 and max(yv) >= 100 * min(yv):
                ax.set_yscale("log")
            _finish(ax, metric.replace("_", " "), None, legend=True, xlabel=key)
        for ax in axes[len(present) :]:
            ax.set_visible(False)
        name = "".join(c if c.isalnum() or c in "._-" else "_" for c in key)
        paths.append(_save(fig, os.path.join(directory, f"{name}.png")))
    return paths
