"""How a run ends early: the status it records and the exception that carries its prefix.

Shared by the continuous loop (continuous.py) and the sampled-data loop (sampled.py).
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Callable

import numpy as np

from ..exceptions import DivergenceError, FeatureLossError, SingularityError
from .result import Result

#: Exceptions a simulation loop turns into a stopped run with its recorded prefix.
STOPPING = (
    FeatureLossError,
    SingularityError,
    DivergenceError,
    np.linalg.LinAlgError,
    FloatingPointError,
    KeyboardInterrupt,
)

_RAISED = {"target_lost": FeatureLossError, "singular": SingularityError, "diverged": DivergenceError}


def stop_status(
    exc: BaseException, t: float, divergence_message: Callable[[float, str], str]
) -> tuple[str, str, BaseException | None]:
    """(status, message, cause) of a run stopped at time ``t`` [s] by ``exc`` (one of STOPPING)."""
    if isinstance(exc, FeatureLossError):
        return "target_lost", str(exc), exc
    if isinstance(exc, SingularityError):
        return "singular", f"t = {t:.4f} s: {exc}", exc
    if isinstance(exc, DivergenceError):
        return "diverged", str(exc), exc
    if isinstance(exc, KeyboardInterrupt):
        return "interrupted", f"interrupted at t = {t:.4f} s", None
    if isinstance(exc, FloatingPointError):  # NonFiniteError included: NaN or inf met by the law
        message = divergence_message(t, f"the state became non-finite ({exc})")
    else:
        message = divergence_message(t, f"linear algebra failed ({exc})")
    return "diverged", message, DivergenceError(message)


def finish(result: Result, status: str, message: str, cause: BaseException | None) -> Result:
    """Return a complete result; otherwise raise with the recorded prefix attached.

    An interrupted run raises KeyboardInterrupt (callers and process pools rely on it) with
    the prefix as its ``result`` attribute, so a caller can keep it marked "interrupted".
    ``target_lost`` raises FeatureLossError, ``singular`` SingularityError, and any other
    status (``diverged``) DivergenceError.
    """
    if status == "complete":
        return result
    if status == "interrupted":
        interrupt = KeyboardInterrupt(message)
        interrupt.result = result
        raise interrupt from None
    raise _RAISED.get(status, DivergenceError)(message, result=result) from cause


class deferred_interrupts:  # noqa: N801 - used as a context manager, like contextlib's
    """Turn SIGINT / SIGTERM into a request the loop honours at its next step.

    A signal handler that raises while compiled code (the numba kernel) is on the stack
    surfaces as a SystemError instead of a KeyboardInterrupt; deferring it to a safe point in
    the loop keeps an interrupted run an ordinary, recorded "interrupted" stop. Only the main
    thread can install handlers; elsewhere, and for a signal that is ignored, nothing changes.
    """

    def __init__(self):
        self.signum: int | None = None
        self._previous: dict[int, object] = {}

    def _request(self, signum, frame) -> None:
        self.signum = signum

    def __enter__(self) -> deferred_interrupts:
        return self.start()

    def start(self) -> deferred_interrupts:
        """Install the deferring handlers (what ``with`` does)."""
        if threading.current_thread() is threading.main_thread():
            for signum in (signal.SIGINT, signal.SIGTERM):
                current = signal.getsignal(signum)
                if current is not signal.SIG_IGN and current is not None:
                    self._previous[signum] = signal.signal(signum, self._request)
        return self

    def check(self) -> None:
        """Raise KeyboardInterrupt once a signal has asked the run to stop."""
        if self.signum is not None:
            raise KeyboardInterrupt(f"stopped by signal {signal.Signals(self.signum).name}")

    def __exit__(self, *exc) -> None:
        self.stop()

    def stop(self) -> None:
        """Put the previous handlers back."""
        for signum, handler in self._previous.items():
            signal.signal(signum, handler)
        self._previous.clear()
