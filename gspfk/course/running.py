"""Running a learner's answer safely: a time limit, copies of the inputs, one-line errors.

The checker (:mod:`gspfk.course.checking`) never lets an answer's exception, endless loop or
in-place write escape as anything but a verdict; these are its tools.
"""

from __future__ import annotations

import contextlib
import copy
import math
import signal
import threading
import time

from ..settings import env_float

__all__ = ["TIME_LIMIT_S", "TimeUp", "copy_inputs", "is_stub", "one_line", "resolve_time_limit", "time_limit"]

#: The default wall-clock limit of one check, seconds (an answer that runs longer FAILs).
TIME_LIMIT_S = 30.0


def resolve_time_limit(seconds: float | None) -> float:
    """``seconds``, else ``GSPFK_CHECK_TIME_LIMIT_S`` (:func:`gspfk.settings.env_float`), else
    :data:`TIME_LIMIT_S`; a positive finite number of seconds."""
    if seconds is None:
        seconds = env_float("GSPFK_CHECK_TIME_LIMIT_S", TIME_LIMIT_S)
        name = "GSPFK_CHECK_TIME_LIMIT_S"
    else:
        name = "time_limit_s"
    try:
        seconds = float(seconds)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a positive number of seconds, got {seconds!r}") from None
    if not (math.isfinite(seconds) and seconds > 0):
        raise ValueError(f"{name} must be a positive number of seconds, got {seconds!r}")
    return seconds


class TimeUp(BaseException):
    """Raised by the alarm inside an answer that runs past the time limit (a BaseException, so an
    answer's own ``except Exception`` cannot swallow it)."""


@contextlib.contextmanager
def time_limit(seconds: float):
    """Interrupt the block after ``seconds`` where SIGALRM works (the main thread on Unix); a
    timer set before (pytest-timeout, say) is put back with what is left of it."""
    usable = hasattr(signal, "setitimer") and threading.current_thread() is threading.main_thread()
    if not usable or not seconds or seconds <= 0:
        yield
        return

    def _ring(signum, frame):
        raise TimeUp

    start = time.monotonic()
    old_handler = signal.signal(signal.SIGALRM, _ring)
    old_delay, old_interval = signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old_handler)
        if old_delay > 0:
            left = max(old_delay - (time.monotonic() - start), 1e-3)
            signal.setitimer(signal.ITIMER_REAL, left, old_interval)


def is_stub(answer) -> bool:
    """An unfilled value answer: ``...`` or ``None``."""
    return answer is ... or answer is None


def copy_inputs(case):
    """A deep copy of a :class:`gspfk.course.checking.Case`, or the case itself where its inputs
    cannot be copied (then no mutation check is possible)."""
    try:
        return type(case)(copy.deepcopy(case.args), copy.deepcopy(case.kwargs))
    except Exception:  # noqa: BLE001 - inputs that cannot be copied are shared (no mutation check)
        return case


def one_line(e: BaseException) -> str:
    """``TypeError: the first line of the message`` (at most 200 characters of it)."""
    text = str(e).strip().splitlines()
    return f"{type(e).__name__}: {text[0][:200]}" if text else type(e).__name__
