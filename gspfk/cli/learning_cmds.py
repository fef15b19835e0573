"""``gspfk train`` and ``gspfk evaluate``."""

from __future__ import annotations

import json
import os

from ..data import MAX_POSES
from ..learning.config import MAX_LR
from .common import count, folder, number, out, seed, threads_option
from .platform_cmds import platform_from, platform_option

#: where the size caps live, for the usage errors
_POSES = " (gspfk.data.MAX_POSES)"

__all__ = ["add"]


def add(sub) -> None:
    _add_train(sub)
    _add_evaluate(sub)


def _train(args) -> int:
    from ..learning.train import TrainConfig, train
    from ..paper import TABLE3_HEADER, format_table3_row

    overrides = dict(
        epochs=args.epochs,
        batch_size=args.batch_size,
        lr=args.lr,
        n_total=args.n_total,
        n_train=args.n_train,
        n_eval=args.n_eval,
        seed=args.seed,
        data_seed=args.data_seed,
        device=args.device,
        beta=args.beta,
    )
    if args.platform is not None:  # its own box and limits (the paper's Table 1 without --platform)
        overrides["platform"] = platform_from(args)
    config = TrainConfig.preset(args.preset, model=args.model, **overrides)
    result = train(
        config, args.out, resume=not args.no_resume, progress=not args.quiet, cache_dir=args.cache_dir,
        threads=args.threads,
    )  # fmt: skip
    if result.rank != 0:  # under torchrun: rank 0 alone evaluates what it saves and reports it
        return 0
    last = result.history[-1] if result.history else None
    out(f"checkpoint: {result.checkpoint}")
    if last and "trans_median_mm" in last:
        out(TABLE3_HEADER)
        out(format_table3_row(args.model, last))
    else:  # say so: a run without test metrics must not look like one whose report went missing
        out(
            f"test metrics: none (n_eval = {config.n_eval}: no test poses evaluated); "
            f"`gspfk evaluate {result.checkpoint}` gives them"
        )
    return 0


def _evaluate(args) -> int:
    from ..learning.train import evaluate
    from ..learning.weights import PRETRAINED, PRETRAINED_DIR, resolve_pretrained
    from ..paper import TABLE3_HEADER, TEST_SEED, format_table3_row

    target, seed = args.checkpoint, args.seed
    if not os.path.exists(target) and (target == "best" or target in PRETRAINED):
        target = PRETRAINED_DIR / f"{resolve_pretrained(target)}.safetensors"
    if str(target).endswith(".safetensors") and seed is None:
        seed = TEST_SEED  # weights carry no test split: fresh poses of the paper's test seed
    platform = None if args.platform is None else platform_from(args)
    m = evaluate(target, n_test=args.n_test, seed=seed, cache_dir=args.cache_dir, platform=platform)
    if args.json:
        out(json.dumps(m, indent=2))
    else:
        out(TABLE3_HEADER)
        out(format_table3_row(m["model"], m))
        out(f"E-trans {m['e_trans_mm']:.3f} mm, E-rot {m['e_rot_deg']:.3f} deg, n = {m['n']}")
    return 0


def _add_train(sub) -> None:
    from ..learning.train import PRESETS
    from ..nn.models import MODEL_NAMES

    t = sub.add_parser(
        "train",
        help="train a model; resumes from DIR/checkpoint.pt",
        description="Train a model; checkpoints every epoch and resumes from OUT/checkpoint.pt. "
        "Example: gspfk train --model gct-fkp --preset laptop --out runs/gct-fkp",
    )
    t.add_argument(
        "--model",
        default="gct-fkp",
        choices=MODEL_NAMES,
        metavar="MODEL",
        help=f"one of {', '.join(MODEL_NAMES)} (default gct-fkp)",
    )
    t.add_argument("--out", required=True, type=folder, help="output directory (checkpoint.pt, metrics.csv)")
    t.add_argument(
        "--preset",
        default="cpu",
        choices=list(PRESETS),
        help="cpu (default: 15 epochs of 40k poses), laptop (the recipe of the shipped weights), paper "
        "(section 4.3: 800 epochs, batch 4000) or fast (tiny models, for tests)",
    )
    t.add_argument("--epochs", type=count(1), help="passes over the training poses (preset's default)")
    t.add_argument("--batch-size", type=count(1), help="poses per optimiser step")
    t.add_argument(
        "--lr",
        type=number(0, strict=True, max_value=MAX_LR, cap=" (gspfk.learning.config.MAX_LR)"),
        help="learning rate (peak of the one-cycle schedule in the laptop preset)",
    )
    t.add_argument("--beta", type=number(0), help="weight of the rotation term of eq. (19) (the paper: 200)")
    t.add_argument("--n-total", type=count(3, MAX_POSES, _POSES), help="poses generated (8:2 train/test)")
    t.add_argument(
        "--n-train", type=count(1, MAX_POSES, _POSES), help="training poses used (default: the whole training split)"
    )
    t.add_argument("--n-eval", type=count(0, MAX_POSES, _POSES), help="test poses evaluated after every epoch")
    t.add_argument("--seed", type=seed, help="seed of the initial weights and the shuffles")
    t.add_argument("--data-seed", type=seed, help="seed of the generated poses")
    t.add_argument("--device", help="auto (default), cpu, cuda, mps")
    t.add_argument("--cache-dir", type=folder, help="dataset cache (default $GSPFK_CACHE or ~/.cache/gspfk)")
    t.add_argument("--no-resume", action="store_true", help="start afresh even if DIR holds a checkpoint")
    threads_option(t)
    platform_option(t)
    t.add_argument("--quiet", action="store_true", help="no progress bar")
    t.set_defaults(func=_train)


def _add_evaluate(sub) -> None:
    e = sub.add_parser(
        "evaluate",
        help="Table 3 metrics of a checkpoint, weights file or shipped model",
        description="Table 3 metrics (mm per axis, geodesic deg) of a training checkpoint, a weights file or "
        "shipped weights. "
        "Example: gspfk evaluate runs/gct-fkp/checkpoint.pt --n-test 100000 --seed 2024",
    )
    e.add_argument(
        "checkpoint",
        help="a checkpoint.pt written by gspfk train (or its run directory), a .safetensors weights file, or a "
        "shipped name (best, gct-fkp, resmlp, ...; evaluated on fresh poses of seed 2024 unless --seed)",
    )
    e.add_argument(
        "--n-test", type=count(1, MAX_POSES, _POSES), help="number of test poses (default: the run's test split)"
    )
    e.add_argument("--seed", type=seed, help="evaluate on fresh poses drawn with this seed")
    e.add_argument("--cache-dir", type=folder, help="dataset cache (default $GSPFK_CACHE or ~/.cache/gspfk)")
    e.add_argument("--json", action="store_true", help="print the pose_metrics dict as JSON")
    platform_option(e)
    e.set_defaults(func=_evaluate)
