"""``Simulation.run`` with the compiled closed loop: per RK4 stage, the Pinocchio pass and one call.

The scheme, the recorded series and the stops are those of the Python loop in
``Simulation.run`` (tests/test_compiled_loop.py compares the two); only where each number
is computed changes. Used when ``applicable(sim)``: the continuous mode, the passivity
controller with its compiled step (numba, an objective the kernel evaluates or none, the
linearized image estimate or the exact one), and the controller's own model as the plant, on
vector-space joints (q advances by q + h dq, as ``pinocchio.integrate`` does there).
"""

from __future__ import annotations

import time

import numpy as np
import pinocchio as pin

from .controller import ControlOutput, PassivityController, _kernel
from .estimator import ExactEstimator
from .exceptions import DivergenceError
from .stops import STOPPING, deferred_interrupts, finish, stop_status

__all__ = ["applicable", "run_compiled"]

#: Steps of target poses (and disturbance torques) tabulated at once.
CHUNK = 1024


def applicable(sim) -> bool:
    """Whether ``run_compiled`` can integrate this simulation."""
    ctrl = sim.controller
    if sim.mode != "continuous" or sim.plant is not sim.robot or not sim.robot.vector_space:
        return False
    if not isinstance(ctrl, PassivityController) or not ctrl.use_kernel or _kernel() is None:
        return False
    if ctrl._plan is None:
        ctrl._prepare()
    if ctrl._fast is None or ctrl._python_value:
        return False
    return ctrl._kernel_image or isinstance(ctrl.estimator, ExactEstimator)


def _table(sim, first_step: int, steps: int) -> np.ndarray:
    """Rows [H_wo (16), V_wo (6), tau_d (n)] at t = k h and k h + h/2 for k = first_step ..."""
    h, n = sim.dt, sim.robot.nv
    k = np.arange(first_step, first_step + steps + 1, dtype=float)
    t = np.empty(2 * len(k))
    t[0::2] = k * h
    t[1::2] = k * h + 0.5 * h  # the Python loop's t + 0.5 h, bit for bit
    H, V = sim.motion.poses_and_velocities(t, sim.world_object_pose)
    table = np.zeros((len(t), 22 + n))
    table[:, :16] = H.reshape(len(t), 16)
    table[:, 16:22] = V
    if sim.disturbance is not None:
        for i, ti in enumerate(t.tolist()):
            table[i, 22:] = np.asarray(sim.disturbance(ti), float)
    return table


