"""How a run ends early (simulation/stops.py): the status of each stopping exception, what
``finish`` raises with the prefix, and SIGINT / SIGTERM deferred to the loop."""

import signal
import threading
import time

import numpy as np
import pytest

import pbvs_redundant as pb
from pbvs_redundant import Result
from pbvs_redundant.exceptions import FeatureLossError
from pbvs_redundant.simulation.stops import STOPPING, deferred_interrupts, finish, stop_status


def _advice(t, what):
    return f"diverged at t = {t:.4f} s: {what}; reduce simulation.dt"


def _prefix():
    return Result({"t": np.array([0.0, 1e-3])}, status="complete")


@pytest.mark.parametrize(
    "exc, status, message, cause",
    [
        (
            FeatureLossError("only 2 features visible for 0.2 s"),
            "target_lost",
            "only 2 features visible for 0.2 s",
            "itself",
        ),
        (
            pb.SingularityError("cond(J_b) = 2e6 exceeds the limit"),
            "singular",
            "t = 0.1235 s: cond(J_b) = 2e6 exceeds the limit",
            "itself",
        ),
        (pb.DivergenceError("energy ran away"), "diverged", "energy ran away", "itself"),
        (KeyboardInterrupt(), "interrupted", "interrupted at t = 0.1235 s", None),
        (
            np.linalg.LinAlgError("Singular matrix"),
            "diverged",
            "diverged at t = 0.1235 s: linear algebra failed (Singular matrix); reduce simulation.dt",
            "new",
        ),
        (
            FloatingPointError("overflow in matmul"),
            "diverged",
            "diverged at t = 0.1235 s: the state became non-finite (overflow in matmul); reduce simulation.dt",
            "new",
        ),
        (
            pb.NonFiniteError("q has non-finite entries: [nan]"),
            "diverged",
            "diverged at t = 0.1235 s: the state became non-finite (q has non-finite entries: [nan]); "
            "reduce simulation.dt",
            "new",
        ),
    ],
)
def test_stop_status_of_each_stopping_exception(exc, status, message, cause):
    assert isinstance(exc, STOPPING)
    got_status, got_message, got_cause = stop_status(exc, 0.123456, _advice)
    assert (got_status, got_message) == (status, message)
    if cause == "itself":
        assert got_cause is exc
    elif cause is None:
        assert got_cause is None
    else:  # numpy's and the FPU's failures become a DivergenceError with the advice
        assert type(got_cause) is pb.DivergenceError and str(got_cause) == message


def test_a_non_finite_state_is_a_divergence():
    """NonFiniteError is a FloatingPointError: the loop stops it as diverged."""
    exc = pb.NonFiniteError("tau has non-finite entries")
    assert isinstance(exc, STOPPING)
    assert stop_status(exc, 0.5, _advice)[0] == "diverged"


def test_ordinary_errors_do_not_stop_a_run_quietly():
    for exc in (ValueError("bug"), pb.ConfigError("x"), RuntimeError("y"), pb.SimulationError("z")):
        assert not isinstance(exc, STOPPING), exc


def test_finish_returns_a_complete_result_unchanged():
    result = _prefix()
    assert finish(result, "complete", "", None) is result


@pytest.mark.parametrize(
    "status, error",
    [
        ("target_lost", FeatureLossError),
        ("singular", pb.SingularityError),
        ("diverged", pb.DivergenceError),
        ("failed", pb.DivergenceError),
    ],
)
def test_finish_raises_the_matching_error_with_the_prefix(status, error):
    result, cause = _prefix(), ValueError("the original failure")
    with pytest.raises(error, match="^stopped early$") as info:
        finish(result, status, "stopped early", cause)
    assert type(info.value) is error
    assert info.value.result is result and info.value.__cause__ is cause


def test_finish_raises_keyboard_interrupt_with_the_prefix_and_no_chained_cause():
    result = _prefix()
    with pytest.raises(KeyboardInterrupt) as info:
        finish(result, "interrupted", "interrupted at t = 0.0010 s", None)
    assert info.value.result is result and str(info.value) == "interrupted at t = 0.0010 s"
    assert info.value.__cause__ is None and info.value.__suppress_context__


def _wait_for(predicate, timeout=2.0):
    end = time.monotonic() + timeout
    while not predicate() and time.monotonic() < end:
        time.sleep(1e-3)
    return predicate()


@pytest.mark.parametrize("signum, name", [(signal.SIGINT, "SIGINT"), (signal.SIGTERM, "SIGTERM")])
def test_a_signal_is_deferred_to_check_and_the_handlers_come_back(signum, name):
    before = signal.getsignal(signum)
    with deferred_interrupts() as deferred:
        deferred.check()  # nothing asked yet
        signal.raise_signal(signum)  # would raise KeyboardInterrupt (or end the process) right here
        assert _wait_for(lambda: deferred.signum == signum)
        with pytest.raises(KeyboardInterrupt, match=f"^stopped by signal {name}$"):
            deferred.check()
    assert signal.getsignal(signum) is before


def test_an_ignored_signal_stays_ignored():
    previous = signal.signal(signal.SIGTERM, signal.SIG_IGN)
    try:
        with deferred_interrupts() as deferred:
            assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
            assert signal.getsignal(signal.SIGINT) == deferred._request
        assert signal.getsignal(signal.SIGTERM) is signal.SIG_IGN
    finally:
        signal.signal(signal.SIGTERM, previous)


def test_outside_the_main_thread_nothing_changes():
    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    seen = []

    def worker():
        deferred = deferred_interrupts().start()
        seen.append((signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)))
        deferred.check()
        deferred.stop()
        seen.append("done")

    thread = threading.Thread(target=worker)
    thread.start()
    thread.join(5.0)
    assert seen == [before, "done"]
