"""Twins of the objectives' ``evaluate`` (tasks/): H, h = grad H and dh/dt of the posture and
joint-limit objectives, written into h and h_dot (n,), H returned."""

from __future__ import annotations

from .jit import jit_inline

__all__ = ["joint_limits", "posture"]


@jit_inline
def posture(q_ref, q, dq, h, h_dot):
    """H = -1/2 |q_ref - q|^2, h = q_ref - q, dh/dt = -dq (vector-space joints: PostureObjective)."""
    value = 0.0
    for i in range(q.shape[0]):
        d = q_ref[i] - q[i]
        h[i] = d
        h_dot[i] = -dq[i]
        value += d * d
    return -0.5 * value


@jit_inline
def joint_limits(lower, upper, delta, q_index, v_index, q, dq, h, h_dot):
    """The cubic potentials of JointLimitObjective inside the margins ``delta`` of the limited
    joints (their entries ``q_index`` in q, ``v_index`` in dq and h); h, h_dot zero elsewhere."""
    for i in range(h.shape[0]):
        h[i] = 0.0
        h_dot[i] = 0.0
    value = 0.0
    for i in range(q_index.shape[0]):
        x = q[q_index[i]]
        s_hi = max(0.0, (x - (upper[i] - delta[i])) / delta[i])
        s_lo = max(0.0, ((lower[i] + delta[i]) - x) / delta[i])
        h[v_index[i]] = -3.0 * (s_hi * s_hi - s_lo * s_lo) / delta[i]
        h_dot[v_index[i]] = (-6.0 * (s_hi + s_lo) / (delta[i] * delta[i])) * dq[v_index[i]]
        value += s_hi * s_hi * s_hi + s_lo * s_lo * s_lo
    return -value