def run_compiled(sim, rec, bar):
    """Integrate ``sim`` into the recorder ``rec``; the Result (or the stop it raises)."""
    from . import loop_kernel as lk

    ctrl, robot = sim.controller, sim.robot
    n, h, steps = robot.nv, sim.dt, sim.steps
    lay = lk.work_layout(n)
    work = np.zeros(lay["size"])
    H0 = sim.estimate_pose.homogeneous.reshape(16)
    for name, value in (("q", sim.q0), ("dq", sim.dq0), ("H", H0), ("qs", sim.q0), ("dqs", sim.dq0), ("Hs", H0)):
        work[lay[name] : lay[name] + value.size] = value
    q_s, dq_s = work[lay["qs"] : lay["qs"] + n], work[lay["dqs"] : lay["dqs"] + n]
    H_s = work[lay["Hs"] : lay["Hs"] + 16].reshape(4, 4)
    scalars = work[lay["scalars"] : lay["scalars"] + 14]
    w_pe, w_re = ctrl.gains.estimation_weight
    sim_f = np.array([h, w_pe, w_re, sim.velocity_limit, sim.energy_factor, float(sim._check_energy),
                      float(sim._static), float(sim.disturbance is not None)])
    cols = rec.columns
    sim_i = np.array(
        [n, steps, sim.record_every, 0, 0, rec.layout["head"][1]]
        + [cols[c][0] for c in ("t", "q", "dq", "V", "dissipated", "supply", "supplied", "g_co", "g_co_est",
                                "camera_position", "head")],
        dtype=np.int64,
    )
    basis = np.zeros((robot.r, n))
    packed = np.empty(ControlOutput.size(n, robot.m))
    plan_f, plan_i = ctrl._plan
    given, svd_start = ctrl._given, ctrl._svd_start
    views = robot.dynamics_views
    cond_at = rec.layout["condition_number"][0]
    stage, absorb = lk.stage, lk.absorb
    OK, DECLINED, LAST = lk.OK, lk.DECLINED, lk.LAST

    def fallback(which, step):
        """Stage ``which`` by Simulation._evaluate (the numpy controller where the kernel declines)."""
        t = step * h if which == 0 else ((step + 1) * h if which == 3 else step * h + 0.5 * h)
        if step > 0 or which > 0:
            ctrl._previous_basis = basis
        ddq, out, V, supply, g_co, _, _ = sim._evaluate(t, q_s.copy(), dq_s.copy(), pin.SE3(H_s.copy()), which == 0)
        if which == 0:
            basis[:] = ctrl._previous_basis
        ctrl._previous_basis = basis
        packed[:] = out.packed
        return absorb(which, step, ddq, packed, V, supply, g_co.homogeneous, sim._camera_pose.homogeneous,
                      sim_f, sim_i, work, rec.rows)

    status, message, error = "complete", "", None
    step = 0
    table = None
    start = time.perf_counter()
    interrupts = deferred_interrupts().start()
    try:
        for step in range(steps + 1):
            interrupts.check()
            if table is None or 2 * step + 2 >= sim_i[4] + len(table):
                table = _table(sim, step, min(CHUNK, steps - step + 1))
                sim_i[4] = 2 * step
            for which in range(4):
                J6, J6_dot, pose = robot.dynamics_pass(q_s, dq_s)
                H_wc = pose.homogeneous
                if step == 0 and which == 0:
                    code = DECLINED  # the first step sets the null-space basis (numpy code, by design)
                else:
                    code = stage(which, step, *views, J6, J6_dot, H_wc, table, basis, svd_start, given, plan_f,
                                 plan_i, sim_f, sim_i, packed, work, rec.rows)
                if code == DECLINED:
                    code = fallback(which, step)
                if which == 0:
                    _warn_near_singularity(sim, rec, step * h, packed[cond_at])
                if code == LAST:
                    break
                if code != OK:
                    _raise(sim, code, lk, step, which, work, lay, scalars, packed)
            if bar is not None and step < steps:
                bar(step + 1)
    except STOPPING as exc:
        status, message, error = stop_status(exc, step * h, sim._divergence_message)
    finally:
        interrupts.stop()
        if bar is not None:
            bar(None)
        ctrl._previous_basis = basis.copy()
        rec.i = int(sim_i[3])
    result = rec.result(status, message, time.perf_counter() - start)
    return finish(result, status, message, error)


def _warn_near_singularity(sim, rec, t, condition_number):
    if condition_number > sim.condition_warning and not rec.warnings:
        sim._warn_singularity(rec, t, condition_number)


def _raise(sim, code, lk, step, which, work, lay, scalars, packed):
    """The DivergenceError of the Python loop for a stop code of the compiled one."""
    n, t = sim.robot.nv, step * sim.dt
    if code == lk.NON_FINITE:
        raise DivergenceError(sim._divergence_message(t + sim.dt, "the state became non-finite"))
    # The checks of Simulation._check on the values the kernel saw (it raises with their message).
    dq = work[lay["dq"] : lay["dq"] + n].copy()
    out = ControlOutput(packed.copy(), n, sim.robot.m)
    V, V0, supplied_abs = scalars[12], scalars[11], scalars[10]
    sim._check(t, dq, V, V0, supplied_abs, out)
    raise DivergenceError(sim._divergence_message(t, f"stop code {code} of the compiled loop"))  # pragma: no cover
