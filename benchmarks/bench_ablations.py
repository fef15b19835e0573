"""Tables 6 and 7 at one equal budget, several seeds each: do the paper's claims hold? (issue 21, item 1)

    python -m benchmarks.bench_ablations [--epochs 4] [--seeds 0 1 2] [--models ...] [--threads 1]
    python -m benchmarks.bench_ablations --report-only   # aggregate the finished runs, train nothing

Every run trains one variant of GCT-FKP with the current best recipe (``bench_recipe``'s ``+muon``
row: Muon on the hidden matrices, AdamW on the rest, one-cycle to 2e-3, clipping at 1, weight decay
1e-5, batch 512, beta = 50) on the same 32,000 training poses (data seed 0) for the same number of
optimiser steps; ``--seeds`` change the initial weights and the batch order. Each run is evaluated
with the Table 3 metrics on 20,000 fresh Table 1 poses (the paper's test seed, 2024).

The budget is counted in optimiser steps, not wall time, so the result does not depend on what else
the machine runs. Resumable: each finished (model, seed) writes its own record to
``benchmarks/results/ablations/steps-N/MODEL-sSEED.json`` and is skipped on a rerun; an unfinished
run resumes from its per-epoch checkpoint in ``--work-dir``.

Writes the aggregate ``benchmarks/results/ablations.json`` (rows with ``model``, ``seed`` and
``metrics``; per-variant means with 95% t-intervals; the verdict on each of the paper's claims,
:data:`gspfk.report.ablations.CLAIMS`), ``ablations.txt`` (the table), ``ablations.png`` (the plot) and the
package copy ``gspfk/records/ablations.json`` that the course and ``gspfk reproduce`` read.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from gspfk.data import atomic_write
from gspfk.learning.metrics import TABLE3_KEYS
from gspfk.learning.train import TrainConfig, steps_per_epoch, train
from gspfk.paper import TABLE6, TABLE7, table3_row
from gspfk.report.ablations import TABLE6_MODELS, TABLE7_MODELS, evaluate_claims, summarize
from gspfk.version import __version__

from ._common import RESULTS, machine
from .bench_recipe import VARIANTS

RECIPE = dict(VARIANTS["+muon"], n_total=40_000, batch_size=512, beta=50.0, n_eval=2_000)
MODELS = tuple(dict.fromkeys(TABLE6_MODELS + TABLE7_MODELS))
TEST_SEED, N_TEST = 2024, 20_000
PACKAGE_COPY = Path(__file__).resolve().parents[1] / "gspfk" / "records" / "ablations.json"
HISTORY_KEYS = ("epoch", "train_loss", "wall_s", "trans_median_mm", "rot_median_deg", "trans_acc_1mm", "rot_acc_1deg")


def run_config(model: str, seed: int, epochs: int) -> TrainConfig:
    return TrainConfig(model=model, seed=seed, epochs=epochs, **RECIPE)


def run_one(model: str, seed: int, epochs: int, runs_dir: Path, work_dir: Path, threads: int) -> dict:
    """Train (or resume) one run and write its record; an existing record is returned untouched."""
    path = runs_dir / f"{model}-s{seed}.json"
    if path.is_file():
        return json.loads(path.read_text())
    config = run_config(model, seed, epochs)
    t0 = time.perf_counter()
    result = train(config, work_dir / f"{model}-s{seed}-e{epochs}", progress=False, threads=threads)
    n_train = config.n_train or config.dataset_spec().n_train
    rec = {
        "model": model,
        "seed": seed,
        "steps": steps_per_epoch(n_train, config.batch_size) * len(result.history),
        "epochs": len(result.history),
        "metrics": table3_row(result.model, n=N_TEST, seed=TEST_SEED),
        "train_wall_s": sum(r["epoch_s"] for r in result.history),
        "threads": threads,
        "history": [{k: r[k] for k in HISTORY_KEYS if k in r} for r in result.history],
        "config": config.as_dict(),
        "gspfk_version": __version__,
        "machine": machine(),
        "finished_s": time.perf_counter() - t0,
    }
    runs_dir.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda p: p.write_text(json.dumps(rec, indent=1) + "\n"))
    return rec


def _fmt(iv: dict, digits: int) -> str:
    return f"{iv['mean']:.{digits}f} +- {iv['half_width']:.{digits}f}"


def table_text(record: dict) -> str:
    """The table of means with 95% t-intervals, the paper's rows beside them, and the verdicts."""
    b = record["budget"]
    lines = [
        f"GCT-FKP ablations at an equal budget: {b['steps']} optimiser steps ({b['epochs']} epochs of "
        f"{b['n_train']:,} poses, batch {b['batch_size']}), recipe {record['recipe_name']}; "
        f"{N_TEST:,} fresh poses (seed {TEST_SEED}); mean +- 95% t half-width over seeds",
        "",
        f"{'model':24s} {'seeds':>5s} {'trans Md mm':>16s} {'< 1 mm %':>14s} {'rot Md deg':>16s} "
        f"{'< 1 deg %':>14s} {'paper Md mm / deg':>18s}",
    ]
    for name in MODELS:
        s = record["summary"].get(name)
        if s is None:
            continue
        p = {**TABLE7.get(name, {}), **TABLE6.get(name, {})}
        trans = f"{p['trans_median_mm']:.2f}" if "trans_median_mm" in p else "-"
        paper = f"{trans} / {p['rot_median_deg']:.2f}"
        lines.append(
            f"{name:24s} {s['trans_median_mm']['n']:5d} {_fmt(s['trans_median_mm'], 3):>16s} "
            f"{_fmt(s['trans_acc_1mm'], 1):>14s} {_fmt(s['rot_median_deg'], 3):>16s} "
            f"{_fmt(s['rot_acc_1deg'], 1):>14s} {paper:>18s}"
        )
    lines += ["", "The paper's claims (95% intervals of mean(better) - mean(worse): Welch, unpaired; paired by seed):"]
    for v in record["verdicts"]:
        paired = (f"paired [{v['paired_lo']:+.3f}, {v['paired_hi']:+.3f}]: {v['paired_verdict']}"
                  if "paired_lo" in v else "")  # fmt: skip
        lines.append(
            f"  {v['claim']:34s} {v['diff']:+.3f} Welch [{v['lo']:+.3f}, {v['hi']:+.3f}] "
            f"(intervals {'overlap' if v['intervals_overlap'] else 'apart'}): {v['verdict']}; {paired}"
        )
    return "\n".join(lines) + "\n"


