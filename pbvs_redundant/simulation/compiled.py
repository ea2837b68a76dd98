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

from ..compiled.loop import TABLE_DISTURBANCE, TABLE_POSE, TABLE_VELOCITY
from ..control.passivity import ControlOutput, PassivityController
from ..exceptions import DivergenceError
from .stops import STOPPING, deferred_interrupts, finish, stop_status

__all__ = ["applicable", "run_compiled"]

#: Steps of target poses (and disturbance torques) tabulated at once.
CHUNK = 1024


def applicable(sim) -> bool:
    """Whether ``run_compiled`` can integrate this simulation."""
    ctrl = sim.controller
    if sim.mode != "continuous" or sim.plant is not sim.robot or not sim.robot.vector_space:
        return False
    if not isinstance(ctrl, PassivityController) or not ctrl.use_kernel or ctrl.adaptation is not None:
        return False
    plan = ctrl.compiled_plan
    return plan is not None and plan.whole_step and not plan.objective_in_python and plan.compiled_measurement


def _table(sim, first_step: int, steps: int) -> np.ndarray:
    """Rows [H_wo (16), V_wo (6), tau_d (n)] at t = k h and k h + h/2 for k = first_step ..."""
    h, n = sim.dt, sim.robot.nv
    k = np.arange(first_step, first_step + steps + 1, dtype=float)
    t = np.empty(2 * len(k))
    t[0::2] = k * h
    t[1::2] = k * h + 0.5 * h  # the Python loop's t + 0.5 h, bit for bit
    H, V = sim.motion.poses_and_velocities(t, sim.world_object_pose)
    table = np.zeros((len(t), TABLE_DISTURBANCE + n))
    table[:, TABLE_POSE : TABLE_POSE + 16] = H.reshape(len(t), 16)
    table[:, TABLE_VELOCITY : TABLE_VELOCITY + 6] = V
    return table  # tau_d is filled step by step (_disturb): the user's function runs when its time comes


def _disturb(sim, table, row0: int, step: int) -> None:
    """tau_d at the stage times of this step (k h at step 0, then k h + h/2 and (k + 1) h)."""
    h = sim.dt
    times = ((step * h, 0),) if step == 0 else ()
    times += ((step * h + 0.5 * h, 1), ((step + 1) * h, 2))  # not past the end: the last step has no stages
    for t, offset in times:
        row = 2 * step + offset - row0
        if row < len(table):
            table[row, TABLE_DISTURBANCE:] = np.asarray(sim.disturbance(t), float)


