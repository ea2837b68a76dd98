"""Twin of ``control/extended_space.py``: J_e = [J_b; J_n], J_e^-1 = [J^#, Z^T] and J_e_dot of (14)-(15).

d/dt J_e^-1 of (16) (2 n^3 multiply-adds) is not formed: ``ControlOutput.extended`` forms it
on demand, and the step needs only J_e^-1 (x_ed_ddot - J_e_dot q_d_dot).
"""

from __future__ import annotations

import numpy as np

from .jit import jit_inline
from .linalg import cho_solve, cholesky, mm, mmt
from .null_space import decompose, dynamic_null_space_factor, dynamically_consistent_jacobian, null_space_basis_rate

__all__ = ["extended_task_space"]


@jit_inline
def extended_task_space(J6, J6_dot, axes, M, M_inv, C, previous, svd_start, condition_limit, dynamic,
                        J_e, J_e_dot, J_e_inv, basis, basis_rate, singular_values):
    """J_e, J_e_dot, J_e^-1, Z, Z_dot and the singular values of J_b written into the arrays given.

    M and M^-1 are full and symmetric, ``dynamic`` selects J_n = (Z M Z^T)^-1 Z M (else Z).
    With the dynamic J_n and r > 1 the rows of J_n_dot are left zero (``lazy``): the caller
    forms their products by ``null_space.null_rate_times`` with the returned factor.

    Returns (done, Z, Z_dot, J_n, J_n_dot, lazy, L_A, Z M): done False where the numpy code must decide.
    """
    m = axes.shape[0]
    n = J6.shape[1]
    r = n - m
    J = np.empty((m, n))
    J_dot = np.empty((m, n))
    for i in range(m):
        for j in range(n):
            J[i, j] = J6[axes[i], j]
            J_dot[i, j] = J6_dot[axes[i], j]
    Z, J_pinv, s = decompose(J, previous, svd_start, condition_limit)
    lazy = dynamic and r > 1
    LA = np.empty((0, 0))
    ZM = np.empty((0, n))
    if s.shape[0] == 0:
        return False, Z, Z, Z, Z, lazy, LA, ZM
    Z_dot = null_space_basis_rate(Z, J_pinv, J_dot)
    if not dynamic:
        J_n, J_n_dot, J_task_inv = Z, Z_dot, J_pinv
    else:
        if r == 1:
            J_n, J_n_dot = dynamically_consistent_jacobian(Z, Z_dot, M, C)
        elif r == 0:
            J_n, J_n_dot = np.empty((0, n)), np.empty((0, n))
        else:
            J_n, LA, ZM = dynamic_null_space_factor(Z, M)
            if LA.shape[0] == 0:
                return False, Z, Z_dot, J_n, J_n, lazy, LA, ZM
            J_n_dot = np.zeros((r, n))  # not formed (see above)
        # J^# = M^-1 J^T (J M^-1 J^T)^-1, the inertia-weighted inverse that J_n annihilates.
        MiJt = mmt(M_inv, J)  # (n, m)
        LJ = cholesky(mm(J, MiJt))
        if LJ.shape[0] == 0:
            return False, Z, Z_dot, J_n, J_n, lazy, LA, ZM
        J_task_inv = np.ascontiguousarray(cho_solve(LJ, np.ascontiguousarray(MiJt.T)).T)
    J_e[:m] = J
    J_e[m:] = J_n
    J_e_dot[:m] = J_dot
    J_e_dot[m:] = J_n_dot
    J_e_inv[:, :m] = J_task_inv
    J_e_inv[:, m:] = Z.T
    basis[:, :] = Z
    basis_rate[:, :] = Z_dot
    singular_values[:] = s
    return True, Z, Z_dot, J_n, J_n_dot, lazy, LA, ZM
