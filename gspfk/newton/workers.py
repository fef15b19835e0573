"""The worker threads of the compiled kernels (the Newton kernel and the modes' path tracker).

numba kernels that release the GIL run in chunks on a process-wide pool of Python threads, one per
core by default; ``forward_kinematics(threads=n)`` sets the count for its call (:class:`workers_for`).
Python threads over a GIL-free kernel do not spin-wait, so a core held by another process slows
only its share of the chunks.
"""

from __future__ import annotations

import contextvars
import functools
import threading
from concurrent.futures import ThreadPoolExecutor

from ..settings import usable_cores

__all__ = ["MIN_POSES_PER_WORKER", "kernel_workers", "run_chunks", "worker_pool", "workers_for"]


#: The fewest poses a worker thread gets. A batch of fewer than twice this runs on the calling
#: thread alone (waking a pool costs tens of microseconds; ``python -m benchmarks.bench_fk``).
MIN_POSES_PER_WORKER = 1024
#: The worker threads of a batched kernel call, ``None`` for one per core this process may use; set
#: by ``forward_kinematics(threads=n)`` for its call (:func:`workers_for`).
_WORKERS: contextvars.ContextVar[int | None] = contextvars.ContextVar("gspfk_kernel_workers", default=None)


def kernel_workers(n: int, per_worker: int = MIN_POSES_PER_WORKER) -> int:
    """Threads for a batch of ``n`` items: at most one per core (or the count a caller set with
    :func:`workers_for`), and at least ``per_worker`` items each (poses here; the homotopy's paths,
    ~20x dearer, pass their own). Python threads over a GIL-free kernel do not spin-wait, so a core
    held by another process slows only its share."""
    want = _WORKERS.get()
    if want is None:
        want = _cores()
    return max(1, min(want, n // per_worker))


class workers_for:
    """``with workers_for(n):`` batched kernel calls inside use at most ``n`` threads (``None``: one
    per core). A class, not a generator context manager: the one-pose path enters it on every call."""

    __slots__ = ("n", "token")

    def __init__(self, n: int | None):
        self.n = n

    def __enter__(self):
        self.token = _WORKERS.set(self.n)

    def __exit__(self, *exc):
        _WORKERS.reset(self.token)


#: (cached: kernel_workers runs on every batched call, and the affinity is a system call)
_cores = functools.cache(usable_cores)


@functools.cache
def worker_pool(workers: int) -> ThreadPoolExecutor:
    """The process's pool of ``workers`` threads for GIL-free kernels (made once per size: starting
    threads on every call would cost more than a small batch's solve)."""
    return ThreadPoolExecutor(workers, thread_name_prefix="gspfk-newton")


def run_chunks(run, bounds, workers: int) -> None:
    """``run(lo, hi)`` for each chunk ``bounds[i]:bounds[i + 1]``, on ``workers`` threads: the calling
    thread and ``workers - 1`` of the pool, each taking the next chunk as it finishes one. The caller
    works instead of waiting (one thread fewer to wake: 70 paths of the homotopy 5-10% faster), and
    a thread on a core held elsewhere takes fewer chunks. The first exception raised is re-raised."""
    lock, nxt = threading.Lock(), [0]
    n = len(bounds) - 1

    def loop():
        while True:
            with lock:
                i = nxt[0]
                nxt[0] += 1
            if i >= n:
                return
            run(int(bounds[i]), int(bounds[i + 1]))

    helpers = [worker_pool(workers - 1).submit(loop) for _ in range(workers - 1)] if workers > 1 else []
    try:
        loop()
    finally:
        with lock:  # (on an exception here, the helpers take no further chunk)
            if nxt[0] < n:
                nxt[0] = n
        for f in helpers:
            f.result()