def plot(record: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    panels = [
        (axes[0], TABLE6_MODELS, "trans_median_mm", TABLE6, "Table 6: translation median, per axis (mm)"),
        (axes[1], TABLE6_MODELS, "rot_median_deg", TABLE6, "Table 6: rotation median (deg)"),
        (axes[2], TABLE7_MODELS, "rot_median_deg", TABLE7, "Table 7: rotation median (deg)"),
    ]
    for ax, names, key, paper, title in panels:
        names = [n for n in names if n in record["summary"]]
        for i, n in enumerate(names):
            vals = [r["metrics"][key] for r in record["rows"] if r["model"] == n]
            iv = record["summary"][n][key]
            ax.scatter([i - 0.12] * len(vals), vals, s=14, color="0.5", zorder=3)
            ax.errorbar([i + 0.05], [iv["mean"]], yerr=[[iv["half_width"]]], fmt="o", color="C0", capsize=4)
            ax.scatter([i + 0.22], [paper[n][key]], marker="x", color="C3", zorder=4)
        ax.set_xticks(range(len(names)), [n.replace("gct-fkp-", "").replace("gct-fkp", "full / 9d") for n in names])
        ax.set_title(title, fontsize=9)
        ax.set_yscale("log")
        ax.grid(alpha=0.3, which="both")
    axes[0].legend(
        handles=[
            plt.Line2D([], [], marker="o", ls="", color="0.5", label="one seed"),
            plt.Line2D([], [], marker="o", color="C0", label="mean, 95% t-interval"),
            plt.Line2D([], [], marker="x", ls="", color="C3", label="paper (800 epochs)"),
        ],
        fontsize=7,
    )
    fig.suptitle(f"GCT-FKP ablations, {record['budget']['steps']} steps each, recipe {record['recipe_name']}")
    fig.tight_layout()
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)


def aggregate(runs_dir: Path, epochs: int, out_json: Path, package_copy: bool = True) -> dict:
    rows = [json.loads(p.read_text()) for p in sorted(runs_dir.glob("*-s*.json"))]
    rows.sort(key=lambda r: (MODELS.index(r["model"]) if r["model"] in MODELS else 99, r["seed"]))
    config = run_config("gct-fkp", 0, epochs)
    n_train = config.dataset_spec().n_train
    record = {
        "benchmark": "ablations",
        "command": f"python -m benchmarks.bench_ablations --epochs {epochs}",
        "recipe_name": "+muon (bench_recipe)",
        "recipe": {k: v for k, v in config.as_dict().items() if k not in ("model", "seed", "epochs")},
        "budget": dict(
            steps=steps_per_epoch(n_train, config.batch_size) * epochs,
            epochs=epochs,
            n_train=n_train,
            batch_size=config.batch_size,
        ),  # fmt: skip
        "test": dict(n=N_TEST, seed=TEST_SEED),
        "rows": rows,
        "summary": summarize(rows, TABLE3_KEYS),
        "verdicts": evaluate_claims(rows),
        "paper": {"table6": TABLE6, "table7": TABLE7},
        "machine": machine(),
    }
    for path in (out_json, PACKAGE_COPY) if package_copy else (out_json,):
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda p: p.write_text(json.dumps(record, indent=1) + "\n"))
    return record


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--epochs", type=int, default=4, help="epochs of 63 steps each (default 4: 252 steps)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    ap.add_argument("--work-dir", default="runs/ablations", help="per-epoch checkpoints of unfinished runs")
    ap.add_argument("--report-only", action="store_true", help="aggregate the finished runs, train nothing")
    ap.add_argument("--out-json", default=None, help="default benchmarks/results/ablations.json (--probe: -steps-N)")
    ap.add_argument(
        "--probe",
        action="store_true",
        help="a budget probe: write ablations-steps-N.json beside the study and leave the package copy alone",
    )
    a = ap.parse_args(argv)
    steps = steps_per_epoch(run_config("gct-fkp", 0, a.epochs).dataset_spec().n_train, 512) * a.epochs
    runs_dir = RESULTS / "ablations" / f"steps-{steps}"
    if not a.report_only:
        for seed in a.seeds:
            for model in a.models:
                t0 = time.perf_counter()
                rec = run_one(model, seed, a.epochs, runs_dir, Path(a.work_dir), a.threads)
                m = rec["metrics"]
                print(f"{model} s{seed}: {rec['steps']} steps, {m['trans_median_mm']:.3f} mm, "
                      f"{m['rot_median_deg']:.3f} deg ({time.perf_counter() - t0:.0f} s)", flush=True)  # fmt: skip
    out = Path(a.out_json or RESULTS / (f"ablations-steps-{steps}.json" if a.probe else "ablations.json"))
    record = aggregate(runs_dir, a.epochs, out, package_copy=not a.probe)
    text = table_text(record)
    out.with_suffix(".txt").write_text(text)
    plot(record, out.with_suffix(".png"))
    print(text)


if __name__ == "__main__":
    main()
