"""Each compiled function (compiled/) against its numpy twin, pair by pair, and the packed layout
(control/layout.py) that both paths read: a field added to it moves every start, and the
compiled step, the compiled loop and ``ControlOutput`` still agree with the numpy code.

The states cover both null spaces, r = 0 (UR5), r = 1 (planar arm, Panda), r > 1 (planar6,
chain9), subset task axes (the planar arms), every objective the compiled step evaluates (and
one it is handed), and inertia-shaped damping.
"""

import numpy as np
import pinocchio as pin
import pytest
from helpers import PAPER_K_C, SQUARE, build_run, random_state

import pbvs_redundant as pb
from pbvs_redundant.compiled import estimator as c_estimator
from pbvs_redundant.compiled import extended_space as c_extended
from pbvs_redundant.compiled import linalg as c_linalg
from pbvs_redundant.compiled import loop as c_loop
from pbvs_redundant.compiled import null_space as c_null
from pbvs_redundant.compiled import objective as c_objective
from pbvs_redundant.compiled import se3 as c_se3
from pbvs_redundant.compiled import torque as c_torque
from pbvs_redundant.compiled import visual_feedback as c_visual
from pbvs_redundant.compiled.jit import AVAILABLE
from pbvs_redundant.control import layout
from pbvs_redundant.control import null_space as np_null
from pbvs_redundant.control import visual_feedback as np_visual
from pbvs_redundant.control.extended_space import extended_task_space
from pbvs_redundant.se3 import error_vector, error_vector_of_matrix
from pbvs_redundant.tasks.base import OBJECTIVE_MANIPULABILITY

needs_numba = pytest.mark.skipif(not AVAILABLE, reason="numba is not installed")

TOL = 1e-11
ROBOTS = ["planar", "panda", "planar6", "chain9", "ur5"]


@pytest.fixture(scope="module")
def ur5():
    return pb.Robot.from_example_robot_data("ur5", "tool0")


def _close(a, b, tol=TOL):
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert a.shape == b.shape
    scale = max(1.0, float(np.abs(b).max(initial=0.0)))
    np.testing.assert_allclose(a, b, rtol=0, atol=tol * scale)


def _state(robot, seed):
    """A robot update at a random state, and one nearby (to align a basis to)."""
    if robot.name == "ur5":
        q, dq = np.array([0.3, -1.2, 1.4, -1.5, -1.4, 0.2]), np.full(6, 0.1)
    else:
        q, dq = random_state(robot, seed)
    q2 = pin.integrate(robot.model, q, 1e-2 * np.random.default_rng(seed).standard_normal(robot.nv))
    return robot.update(q, dq), robot.update(q2, dq)


def _sym(state):
    return np.ascontiguousarray(state.M), np.ascontiguousarray(state.M_inv), np.ascontiguousarray(state.C)


