"""How a controller gets its compiled step without importing it: a hook that ``compiled/`` fills.

The choice, against the simulation passing a callable in: the compiled step serves every user
of ``PassivityController.step`` (a 1 kHz loop on a real arm as much as ``Simulation``), so it
must reach the controller without wiring by the caller. ``pbvs_redundant/__init__`` imports
``compiled/``, whose ``__init__`` registers a loader here; the loader imports numba and the
compiled functions only when the first controller asks. The controller then depends on this
contract alone: ``CompiledStep`` below, the arrays of ``control/layout.py`` and the return
codes. ``compiled/`` stays optional: without numba nothing registers, with
``PBVS_NO_NUMBA=1`` (or ``controller.use_kernel = False``) nothing is asked, and the numpy
code runs.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from typing import NamedTuple

__all__ = ["DECLINED", "DONE", "CompiledStep", "available", "compiled_step", "disabled", "register"]

#: What the compiled step returns: it declined (the numpy code decides) or it wrote the output.
#: (A numba cache older than its sources never answers: ``compiled/`` drops it on import.)
DECLINED, DONE = 0, 1


class CompiledStep(NamedTuple):
    """What ``compiled/`` hands the controller.

    Attributes:
        step: ``step(M, M_inv, C, N, J_b6, J_b6_dot, q, dq, previous_basis, svd_start, g_bar,
            features, given, plan_f, plan_i, out) -> DECLINED | DONE``: one evaluation
            of (23) + (31) written into ``out`` (``layout.output_layout``). M and M^-1 are read
            from their upper triangles; g_bar is 4x4; ``svd_start`` (m, m) is updated in place.
        forward_dynamics: ``forward_dynamics(M_inv, C, N, dq, tau, out)``: out = M^-1 (tau - C dq - N) of (19).
        fit_pose: ``fit_pose(features, P_h, minus_skew, focal_length, sign, H_guess, iterations,
            tolerance) -> H``: the sampled camera's Gauss-Newton pose fit (4, 4), or a (0, 0)
            array when a normal matrix is singular.
    """

    step: Callable
    forward_dynamics: Callable
    fit_pose: Callable


_loaders: list[Callable[[], CompiledStep | None]] = []
_loaded: list[CompiledStep | None] = []


def disabled() -> bool:
    """True when ``PBVS_NO_NUMBA`` is set to a non-empty value other than 0."""
    return os.environ.get("PBVS_NO_NUMBA", "") not in ("", "0")


def register(loader: Callable[[], CompiledStep | None]) -> None:
    """Offer a compiled step: ``loader()`` (called once, on first use) returns it, or None."""
    _loaders.append(loader)
    _loaded.clear()


def available() -> bool:
    """Whether a compiled step is on offer (without loading it)."""
    return bool(_loaders) and not disabled()


def compiled_step() -> CompiledStep | None:
    """The compiled step, loaded on first use, or None (the numpy code runs)."""
    if not available():
        return None
    if not _loaded:
        _loaded.append(next((s for s in (load() for load in _loaders) if s is not None), None))
    return _loaded[0]
