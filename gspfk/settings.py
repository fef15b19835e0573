"""Process-wide switches read from the environment, in one place: no other gspfk module reads
``os.environ`` (torchrun's ``WORLD_SIZE``, ``RANK`` and ``LOCAL_RANK`` are listed too, for :func:`env_int`).

Every switch is listed in :data:`ENVIRONMENT` and parsed by one of three readers, each reading the
environment anew on every call:

* :func:`env_flag` for on/off switches: off where unset, empty, ``0``, ``false``, ``no`` or
  ``off`` (any case, surrounding spaces ignored), on for any other value;
* :func:`env_path` for folders; :func:`env_int` for integers; :func:`env_float` for numbers.

The switches:

* ``GSPFK_FAST``: fast mode for tests, notebooks under nbval and the book build. ``conftest.py``
  sets it; notebooks read :data:`gspfk.FAST` and take their small and full configurations from the
  trainer's presets (``"fast"`` and ``"cpu"``). :func:`fast_mode`.
* ``GSPFK_NO_NUMBA``: run the torch Newton loop instead of the compiled kernel of
  :mod:`gspfk.newton.kernel` (:func:`numba_disabled`); ``GSPFK_NO_NUMBA=0`` or ``=false`` keeps the
  kernel.
* ``GSPFK_CACHE``: the folder of the dataset cache, ``~/.cache/gspfk`` when unset
  (:func:`cache_dir`).
* ``GSPFK_CHECK_TIME_LIMIT_S``: the wall-clock limit of one exercise check, seconds (the course's
  checkers, :mod:`gspfk.course.running`; :func:`env_float`).
"""

from __future__ import annotations

import os
import platform
from pathlib import Path

__all__ = [
    "ENVIRONMENT",
    "THREADS_PER_CORE",
    "FAST",
    "cache_dir",
    "env_flag",
    "env_float",
    "env_int",
    "env_path",
    "fast_mode",
    "flush_denormal",
    "flush_denormal_enabled",
    "BUSY_CORE_SHARE",
    "default_threads",
    "free_cores",
    "intra_op_threads",
    "pick_threads",
    "machine",
    "max_threads",
    "usable_cores",
    "numba_disabled",
]

#: Every environment variable gspfk reads, with what it does.
ENVIRONMENT = {
    "GSPFK_FAST": "fast mode (tests, notebooks, book): small data, short runs",
    "GSPFK_NO_NUMBA": "run the torch Newton loop instead of the compiled numba kernel",
    "GSPFK_CACHE": "folder of the dataset cache (default ~/.cache/gspfk)",
    "GSPFK_CHECK_TIME_LIMIT_S": "wall-clock limit of one exercise check in the course, seconds (default 30)",
    "GSPFK_THREADS": "torch threads of gspfk train and reproduce where --threads is not given (default: the "
    "cores free at start, settings.default_threads); the test suite pins it, as thread counts change float bits",
    "WORLD_SIZE": "torchrun: number of processes",
    "RANK": "torchrun: this process's rank (only rank 0 writes and locks the output folder)",
    "LOCAL_RANK": "torchrun: this process's GPU",
}

_FALSE = ("", "0", "false", "no", "off")


def _known(name: str) -> str:
    if name not in ENVIRONMENT:
        raise KeyError(f"{name!r} is not a gspfk environment switch; known: {', '.join(ENVIRONMENT)}")
    return name


def env_flag(name: str) -> bool:
    """An on/off switch from the environment: False where unset or ``""``, ``0``, ``false``, ``no``,
    ``off`` (any case), True otherwise.

    Raises:
        KeyError: ``name`` is not in :data:`ENVIRONMENT` (a misspelt switch is a bug, not "off").
    """
    return os.environ.get(_known(name), "").strip().lower() not in _FALSE


def env_path(name: str, default: str | os.PathLike | None = None) -> Path | None:
    """A folder or file from the environment (``~`` expanded), ``default`` where unset or empty."""
    value = os.environ.get(_known(name), "").strip()
    if not value:
        return None if default is None else Path(default)
    return Path(value).expanduser()


def env_int(name: str, default: int) -> int:
    """An integer from the environment, ``default`` where unset or empty.

    Raises:
        ValueError: a value that is not an integer.
    """
    value = os.environ.get(_known(name), "").strip()
    if not value:
        return default
    try:
        return int(value)
    except ValueError:
        raise ValueError(f"{name}={value!r} must be an integer") from None


def env_float(name: str, default: float) -> float:
    """A number from the environment, ``default`` where unset or empty.

    Raises:
        ValueError: a value that is not a number.
    """
    value = os.environ.get(_known(name), "").strip()
    if not value:
        return default
    try:
        return float(value)
    except ValueError:
        raise ValueError(f"{name}={value!r} must be a number") from None


