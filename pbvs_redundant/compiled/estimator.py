"""Twins of control/estimator.py: ``ImageEstimator.estimation_error`` with no refinement (the
linearized image-based e_e of [4]) and, with refinement, the sampled camera's pose fit."""

from __future__ import annotations

import numpy as np

from .jit import jit
from .linalg import cho_solve, cholesky
from .se3 import exp6, exp6_error, times

__all__ = ["estimation_error", "fit_pose", "gauss_newton_step", "measure", "normal_equations"]


@jit
def normal_equations(features, P_h, minus_skew, lam, sign, H):
    """[J_f^T J_f | J_f^T (f - f_bar)] (6, 7) at the estimate H = g_bar (4, 4), as
    ``ImageEstimator._step`` assembles it.

    ``features`` (k, 2) are the measured image points, P_h (k, 4) the object points
    (homogeneous), ``minus_skew`` (k, 3, 3) their -[p]x, lambda the focal length and ``sign``
    +1 / -1 for a camera looking along +z / -z.
    """
    k = P_h.shape[0]
    N = np.zeros((6, 7))
    row = np.empty(7)
    for i in range(k):
        p0, p1, p2, p3 = P_h[i, 0], P_h[i, 1], P_h[i, 2], P_h[i, 3]
        x = p0 * H[0, 0] + p1 * H[0, 1] + p2 * H[0, 2] + p3 * H[0, 3]
        y = p0 * H[1, 0] + p1 * H[1, 1] + p2 * H[1, 2] + p3 * H[1, 3]
        z = p0 * H[2, 0] + p1 * H[2, 1] + p2 * H[2, 2] + p3 * H[2, 3]
        iz = 1.0 / z
        scale = (sign * lam) * iz
        f_scale = lam / (sign * z)
        for j in range(2):
            pj = x if j == 0 else y
            u = pj * iz
            for a in range(3):
                row[a] = (H[j, a] - u * H[2, a]) * scale
            for a in range(3):
                row[3 + a] = row[0] * minus_skew[i, 0, a] + row[1] * minus_skew[i, 1, a] + row[2] * minus_skew[i, 2, a]
            row[6] = features[i, j] - f_scale * pj
            for a in range(6):
                ra = row[a]
                for b in range(7):
                    N[a, b] += ra * row[b]
    return N


@jit
def gauss_newton_step(features, P_h, minus_skew, lam, sign, H):
    """xi (6,) solving J_f^T J_f xi = J_f^T (f - f_bar) at H; empty when J_f^T J_f is singular."""
    N = normal_equations(features, P_h, minus_skew, lam, sign, H)
    L = cholesky(N[:, :6])
    if L.shape[0] == 0:
        return np.empty(0)
    return cho_solve(L, N[:, 6:7])[:, 0]


@jit
def estimation_error(features, P_h, minus_skew, lam, sign, H):
    """e_e = e(exp(xi^)), xi = (J_f^T J_f)^-1 J_f^T (f - f_bar) at the estimate H = g_bar (4, 4)
    (arguments as ``normal_equations``). An empty array when J_f^T J_f is singular."""
    xi = gauss_newton_step(features, P_h, minus_skew, lam, sign, H)
    if xi.shape[0] == 0:
        return xi
    return exp6_error(xi)


@jit
def fit_pose(features, P_h, minus_skew, lam, sign, H_guess, iterations, tolerance):
    """The pose g_co (4, 4) that fits the features: twin of ``guess * ImageEstimator(iterations,
    tolerance).error_pose(features, guess)`` (the sampled camera's pose fit).

    The linear step, then up to ``iterations`` Gauss-Newton steps, each applied as
    H <- H exp(xi^), stopping after a step with |xi| < tolerance. An empty (0, 0) array when
    a normal matrix is singular.
    """
    H = H_guess.copy()
    E = np.empty((4, 4))
    out = np.empty((4, 4))
    for it in range(iterations + 1):
        xi = gauss_newton_step(features, P_h, minus_skew, lam, sign, H)
        if xi.shape[0] == 0:
            return np.empty((0, 0))
        exp6(xi, E)
        times(H, E, out)
        H[:, :] = out
        if it > 0 and np.sqrt(np.sum(xi * xi)) < tolerance:
            break
    return H


@jit
def measure(P_h, lam, sign, H_co):
    """The image features (k, 2) the camera sees of the points P_h (k, 4) at the true pose H_co,
    as ``ImageEstimator.measure``."""
    k = P_h.shape[0]
    features = np.empty((k, 2))
    for i in range(k):
        x = P_h[i, 0] * H_co[0, 0] + P_h[i, 1] * H_co[0, 1] + P_h[i, 2] * H_co[0, 2] + P_h[i, 3] * H_co[0, 3]
        y = P_h[i, 0] * H_co[1, 0] + P_h[i, 1] * H_co[1, 1] + P_h[i, 2] * H_co[1, 2] + P_h[i, 3] * H_co[1, 3]
        z = P_h[i, 0] * H_co[2, 0] + P_h[i, 1] * H_co[2, 1] + P_h[i, 2] * H_co[2, 2] + P_h[i, 3] * H_co[2, 3]
        f = lam / (sign * z)
        features[i, 0] = f * x
        features[i, 1] = f * y
    return features
