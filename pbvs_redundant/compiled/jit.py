"""The one switch of the compiled code: numba's ``njit`` when numba imports, else nothing.

Without numba (or with ``PBVS_NO_NUMBA=1``) the functions of ``compiled/`` stay plain Python:
the recorder still calls the loop's trackers that way, and the controller runs the numpy code.
"""

from __future__ import annotations

from ..control.adapter import disabled

__all__ = ["AVAILABLE", "jit", "jit_inline"]

try:
    if disabled():
        raise ImportError("disabled by PBVS_NO_NUMBA")
    from numba import njit
except ImportError:  # numba is optional: the numpy code is the reference implementation
    AVAILABLE = False
else:
    AVAILABLE = True


def jit(f):
    """``f`` compiled (cached on disk, no fastmath: the twins agree to rounding), or ``f``."""
    return njit(cache=True, nogil=True, fastmath=False)(f) if AVAILABLE else f


def jit_inline(f):
    """``jit`` with the function inlined where it is called (numba's IR inlining): for the small
    readers of the directory, called dozens of times a step."""
    return njit(cache=True, nogil=True, fastmath=False, inline="always")(f) if AVAILABLE else f
