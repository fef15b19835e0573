"""The training recipe against the paper's plain Adam, part by part, at one budget (Fig. 7 on a time axis).

    python -m benchmarks.bench_recipe [--model gct-fkp] [--n-total 40000] [--epochs 6] [--seed 0]

Every variant trains ``--model`` on the same poses for the same optimiser steps (batch 512) and is
evaluated on 20,000 fresh Table 1 poses (seed 2024). The variants, each one change from the one
before (except ``+muon``):

* ``paper``: Adam, constant lr 1e-3 (section 4.3), no clipping;
* ``+adamw-onecycle``: AdamW (weight decay 1e-5) with one-cycle to 2e-3 (warm-up 10%, cosine);
* ``+clip``: gradient clipping at norm 1: the ``laptop`` recipe (``standardize`` does nothing for
  GCT-FKP, whose scaling is fixed; it matters for ``resmlp``);
* ``+ema``: an exponential moving average of the weights (decay 0.99, ~100 steps), evaluated
  instead of the last iterate (``TrainConfig.ema_decay``);
* ``+muon``: instead of ``+ema``, Muon on the 2-D weights with both sides >= 32 (attention and
  decoder Linear layers; the SemGConv weights are 3-D and stay on AdamW), the strong model's
  optimiser (``benchmarks/bench_strong.py``).

Writes ``benchmarks/results/recipe.json`` and ``recipe.png`` (test accuracy after every epoch against
training wall time). Budget-bound: a short run says which parts help early, not at 800 epochs.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from gspfk.learning.train import TrainConfig, train
from gspfk.paper import TEST_SEED, table3_row

from ._common import RESULTS, add_output_argument, emit, machine

VARIANTS = {
    "paper": dict(optimizer="adam", lr=1e-3, schedule="constant", grad_clip=None, weight_decay=0.0),
    "+adamw-onecycle": dict(optimizer="adamw", lr=2e-3, schedule="onecycle", grad_clip=None, weight_decay=1e-5),
    "+clip": dict(optimizer="adamw", lr=2e-3, schedule="onecycle", grad_clip=1.0, weight_decay=1e-5),
    "+ema": dict(optimizer="adamw", lr=2e-3, schedule="onecycle", grad_clip=1.0, weight_decay=1e-5, ema_decay=0.99),
    "+muon": dict(optimizer="muon", lr=2e-3, schedule="onecycle", grad_clip=1.0, weight_decay=1e-5),
}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--model", default="gct-fkp")
    ap.add_argument("--n-total", type=int, default=40_000)
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--n-test", type=int, default=20_000)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--plot", default=str(RESULTS / "recipe.png"), help="figure path ('-' for none)")
    add_output_argument(ap, "recipe")
    a = ap.parse_args(argv)
    runs = {}
    for name, parts in VARIANTS.items():
        config = TrainConfig(
            model=a.model, n_total=a.n_total, epochs=a.epochs, batch_size=512, n_eval=2_000, seed=a.seed,
            beta=50.0, **parts,
        )  # fmt: skip
        result = train(config, None, progress=False)
        runs[name] = {
            "parts": parts,
            "metrics": table3_row(result.model, n=a.n_test, seed=TEST_SEED),
            "train_wall_s": sum(r["epoch_s"] for r in result.history),
            "history": [
                {k: r[k] for k in ("epoch", "wall_s", "trans_median_mm", "rot_median_deg", "trans_acc_1mm")}
                for r in result.history
            ],
        }
    res = {
        "benchmark": "recipe",
        "model": a.model,
        "n_total": a.n_total,
        "epochs": a.epochs,
        "batch_size": 512,
        "seed": a.seed,
        "machine": machine(),
        "runs": runs,
    }
    rows = [
        [n, f"{r['train_wall_s'] / 60:.1f}", f"{r['metrics']['trans_median_mm']:.2f}",
         f"{r['metrics']['trans_acc_1mm']:.1f}", f"{r['metrics']['rot_median_deg']:.2f}"]
        for n, r in runs.items()
    ]  # fmt: skip
    if a.plot != "-":
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 3.6))
        for n, r in runs.items():
            t = [h["wall_s"] / 60 for h in r["history"]]
            axes[0].plot(t, [h["trans_median_mm"] for h in r["history"]], marker="o", label=n)
            axes[1].plot(t, [h["rot_median_deg"] for h in r["history"]], marker="o", label=n)
        for ax, lab in zip(axes, ("translation median, per axis (mm)", "rotation median (deg)"), strict=True):
            ax.set(xlabel="training wall time (min, 2 CPU cores)", ylabel=lab, yscale="log")
            ax.grid(alpha=0.3, which="both")
            ax.legend(fontsize=8)
        fig.suptitle(f"{a.model}: the recipe against plain Adam, {a.epochs} epochs of {int(0.8 * a.n_total):,} poses")
        fig.tight_layout()
        Path(a.plot).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(a.plot, dpi=110)
    emit(res, rows, ["variant", "train min", "trans Md mm", "< 1 mm %", "rot Md deg"], a.out_json)


if __name__ == "__main__":
    main()
