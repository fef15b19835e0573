"""Fig. 8 / Table 4: Newton-Raphson success rate, iterations and time per initialiser and precision.

    python benchmarks/bench_newton_study.py [--n 4000] [--method newton|lm] [--checkpoint NAME=PATH ...]

Initialisers: the paper's ``torch.randn`` (seed 0) and the home pose, plus any checkpoint written by
``gspfk train`` (e.g. ``--checkpoint GCT-FKP=runs/gct-fkp/checkpoint.pt``). Test poses: Table 1,
seed 2024. Success = converged and within 1 mm / 1 deg of the ground truth. Paper, Table 4 (success at
1e-4): random 35.5%, MLP 79.8-82.7%, GCT-FKP 99.3%.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, machine  # noqa: E402

import gspfk  # noqa: E402
from gspfk.refine import newton_study  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--method", default="newton", choices=["newton", "lm"])
    ap.add_argument("--checkpoint", action="append", default=[], metavar="NAME=PATH")
    a = ap.parse_args(argv)
    geom = gspfk.GSPGeometry.paper()
    ds = gspfk.make_dataset(geom, a.n, seed=2024)
    inits = {"randn": "randn", "home": "home"}
    for item in a.checkpoint:
        name, _, path = item.partition("=")
        inits[name] = path
    rows = newton_study(geom, ds.leg_lengths_mm, ds.position_mm, ds.rotation, inits, method=a.method)
    table = [
        [r["init"], f"{r['tol_mm']:.0e}", f"{r['success_pct']:.1f}", f"{r['other_branch_pct']:.1f}",
         f"{r['not_converged_pct']:.1f}", f"{r['mean_iterations']:.2f}", f"{r['solve_s'] * 1e3:.1f}"]
        for r in rows
    ]  # fmt: skip
    header = ["init", "tol mm", "success %", "other mode %", "no conv %", "iterations", "solve ms"]
    emit({"benchmark": "newton_study", "n": a.n, "method": a.method, "rows": rows, "machine": machine()}, table, header)


if __name__ == "__main__":
    main()
