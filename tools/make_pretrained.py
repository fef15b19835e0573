"""Train (or resume) a shipped model and write its weights into the package, with its Table 3 row.

    python -m tools.make_pretrained NAME [--runs runs] [--n-test 100000]
    torchrun --nproc-per-node 2 -m tools.make_pretrained NAME    # the same run with DDP, 2 processes

NAME is a key of ``RECIPES`` below, or of ``TRIALS`` (measured, not shipped). The run lives in
``runs/NAME`` (checkpointed every epoch, so the same command resumes an interrupted run); when it
has finished, the model is evaluated on ``--n-test`` fresh Table 1 poses (seed 2024, never a
training seed) with the paper's Table 3 protocol (``gspfk.paper.table3_row``), and
``gspfk/pretrained/NAME.safetensors`` + ``NAME.json`` are written with the command, the wall time,
the machine and the metrics (a trial writes ``benchmarks/results/trial_NAME.json`` instead). The
per-epoch log is copied to ``benchmarks/results/train_NAME_metrics.csv``.
"""

from __future__ import annotations

import argparse
import dataclasses
import shutil
from pathlib import Path

import torch

import gspfk
from benchmarks._common import RESULTS, machine
from gspfk.learning.checkpoint import HISTORY_KEYS, validate_metadata
from gspfk.learning.metrics import pose_errors
from gspfk.learning.train import TrainConfig, train
from gspfk.learning.weights import PRETRAINED_DIR, save_pretrained
from gspfk.paper import SECTION_4_3, TABLE3_HEADER, TEST_SEED, format_table3_row, table3_row

#: name -> (preset, overrides) of every shipped model. What each took to train is its record:
#: ``train_wall_s`` and ``machine`` in ``gspfk/pretrained/NAME.json``.
RECIPES = {
    # the strong model: residual MLP + 9D SVD head, the laptop recipe with Muon on the hidden
    # matrices, the SVD left out of the loss (rotation_loss="raw") and rotation weighted 3x
    # (benchmarks/bench_strong.py measures each change)
    "resmlp": (
        "laptop",
        dict(
            model="resmlp",
            model_kwargs={"rotation_loss": "raw", "rotation_weight": 3.0},
            optimizer="muon",
            epochs=92,
        ),
    ),
    # a small, fast one for the hybrid solver (learned start + Newton)
    # (6D head: Gram-Schmidt costs a fraction of the 9D head's SVD at inference)
    "resmlp-fast": (
        "laptop",
        dict(model="resmlp", model_kwargs={"width": 64, "blocks": 2, "rotation": "6d"}, epochs=30),
    ),
    # the faithful GCT-FKP (paper text) in <= 15 minutes on 2 CPU cores (issue 21): the laptop recipe
    # with Muon, one-cycle to 1e-2 and batch 128 (benchmarks/bench_gct_budget.py chose them at 250k
    # poses: the small batch wins on poses seen although it is ~30% slower per pose), 4 epochs of 110k
    # poses; beta = 50 rather than the paper's 200 moves weight from rotation (which beats the paper
    # early) to translation. Its earlier weights took 51 minutes (AdamW to 2e-3, batch 512, 14 epochs).
    "gct-fkp": (
        "laptop",
        dict(model="gct-fkp", optimizer="muon", lr=1e-2, batch_size=128, beta=50.0, n_train=110_000, epochs=4),
    ),
    # the small GCT-FKP of section 4.4(b) in <= 15 minutes (issue 21): gct-fkp-15min's recipe (Muon,
    # one-cycle to 1e-2, batch 128, beta = 50; benchmarks/bench_gct_budget.py), 4 epochs of 160k poses
    "gct-fkp-small": (
        "laptop",
        dict(model="gct-fkp-small", optimizer="muon", lr=1e-2, batch_size=128, beta=50.0, n_train=160_000, epochs=4),
    ),
    # the network as the authors' code builds it (gspfk.nn.authors), the code's loss (cm, beta = 200),
    # the earlier gct-fkp weights' recipe (AdamW, batch 512) and about their 51 minutes (its epochs
    # take twice as long: 8 epochs against their 14)
    "gct-fkp-authors": ("laptop", dict(model="gct-fkp-authors", epochs=8, batch_size=512, beta=SECTION_4_3["beta"])),
    # the paper's 1-layer MLP baseline, its settings but 100 epochs (the paper: 800)
    "mlp-1": ("paper", dict(model="mlp-1", epochs=100)),
}

#: recipes measured but not shipped: the same command trains and evaluates them and writes
#: ``benchmarks/results/trial_NAME.json`` and the log, never package weights.
TRIALS = {
    # issue 32: the strong model in <= 15 minutes on the 2-core AMD EPYC VM, where the shipped
    # recipe's epoch takes 15.3 s (9.2 s on the Intel VM that trained it: 92 epochs no longer fit).
    # bench_strong's winner at 3 minutes there: 128 wide, 4 blocks (0.055 mm against 0.087 for 192 x 3).
    # 74 epochs of ~11.5 s.
    "resmlp-15min": (
        "laptop",
        {
            **RECIPES["resmlp"][1],
            "model_kwargs": {**RECIPES["resmlp"][1]["model_kwargs"], "width": 128, "blocks": 4},
            "epochs": 74,
        },
    ),
    # gct-fkp's recipe with 4 epochs of 125k poses: run 2 of the three full runs (README, "Shipped
    # weights"), which missed the Table 3 row (0.505 mm, 81.0% < 1 mm) in 16.2 minutes.
    "gct-fkp-15min": (
        "laptop",
        dict(model="gct-fkp", optimizer="muon", lr=1e-2, batch_size=128, beta=50.0, n_train=125_000, epochs=4),
    ),
}


