"""The L2 gain from the disturbances w = (tau_d, V_wo^b) to the passive outputs that the
storage function V of (27) bounds (docs/theory.md has the derivation).

Along (24) + (31), V_dot = -D + y^T w with y = (s, y_e): s = q_dot - q_d_dot = J_e^-1 xi_e
(n,) and y_e = Ad(R_ee)^T W_e e_e (6,), D the recorded dissipation nu^T K nu. At every
sample D >= eps_k |s|^2 + eps_v |y_e|^2 with the sharp constants

    eps_k = lambda_min(J_e^T K_xi J_e)                (= k lambda_min(M) with K_xi = k M_e),
    eps_v = 1 / lambda_max(P Q^-1 P^T + K_e^-1),     Q = B^T K_c B, B = S Ad(g_d^-1)^T S^T,

(S the task axes, P = S diag(R_ec^T, R_ec^T) S^T). With eps the smallest over the run,
eps ||y||^2 <= V(0) - V(T) + ||y|| ||w||: the gain 1/eps, and per channel
eps_k ||s||^2 + eps_v ||y_e||^2 <= V(0) - V(T) + ||s|| ||tau_d|| + ||y_e|| ||V_wo||.

Everything is computed from a ``Result``'s samples (trapezoid rule in t) and the objects of
the run; s is rebuilt from q, dq and xi_e with the run's null-space basis (kept continuous
from sample to sample as the controller keeps it).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from ..control.extended_space import extended_task_space
from ..gains import Gains
from ..robot import Robot
from ..simulation.result import Result

__all__ = [
    "APPLIES_TOLERANCE",
    "ENERGY_TOLERANCE",
    "L2Gain",
    "METRICS_KEY",
    "PassiveSignals",
    "l2_gain",
    "l2_gain_metrics",
    "passive_signals",
    "visual_epsilon",
]

#: Relative tolerance of the algebraic checks that the run meets the hypotheses of the bound:
#: D >= eps |y|^2 at every sample, the rebuilt outputs give the recorded supply and null-space
#: velocity, the errors stay on the task axes (all hold to rounding, ~1e-15, when they hold).
APPLIES_TOLERANCE = 1e-6
#: Relative tolerance of the recorded energy balance V(t) - V(0) + int D - int supply = 0: the
#: RK4 error of the shipped configs at dt = 1 ms is below it (1e-5 measured for 10 s of
#: panda_tracking, 4e-7 for paper_sim1), a law or plant that breaks the balance is far above
#: it (4e-2 for the sampled loop, 6e-3 with the linearized image estimate on the Panda, 0.4
#: with masses 20 % off).
ENERGY_TOLERANCE = 1e-4
#: The key of metrics.json that holds ``L2Gain.metrics``, the whole record in one mapping; its
#: two headline numbers are also top-level metrics (``HEADLINE_METRICS``, which the sweep
#: summary knows: batch/sweep.py ``metric_names``).
METRICS_KEY = "l2_gain"


class PassiveSignals(NamedTuple):
    """The disturbance inputs, the passive outputs and the pointwise constants, per sample.

    Attributes:
        t: Sample times (N,) [s].
        joint_velocity_error: y_1 = s = q_dot - q_d_dot = J_e^-1 xi_e (N, n) [rad/s].
        estimation_output: y_2 = Ad(R_ee)^T W_e e_e = [w_pe R_ee^T p_ee; w_re e_R(R_ee)]
            (N, 6), from the true g_ee; |y_2| = |W_e e_e|.
        torque_disturbance: w_1 = tau_d(t) (N, n) [N m].
        object_velocity: w_2 = V_wo^b(t) (N, 6) [m/s, rad/s].
        kinetic_epsilon: eps_k(q) = lambda_min(J_e^T K_xi J_e) (N,).
        visual_epsilon: eps_v(R_ec) (N,).
        null_space_residual: max |J_n dq - (xi_n + xnd_dot)| over the samples relative to the
            largest |xi_n + xnd_dot| or |xi_e|: how well the rebuilt null-space basis matches
            the run's (0 for r = 0).
        off_task_error: max |e_c|, |e_e| along the dropped task axes (0 with all six).
    """

    t: np.ndarray
    joint_velocity_error: np.ndarray
    estimation_output: np.ndarray
    torque_disturbance: np.ndarray
    object_velocity: np.ndarray
    kinetic_epsilon: np.ndarray
    visual_epsilon: np.ndarray
    null_space_residual: float
    off_task_error: float


class L2Gain(NamedTuple):
    """The L2-gain bound of a run and what the run measured (docs/theory.md).

    Attributes:
        gain_bound: gamma = 1 / eps, eps = min over the run of min(eps_k, eps_v).
        kinetic_gain_bound: 1 / min eps_k, the gain tau_d -> s when V_wo = 0.
        visual_gain_bound: 1 / min eps_v, the gain V_wo -> y_e when tau_d = 0.
        measured_gain: ||y||_2 / ||w||_2 over the run (NaN when ||w|| = 0).
        corrected_gain: (||y||^2 - gamma dV) / (||y|| ||w||), dV = V(0) - V(T); the bound
            says corrected_gain <= gain_bound. It is measured_gain when V(T) = V(0).
        channel_ratio: (eps_k ||s||^2 + eps_v ||y_e||^2 - dV) / (||s|| ||tau_d|| +
            ||y_e|| ||V_wo||), with the run's smallest eps_k, eps_v; the sharper statement
            says channel_ratio <= 1.
        storage_change: dV = V(0) - V(T) [J].
        output_norms: (||s||_2, ||y_e||_2) over the run.
        input_norms: (||tau_d||_2, ||V_wo||_2) over the run.
        dissipation_margin: min over the samples of D - eps_k |s|^2 - eps_v |y_e|^2, relative
            to max D (>= 0 up to rounding when D has the form of (32)).
        supply_residual: max |recorded supply - (s^T tau_d + y_e^T V_wo)| relative to the
            largest term: 0 up to rounding when s and y_e are the run's outputs.
        energy_residual: max |V(t) - V(0) + int D - int supply| relative to the largest
            energy in it: 0 up to the integration error in the closed loop of (24) + (31).
        applies: Whether the run meets the hypotheses of the bound: the energy balance
            closes (``ENERGY_TOLERANCE``), D >= eps |y|^2 at every sample, the rebuilt outputs
            reproduce the recorded supply and the errors stay on the task axes
            (``APPLIES_TOLERANCE``). False for the sampled loop, a plant the law does not
            model, an approximate e_e that breaks the balance or leaves the task axes (the
            linearized image estimate), ...
    """

    gain_bound: float
    kinetic_gain_bound: float
    visual_gain_bound: float
    measured_gain: float
    corrected_gain: float
    channel_ratio: float
    storage_change: float
    output_norms: tuple[float, float]
    input_norms: tuple[float, float]
    dissipation_margin: float
    supply_residual: float
    energy_residual: float
    applies: bool

    def metrics(self) -> dict:
        """What metrics.json holds under ``METRICS_KEY``: bound, bound_kinetic, bound_visual,
        measured, measured_corrected, channel_ratio, storage_change [J], applies."""
        return {
            "bound": self.gain_bound,
            "bound_kinetic": self.kinetic_gain_bound,
            "bound_visual": self.visual_gain_bound,
            "measured": self.measured_gain,
            "measured_corrected": self.corrected_gain,
            "channel_ratio": self.channel_ratio,
            "storage_change": self.storage_change,
            "applies": self.applies,
        }


def visual_epsilon(
    gains: Gains, reference_pose: pin.SE3, axes: np.ndarray, control_rotations: np.ndarray
) -> np.ndarray:
    """eps_v (N,) for the rotations R_ec (N, 3, 3): the largest eps with
    nu_c^T S^T K_c S nu_c + nu_e^T K_e nu_e >= eps |W_e e_e|^2 for every e_c, e_e on the task
    axes (nu_c = -Ad(g_d^-1)^T W_c e_c, nu_e = Ad(R_ec)^T W_c e_c - W_e e_e).

    The infimum over e_c of z^T Q z + (P z - u)^T K_e (P z - u) is u^T (P Q^-1 P^T + K_e^-1)^-1 u
    (z = W_c e_c, u = W_e e_e), so eps_v = 1 / lambda_max(P Q^-1 P^T + K_e^-1).
    """
    axes = np.asarray(axes, dtype=int)
    B = reference_pose.inverse().action.T[np.ix_(axes, axes)]
    Q = B.T @ (gains.control[axes][:, None] * B)
    Q_inv = np.linalg.inv(Q)
    K_e_inv = np.diag(1.0 / gains.estimation[axes])
    R = np.asarray(control_rotations, dtype=float)
    P = np.zeros((len(R), 6, 6))
    RT = np.swapaxes(R, 1, 2)
    P[:, :3, :3] = RT
    P[:, 3:, 3:] = RT
    P = P[:, axes][:, :, axes]
    H = P @ Q_inv @ np.swapaxes(P, 1, 2) + K_e_inv
    return 1.0 / np.linalg.eigvalsh(H)[:, -1]


def passive_signals(
    result: Result,
    robot: Robot,
    gains: Gains,
    disturbance: Callable[[float], np.ndarray] | None = None,
    motion=None,
) -> PassiveSignals:
    """The inputs w, the outputs y and eps_k, eps_v at every sample of ``result``.

    Args:
        result: A run of the passivity-based law (q, dq, xi_e, xi_n, xnd_dot, e_c, e_e_true,
            g_co, g_co_est, ``metadata["null_space"]``, ``metadata["reference_pose"]``).
        robot: The controller's model of the run (``Robot.update`` is called at each sample).
        gains: The run's gains.
        disturbance: The run's tau_d(t), or None.
        motion: The run's target motion (``target.Motion``), or None for a static target.
    """
    t = np.asarray(result["t"], dtype=float)
    q, dq, xi = (np.asarray(result[k], dtype=float) for k in ("q", "dq", "xi_e"))
    xi_n, xnd = np.asarray(result["xi_n"], dtype=float), np.asarray(result["xnd_dot"], dtype=float)
    method = result.metadata.get("null_space", "dynamic")
    reference = pin.SE3(np.asarray(result.metadata["reference_pose"], dtype=float))
    axes, m, r = robot.axes, robot.m, robot.r
    N, n = len(t), robot.n
    s = np.empty_like(xi)
    # J_e^T K_xi J_e, or M for the inertia-shaped K_xi = k M_e, per sample: eps_k after the loop.
    damping = np.empty((N, n, n))
    shaped = gains.inertia_shaped
    previous = None
    worst, scale = 0.0, 0.0
    for k in range(N):
        state = robot.update(q[k], dq[k])
        ext = extended_task_space(state, axes, method, previous)
        J_inv, J_n, Z = ext.inverse, ext.null_space_jacobian, ext.basis
        if r:
            x_n = xi_n[k] + xnd[k]  # J_n dq with the run's basis
            rebuilt = J_n @ dq[k]
            if r == 1 and abs(rebuilt[0] + x_n[0]) < abs(rebuilt[0] - x_n[0]):
                # The run's basis has the other sign (only its alignment to the previous
                # step fixes it): flip J_n and the Z^T columns of J_e^-1.
                Z, J_n, rebuilt = -Z, -J_n, -rebuilt
                J_inv = J_inv.copy()
                J_inv[:, m:] *= -1.0
            d = rebuilt - x_n
            worst = max(worst, float(d @ d))
            scale = max(scale, float(x_n @ x_n), float(xi[k] @ xi[k]))
        previous = Z
        s[k] = J_inv @ xi[k]
        if shaped:
            damping[k] = state.M
        else:
            J_e = ext.jacobian  # a flipped J_n row leaves J_e^T K_xi J_e as it is
            damping[k] = J_e.T @ (gains.velocity[:, None] * J_e)
    eps_k = np.linalg.eigvalsh(damping)[:, 0] if N else np.zeros(0)
    if shaped:
        eps_k = gains.velocity[0] * eps_k

    H_co, H_bar = np.asarray(result["g_co"], dtype=float), np.asarray(result["g_co_est"], dtype=float)
    R_bar_T = np.swapaxes(H_bar[:, :3, :3], 1, 2)
    R_ee = R_bar_T @ H_co[:, :3, :3]
    p_ee = np.einsum("kij,kj->ki", R_bar_T, H_co[:, :3, 3] - H_bar[:, :3, 3])
    e_R = 0.5 * np.stack(
        [R_ee[:, 2, 1] - R_ee[:, 1, 2], R_ee[:, 0, 2] - R_ee[:, 2, 0], R_ee[:, 1, 0] - R_ee[:, 0, 1]], axis=1
    )
    w_pe, w_re = gains.estimation_weight
    y_e = np.concatenate([w_pe * np.einsum("kji,kj->ki", R_ee, p_ee), w_re * e_R], axis=1)
    R_ec = reference.rotation.T @ H_bar[:, :3, :3]
    eps_v = visual_epsilon(gains, reference, axes, R_ec)

    tau_d = np.zeros((N, robot.nv))
    if disturbance is not None:
        for k, tk in enumerate(t.tolist()):
            tau_d[k] = np.asarray(disturbance(tk), dtype=float)
    V_wo = np.zeros((N, 6))
    if motion is not None and N:
        world_object = robot.camera_pose(q[0]) * pin.SE3(H_co[0])  # g_wo(0) = g_wc(q0) g_co(0)
        V_wo = np.asarray(motion.poses_and_velocities(t, world_object)[1], dtype=float)

    dropped = robot.dropped_axes
    off_task = 0.0
    if dropped.size and N:
        e_e = np.concatenate([p_ee, e_R], axis=1)
        off_task = float(max(np.max(np.abs(result["e_c"][:, dropped])), np.max(np.abs(e_e[:, dropped]))))
    residual = math.sqrt(worst / scale) if scale > 0.0 else 0.0
    return PassiveSignals(t, s, y_e, tau_d, V_wo, eps_k, eps_v, residual, off_task)


def _norm(t: np.ndarray, x: np.ndarray) -> float:
    """||x||_2 over [t_0, t_N] by the trapezoid rule, x (N, k)."""
    if len(t) < 2:
        return 0.0
    return math.sqrt(max(float(np.trapezoid(np.sum(x * x, axis=1), t)), 0.0))


def _ratio(a: float, b: float) -> float:
    return a / b if b > 0.0 else float("nan")


def l2_gain(
    result: Result,
    robot: Robot,
    gains: Gains,
    disturbance: Callable[[float], np.ndarray] | None = None,
    motion=None,
) -> L2Gain:
    """The bound gamma = 1 / eps of docs/theory.md for ``result`` and what the run measured
    (arguments as ``passive_signals``)."""
    sig = passive_signals(result, robot, gains, disturbance, motion)
    t = sig.t
    nan = float("nan")
    eps_k = float(np.min(sig.kinetic_epsilon)) if len(t) else nan
    eps_v = float(np.min(sig.visual_epsilon)) if len(t) else nan
    eps = min(eps_k, eps_v)
    gamma = 1.0 / eps if eps > 0.0 else math.inf
    Y1, Y2 = _norm(t, sig.joint_velocity_error), _norm(t, sig.estimation_output)
    W1, W2 = _norm(t, sig.torque_disturbance), _norm(t, sig.object_velocity)
    Y, W = math.hypot(Y1, Y2), math.hypot(W1, W2)
    V = np.asarray(result["V"], dtype=float)
    dV = float(V[0] - V[-1]) if len(V) else nan
    corrected = _ratio(Y * Y - gamma * dV, Y * W) if math.isfinite(gamma) else nan
    channel = _ratio(eps_k * Y1 * Y1 + eps_v * Y2 * Y2 - dV, Y1 * W1 + Y2 * W2)

    D = np.asarray(result["dissipation"], dtype=float)
    pointwise = sig.kinetic_epsilon * np.sum(sig.joint_velocity_error**2, axis=1) + sig.visual_epsilon * np.sum(
        sig.estimation_output**2, axis=1
    )
    margin = float(np.min(D - pointwise) / max(float(np.max(np.abs(D))), 1e-300)) if len(t) else nan
    disturbance_power = np.sum(sig.joint_velocity_error * sig.torque_disturbance, axis=1)
    target_power = np.sum(sig.estimation_output * sig.object_velocity, axis=1)
    supply = np.asarray(result["supply"], dtype=float)
    terms = max(float(np.max(np.abs(disturbance_power), initial=0.0)), float(np.max(np.abs(target_power), initial=0.0)))
    supply_residual = (
        float(np.max(np.abs(supply - disturbance_power - target_power), initial=0.0)) / terms if terms > 0 else 0.0
    )
    energy = np.asarray(result.energy_residual, dtype=float)
    energy_scale = max(
        (float(np.max(np.abs(result[k]), initial=0.0)) for k in ("V", "dissipated", "supplied")), default=0.0
    )
    energy_residual = float(np.max(np.abs(energy), initial=0.0)) / energy_scale if energy_scale > 0 else 0.0
    tol = APPLIES_TOLERANCE
    applies = bool(
        len(t) >= 2
        and energy_residual <= ENERGY_TOLERANCE
        and margin >= -tol
        and supply_residual <= tol
        and sig.null_space_residual <= tol
        and sig.off_task_error <= tol * max(1.0, float(np.max(np.abs(result["e_c"]), initial=0.0)))
    )
    return L2Gain(
        gain_bound=gamma,
        kinetic_gain_bound=1.0 / eps_k if eps_k > 0 else math.inf,
        visual_gain_bound=1.0 / eps_v if eps_v > 0 else math.inf,
        measured_gain=_ratio(Y, W),
        corrected_gain=corrected,
        channel_ratio=channel,
        storage_change=dV,
        output_norms=(Y1, Y2),
        input_norms=(W1, W2),
        dissipation_margin=margin,
        supply_residual=supply_residual,
        energy_residual=energy_residual,
        applies=applies,
    )


#: Top-level metric -> its key in the ``l2_gain`` mapping: the bound gamma and the ratio measured.
HEADLINE_METRICS = {"l2_gain_bound": "bound", "l2_gain_measured": "measured"}


def l2_gain_metrics(result: Result, robot: Robot | None = None) -> dict:
    """``{METRICS_KEY: L2Gain.metrics()}`` for a run of the passivity-based law with a
    disturbance or a moving target, rebuilt from ``result.metadata["config"]``; {} for any
    other run (no config, the kinematic baseline, no disturbance and a static target, fewer
    than two finite samples).

    Args:
        result: The run.
        robot: The controller's model of the run (``Experiment.robot``); built from the
            config when None.
    """
    from .build import build_disturbance, build_gains, build_motion, build_robot
    from .config import validate_config

    raw = result.metadata.get("config")
    if not raw or len(result) < 2:
        return {}
    for key in ("q", "dq", "xi_e", "V"):
        if key not in result or not np.all(np.isfinite(result[key])):
            return {}
    cfg = validate_config(raw, check_robot=False)
    if cfg.controller.type != "passivity" or result.metadata.get("null_space") is None:
        return {}
    moving = cfg.target.motion.type != "static"
    if cfg.disturbance.type == "none" and not moving:
        return {}
    if robot is None:
        robot = build_robot(cfg)
    gains = build_gains(cfg.controller, robot.n)
    disturbance = build_disturbance(cfg.disturbance, robot.nv)
    motion = build_motion(cfg.target.motion) if moving else None
    gain = l2_gain(result, robot, gains, disturbance, motion).metrics()
    # The two headline numbers also at the top level, where sweep summaries read metrics.
    return {METRICS_KEY: gain, **{name: gain[key] for name, key in HEADLINE_METRICS.items() if key in gain}}