# ---------------------------------------------------------------------- null_space.py
@needs_numba
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_svd_decompose_align_and_basis_rate(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    first, state = _state(robot, 11)
    axes = robot.axes
    previous = np_null.decompose(first.body_jacobian_6d[axes]).basis
    J = np.ascontiguousarray(state.body_jacobian_6d[axes])
    J_dot = np.ascontiguousarray(state.body_jacobian_6d_rate[axes])
    U, s, Vt = np_null.svd(J)
    L, s_c, R = c_null.svd(J, np.eye(robot.m))
    _close(s_c, s)
    _close(L @ np.diag(s_c) @ R.T, J)
    _close(R.T @ R, np.eye(robot.m))
    ref = np_null.decompose(J, previous)
    start = np.eye(robot.m)
    Z, J_pinv, s_c = c_null.decompose(J, np.ascontiguousarray(previous), start, 1e6)
    _close(Z, ref.basis)
    _close(J_pinv, ref.pseudo_inverse)
    _close(s_c, ref.singular_values)
    _close(start @ np.diag(s_c) @ (J_pinv @ start @ np.diag(s_c)).T, J)  # start became L
    if robot.r > 0:
        _close(c_null.align_basis(np.ascontiguousarray(previous), R), np_null.align_basis(Vt[robot.m :], previous))
    _close(c_null.null_space_basis_rate(Z, J_pinv, J_dot), np_null.null_space_basis_rate(ref.basis, J_pinv, J_dot))
    # Past the condition limit the numpy code decides (and raises): the twin declines.
    assert c_null.decompose(J, np.ascontiguousarray(previous), np.eye(robot.m), 1.0)[2].shape == (0,)


@needs_numba
@pytest.mark.parametrize("robot_name", ["planar", "panda", "planar6", "chain9"])
def test_dynamically_consistent_jacobian_and_its_rate_times_vectors(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    _, state = _state(robot, 12)
    J, J_dot = state.body_jacobian_6d[robot.axes], state.body_jacobian_6d_rate[robot.axes]
    dec = np_null.decompose(J)
    Z = np.ascontiguousarray(dec.basis)
    Z_dot = np.ascontiguousarray(np_null.null_space_basis_rate(Z, dec.pseudo_inverse, J_dot))
    M, _, C = _sym(state)
    J_n, J_n_dot = np_null.dynamically_consistent_jacobian(Z, Z_dot, M, C + C.T)
    if robot.r == 1:
        got = c_null.dynamically_consistent_jacobian(Z, Z_dot, M, C)
        _close(got[0], J_n)
        _close(got[1], J_n_dot)
    else:
        J_n_c, LA, ZM = c_null.dynamic_null_space_factor(Z, M)
        _close(J_n_c, J_n)
        v = np.random.default_rng(1).standard_normal(robot.n)
        _close(c_null.null_rate_times(LA, Z, Z_dot, ZM, M, C + C.T, v, J_n_c @ v), J_n_dot @ v)


# ---------------------------------------------------------------------- extended_space.py
@needs_numba
@pytest.mark.parametrize("method", ["dynamic", "svd"])
@pytest.mark.parametrize("robot_name", ROBOTS)
def test_extended_task_space(robot_name, method, request):
    robot = request.getfixturevalue(robot_name)
    first, state = _state(robot, 13)
    previous = np.ascontiguousarray(extended_task_space(first, robot.axes, method).basis)
    ref = extended_task_space(state, robot.axes, method, previous)
    n, m, r = robot.n, robot.m, robot.r
    J_e, J_e_dot, J_e_inv = np.empty((n, n)), np.empty((n, n)), np.empty((n, n))
    basis, basis_rate, s = np.empty((r, n)), np.empty((r, n)), np.empty(m)
    M, M_inv, C = _sym(state)
    done, Z, Z_dot, J_n, J_n_dot, lazy, LA, ZM = c_extended.extended_task_space(
        state.body_jacobian_6d, state.body_jacobian_6d_rate, robot.axes.astype(np.int64), M, M_inv, C, previous,
        np.eye(m), 1e6, method == "dynamic", J_e, J_e_dot, J_e_inv, basis, basis_rate, s,
    )
    assert done and lazy == (method == "dynamic" and r > 1)
    _close(J_e, ref.jacobian)
    _close(J_e_inv, ref.inverse)
    _close(basis, ref.basis)
    _close(basis_rate, ref.basis_rate)
    _close(s, ref.singular_values)
    if lazy:  # the rows of J_n_dot are left out; their products come from the factor
        _close(J_e_dot[:m], ref.jacobian_rate[:m])
        v = np.random.default_rng(2).standard_normal(n)
        _close(c_null.null_rate_times(LA, Z, Z_dot, ZM, M, C + C.T, v, J_n @ v), ref.jacobian_rate[m:] @ v)
    else:
        _close(J_e_dot, ref.jacobian_rate)
        _close(J_n_dot, ref.jacobian_rate[m:])


# ---------------------------------------------------------------------- estimator.py, visual_feedback.py
@needs_numba
@pytest.mark.parametrize("axis", ["+z", "-z"])
def test_image_estimate_and_measurement(axis):
    sign = 1.0 if axis == "+z" else -1.0
    est = pb.ImageEstimator(pb.PinholeCamera(0.01, axis), SQUARE)
    g_co = pb.make_pose([0.01, 0.02, sign * 0.6], [0.05, -0.03, -0.1])
    g_bar = pb.make_pose([0.02, -0.01, sign * 0.62], [0.0, 0.02, 0.1])
    pts = est._features
    features = c_estimator.measure(pts.homogeneous, 0.01, sign, g_co.homogeneous)
    _close(features, est.measure(g_co))
    got = c_estimator.estimation_error(features, pts.homogeneous, pts.minus_skew, 0.01, sign, g_bar.homogeneous)
    _close(got, est.estimation_error(features, g_bar))


@needs_numba
@pytest.mark.parametrize("robot_name", ["planar", "panda"])
def test_visual_feedback_and_the_storage_terms(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    _, state = _state(robot, 14)
    gains = pb.Gains.create(robot.n, K_xi=20.0, K_c=PAPER_K_C, K_e=np.linspace(20, 70, 6), W_c=[0.1, 2.0],
                            W_e=[3.0, 0.2])
    est = pb.ExactEstimator()
    g_d, g_co = pb.make_pose([0, 0, 0.6]), pb.make_pose([0.01, 0.02, 0.6], [0.05, -0.03, -0.1])
    g_bar = pb.make_pose([0.02, -0.01, 0.62], [0.0, 0.02, 0.1])
    H_d_inv = g_d.inverse().homogeneous
    ref = np_visual.visual_feedback(H_d_inv, gains.W_c, gains.W_e, -gains.estimation, est, g_co, g_bar,
                                    state.body_jacobian_6d, state.dq)
    e_c, u_e, V_bar = np.empty(6), np.empty(6), np.empty(6)
    H_ec, We, nu_e = c_visual.visual_feedback(H_d_inv, gains.W_c, gains.W_e, -gains.estimation, g_bar.homogeneous,
                                              ref.e_e, state.body_jacobian_6d, state.dq, e_c, u_e, V_bar)
    for got, want in ((H_ec, ref.H_ec), (e_c, ref.e_c), (We, ref.We_c), (nu_e, ref.nu_e), (u_e, ref.u_e),
                      (V_bar, ref.V_bar)):
        _close(got, want)
    # The rate of e_c (PassivityController.compute) against a central difference along (5).
    e_c_dot, trace = c_visual.control_error_rate(H_ec, V_bar)
    eps = 1e-6
    fd = (error_vector(g_d.inverse() * g_bar * pin.exp6(eps * V_bar))
          - error_vector(g_d.inverse() * g_bar * pin.exp6(-eps * V_bar))) / (2 * eps)
    _close(e_c_dot, fd, 1e-8)
    w_pc, w_rc = gains.control_weight
    _close(c_visual.control_storage(w_pc, w_rc, e_c, trace), np_visual.control_storage(gains, ref.e_c, trace))
    g_ee = g_bar.inverse() * g_co
    w_pe, w_re = gains.estimation_weight
    _close(c_visual.estimation_storage(w_pe, w_re, g_ee.homogeneous), np_visual.estimation_storage(gains, g_ee))
    V_wo = np.array([0.1, -0.2, 0.3, 0.4, -0.5, 0.6])
    _close(c_visual.estimation_supply(w_pe, w_re, g_ee.homogeneous, V_wo),
           np_visual.estimation_supply(gains, g_ee, V_wo))


@needs_numba
def test_se3_twins():
    rng = np.random.default_rng(4)
    for scale in (1e-9, 1e-3, 0.3, 2.0):
        xi = scale * rng.standard_normal(6)
        H = pin.exp6(xi).homogeneous
        out = np.empty(6)
        c_se3.error_vector_of_matrix(np.ascontiguousarray(H), out)
        _close(out, error_vector_of_matrix(H), 1e-15)
        _close(c_se3.exp6_error(xi), error_vector(pin.exp6(xi)), 1e-14)
        A, B = pin.exp6(rng.standard_normal(6)), pin.exp6(rng.standard_normal(6))
        _close(c_se3.rigid_inverse_times(A.homogeneous, B.homogeneous), (A.inverse() * B).homogeneous, 1e-14)


# ---------------------------------------------------------------------- tasks/
@needs_numba
@pytest.mark.parametrize("robot_name", ["planar", "panda", "chain9"])
def test_objectives(robot_name, request):
    robot = request.getfixturevalue(robot_name)
    n = robot.n
    _, state = _state(robot, 15)
    posture = pb.PostureObjective(robot, robot.neutral())
    h, h_dot = np.empty(n), np.empty(n)
    value = c_objective.posture(posture.compiled_form().data["posture"], state.q, state.dq, h, h_dot)
    for got, want in zip((value, h, h_dot), posture.evaluate(state), strict=True):
        _close(got, want)
    limits = pb.JointLimitObjective(robot, 0.45)  # wide margins: the random state is inside some
    form = limits.compiled_form()
    value = c_objective.joint_limits(form.data["limit_lower"], form.data["limit_upper"], form.data["limit_margin"],
                                     np.array(form.q_index), np.array(form.v_index), state.q, state.dq, h, h_dot)
    want = limits.evaluate(state)
    assert np.any(want[1] != 0.0)
    for got, want_part in zip((value, h, h_dot), want, strict=True):
        _close(got, want_part)


# ---------------------------------------------------------------------- the torque of compute
@needs_numba
@pytest.mark.parametrize("shaped", [False, True], ids=["diagonal", "inertia_shaped"])
@pytest.mark.parametrize("robot_name", ["planar", "chain9", "ur5"])
def test_torque_chain(robot_name, shaped, request):
    """x_ed_dot (17)-(18), q_d_dot, its rate (16), the torque (23) via (20) and the dissipation
    (32), as PassivityController.compute forms them."""
    robot = request.getfixturevalue(robot_name)
    n, m = robot.n, robot.m
    first, state = _state(robot, 16)
    ext = extended_task_space(state, robot.axes, "dynamic", extended_task_space(first, robot.axes).basis)
    rng = np.random.default_rng(5)
    G, e_c, e_c_dot, h, h_dot = (rng.standard_normal(shape) for shape in ((m, 6), 6, 6, n, n))
    nu_c, nu_e, u_e = rng.standard_normal(6), rng.standard_normal(6), rng.standard_normal(6)
    k2 = 1.5
    J_e, Ji = ext.jacobian, ext.inverse
    D, D_dot = np.ascontiguousarray(ext.basis), np.ascontiguousarray(ext.basis_rate)
    xed, xed_dot = np.empty(n), np.empty(n)
    c_torque.desired_velocity(G, e_c, e_c_dot, D, D_dot, h, h_dot, k2, xed, xed_dot)
    _close(xed, np.concatenate([G @ e_c, k2 * (D @ h)]))
    _close(xed_dot, np.concatenate([G @ e_c_dot, k2 * (D_dot @ h + D @ h_dot)]))
    none = np.empty((0, n))
    c_torque.desired_velocity(G, e_c, e_c_dot, none, none, h, h_dot, k2, xed, xed_dot)
    assert not np.any(xed[m:]) and not np.any(xed_dot[m:])
    c_torque.desired_velocity(G, e_c, e_c_dot, D, D_dot, h, h_dot, k2, xed, xed_dot)
    qd_dot, xi = np.empty(n), np.empty(n)
    c_torque.joint_velocities(J_e, Ji, xed, state.dq, qd_dot, xi)
    _close(qd_dot, Ji @ xed)
    _close(xi, J_e @ state.dq - xed)
    qd_ddot = c_torque.joint_acceleration(ext.jacobian_rate, Ji, xed_dot, qd_dot, np.empty(0))
    _close(qd_ddot, Ji @ xed_dot + ext.inverse_rate @ xed)
    K_xi = np.full(n, 20.0) if shaped else np.linspace(10, 30, n)
    M, _, C = _sym(state)
    dq_err, tau = np.empty(n), np.empty(n)
    diss_xi, kinetic = c_torque.torque(M, C, state.g, state.body_jacobian_6d, J_e, nu_c, state.dq, qd_dot, qd_ddot,
                                       xi, K_xi, shaped, dq_err, tau)
    want_err = state.dq - Ji @ xed
    want = M @ qd_ddot + C @ qd_dot + state.g - state.body_jacobian_6d.T @ nu_c
    if shaped:
        want -= K_xi[0] * (M @ want_err)
        want_diss = K_xi[0] * float(want_err @ M @ want_err)
    else:
        want -= J_e.T @ (K_xi * xi)
        want_diss = float(xi @ (K_xi * xi))
    _close(dq_err, want_err)
    _close(tau, want)
    _close(diss_xi, want_diss)
    _close(kinetic, 0.5 * float(want_err @ M @ want_err))
    axes = robot.axes.astype(np.int64)
    K_c = rng.uniform(1, 2, m)
    _close(c_torque.dissipation(diss_xi, nu_c, axes, K_c, nu_e, u_e),
           want_diss + float(nu_c[axes] @ (K_c * nu_c[axes])) - float(nu_e @ u_e))


@needs_numba
def test_forward_dynamics_and_spd_inverse(panda):
    _, state = _state(panda, 17)
    tau = np.random.default_rng(6).standard_normal(panda.nv)
    out = np.empty(panda.nv)
    c_loop.forward_dynamics(np.ascontiguousarray(state.M_inv), np.ascontiguousarray(state.C), state.g, state.dq, tau,
                            out)
    _close(out, panda.forward_dynamics(state.q, state.dq, tau), 1e-9)
    _close(c_linalg.spd_inverse(np.ascontiguousarray(state.M)), np.linalg.inv(state.M), 1e-9)


# ---------------------------------------------------------------------- the whole step, every objective
@needs_numba
@pytest.mark.parametrize("objective", [None, "posture", "joint_limits", "manipulability"])
@pytest.mark.parametrize("robot_name", ["planar6", "chain9"])
def test_the_step_with_every_objective(robot_name, objective, request):
    """r > 1 with the paper's direction (J_n_dot left to products) and each objective kind: the
    two the step evaluates, one Python hands in, and none."""
    robot = request.getfixturevalue(robot_name)
    make = {None: lambda: None, "posture": lambda: pb.PostureObjective(robot, robot.neutral()),
            "joint_limits": lambda: pb.JointLimitObjective(robot, 0.45),
            "manipulability": lambda: pb.ManipulabilityObjective(robot)}[objective]
    _compare_steps(robot, make(), "paper")


def _compare_steps(robot, objective, direction="projected", inertia_shaped=False, null_space="dynamic"):
    """The compiled step against the numpy one at a state next to a committed basis."""
    sign = -1.0 if robot.m == 3 else 1.0
    est = pb.ImageEstimator(pb.PinholeCamera(0.01, "-z" if sign < 0 else "+z"), SQUARE)
    if inertia_shaped:
        gains = pb.Gains.create(robot.n, K_xi=20.0, K_c=PAPER_K_C, K_e=50, W_c=0.1, W_e=1.0, inertia_shaped=True)
    else:
        gains = pb.Gains.create(robot.n, K_xi=np.linspace(10, 30, robot.n), K_c=PAPER_K_C, K_e=50, W_c=0.1, W_e=1.0)
    ctrl = pb.PassivityController(robot, gains, pb.make_pose([0, 0, sign * 0.6]), est, null_space, objective, 1.5,
                                  secondary_direction=direction)
    first, state = _state(robot, 18)
    g_bar = pb.make_pose([0.02, -0.01, sign * 0.62], [0, 0, 0.1] if robot.m == 3 else [0.05, -0.03, 0.1])
    meas = est.measure(pb.make_pose([0.01, 0.02, sign * 0.6], [0, 0, -0.1]))
    ctrl.use_kernel = False
    ctrl.compute(first, meas, g_bar)
    ref = ctrl.compute(state, meas, g_bar, commit=False)
    ctrl.use_kernel = True
    out = ctrl._compute_compiled(state, meas, g_bar, commit=False)
    assert out is not None
    lay = out._layout
    lazy = lay.view(out.packed, "rate_pending") == 1.0
    for name in lay:
        # M and C are stored by the compiled step only when it leaves the rows of J_n_dot out
        # (then ``extended`` forms them: compared below).
        if name in ("inertia", "coriolis", "rate_pending") or (lazy and name == "jacobian_rate"):
            continue
        _close(lay.view(out.packed, name), lay.view(ref.packed, name), 1e-9)
    for name in ref.extended._fields:
        _close(getattr(out.extended, name), getattr(ref.extended, name), 1e-9)
    return ctrl, out


@needs_numba
@pytest.mark.parametrize("robot_name", ["planar", "panda", "chain9"])
def test_manipulability_terms(robot_name, request):
    """w, grad w and its rate (compiled/objective.py) against tasks/manipulability.py at random
    states: the planar arm on 3 task axes, the Panda, a 3D chain with r = 3."""
    from pbvs_redundant.tasks.manipulability import manipulability_terms

    robot = request.getfixturevalue(robot_name)
    objective = pb.ManipulabilityObjective(robot)
    form = objective.compiled_form()
    zero_pairs = form.data["zero_pairs"]
    assert form.kind == OBJECTIVE_MANIPULABILITY and zero_pairs.dtype == np.int64
    axes = np.asarray(robot.axes, dtype=np.int64)
    for seed in range(5):
        state = _state(robot, 40 + seed)[0]
        w, h, h_dot = manipulability_terms(state.body_jacobian_6d, state.body_jacobian_6d_rate, robot.axes,
                                           objective._zero_pairs)
        h2, h_dot2 = np.full(robot.n, np.nan), np.full(robot.n, np.nan)
        w2 = c_objective.manipulability_terms(state.body_jacobian_6d, state.body_jacobian_6d_rate, axes, zero_pairs,
                                              h2, h_dot2)
        assert w > 0.0 and abs(w2 - w) <= 1e-12 * max(1.0, w)
        _close(h2, h, 1e-12)
        _close(h_dot2, h_dot, 1e-10)
        assert np.abs(h).max() > 1e-3 and np.abs(h_dot).max() > 1e-3
    # At a singular J (a zero task row) both give w = 0 and zero h, h_dot.
    J6 = state.body_jacobian_6d.copy()
    J6[axes[-1]] = 0.0
    h2, h_dot2 = np.full(robot.n, np.nan), np.full(robot.n, np.nan)
    assert c_objective.manipulability_terms(J6, state.body_jacobian_6d_rate, axes, zero_pairs, h2, h_dot2) == 0.0
    assert manipulability_terms(J6, state.body_jacobian_6d_rate, robot.axes, objective._zero_pairs)[0] == 0.0
    assert not h2.any() and not h_dot2.any()


@needs_numba
@pytest.mark.parametrize("method", ["dynamic", "svd"])
@pytest.mark.parametrize("robot_name", ["planar", "panda", "planar6", "chain9"])
def test_inertia_direction(robot_name, method, request):
    """D = (Z M Z^T)^-1 Z and its rate (compiled/torque.py) against control/passivity.py, on the
    basis of either null space, r = 1 and r > 1."""
    from pbvs_redundant.control.passivity import _inertia_direction

    robot = request.getfixturevalue(robot_name)
    first, state = _state(robot, 23)
    previous = extended_task_space(first, robot.axes, method, None, np.inf).basis
    ext = extended_task_space(state, robot.axes, method, previous, np.inf)
    Z, Z_dot = np.ascontiguousarray(ext.basis), np.ascontiguousarray(ext.basis_rate)
    D, D_dot = _inertia_direction(Z, Z_dot, state.M, state.C)
    M, _, C = _sym(state)
    D2, D_dot2 = c_torque.inertia_direction(Z, Z_dot, M, C)
    _close(D2, D, 1e-11)
    _close(D_dot2, D_dot, 1e-10)
    assert c_torque.inertia_direction(Z, Z_dot, -np.eye(robot.n), np.zeros((robot.n, robot.n)))[0].shape == (0, robot.n)


@needs_numba
@pytest.mark.parametrize("method", ["dynamic", "svd"])
@pytest.mark.parametrize("objective", ["manipulability", "posture"])
@pytest.mark.parametrize("robot_name", ["planar", "panda", "planar6", "chain9"])
def test_the_step_with_the_inertia_direction(robot_name, objective, method, request):
    """The compiled step with xnd_dot = K_2nd (Z M Z^T)^-1 Z h against the numpy step, both null
    spaces, r = 1 and r > 1; the manipulability objective evaluated by the step itself."""
    robot = request.getfixturevalue(robot_name)
    if objective == "manipulability":
        obj = pb.ManipulabilityObjective(robot)
    else:
        obj = pb.PostureObjective(robot, robot.neutral())
    ctrl, out = _compare_steps(robot, obj, "inertia", null_space=method)
    assert ctrl.compiled_plan is not None and ctrl._fast is not None and not ctrl._python_objective
    assert np.abs(out.null_space_velocity).max() > 1e-6


@needs_numba
@pytest.mark.parametrize("direction", ["paper", "inertia"])
def test_the_compiled_loop_with_the_manipulability_objective(panda, chain9, direction):
    """The manipulability objective no longer leaves the compiled loop to Python: the compiled
    loop against the Python loop, on the Panda (r = 1) and a chain with r = 3."""
    from helpers import PANDA_Q0

    from pbvs_redundant.simulation import compiled as compiled_loop

    for robot, q0 in ((panda, PANDA_Q0), (chain9, 0.4 * np.sin(np.arange(1.0, 10.0)))):
        gains = pb.Gains.create(robot.n, K_xi=20.0, K_c=[40, 40, 40, 10, 10, 10], K_e=20.0, W_c=1.0, W_e=1.0,
                                inertia_shaped=True)

        def build(robot=robot, q0=q0, gains=gains):
            sim = build_run(robot, q0, estimator="image", gains=gains, objective=pb.ManipulabilityObjective(robot),
                            secondary_gain=1.0, duration=0.2, motion=pb.CircleMotion(0.05, 1.0))
            sim.controller.secondary_direction = direction
            return sim

        fast, slow = build(), build()
        assert compiled_loop.applicable(fast)
        slow.compiled_loop = False
        a, b = fast.run(), slow.run()
        assert a.status == b.status == "complete"
        for name in b.arrays:
            _close(a[name], b[name], 1e-9)
        for key, value in b.run_extrema().items():
            _close(a.run_extrema()[key], value, 1e-7)


# ---------------------------------------------------------------------- the layout
def test_the_directory_names_every_start_and_the_int_plan_begins_with_it():
    out = layout.output_layout(7, 6)
    floats, ints = layout.plan_layouts(7, 6, 4, 2, 7)
    d = layout.directory(out, floats, ints, layout.given_layout(7))
    assert d[layout.FINGERPRINT_AT] == layout.FINGERPRINT
    assert ints["directory"].start == 0  # the compiled code finds the directory at the head
    for enum, lay in ((layout.OutputSlot, out), (layout.FloatSlot, floats), (layout.IntSlot, ints)):
        assert [d[s] for s in enum] == [lay[s.name].start for s in enum]
    assert sorted(int(s) for e in (layout.OutputSlot, layout.FloatSlot, layout.IntSlot, layout.GivenSlot)
                  for s in e) == list(range(1, layout.DIRECTORY_SIZE))
    assert out["null_space_velocity"] == (out["desired_velocity"].start + 6, out["desired_velocity"].stop, (1,))
    assert out.head == out["singular_values"].start and out.size == out["rate_pending"].stop


@pytest.fixture
def dummy_field(monkeypatch):
    """A 3-entry field at the head of the output and a scalar in the middle of the extended part."""
    recorded = (layout.Field("dummy_head", (3,), fill=np.nan),) + layout.OUTPUT_RECORDED
    k = [f.name for f in layout.OUTPUT_EXTENDED].index("basis")
    middle = (layout.Field("dummy_middle", (), fill=np.nan),)
    extended = layout.OUTPUT_EXTENDED[:k] + middle + layout.OUTPUT_EXTENDED[k:]
    monkeypatch.setattr(layout, "OUTPUT_RECORDED", recorded)
    monkeypatch.setattr(layout, "OUTPUT_FIELDS", recorded + extended)
    layout.output_layout.cache_clear()
    yield
    monkeypatch.undo()
    layout.output_layout.cache_clear()


@needs_numba
def test_a_dummy_field_moves_every_start_and_both_steps_still_agree(dummy_field, planar6, panda):
    lay = layout.output_layout(6, 3)
    assert lay["torque"].start == 3 and "dummy_middle" in lay
    for robot, objective, shaped in ((planar6, pb.PostureObjective(planar6, planar6.neutral()), False),
                                     (panda, pb.JointLimitObjective(panda, 0.45), True)):
        ctrl, out = _compare_steps(robot, objective, "paper", shaped)
        assert out.packed.size == layout.output_layout(robot.n, robot.m).size
        assert ctrl.compiled_plan.ints[layout.OutputSlot.torque] == 3
        assert np.all(np.isnan(out._layout.view(out.packed, "dummy_head")))  # at its fill, as from_fields


@needs_numba
def test_a_field_the_compiled_step_cannot_fill_leaves_the_step_to_numpy(monkeypatch, planar):
    monkeypatch.setattr(layout, "OUTPUT_FIELDS", layout.OUTPUT_FIELDS + (layout.Field("needs_a_value", (2,)),))
    layout.output_layout.cache_clear()
    try:
        ctrl, _ = _build_planar(planar)
        assert ctrl.use_kernel and ctrl.compiled_plan is None
    finally:
        monkeypatch.undo()
        layout.output_layout.cache_clear()


@needs_numba
def test_a_dummy_field_and_the_compiled_loop(dummy_field, planar):
    from pbvs_redundant.simulation import compiled as compiled_loop

    def build():
        return build_run(planar, [0.35, 0.52, 0.35, 0.0], optical_axis="-z", depth=0.6, estimator="image",
                         objective=pb.PostureObjective(planar, [0.6, 0.3, -0.2, 0.1]), secondary_gain=2.0,
                         duration=0.05, motion=pb.CircleMotion(0.05, 1.0))

    fast, slow = build(), build()
    assert compiled_loop.applicable(fast)
    slow.compiled_loop = False
    a, b = fast.run(), slow.run()
    for name in b.arrays:
        _close(a[name], b[name], 1e-9)
    for key, value in b.run_extrema().items():
        _close(a.run_extrema()[key], value, 1e-7)


def test_without_the_compiled_step_the_numpy_code_runs(planar, monkeypatch):
    """PBVS_NO_NUMBA: nothing is asked of compiled/, and the controller runs the numpy code."""
    from pbvs_redundant.control import adapter

    monkeypatch.setenv("PBVS_NO_NUMBA", "1")
    assert adapter.compiled_step() is None and not adapter.available()
    ctrl, _ = _build_planar(planar)
    assert not ctrl.use_kernel and ctrl.compiled_plan is None and ctrl._fast is None
    out = ctrl.step(np.array([0.35, 0.52, 0.35, 0.0]), np.zeros(4), pb.make_pose([0, 0, -0.6]),
                    pb.make_pose([0.01, 0, -0.6]))
    assert np.all(np.isfinite(out.torque))


def _build_planar(planar):
    gains = pb.Gains.create(4, K_xi=20.0, K_c=PAPER_K_C, K_e=50.0, W_c=0.1, W_e=1.0)
    ctrl = pb.PassivityController(planar, gains, pb.make_pose([0, 0, -0.6]), pb.ExactEstimator())
    return ctrl, gains



# ---------------------------------------------------------------------------- the pose fit
def test_compiled_pose_fit_is_the_twin_of_the_sampled_cameras_fit():
    """compiled.estimator.fit_pose against guess * ImageEstimator(10).error_pose: noisy
    features, a guess off by centimetres and degrees, both optical axes, and a singular case."""
    from pbvs_redundant.compiled.estimator import fit_pose
    from pbvs_redundant.control.estimator import ImageEstimator
    from pbvs_redundant.simulation.sampled import FIT_ITERATIONS

    rng = np.random.default_rng(3)
    points = np.array([[0.05, 0.05, 0], [-0.05, 0.05, 0], [-0.05, -0.05, 0], [0.05, -0.05, 0], [0.0, 0.02, 0.03]])
    for axis, depth in (("+z", 0.5), ("-z", -0.8)):
        camera = pb.PinholeCamera(0.01, axis)
        fitter = ImageEstimator(camera, points, iterations=FIT_ITERATIONS)
        for _ in range(20):
            truth = pb.make_pose([*rng.uniform(-0.05, 0.05, 2), depth], rng.uniform(-0.2, 0.2, 3))
            guess = truth * pin.exp6(np.concatenate([rng.uniform(-0.03, 0.03, 3), rng.uniform(-0.05, 0.05, 3)]))
            features = camera.project_pose(truth, points) + rng.normal(0, 1e-6, (len(points), 2))
            reference = guess * fitter.error_pose(features, guess)
            points_h = fitter.feature_points
            twin = fit_pose(features, points_h.homogeneous, points_h.minus_skew, 0.01, camera.sign,
                            guess.homogeneous, fitter.iterations, fitter.tolerance)
            assert np.max(np.abs(twin - reference.homogeneous)) < 1e-12
    collinear = ImageEstimator(pb.PinholeCamera(0.01), points[:4], iterations=2).feature_points
    same = np.zeros((4, 2))  # every point seen at the image centre: no pose fits
    H = fit_pose(same, np.tile(collinear.homogeneous[:1], (4, 1)), np.tile(collinear.minus_skew[:1], (4, 1, 1)),
                 0.01, 1.0, pb.make_pose([0, 0, 0.5]).homogeneous, 2, 1e-12)
    assert H.shape == (0, 0)
