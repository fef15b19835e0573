"""GCT-FKP's learning rate and batch size at a short, equal number of poses: the sweep that chose the
15-minute recipe of the shipped ``gct-fkp`` (``tools/make_pretrained.py``).

    python -m benchmarks.bench_gct_budget [--jobs 2] [--only NAME ...] [--report-only]

Every variant trains the faithful ``gct-fkp`` with the ``laptop`` preset and Muon
(:class:`gspfk.learning.optim.MuonWithAdamW`), seed 0 (two variants change one of these: ``OVERRIDES``),
for 2 epochs of 125,000 poses (250,000 poses seen, about a third of what 15 minutes hold on the
2-core machine) and is evaluated after each epoch on the run's 20,000 held-out poses. Variants
differ in the one-cycle peak ``lr``, the batch size and beta (the rotation weight of eq. (19));
one gives Muon the graph convolutions' weights too, and one repeats the batch-128 recipe with
seed 1 (the noise between seeds). The result is a count of poses, not of seconds: every run takes
one thread, ``--jobs`` of them run side by side, and the metrics do not depend on the load.

Each finished variant writes ``benchmarks/results/gct_budget/NAME.json`` (the run itself lives in
``runs/gct_budget/NAME`` and resumes); the report (``gct_budget.json``, ``gct_budget.txt``,
``gct_budget.png``) is made from those files. Budget-bound: it ranks the settings at a third of the
budget; the shipped run's own log says what the full budget gives.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

from ._common import RESULTS, emit, machine, plain_table

#: name -> (peak lr, batch size, beta); the laptop preset's AdamW at 2e-3 is the reference the
#: recipe benchmark (``bench_recipe``) already has at 378 steps
VARIANTS = {
    "muon2e3": (2e-3, 512, 50.0),
    "muon5e3": (5e-3, 512, 50.0),
    "muon1e2": (1e-2, 512, 50.0),
    "muon2e2": (2e-2, 512, 50.0),
    "muon5e3b256": (5e-3, 256, 50.0),
    "muon1e2b256": (1e-2, 256, 50.0),
    "muon1e2b256beta20": (1e-2, 256, 20.0),
    "muon1e2b128": (1e-2, 128, 50.0),
    "muon2e2b128": (2e-2, 128, 50.0),
    "muon1e2b64": (1e-2, 64, 50.0),
    # Muon on the graph convolutions' per-term weights too (optimizer="muon-stacked")
    "muon1e2b128stacked": (1e-2, 128, 50.0),
    # the batch-128 recipe again with another seed (weights and shuffles): the sweep's noise
    "muon1e2b128seed1": (1e-2, 128, 50.0),
}
#: the variants' other settings, beside (lr, batch, beta): every other one trains with
#: optimizer="muon" and seed 0
OVERRIDES = {"muon1e2b128stacked": {"optimizer": "muon-stacked"}, "muon1e2b128seed1": {"seed": 1}}
N_TRAIN, EPOCHS = 125_000, 2
OUT = RESULTS / "gct_budget"
KEYS = ("epoch", "epoch_s", "trans_median_mm", "trans_acc_1mm", "rot_median_deg", "rot_acc_1deg")


def config(name: str, n_train: int = N_TRAIN, epochs: int = EPOCHS, n_total: int = 500_000):
    """The variant's :class:`gspfk.learning.train.TrainConfig` (the defaults are the committed sweep's)."""
    from gspfk.learning.train import TrainConfig

    lr, batch, beta = VARIANTS[name]
    return TrainConfig.preset(
        "laptop", **{"model": "gct-fkp", "optimizer": "muon", "seed": 0, **OVERRIDES.get(name, {})}, lr=lr,
        batch_size=batch, beta=beta, n_train=n_train, epochs=epochs, n_total=n_total, n_eval=min(20_000, n_total // 5),
    )  # fmt: skip


def run_one(name: str, runs: Path, out: Path, **sizes) -> None:
    """Train one variant on one thread and write its record into ``out``."""
    import dataclasses

    from gspfk.data import atomic_write
    from gspfk.learning.train import train

    c = config(name, **sizes)
    result = train(c, runs / name, progress=False, threads=1)
    record = {
        "name": name,
        "config": dataclasses.asdict(c),
        "machine": {**machine(), "torch_threads": 1},
        "history": [{k: row[k] for k in KEYS} for row in result.history],
    }
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / f"{name}.json", lambda p: p.write_text(json.dumps(record, indent=1) + "\n"))


def report(out: Path, plot: str | None, out_json: str) -> None:
    from gspfk.data import atomic_write

    recs = {n: json.loads((out / f"{n}.json").read_text()) for n in VARIANTS if (out / f"{n}.json").exists()}
    if not recs:
        raise SystemExit(f"no variant has a record in {out}: run without --report-only first")
    rows = []
    for n, r in recs.items():
        last = r["history"][-1]
        lr, batch, beta = VARIANTS[n]
        rows.append([n, f"{lr:g}", batch, f"{beta:g}", f"{last['trans_median_mm']:.3f}", f"{last['trans_acc_1mm']:.1f}",
                     f"{last['rot_median_deg']:.3f}", f"{last['rot_acc_1deg']:.1f}"])  # fmt: skip
    header = ["variant", "peak lr", "batch", "beta", "trans Md mm", "< 1 mm %", "rot Md deg", "< 1 deg %"]
    res = {"benchmark": "gct_budget", "variants": recs}
    emit(res, rows, header, out_json)
    if out_json != "-":  # the plain table beside the JSON
        atomic_write(Path(out_json).with_suffix(".txt"), lambda f: f.write_text(plain_table(rows, header) + "\n"))
    if plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        for n, r in recs.items():
            seen = [(h["epoch"] + 1) * r["config"]["n_train"] / 1e3 for h in r["history"]]
            axes[0].plot(seen, [h["trans_median_mm"] for h in r["history"]], marker="o", label=n)
            axes[1].plot(seen, [h["rot_median_deg"] for h in r["history"]], marker="o", label=n)
        for ax, lab, paper in zip(axes, ("translation median, per axis (mm)", "rotation median (deg)"), (0.47, 0.44),
                                  strict=True):  # fmt: skip
            ax.axhline(paper, color="k", ls="--", lw=1, label="paper (800 epochs)")
            ax.set(xlabel="training poses seen (thousands)", ylabel=lab, yscale="log")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=7)
        fig.suptitle("gct-fkp with Muon: peak learning rate, batch and beta at equal poses seen")
        fig.tight_layout()
        fig.savefig(plot, dpi=110)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--only", nargs="+", choices=sorted(VARIANTS), help="run these variants only")
    ap.add_argument("--jobs", type=int, default=2, help="variants trained side by side (one thread each)")
    ap.add_argument("--runs", default="runs/gct_budget", help="where the resumable runs live")
    ap.add_argument("--records", default=str(OUT), help="where each variant's record is written")
    ap.add_argument("--n-train", type=int, default=N_TRAIN, help="training poses per epoch")
    ap.add_argument("--epochs", type=int, default=EPOCHS)
    ap.add_argument("--n-total", type=int, default=500_000, help="poses generated (80%% train)")
    ap.add_argument("--report-only", action="store_true", help="only rebuild the report from the records")
    ap.add_argument("--one", help=argparse.SUPPRESS)  # a worker process: train this variant
    ap.add_argument("--plot", default=str(RESULTS / "gct_budget.png"), help="figure path ('-' for none)")
    ap.add_argument("--out-json", default=str(RESULTS / "gct_budget.json"))
    a = ap.parse_args(argv)
    if a.jobs < 1:
        ap.error("--jobs must be >= 1")
    out = Path(a.records)
    sizes = dict(n_train=a.n_train, epochs=a.epochs, n_total=a.n_total)
    if a.one:
        run_one(a.one, Path(a.runs), out, **sizes)
        return
    if not a.report_only:
        todo = [n for n in (a.only or VARIANTS) if not (out / f"{n}.json").exists()]
        cmd = [sys.executable, "-m", "benchmarks.bench_gct_budget", "--runs", a.runs, "--records", a.records]
        cmd += ["--n-train", str(a.n_train), "--epochs", str(a.epochs), "--n-total", str(a.n_total), "--one"]
        for i in range(0, len(todo), a.jobs):
            procs = [subprocess.Popen([*cmd, n]) for n in todo[i : i + a.jobs]]
            if any(p.wait() for p in procs):
                raise SystemExit("a variant failed (its run resumes when the command is run again)")
    report(out, None if a.plot == "-" else a.plot, a.out_json)


if __name__ == "__main__":
    main()