def fast_mode() -> bool:
    """``GSPFK_FAST`` (:func:`env_flag`); read anew on every call."""
    return env_flag("GSPFK_FAST")


def numba_disabled() -> bool:
    """``GSPFK_NO_NUMBA`` (:func:`env_flag`): the compiled Newton kernel is switched off."""
    return env_flag("GSPFK_NO_NUMBA")


def cache_dir() -> Path:
    """``GSPFK_CACHE`` (:func:`env_path`), or ``~/.cache/gspfk``."""
    return env_path("GSPFK_CACHE", Path.home() / ".cache" / "gspfk")


#: :func:`fast_mode` at import time.
FAST: bool = fast_mode()


def machine() -> dict:
    """The machine a result was measured on: CPU model, cores, torch threads and version, GPU."""
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "python": platform.python_version(),
    }


#: ``threads`` may ask for at most this many threads per core (:func:`max_threads`): more only
#: oversubscribes the CPU, and a million threads exhausts memory or aborts the interpreter.
THREADS_PER_CORE = 4


def max_threads() -> int:
    """The most intra-op threads gspfk sets: :data:`THREADS_PER_CORE` per core of this machine."""
    return THREADS_PER_CORE * (os.cpu_count() or 1)


#: :func:`free_cores` counts a core busy when other processes used this share of it over the sample.
BUSY_CORE_SHARE = 0.5


def usable_cores() -> int:
    """The cores this process may run on (its CPU affinity; ``os.cpu_count()`` where that is unknown)."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def _cpu_times() -> tuple[float, float] | None:
    """(busy, total) jiffies of all CPUs from ``/proc/stat``, or ``None`` where it cannot be read."""
    try:
        with open("/proc/stat") as f:
            fields = [float(v) for v in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0.0)  # idle + iowait
    return sum(fields) - idle, sum(fields)


def free_cores(sample_s: float = 0.25) -> int:
    """How many of the cores this process may use the other processes leave free right now (>= 1):
    the cores less the busy share of all CPUs over a ``sample_s`` sample of ``/proc/stat`` (this
    process sleeps meanwhile, so the load is others'), rounded so that a core
    :data:`BUSY_CORE_SHARE` busy counts as busy; the 1-minute load average where ``/proc/stat`` is
    missing; all cores where neither is."""
    import time

    cores = usable_cores()
    first = _cpu_times()
    if first is not None:
        time.sleep(sample_s)
        second = _cpu_times()
        total = second[1] - first[1] if second else 0.0
        if total > 0:
            busy_cores = (second[0] - first[0]) / total * (os.cpu_count() or cores)
            return max(1, min(cores, cores - int(busy_cores + (1 - BUSY_CORE_SHARE))))
    try:
        return max(1, min(cores, cores - int(os.getloadavg()[0] + (1 - BUSY_CORE_SHARE))))
    except (AttributeError, OSError):
        return cores


def default_threads() -> int:
    """The intra-op threads a long job (``gspfk train``, ``gspfk reproduce``) takes when none are
    asked for: ``$GSPFK_THREADS`` where set, else torch's default (one per core) on a quiet machine
    and the free cores (:func:`free_cores`) where other processes keep some busy. Small-batch steps
    beside a busy core spend more time in OpenMP's spin-waiting than computing
    (``python -m benchmarks.bench_threads``)."""
    import torch

    pinned = env_int("GSPFK_THREADS", 0)
    if pinned < 0:
        raise ValueError(f"GSPFK_THREADS={pinned} must be an integer >= 1 (or unset: the free cores)")
    if pinned:
        return min(pinned, max_threads())
    return max(1, min(torch.get_num_threads(), free_cores()))


class intra_op_threads:
    """``with intra_op_threads(n):`` torch's intra-op thread count is ``n`` inside (a process-wide
    setting, restored on exit; ``None`` leaves it alone). On a machine whose cores are busy, fewer
    threads than cores avoid OpenMP's spin-waiting (the measurements are on the book's results pages,
    ``python -m benchmarks.bench_fk``). A class, not a generator context manager: it sits on the single-pose path."""

    __slots__ = ("n", "old")

    def __init__(self, n: int | None):
        # (at most max_threads(): a million threads exhausts memory or aborts the interpreter)
        # (n == 1 first: the one-pose FK path enters this on every call, and os.cpu_count() is a syscall)
        if n is not None and (isinstance(n, bool) or not isinstance(n, int) or not (n == 1 or 1 <= n <= max_threads())):
            raise ValueError(
                f"threads must be None or an integer in [1, {max_threads()}] ({THREADS_PER_CORE} per core of the "
                f"{os.cpu_count()} here, gspfk.settings.THREADS_PER_CORE), got {n!r}"
            )
        self.n = n

    def __enter__(self):
        import torch

        self.old = torch.get_num_threads()
        if self.n is None:
            self.n = self.old
        if self.n != self.old:
            torch.set_num_threads(self.n)

    def __exit__(self, *exc):
        import torch

        if self.n != self.old:
            torch.set_num_threads(self.old)


def flush_denormal_enabled() -> bool:
    """Whether subnormal floats are flushed to zero now, on the calling thread and on every thread of
    torch's intra-op pool (``torch.set_flush_denormal`` has no getter). Reads the bits of a subnormal
    float32 tensor times one, computed by all of torch's threads: zero where they flush."""
    import numpy as np
    import torch

    n = 65_536 * max(2, torch.get_num_threads())  # (torch splits elementwise work in 32k pieces)
    subnormal = torch.from_numpy(np.ones(n, dtype=np.uint32).view(np.float32))  # 1.4e-45, made bitwise
    return not bool((subnormal * 1.0).view(torch.int32).any())


