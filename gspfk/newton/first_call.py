"""A one-line notice on stderr while a compiled kernel's first call runs long (numba compiling it).

numba compiles on first use and keeps the machine code in its disk cache, so a fresh environment
waits seconds once and later processes load the kernel in milliseconds. The wait is said, not
hidden: :func:`announced` wraps a kernel so that, if its first call is still running after
``after_s`` seconds, one line says what is being compiled and that it happens once::

    gspfk: compiling the Newton kernel of exact FK with numba, once (later runs load it from disk) ...

A cache hit returns before the timer fires and prints nothing.
"""

from __future__ import annotations

import contextlib
import sys
import threading

__all__ = ["announced", "cache_folder", "said_if_slow"]

#: seconds a first call may take before the notice is printed
NOTICE_AFTER_S = 1.0


@contextlib.contextmanager
def said_if_slow(what: str, *, after_s: float = NOTICE_AFTER_S, stream=None):
    """Print ``gspfk: <what> ...`` once if the block is still running after ``after_s`` seconds.

    The line is printed by a timer thread, which can run during a compile because numba's LLVM
    passes release the GIL; it goes to ``stream`` (default: ``sys.stderr`` at the time it fires).
    """

    def say():
        print(f"gspfk: {what} ...", file=stream or sys.stderr, flush=True)

    timer = threading.Timer(after_s, say)
    timer.daemon = True
    timer.start()
    try:
        yield
    finally:
        timer.cancel()


def announced(kernel, name: str, *, after_s: float = NOTICE_AFTER_S):
    """``kernel`` with its first call under :func:`said_if_slow` (``name``: what it is, for the
    notice); later calls go straight through."""
    what = f"compiling {name} with numba, once (later runs load it from disk)"
    pending = [True]

    def call(*args):
        if pending:
            pending.clear()
            with said_if_slow(what, after_s=after_s):
                return kernel(*args)
        return kernel(*args)

    call.__wrapped__ = kernel
    call.__doc__ = kernel.__doc__
    return call


def cache_folder(kernel) -> str | None:
    """The folder where numba keeps ``kernel``'s machine code (a compiled function, or one wrapped by
    :func:`announced`), ``None`` where it compiles in every process (no writable cache folder)."""
    cache = getattr(getattr(kernel, "__wrapped__", kernel), "_cache", None)  # (numba's dispatcher)
    return getattr(cache, "_cache_path", None)
