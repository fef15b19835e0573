"""Train (or resume) the shipped ``any-platform`` model: one network for the paper's platform family.

    python -m tools.make_any_platform [--steps 12000] [--threads 1] [--runs runs]
    python -m tools.make_any_platform --from-study mlp-any-s0   # ship a finished run of the study
    python -m tools.make_any_platform --specialist calibration --steps 36000 --platforms 8000 --threads 2

The run is ``resmlp-any`` (:mod:`gspfk.nn.conditioned`) on the default platform splits
(:class:`gspfk.platforms.data.PlatformSplitSpec`: 2,000 calibration and 2,000 design platforms, 64 Table
1 poses each), with the study's recipe (``benchmarks/bench_platforms.py``: Muon + AdamW, one-cycle to
2e-3, clipping at 1, batch 512), for longer. It lives in ``runs/any-platform`` (checkpointed every
``eval_every`` steps, so the same command resumes it). When it has finished, it is evaluated on the
unseen test platforms of both regimes (net only, and the hybrid with the true geometry) and on the
nominal platform with the Table 3 protocol (100,000 fresh poses, seed 2024), and
``gspfk/pretrained/any-platform.safetensors`` + ``.json`` are written (``"conditioned": true``, the
command, wall time, machine, metrics and the validation curve). The log goes to
``benchmarks/results/train_any-platform_metrics.csv``. ``--from-study MODEL-sSEED`` ships a finished
run of ``benchmarks/bench_platforms.py`` instead (its checkpoint in ``runs/platforms``), with the
same evaluation. ``--specialist REGIME`` trains the same network on that regime's platforms alone
(issue 32: in the mixed set the hinge coordinates are standardised by the design spread, tens of mm,
which leaves a built copy's 2 mm errors a signal of a few hundredths; alone, they are standardised
by their own spread) and ships it as ``any-platform-REGIME``, evaluated on the same unseen test
platforms of that regime as the general model.
"""

from __future__ import annotations

import argparse
import shutil
from pathlib import Path

import torch

from benchmarks._common import RESULTS, machine
from benchmarks.bench_platforms import RECIPE, hybrid_counts
from gspfk.learning.checkpoint import read_checkpoint
from gspfk.learning.train_platforms import PlatformTrainConfig, evaluate_platforms, train_platforms
from gspfk.learning.weights import PRETRAINED_DIR, save_pretrained
from gspfk.nn import build_model
from gspfk.paper import TABLE3_HEADER, TEST_SEED, format_table3_row, table3_row
from gspfk.platforms.data import load_or_make_platform_splits
from gspfk.platforms.family import REGIMES

NAME = "any-platform"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--steps", type=int, default=12_000)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    ap.add_argument("--runs", default="runs", help="where the run directory lives")
    ap.add_argument("--n-test", type=int, default=100_000, help="nominal-platform Table 3 poses")
    ap.add_argument("--quiet", action="store_true")
    ap.add_argument("--from-study", default=None, help="MODEL-sSEED: ship that finished run of bench_platforms")
    ap.add_argument("--specialist", choices=sorted(REGIMES), default=None, help="train on this regime alone")
    ap.add_argument("--platforms", type=int, default=None, help="training platforms a regime (default 2,000)")
    a = ap.parse_args(argv)
    if a.from_study and (a.specialist or a.platforms is not None):
        ap.error("--from-study ships a run of the study; --specialist trains a new one: choose one")
    name = NAME if a.specialist is None else f"{NAME}-{a.specialist}"
    data = {} if a.specialist is None else {"regimes": [a.specialist]}
    if a.platforms is not None:  # (the validation and test platforms do not depend on it)
        data["n_platforms"] = a.platforms
    if a.from_study:
        (run,) = sorted(Path(a.runs, "platforms").glob(f"{a.from_study}-*"))
        ckpt = read_checkpoint(run / "checkpoint.pt")
        config = PlatformTrainConfig(**ckpt["platform_train_config"])
        if ckpt["step"] != config.steps:
            raise SystemExit(f"{run} has not finished ({ckpt['step']} of {config.steps} steps)")
        model = build_model(config.model, **config.model_kwargs)
        model.load_state_dict(ckpt["state_dict"])
        model.eval()
        history = ckpt["history"]
        command = f"python -m benchmarks.bench_platforms; python -m tools.make_any_platform --from-study {a.from_study}"
    else:
        config = PlatformTrainConfig(model="resmlp-any", steps=a.steps, data=data, **{**RECIPE, "eval_every": 500})
        run = Path(a.runs) / name
        result = train_platforms(config, run, progress=not a.quiet, threads=a.threads)
        model, history = result.model, result.history
        command = f"python -m tools.make_any_platform --steps {a.steps} --threads {a.threads}"
        if a.specialist:
            command += f" --specialist {a.specialist}"
        if a.platforms is not None:
            command += f" --platforms {a.platforms}"
    splits = load_or_make_platform_splits(config.split_spec())
    n_train = len(splits.train.leg_lengths_mm)
    meta = {
        "conditioned": True,
        "command": command,
        "train_config": config.as_dict(),
        "train_wall_s": history[-1]["wall_s"],
        "steps": config.steps,
        "epochs": config.steps * config.batch_size // n_train,
        "machine": {**machine(), "torch_threads": a.threads},
        "metrics": table3_row(model, n=a.n_test, seed=TEST_SEED),
        "test_poses": {"n": a.n_test, "seed": TEST_SEED, "protocol": "gspfk.paper.table3_row (nominal platform)"},
        "platform_metrics": evaluate_platforms(model, splits.test),
        "platform_hybrid": hybrid_counts(model, splits.test),
        "platform_splits": config.split_spec().as_dict(),
        "history": history,
    }
    path = save_pretrained(model.to(torch.float32), PRETRAINED_DIR / name, name=config.model, meta=meta)
    shutil.copyfile(run / "metrics.csv", RESULTS / f"train_{name}_metrics.csv")
    print(f"{path} ({path.stat().st_size / 1e6:.2f} MB), trained in {meta['train_wall_s'] / 60:.1f} min")
    print(TABLE3_HEADER)
    print(format_table3_row(name + " (nominal)", meta["metrics"]))
    for regime, m in meta["platform_metrics"].items():
        print(f"{regime}: {m['trans_median_mm']:.4f} mm, {m['rot_median_deg']:.4f} deg medians; hybrid",
              meta["platform_hybrid"][regime])  # fmt: skip


if __name__ == "__main__":
    main()