def history_from_log(path: Path) -> list[dict]:
    """The per-epoch rows of a run's ``metrics.csv``, reduced to :data:`HISTORY_KEYS`."""
    import csv

    with Path(path).open() as f:
        rows = list(csv.DictReader(f))
    return [{k: (int(r[k]) if k == "epoch" else float(r[k])) for k in HISTORY_KEYS if r.get(k)} for r in rows]


def refresh_history(name: str) -> None:
    """Rewrite ``gspfk/pretrained/NAME.json``'s history from ``benchmarks/results/train_NAME_metrics.csv``
    (weights untouched)."""
    import json

    from gspfk.data import atomic_write

    meta_path = PRETRAINED_DIR / f"{name}.json"
    info = json.loads(meta_path.read_text())
    info["history"] = history_from_log(RESULTS / f"train_{name}_metrics.csv")
    validate_metadata(info, meta_path)  # the schema the loaders check
    atomic_write(meta_path, lambda p: p.write_text(json.dumps(info, indent=1) + "\n"))
    meta_path.chmod(0o644)


def error_tails(model, n: int, seed: int) -> dict:
    """The 99.9th percentile and the maximum of the errors, and where the worst poses lie: the
    condition number of the leg Jacobian there (the Table 1 box reaches the singular surface)."""
    geom = gspfk.GSPGeometry.paper()
    test = gspfk.make_dataset(geom, n, seed=seed)
    position_mm, rotation = model.predict(test.leg_lengths_mm)
    e = pose_errors(position_mm, rotation, test.position_mm, test.rotation)
    ax, rot = e.axis_abs_mm.amax(-1), e.rot_deg
    cond = torch.linalg.cond(gspfk.leg_jacobian(geom, test.position_mm, test.rotation))
    worst = torch.topk(ax, 10).indices
    return {
        "trans_axis_p99.9_mm": float(torch.quantile(e.axis_abs_mm.flatten(), 0.999)),
        "trans_axis_max_mm": float(ax.max()),
        "rot_p99.9_deg": float(torch.quantile(rot, 0.999)),
        "rot_max_deg": float(rot.max()),
        "cond_median": float(cond.median()),
        "cond_at_10_worst_translation": [float(c) for c in cond[worst]],
        "cond_p99.9": float(torch.quantile(cond, 0.999)),
    }


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("name", choices=sorted(RECIPES) + sorted(TRIALS))
    ap.add_argument("--runs", default="runs", help="where the run directories live")
    ap.add_argument("--n-test", type=int, default=100_000)
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--refresh-history", action="store_true", help="only copy the run's log into NAME.json")
    a = ap.parse_args(argv)
    if a.refresh_history:
        refresh_history(a.name)
        return
    preset, overrides = {**RECIPES, **TRIALS}[a.name]
    config = TrainConfig.preset(preset, **overrides)
    run = Path(a.runs) / a.name
    result = train(config, run, progress=not a.quiet)
    if result.rank != 0:  # under torchrun rank 0 alone evaluates and writes
        return
    wall_s = sum(r["epoch_s"] for r in result.history)
    world = int(result.history[-1].get("world_size", 1))
    metrics = table3_row(result.model, n=a.n_test, seed=TEST_SEED)
    tails = error_tails(result.model, n=a.n_test, seed=TEST_SEED)
    launcher = "python" if world == 1 else f"torchrun --nproc-per-node {world}"
    command = f"{launcher} -m tools.make_pretrained {a.name}"
    meta = {
        "command": command,
        "train_config": dataclasses.asdict(config),
        "train_wall_s": wall_s,
        "epochs": len(result.history),
        "machine": {**machine(), "processes": world},
        "metrics": metrics,
        "tails": tails,
        "test_poses": {"n": a.n_test, "seed": TEST_SEED, "protocol": "gspfk.paper.table3_row"},
        "history": history_from_log(run / "metrics.csv"),
    }
    shutil.copyfile(run / "metrics.csv", RESULTS / f"train_{a.name}_metrics.csv")
    if a.name in TRIALS:  # a record of the run, no package weights
        import json

        from gspfk.data import atomic_write

        path = RESULTS / f"trial_{a.name}.json"
        atomic_write(path, lambda p: p.write_text(json.dumps(meta, indent=1) + "\n"))
        print(f"{path} (a trial, not shipped), trained in {wall_s / 60:.1f} min")
    else:
        path = save_pretrained(result.model.to(torch.float32), PRETRAINED_DIR / a.name, name=config.model, meta=meta)
        print(f"{path} ({path.stat().st_size / 1e6:.2f} MB), trained in {wall_s / 60:.1f} min")
    print(TABLE3_HEADER)
    print(format_table3_row(a.name, metrics))
    print({k: v for k, v in tails.items() if not isinstance(v, list)})


if __name__ == "__main__":
    main()
