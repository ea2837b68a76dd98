"""SE(3) in closed form for the compiled code, twins of ``pbvs_redundant/se3.py`` and Pinocchio's
exp6 / Jlog6: e(g), exp, dexp^-1 and products of rigid transforms on 4x4 arrays."""

from __future__ import annotations

import math

import numpy as np

from .jit import jit

__all__ = ["dexp_inv", "error_vector_of_matrix", "exp6", "exp6_error", "exp_coefficients", "rigid_inverse_times",
           "times"]


@jit
def exp_coefficients(t2):
    """(sin t / t, (1 - cos t) / t^2, (t - sin t) / t^3) for t^2 = |w|^2: exp(w^) = I + a w^ +
    b w^ w^ and the translation map I + b w^ + c w^ w^ of exp on SE(3)."""
    t = math.sqrt(t2)
    if t < 1e-4:  # Taylor series, exact to rounding below this angle
        a = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0)
        b = 0.5 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0))
        c = (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0)) / 6.0
    else:
        st, ct = math.sin(t), math.cos(t)
        a = st / t
        b = (1.0 - ct) / t2
        c = (t - st) / (t2 * t)
    return a, b, c


@jit
def error_vector_of_matrix(H, out):
    """out = e(g) = [p; vee(R - R^T) / 2] (6,) of a 4x4 transform H (se3.error_vector_of_matrix)."""
    out[0], out[1], out[2] = H[0, 3], H[1, 3], H[2, 3]
    out[3] = 0.5 * H[2, 1] - 0.5 * H[1, 2]
    out[4] = 0.5 * H[0, 2] - 0.5 * H[2, 0]
    out[5] = 0.5 * H[1, 0] - 0.5 * H[0, 1]


@jit
def exp6_error(xi):
    """e(exp(xi^)) = [p; e_R(R)] (6,) of the SE(3) exponential, in closed form."""
    vx, vy, vz, wx, wy, wz = xi[0], xi[1], xi[2], xi[3], xi[4], xi[5]
    a, b, c = exp_coefficients(wx * wx + wy * wy + wz * wz)
    # p = (I + b w^ + c w^ w^) v;  R - R^T = 2 a w^ since w^ w^ is symmetric: e_R = a w.
    cx, cy, cz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx  # w x v
    ccx, ccy, ccz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx  # w x (w x v)
    out = np.empty(6)
    out[0] = vx + b * cx + c * ccx
    out[1] = vy + b * cy + c * ccy
    out[2] = vz + b * cz + c * ccz
    out[3] = a * wx
    out[4] = a * wy
    out[5] = a * wz
    return out


@jit
def exp6(xi, H):
    """H = exp(xi^) (4, 4) for xi = [v; w], in closed form (Taylor series at small angles)."""
    vx, vy, vz, wx, wy, wz = xi[0], xi[1], xi[2], xi[3], xi[4], xi[5]
    a, b, c = exp_coefficients(wx * wx + wy * wy + wz * wz)
    # R = I + a w^ + b w^ w^;  p = (I + b w^ + c w^ w^) v.
    H[0, 0] = 1.0 - b * (wy * wy + wz * wz)
    H[1, 1] = 1.0 - b * (wx * wx + wz * wz)
    H[2, 2] = 1.0 - b * (wx * wx + wy * wy)
    H[0, 1] = -a * wz + b * wx * wy
    H[1, 0] = a * wz + b * wx * wy
    H[0, 2] = a * wy + b * wx * wz
    H[2, 0] = -a * wy + b * wx * wz
    H[1, 2] = -a * wx + b * wy * wz
    H[2, 1] = a * wx + b * wy * wz
    cx, cy, cz = wy * vz - wz * vy, wz * vx - wx * vz, wx * vy - wy * vx
    ccx, ccy, ccz = wy * cz - wz * cy, wz * cx - wx * cz, wx * cy - wy * cx
    H[0, 3] = vx + b * cx + c * ccx
    H[1, 3] = vy + b * cy + c * ccy
    H[2, 3] = vz + b * cz + c * ccz
    H[3, 0] = 0.0
    H[3, 1] = 0.0
    H[3, 2] = 0.0
    H[3, 3] = 1.0


#: B_k / k! for the Bernoulli numbers B_0..B_12: dexp^-1 = sum_k B_k / k! (-ad)^k (odd k > 1 vanish).
_DEXPINV = (1.0, -0.5, 1.0 / 12.0, 0.0, -1.0 / 720.0, 0.0, 1.0 / 30240.0, 0.0, -1.0 / 1209600.0, 0.0,
            1.0 / 47900160.0, 0.0, -691.0 / 1307674368000.0)


@jit
def dexp_inv(theta, x, out):
    """out = Jlog6(exp(theta^)) x, the inverse right Jacobian of SE(3) applied to x (6,).

    The Bernoulli series to order 12: below rounding for |theta| < 0.3 (the stage increments
    h K of a simulation are far smaller), ~1e-9 at |theta| = 1. At small angles it is closer
    to the exact value than pin.Jlog6's Taylor branch (2e-10 off at |theta| = 1e-3).
    """
    v0, v1, v2, w0, w1, w2 = theta[0], theta[1], theta[2], theta[3], theta[4], theta[5]
    y = x.copy()
    for i in range(6):
        out[i] = x[i]
    for k in range(1, 13):
        # y <- -ad_theta y = -[w x y_v + v x y_w; w x y_w]
        a0 = -(w1 * y[2] - w2 * y[1] + v1 * y[5] - v2 * y[4])
        a1 = -(w2 * y[0] - w0 * y[2] + v2 * y[3] - v0 * y[5])
        a2 = -(w0 * y[1] - w1 * y[0] + v0 * y[4] - v1 * y[3])
        b0 = -(w1 * y[5] - w2 * y[4])
        b1 = -(w2 * y[3] - w0 * y[5])
        b2 = -(w0 * y[4] - w1 * y[3])
        y[0], y[1], y[2], y[3], y[4], y[5] = a0, a1, a2, b0, b1, b2
        c = _DEXPINV[k]
        if c != 0.0:
            for i in range(6):
                out[i] += c * y[i]


@jit
def rigid_inverse_times(A, B):
    """A^-1 B for rigid 4x4 transforms A, B."""
    out = np.zeros((4, 4))
    for i in range(3):
        for j in range(4):
            acc = 0.0
            for k in range(3):
                acc += A[k, i] * B[k, j]
            out[i, j] = acc
        out[i, 3] -= A[0, i] * A[0, 3] + A[1, i] * A[1, 3] + A[2, i] * A[2, 3]
    out[3, 3] = 1.0
    return out


@jit
def times(A, B, out):
    """out = A B for 4x4 transforms."""
    for i in range(4):
        for j in range(4):
            acc = 0.0
            for k in range(4):
                acc += A[i, k] * B[k, j]
            out[i, j] = acc
