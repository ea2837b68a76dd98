"""The numba code: each function named after and placed beside the role of its numpy twin.

``linalg`` (small products, Cholesky), ``se3`` (se3.py, pin.exp6 / Jlog6), ``null_space`` and
``extended_space`` (control/), ``estimator`` and ``visual_feedback`` (control/), ``objective``
(tasks/), ``torque`` (the torque of ``PassivityController.compute``), ``step`` (the whole
controller step), ``loop`` (the continuous closed loop of ``Simulation.run``). Nothing in
``control/`` imports them: importing this package offers the step to ``control.adapter``.

numba caches compiled code on disk and checks only each function's own source file, not the
globals it froze from others: so on import the fingerprint of control/layout.py's enums that
``step`` and ``loop`` were compiled with is checked, and a stale cache is recompiled.
"""

from __future__ import annotations

import importlib.util

from ..control import adapter


def refresh() -> None:
    """Recompile every compiled function (their numba cache predates control/layout.py)."""
    from numba.core.dispatcher import Dispatcher

    from . import estimator, extended_space, linalg, loop, null_space, objective, se3, step, torque, visual_feedback

    for module in (linalg, se3, null_space, extended_space, estimator, visual_feedback, objective, torque, step, loop):
        for f in vars(module).values():
            if isinstance(f, Dispatcher):
                f.recompile()


def _check_cache() -> None:
    from ..control.layout import FINGERPRINT
    from . import loop, step

    if step.fingerprint() != FINGERPRINT or loop.fingerprint() != FINGERPRINT:
        refresh()


def _load() -> adapter.CompiledStep | None:
    """The compiled step, or None when numba is disabled (PBVS_NO_NUMBA)."""
    from . import loop, step

    if not step.AVAILABLE:
        return None
    return adapter.CompiledStep(step.controller_step, loop.forward_dynamics, refresh)


if importlib.util.find_spec("numba") is not None:
    from .jit import AVAILABLE

    if AVAILABLE:
        _check_cache()
    adapter.register(_load)