def _on_every_thread(fn) -> None:
    """Run ``fn()`` on the calling thread and on every thread of torch's OpenMP pool.

    CPU flags such as flush-to-zero belong to a thread, and ``torch.set_flush_denormal`` sets the
    calling thread's only: the pool's threads keep the flags they were created with (a pool made
    before flushing was switched on kept doing half of every 2-thread operation on subnormals at
    the slow speed). This runs one OpenMP parallel region, through the OpenMP runtime torch loaded
    (``GOMP_parallel``: GNU libgomp, and the LLVM and Intel runtimes' compatible entry point), whose
    threads each call ``fn``. Where no such runtime is found (a torch without OpenMP, or no
    ``/proc/self/maps``), only the calling thread runs it.
    """
    import ctypes
    import re

    import torch

    fn()
    if torch.get_num_threads() < 2:
        return
    try:
        with open("/proc/self/maps") as f:
            maps = f.read()
    except OSError:
        return
    found = re.findall(r"(/\S*/lib(?:gomp|iomp5|omp)[^/\s]*\.so[^/\s]*)", maps)
    if not found:
        return
    # torch's own runtime first (in torch/lib or torch.libs): another library may have loaded a
    # second one (numba's OpenMP threading layer does), whose pool is not torch's
    home = os.path.dirname(torch.__file__)
    path = min(dict.fromkeys(found), key=lambda p: not p.startswith(home))
    parallel = getattr(ctypes.CDLL(path), "GOMP_parallel", None)
    if parallel is None:
        return
    callback = ctypes.CFUNCTYPE(None, ctypes.c_void_p)(lambda _: fn())
    parallel.argtypes = [type(callback), ctypes.c_void_p, ctypes.c_uint, ctypes.c_uint]
    parallel.restype = None
    parallel(callback, None, torch.get_num_threads(), 0)  # (ctypes releases the GIL meanwhile)


class flush_denormal:
    """``with flush_denormal():`` subnormal floats are flushed to zero inside, on the calling thread and
    on torch's intra-op threads (``torch.set_flush_denormal`` on each, through one OpenMP parallel region;
    process-wide CPU settings, restored on exit).

    Why the trainers need it: late in a one-cycle run the optimiser state fills with subnormal
    floats, and every operation that touches them takes the CPU's slow path, so the epochs of a run
    grow slower as it converges (the book's page on the recipe searches has the measured run).
    Flushing changes values below 1.2e-38 only. Does nothing where the CPU cannot flush
    (``torch.set_flush_denormal`` returns ``False``)."""

    __slots__ = ("old",)

    def __enter__(self):
        import torch

        self.old = flush_denormal_enabled()
        _on_every_thread(lambda: torch.set_flush_denormal(True))
        return self

    def __exit__(self, *exc):
        import torch

        _on_every_thread(lambda: torch.set_flush_denormal(self.old))


def pick_threads(threads: int | None) -> tuple[int | None, str | None]:
    """``(threads, note)``: ``threads`` as asked, or where it is ``None`` :func:`default_threads`,
    with a one-line note to show when that is fewer than torch's default (else ``None``)."""
    if threads is not None:
        return threads, None
    import torch

    n, full = default_threads(), torch.get_num_threads()
    busy = f"other processes keep {full - n} of {full} cores busy: {n} thread(s) (--threads overrides)"
    return n, busy if n < full else None
