"""Fig. 8 / Tables 4-5: Newton-Raphson success rate, iterations and time per initialiser and precision.

    python -m benchmarks.bench_newton_study [--n 4000] [--method newton|lm] [--checkpoint NAME=PATH ...]

The protocol is :func:`gspfk.paper.newton_study`. Initialisers: the paper's ``torch.randn`` (seed 0)
and the home pose, plus any checkpoint written by ``gspfk train`` (e.g.
``--checkpoint gct-fkp=runs/gct-fkp/checkpoint.pt``). Test poses: Table 1, seed 2024. Success =
converged and within 1 mm / 1 deg of the ground truth. The paper's rows come from
``gspfk.paper.TABLE4`` and ``TABLE5``.
"""

from __future__ import annotations

import argparse

import gspfk
from gspfk.nn import count_parameters
from gspfk.paper import TEST_SEED, newton_study, table4_text, table5_text

from ._common import add_output_argument, emit, machine


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--method", default="newton", choices=["newton", "lm"])
    ap.add_argument("--checkpoint", action="append", default=[], metavar="NAME=PATH")
    add_output_argument(ap, "newton_study")
    a = ap.parse_args(argv)
    geom = gspfk.GSPGeometry.paper()
    ds = gspfk.make_dataset(geom, a.n, seed=TEST_SEED)
    inits = {"randn": "randn", "home": "home"}
    params_m = {"randn": None, "home": None}
    for item in a.checkpoint:
        name, _, path = item.partition("=")
        model = gspfk.load_model(path)
        model.predict(ds.leg_lengths_mm[:8])  # loaded and warmed up outside the timed network call
        inits[name] = model
        params_m[name] = count_parameters(model) / 1e6
    rows = newton_study(geom, ds.leg_lengths_mm, ds.position_mm, ds.rotation, inits, method=a.method)
    table = [
        [r["init"], f"{r['tol_mm']:.0e}", f"{r['success_pct']:.1f}", f"{r['other_mode_pct']:.1f}",
         f"{r['not_converged_pct']:.1f}", f"{r['mean_iterations']:.2f}", f"{r['solve_s'] * 1e3:.1f}"]
        for r in rows
    ]  # fmt: skip
    header = ["init", "tol mm", "success %", "other mode %", "no conv %", "iterations", "solve ms"]
    result = {"benchmark": "newton_study", "n": a.n, "method": a.method, "rows": rows, "machine": machine()}
    emit(result, table, header, a.out_json)
    print()
    print(table4_text(rows, params_m))
    print()
    print(table5_text(rows, a.n))


if __name__ == "__main__":
    main()
