"""Train (or resume) a shipped model and write its weights into the package, with its Table 3 row.

    python -m benchmarks.make_pretrained NAME [--runs runs] [--n-test 100000]

NAME is a key of ``RECIPES`` below. The run lives in ``runs/NAME`` (checkpointed every epoch, so
the same command resumes an interrupted run); when it has finished, the model is evaluated on
``--n-test`` fresh Table 1 poses (seed 2024, never a training seed) with the paper's Table 3
protocol (``gspfk.paper.table3_row``), and ``gspfk/pretrained/NAME.safetensors`` + ``NAME.json``
are written with the command, the wall time, the machine and the metrics. The per-epoch log is
copied to ``benchmarks/results/train_NAME_metrics.csv``.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
from pathlib import Path

import torch

from gspfk.paper import TABLE3_HEADER, format_table3_row, table3_row
from gspfk.train import TrainConfig, train
from gspfk.weights import PRETRAINED_DIR, save_pretrained

from ._common import RESULTS, machine

#: name -> (preset, overrides) of every shipped model
RECIPES = {
    # the strong model: residual MLP + 9D SVD head, the laptop recipe, ~12 min on 2 cores
    "resmlp": ("laptop", dict(model="resmlp", epochs=90)),
    # a small, fast one for the hybrid solver (learned start + Newton): ~3 min on 2 cores
    "resmlp-fast": ("laptop", dict(model="resmlp", model_kwargs={"width": 64, "blocks": 2}, epochs=30)),
    # the paper's 1-layer MLP baseline, its settings but 100 epochs (the paper: 800)
    "mlp-1": ("paper", dict(model="mlp-1", epochs=100)),
}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("name", choices=sorted(RECIPES))
    ap.add_argument("--runs", default="runs", help="where the run directories live")
    ap.add_argument("--n-test", type=int, default=100_000)
    ap.add_argument("--quiet", action="store_true")
    a = ap.parse_args(argv)
    preset, overrides = RECIPES[a.name]
    config = TrainConfig.preset(preset, **overrides)
    run = Path(a.runs) / a.name
    result = train(config, run, progress=not a.quiet)
    wall_s = sum(r["epoch_s"] for r in result.history)
    metrics = table3_row(result.model, n=a.n_test, seed=2024)
    command = f"python -m benchmarks.make_pretrained {a.name}"
    meta = {
        "command": command,
        "train_config": dataclasses.asdict(config),
        "train_wall_s": wall_s,
        "epochs": len(result.history),
        "machine": machine(),
        "metrics": metrics,
        "test_poses": {"n": a.n_test, "seed": 2024, "protocol": "gspfk.paper.table3_row"},
    }
    path = save_pretrained(result.model.to(torch.float32), PRETRAINED_DIR / a.name, name=config.model, meta=meta)
    shutil.copyfile(run / "metrics.csv", RESULTS / f"train_{a.name}_metrics.csv")
    print(f"{path} ({path.stat().st_size / 1e6:.2f} MB), trained in {wall_s / 60:.1f} min")
    print(TABLE3_HEADER)
    print(format_table3_row(a.name, metrics))


if __name__ == "__main__":
    main()
