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
import torch  # noqa: E402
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
    from gspfk.refine import initial_poses
    from gspfk.train import load_checkpoint

    for item in a.checkpoint:
        name, _, path = item.partition("=")
        model, _ = load_checkpoint(path)  # loaded (and warmed up) outside the timed network call
        initial_poses(model, geom, ds.leg_lengths_mm[:8])
        inits[name] = model
    rows = newton_study(geom, ds.leg_lengths_mm, ds.position_mm, ds.rotation, inits, method=a.method)
    table = [
        [r["init"], f"{r['tol_mm']:.0e}", f"{r['success_pct']:.1f}", f"{r['other_branch_pct']:.1f}",
         f"{r['not_converged_pct']:.1f}", f"{r['mean_iterations']:.2f}", f"{r['solve_s'] * 1e3:.1f}"]
        for r in rows
    ]  # fmt: skip
    header = ["init", "tol mm", "success %", "other mode %", "no conv %", "iterations", "solve ms"]
    emit({"benchmark": "newton_study", "n": a.n, "method": a.method, "rows": rows, "machine": machine()}, table, header)
    print()
    print(table4(rows, inits))
    print()
    print(table5(rows, a.n))


# Table 4 of the paper: params, network ms @4000, us/pose, NR ms at 1e-1/1e-2/1e-3/1e-4, E-trans, E-rot, success %
PAPER_TABLE4 = [
    ("Random (paper)", "-", "-", "-", "28.6/50.1/68.4/96.2", "-", "-", "35.5"),
    ("MLP 1-layer (paper)", "0.10M", "20.1", "5.0", "17.5/25.8/35.6/58.7", "5.3", "6.3", "79.8"),
    ("GCT-FKP small (paper)", "0.29M", "235.3", "63.3", "6.9/14.1/21.6/29.9", "1.5", "0.58", "98.5"),
    ("GCT-FKP (paper)", "0.52M", "382.2", "95.5", "6.1/13.4/19.2/26.7", "1.1", "0.52", "99.3"),
]


PAPER_TABLE5 = [
    ("NR (paper)", "89.5 s", "41.2"),
    ("MLP+NR (paper)", "63.2 s", "89.7"),
    ("Ours+NR (paper)", "18.3 s", "100.0"),
]


def table5(rows, n) -> str:
    """Table 5's runtime for the whole batch (network + NR at the tightest precision) and success."""
    tight = min(r["tol_mm"] for r in rows)
    lines = [f"{'method (+NR @' + format(tight, '.0e') + ')':<24} {'poses':>6} {'runtime':>10} {'success %':>10}"]
    for r in rows:
        if r["tol_mm"] == tight:
            lines.append(
                f"{r['init']:<24} {n:>6} {(r['init_s'] + r['solve_s']) * 1e3:>8.1f} ms {r['success_pct']:>10.1f}"
            )
    for name, rt, succ in PAPER_TABLE5:
        lines.append(f"{name:<24} {4000:>6} {rt:>10} {succ:>10}")
    return "\n".join(lines)


def table4(rows, inits) -> str:
    """Table 4's columns for our initialisers, then the paper's rows. Our NR times are per pose
    (batched solve time / n), like the paper's per-pose averages; our network time is for the whole
    test set through ``predict`` (batch 4000)."""
    from gspfk.nn import count_parameters

    lines = [
        f"{'method':<24} {'params':>7} {'net ms':>8} {'us/pose':>8} {'NR ms/pose @1e-1/-2/-3/-4':>30} "
        f"{'E-trans':>8} {'E-rot':>7} {'succ %':>7}"
    ]
    for name, init in inits.items():
        rr = [r for r in rows if r["init"] == name]
        params = "-"
        if isinstance(init, torch.nn.Module):
            params = f"{count_parameters(init) / 1e6:.2f}M"
        net = rr[0]["init_s"] * 1e3 if params != "-" else None
        nr = "/".join(f"{r['solve_s'] / r['n'] * 1e3:.3f}" for r in rr)
        net_s = f"{net:.1f}" if net else "-"
        per_pose = f"{net * 1e3 / rr[0]['n']:.1f}" if net else "-"
        lines.append(
            f"{name:<24} {params:>7} {net_s:>8} {per_pose:>8} {nr:>30} "
            f"{rr[0]['init_e_trans_mm']:8.2f} {rr[0]['init_e_rot_deg']:7.2f} {rr[-1]['success_pct']:7.1f}"
        )
    for p in PAPER_TABLE4:
        lines.append(f"{p[0]:<24} {p[1]:>7} {p[2]:>8} {p[3]:>8} {p[4]:>30} {p[5]:>8} {p[6]:>7} {p[7]:>7}")
    return "\n".join(lines)


if __name__ == "__main__":
    main()
