"""The numba code: each function named after and placed beside the role of its numpy twin.

``linalg`` (small products, Cholesky), ``se3`` (se3.py, pin.exp6 / Jlog6), ``null_space`` and
``extended_space`` (control/), ``estimator`` and ``visual_feedback`` (control/), ``objective``
(tasks/), ``torque`` (the torque of ``PassivityController.compute``), ``step`` (the whole
controller step), ``loop`` (the continuous closed loop of ``Simulation.run``). Nothing in
``control/`` imports them: importing this package offers the step to ``control.adapter``.

numba caches compiled code on disk and checks only each function's own source file, not the
callees it inlined or the globals it froze from other files. So on import, before any compiled
function loads, a digest of every source the compiled code is built from (this folder,
control/layout.py's enums, control/adapter.py's return codes, tasks/base.py's objective kinds) is
compared with the one the cache was written for, and a stale cache is dropped
(``drop_stale_cache``): no function ever runs compiled against older sources.
"""

from __future__ import annotations

import glob
import importlib.util
import os
import zlib

from ..control import adapter

_HERE = os.path.dirname(os.path.abspath(__file__))
#: The files whose content the compiled functions depend on (their code, or globals they freeze).
SOURCES = sorted(glob.glob(os.path.join(_HERE, "*.py"))) + [
    os.path.join(os.path.dirname(_HERE), "control", "adapter.py"),
    os.path.join(os.path.dirname(_HERE), "control", "layout.py"),
    os.path.join(os.path.dirname(_HERE), "tasks", "base.py"),
]
#: Where the digest of SOURCES that the numba cache was written for is kept.
_STAMP = os.path.join(_HERE, "__pycache__", "compiled-sources.crc32")


def sources_digest() -> str:
    """crc32 of the content of SOURCES (hex)."""
    crc = 0
    for path in SOURCES:
        with open(path, "rb") as fh:
            crc = zlib.crc32(fh.read(), crc)
    return f"{crc:08x}"


def drop_stale_cache() -> bool:
    """Remove numba's cache files of this folder when SOURCES changed since they were written.

    Returns whether it dropped them. A folder that cannot be written (an installed, read-only
    package) is left alone: numba then keeps its cache elsewhere or none.
    """
    digest = sources_digest()
    try:
        with open(_STAMP, encoding="ascii") as fh:
            if fh.read().strip() == digest:
                return False
    except OSError:
        pass
    cache = os.path.dirname(_STAMP)
    try:
        for path in glob.glob(os.path.join(cache, "*.nbi")) + glob.glob(os.path.join(cache, "*.nbc")):
            os.remove(path)
        os.makedirs(cache, exist_ok=True)
        with open(_STAMP, "w", encoding="ascii") as fh:
            fh.write(digest + "\n")
    except OSError:
        return False
    return True


def _load() -> adapter.CompiledStep | None:
    """The compiled step, or None when numba is disabled (PBVS_NO_NUMBA)."""
    from . import estimator, loop, step

    if not step.AVAILABLE:
        return None
    return adapter.CompiledStep(step.controller_step, loop.forward_dynamics, estimator.fit_pose)


if importlib.util.find_spec("numba") is not None:
    from .jit import AVAILABLE

    if AVAILABLE:
        drop_stale_cache()
    adapter.register(_load)
