"""The compiled kernels' worker threads: the default exact path with one worker against its default.

    python -m benchmarks.bench_workers [--sizes 1024 2048 4000 16000] [--repeats 15]

``forward_kinematics(geom, legs, tol_mm=1e-9)`` on Table 1 poses (seed 12) from home, with box,
branch and ambiguity checks, float64: ``threads=1`` (one torch thread, one kernel worker) against
the default (one torch thread up to ``gspfk.solver.fk.SMALL_SOLVE_POSES`` poses, one kernel worker
per core, at least ``gspfk.newton.workers.MIN_POSES_PER_WORKER`` poses each), quiet and beside a
process that keeps one core busy (:func:`benchmarks._common.machine_condition`), the two
interleaved in one process. The question it answers (left open at stop 39): does a second worker
pay on two cores, and what does it cost beside a busy one? Writes ``benchmarks/results/workers.json``
and ``workers_cpu2.txt``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import torch

import gspfk
from gspfk.newton.workers import MIN_POSES_PER_WORKER, kernel_workers

from ._common import RESULTS, add_output_argument, emit, machine, machine_condition, plain_table, timeit


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--sizes", type=int, nargs="+", default=[1024, 2048, 4000, 16000])
    ap.add_argument("--repeats", type=int, default=15)
    ap.add_argument("--no-busy", action="store_true", help="the quiet machine only")
    ap.add_argument("--out-txt", default=str(RESULTS / "workers_cpu2.txt"), help="the table as text ('-': none)")
    add_output_argument(ap, "workers")
    a = ap.parse_args(argv)
    geom = gspfk.GSPGeometry.paper().to(dtype=torch.float64)
    res = {"benchmark": "workers", "machine": machine(), "min_poses_per_worker": MIN_POSES_PER_WORKER, "rows": []}
    rows = []
    for cond in ("quiet",) if a.no_busy else ("quiet", "busy"):
        with machine_condition(cond):
            time.sleep(0.5)  # (the busy process up to speed)
            for n in a.sizes:
                p = gspfk.sample_poses(n, generator=torch.Generator().manual_seed(12))
                legs = gspfk.inverse_kinematics(geom, p.position_mm, p.rotation)
                t = {}
                for _ in range(2):  # interleaved: one then the default, twice, the medians kept per setting
                    for name, threads in (("one_worker", 1), ("default", None)):

                        def solve(legs=legs, threads=threads):
                            return gspfk.forward_kinematics(geom, legs, tol_mm=1e-9, threads=threads)

                        r = timeit(solve, a.repeats)
                        t.setdefault(name, []).append(r["median_s"] * 1e3)
                one, default = min(t["one_worker"]), min(t["default"])
                rec = dict(condition=cond, n=n, workers_default=kernel_workers(n), one_worker_ms=one,
                           default_ms=default, default_over_one=default / one)  # fmt: skip
                res["rows"].append(rec)
                rows.append([f"{n} poses, {cond}", f"{one:.2f} ms", f"{default:.2f} ms ({kernel_workers(n)} workers)",
                             f"{default / one:.2f}x"])  # fmt: skip
    quiet = {r["n"]: r["default_ms"] for r in res["rows"] if r["condition"] == "quiet"}
    for r in res["rows"]:
        if r["condition"] == "busy":
            r["busy_over_quiet_default"] = r["default_ms"] / quiet[r["n"]]
    header = ["what (default exact FK, 1e-9 mm, from home)", "threads=1", "default", "default / threads=1"]
    emit(res, rows, header, a.out_json)
    if a.out_txt != "-":
        Path(a.out_txt).write_text(plain_table(rows, header) + "\n")


if __name__ == "__main__":
    main()