def run_compiled(sim, rec, bar):
    """Integrate ``sim`` into the recorder ``rec``; the Result (or the stop it raises)."""
    from ..compiled import loop as lk

    ctrl, robot = sim.controller, sim.robot
    plan = ctrl.compiled_plan
    n, h, steps = robot.nv, sim.dt, sim.steps
    size = plan.output.size
    lay = lk.work_layout(n, robot.m, size, plan.given.size, len(rec.limits))
    work = np.zeros(lay["size"])
    H0 = sim.estimate_pose.homogeneous.reshape(16)
    for name, value in (("q", sim.q0), ("dq", sim.dq0), ("H", H0), ("qs", sim.q0), ("dqs", sim.dq0), ("Hs", H0),
                        ("svd_start", ctrl.svd_start.reshape(-1)), ("given", plan.given),
                        ("extrema", rec.extrema), ("d_inv", rec.reference_inverse.reshape(-1)),
                        ("limits", rec.limits.reshape(-1))):
        work[lay[name] : lay[name] + value.size] = value

    def view(name, shape):
        a = lay[name]
        return work[a : a + int(np.prod(shape))].reshape(shape)

    if plan.blank is not None:  # fields the compiled code does not write, at their fill
        work[lay["packed"] : lay["packed"] + size] = plan.blank
    q_s, dq_s, H_s = view("qs", (n,)), view("dqs", (n,)), view("Hs", (4, 4))
    rec.extrema = view("extrema", rec.extrema.shape)  # the kernel tracks them in place
    scalars = view("scalars", (len(lk.SCALARS),))
    basis, packed = view("basis", (robot.r, n)), view("packed", (size,))
    w_pe, w_re = ctrl.gains.estimation_weight
    settings = {
        "h": h, "w_pe": w_pe, "w_re": w_re, "velocity_limit": sim.velocity_limit, "energy_factor": sim.energy_factor,
        "check_energy": float(sim.checks_energy), "static": float(sim.static_target),
        "disturbance": float(sim.disturbance is not None), "energy_floor": sim.run_energy_floor,
    }
    sim_f = np.array([settings[name] for name in lk.SIM_F])  # in loop.py's order, by name
    cols = rec.columns
    counters = {
        "n": n, "steps": steps, "record_every": sim.record_every, "record_index": 0, "row0": 0,
        "head": plan.output.head, "o_t": cols["t"][0], "o_q": cols["q"][0], "o_dq": cols["dq"][0], "o_V": cols["V"][0],
        "o_dissipated": cols["dissipated"][0], "o_supply": cols["supply"][0], "o_supplied": cols["supplied"][0],
        "o_g_co": cols["g_co"][0], "o_g_est": cols["g_co_est"][0], "o_camera": cols["camera_position"][0],
        "o_head": cols["head"][0], "m": robot.m, "packed": size, "limits": len(rec.limits), "given": plan.given.size,
    }
    sim_i = np.array([counters[name] for name in lk.SIM_I], dtype=np.int64)
    floats = np.concatenate([sim_f, plan.floats])
    ints = np.concatenate([sim_i, plan.ints])
    REC, ROW0 = lk.SIM_I.index("record_index"), lk.SIM_I.index("row0")
    M, _, C, g = robot.dynamics_views
    R_wc, p_wc = robot.camera_views
    cond_at = plan.output["condition_number"].start
    warn_above = sim.condition_warning
    stage, absorb = lk.stage, lk.absorb
    OK, DECLINED, LAST = lk.OK, lk.DECLINED, lk.LAST
    rows, joints, recorded = rec.rows, rec.joints, 0
    walls = bool(sim.obstacles)
    disturbed = sim.disturbance is not None

    def fallback(which, step):
        """Stage ``which`` by Simulation.evaluate (the numpy controller where the kernel declines)."""
        t = step * h if which == 0 else ((step + 1) * h if which == 3 else step * h + 0.5 * h)
        if step > 0 or which > 0:
            ctrl.previous_basis = basis
        ddq, out, V, supply, g_co, _, _ = sim.evaluate(t, q_s.copy(), dq_s.copy(), pin.SE3(H_s.copy()), which == 0)
        if which == 0:
            basis[:] = ctrl.previous_basis
        ctrl.previous_basis = basis
        packed[:] = out.packed
        return absorb(which, step, ddq, V, supply, g_co.homogeneous, sim.last_camera_pose.homogeneous, floats, ints,
                      work, rows)

    status, message, error = "complete", "", None
    step = 0
    table, table_end = None, 0
    start = time.perf_counter()
    interrupts = deferred_interrupts().start()
    try:
        for step in range(steps + 1):
            interrupts.check()
            if 2 * step + 2 >= table_end:
                table = _table(sim, step, min(CHUNK, steps - step + 1))
                ints[ROW0] = 2 * step
                table_end = 2 * step + len(table)
                if disturbed and step > 0:  # this step's start was filled with the previous chunk
                    table[0, TABLE_DISTURBANCE:] = np.asarray(sim.disturbance(step * h), float)
            if disturbed and step < steps:
                _disturb(sim, table, int(ints[ROW0]), step)
            for which in range(4):
                if step == 0 and which == 0:
                    code = DECLINED  # the first step sets the null-space basis (numpy code, by design)
                else:  # M^-1 is factored by the stage itself
                    J6, J6_dot, _ = robot.dynamics_pass(q_s, dq_s, inverse=False)
                    code = stage(which, step, M, C, g, J6, J6_dot, R_wc, p_wc, table, floats, ints, work, rows)
                if code == DECLINED:
                    code = fallback(which, step)
                if which == 0:
                    if walls:  # still the pass of this stage
                        origins = robot.joint_origins()
                        rec.track_walls(origins, p_wc)
                        if ints[REC] > recorded:
                            recorded = int(ints[REC])
                            joints[recorded - 1] = origins
                    if packed[cond_at] > warn_above and not rec.warnings:
                        sim.warn_singularity(rec, step * h, float(packed[cond_at]), stacklevel=4)
                if code == LAST:
                    break
                if code != OK:
                    _raise(sim, code, lk, step, work, lay, scalars, packed)
            if bar is not None and step < steps:
                bar(step + 1)
    except STOPPING as exc:
        status, message, error = stop_status(exc, step * h, sim.divergence_message)
    finally:
        interrupts.stop()
        if bar is not None:
            bar(None)
        ctrl.previous_basis = basis.copy()
        rec.i = int(ints[REC])
        rec.extrema = rec.extrema.copy()  # not a view of the work array
    result = rec.result(status, message, time.perf_counter() - start)
    return finish(result, status, message, error)


def _raise(sim, code, lk, step, work, lay, scalars, packed):
    """The DivergenceError of the Python loop for a stop code of the compiled one."""
    n, t = sim.robot.nv, step * sim.dt
    if code == lk.NON_FINITE:
        raise DivergenceError(sim.divergence_message(t + sim.dt, "the state became non-finite"))
    # The checks of Simulation.check on the values the kernel saw (it raises with their message).
    dq = work[lay["dq"] : lay["dq"] + n].copy()
    out = ControlOutput(packed.copy(), n, sim.robot.m)
    V, V0, supplied_abs = (scalars[lk.SCALARS.index(name)] for name in ("V", "V0", "supplied_abs"))
    sim.check(t, dq, V, V0, supplied_abs, out)
    raise DivergenceError(sim.divergence_message(t, f"stop code {code} of the compiled loop"))  # pragma: no cover
