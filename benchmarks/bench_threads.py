"""The long jobs' default thread count, quiet and beside a busy process (issue 32).

    python -m benchmarks.bench_threads [--epochs 2] [--n-total 40000] [--batch-size 512]

``gspfk train`` (the laptop recipe on the residual MLP, ``--epochs`` epochs of ``--n-total`` poses
at ``--batch-size``: small-batch steps, as the shipped recipes take) runs in a fresh process with
``--threads 1``, ``--threads 2`` and no ``--threads`` (the default,
:func:`gspfk.settings.default_threads`), first on a quiet machine and then beside a process that
keeps one core busy (:func:`benchmarks._common.machine_condition`). Each run's wall time is read
from its own per-epoch log (training only, data generation excluded; the dataset is cached by a
first run). The target: in either condition the default takes at most 1.25x the best explicit
count. Writes ``benchmarks/results/threads.json`` and ``threads.txt``.

``--reproduce``: instead, the README's main job, ``gspfk reproduce --out DIR`` (default threads,
``cpu`` preset, a fresh folder) beside one busy process, timed end to end
(``benchmarks/results/reproduce_busy.log``).
"""

from __future__ import annotations

import argparse
import csv
import os
import subprocess
import sys
import tempfile
from pathlib import Path

from ._common import RESULTS, add_output_argument, emit, machine, machine_condition, plain_table


def _train_s(out: Path, threads: int | None, args, cache: Path) -> float:
    cmd = [sys.executable, "-m", "gspfk", "train", "--model", "resmlp", "--preset", "laptop", "--quiet",
           "--epochs", str(args.epochs), "--n-total", str(args.n_total), "--batch-size", str(args.batch_size),
           "--n-eval", "0", "--seed", "0", "--out", str(out), "--cache-dir", str(cache), "--no-resume"]  # fmt: skip
    if threads is not None:
        cmd += ["--threads", str(threads)]
    env = {k: v for k, v in os.environ.items() if k != "GSPFK_THREADS"}  # (the default must choose)
    subprocess.run(cmd, check=True, env=env, stdout=subprocess.DEVNULL)
    with open(out / "metrics.csv") as f:
        rows = list(csv.DictReader(f))
    return sum(float(r["epoch_s"]) for r in rows)


def _reproduce_busy() -> None:
    import time

    env = {k: v for k, v in os.environ.items() if k not in ("GSPFK_THREADS", "GSPFK_FAST")}
    with tempfile.TemporaryDirectory() as tmp, machine_condition("busy"):
        t = time.perf_counter()
        subprocess.run([sys.executable, "-m", "gspfk", "reproduce", "--out", tmp, "--quiet"], check=True, env=env)
        print(f"gspfk reproduce --out DIR beside one busy process (default threads): {time.perf_counter() - t:.1f} s")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--epochs", type=int, default=2)
    ap.add_argument("--n-total", type=int, default=40_000)
    ap.add_argument("--batch-size", type=int, default=512)
    ap.add_argument("--out-txt", default=str(RESULTS / "threads.txt"), help="the table as text ('-': none)")
    ap.add_argument("--reproduce", action="store_true", help="time gspfk reproduce beside a busy process instead")
    add_output_argument(ap, "threads")
    args = ap.parse_args(argv)
    if args.reproduce:
        _reproduce_busy()
        return
    res = {"benchmark": "threads", "machine": machine(), "epochs": args.epochs, "n_total": args.n_total,
           "batch_size": args.batch_size, "records": {}}  # fmt: skip
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        _train_s(
            tmp / "warm",
            1,
            argparse.Namespace(epochs=1, n_total=args.n_total, batch_size=args.batch_size),
            tmp / "cache",
        )  # fmt: skip  (builds the cached dataset, warms the disk)
        for cond in ("quiet", "busy"):
            with machine_condition(cond):
                times = {name: _train_s(tmp / f"{cond}-{name}", t, args, tmp / "cache")
                         for name, t in (("1", 1), ("2", 2), ("default", None))}  # fmt: skip
            best = min(times["1"], times["2"])
            ratio = times["default"] / best
            res["records"][cond] = {**{f"threads_{k}_s": v for k, v in times.items()}, "default_over_best": ratio}
            rows.append([cond, f"{times['1']:.1f} s", f"{times['2']:.1f} s", f"{times['default']:.1f} s",
                         f"{ratio:.2f}x", "yes" if ratio <= 1.25 else "NO"])  # fmt: skip
    header = ["machine", "--threads 1", "--threads 2", "default", "default / best", "<= 1.25x"]
    emit(res, rows, header, args.out_json)
    if args.out_txt and args.out_txt != "-":
        Path(args.out_txt).write_text(plain_table(rows, header) + "\n")


if __name__ == "__main__":
    main()
