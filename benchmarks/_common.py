"""Shared helpers for the benchmark scripts: timing, machine description, table + JSON output."""

from __future__ import annotations

import contextlib
import json
import multiprocessing as mp
import os
import statistics
import time
from pathlib import Path

import torch
import torch.utils.benchmark as tbench

from gspfk.settings import machine  # noqa: F401  (re-exported for the benchmark scripts)

RESULTS = Path(__file__).resolve().parent / "results"


def timeit(fn, repeats: int = 5, warmup: int = 1) -> dict:
    """Median and min wall time of ``fn()`` in seconds over ``repeats`` single calls.

    ``torch.utils.benchmark.Timer`` does the timing (it synchronises CUDA around each call). It is
    given the process's own thread count: its default of one thread would hide the very thread
    effects the solver benchmarks measure. Single calls rather than ``blocked_autorange`` because a
    call here takes from 50 us to 0.5 s and the spread between calls is part of the result.
    """
    timer = tbench.Timer(stmt="fn()", globals={"fn": fn}, num_threads=torch.get_num_threads())
    for _ in range(warmup):
        fn()
    ts = [timer.timeit(1).times[0] for _ in range(repeats)]
    return {"median_s": statistics.median(ts), "min_s": min(ts), "repeats": repeats}


def timeit_interleaved(fns: dict, repeats: int = 5, warmup: int = 1) -> dict:
    """:func:`timeit` of several calls taken in turns, ``{name: {"median_s", "min_s", "times_s",
    "repeats"}}``: round r times each ``fns[name]()`` once, starting one later each round, so that
    each sees the same phases of a machine whose speed drifts (the 2-core VM's does, by 2x within a
    minute): their ratio is then what changed, not when it was measured."""
    threads = torch.get_num_threads()
    timers = {k: tbench.Timer(stmt="fn()", globals={"fn": f}, num_threads=threads) for k, f in fns.items()}
    names = list(fns)
    for _ in range(warmup):
        for f in fns.values():
            f()
    ts = {k: [] for k in names}
    for r in range(repeats):
        for k in names[r % len(names) :] + names[: r % len(names)]:
            ts[k].append(timers[k].timeit(1).times[0])
    return {k: {"median_s": statistics.median(v), "min_s": min(v), "times_s": v, "repeats": repeats}
            for k, v in ts.items()}  # fmt: skip


def just_outside_table1(n: int, seed: int = 11):
    """``n`` poses of a box 20% larger than Table 1's (60 mm, 36 deg) that lie outside Table 1's
    (drawn ``4 n``, seeded, the first ``n`` outside kept): the "just outside" poses of ``bench_fk``
    and ``bench_versions``."""
    import gspfk

    big = gspfk.WorkspaceBox(1.2 * gspfk.TABLE1_BOX.position_range_mm, 1.2 * gspfk.TABLE1_BOX.angle_range_deg)
    wide = gspfk.sample_poses(4 * n, generator=torch.Generator().manual_seed(seed), box=big)
    out = ~gspfk.TABLE1_BOX.contains(wide.position_mm, wide.rotation)
    return type(wide)(*(t[out][:n] for t in wide))


def add_output_argument(ap, name: str) -> None:
    ap.add_argument(
        "--out-json",
        default=str(RESULTS / f"{name}.json"),
        help=f"where to write the JSON record (default benchmarks/results/{name}.json; '-' for none)",
    )


def plain_table(rows: list[list], header: list[str]) -> str:
    """``header`` and ``rows`` as left-aligned columns two spaces apart, one line each."""
    widths = [max(len(str(h)), *(len(str(r[i])) for r in rows)) for i, h in enumerate(header)] if rows else []
    return "\n".join("  ".join(str(c).ljust(w) for c, w in zip(r, widths, strict=True)) for r in [header, *rows])


def emit(result: dict, rows: list[list], header: list[str], out_json: str | None = None) -> None:
    """Print a plain table and the JSON document (last line), and write the JSON to ``out_json``."""
    print(plain_table(rows, header))
    text = json.dumps(result)
    print(text)
    if out_json and out_json != "-":
        path = Path(out_json)
        path.parent.mkdir(parents=True, exist_ok=True)
        from gspfk.data import atomic_write  # (a temporary file no planted link can redirect)

        atomic_write(path, json.dumps(result, indent=1) + "\n")


def write_table(rows: list[list], header: list[str], out_txt: str | None) -> None:
    """The plain table to ``out_txt`` as well (``None`` or ``'-'``: nowhere)."""
    if out_txt and out_txt != "-":
        Path(out_txt).parent.mkdir(parents=True, exist_ok=True)
        Path(out_txt).write_text(plain_table(rows, header) + "\n")


def _spin(stop) -> None:
    x = 0
    while not stop.is_set():
        for i in range(10_000):
            x += i * i


@contextlib.contextmanager
def machine_condition(condition: str):
    """``"quiet"``: nothing; ``"busy"``: a process that keeps one core busy for the duration (what a
    laptop running anything else looks like to a 2-thread solve)."""
    if condition == "quiet":
        yield
        return
    if condition != "busy":
        raise ValueError(f"condition must be 'quiet' or 'busy', got {condition!r}")
    stop = mp.Event()
    proc = mp.Process(target=_spin, args=(stop,), daemon=True)
    proc.start()
    time.sleep(0.5)
    try:
        yield
    finally:
        stop.set()
        proc.join(timeout=5)


@contextlib.contextmanager
def environment(name: str, value: str):
    """Set an environment variable inside the block (``GSPFK_NO_NUMBA=1``: the torch Newton loop)."""
    old = os.environ.get(name)
    os.environ[name] = value
    try:
        yield
    finally:
        if old is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = old
