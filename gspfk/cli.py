"""Command line: ``gspfk reproduce``, ``train``, ``evaluate``, ``solve`` (also ``python -m gspfk``).

Every failure is one line on stderr, ``gspfk COMMAND: error: ...``, never a traceback: exit status 2
for a bad argument, file or model, 1 for a solve that found no pose or an unexpected error, 130 after
Ctrl-C, 141 when the reader of stdout left before the command was done.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

DESCRIPTION = (
    "gspfk: exact and learned forward kinematics of the 6-UCU Gough-Stewart platform, and the "
    "reproduction of GCT-FKP. Commands: reproduce (the paper's tables and figures beside ours), train, "
    "evaluate (a checkpoint, weights file or shipped name) and solve (FK of six leg lengths). "
    "'gspfk COMMAND --help' describes each."
)


def _out(text: str) -> None:
    """Print a line of the command's output. A reader that left (``| head -1``) does not stop the
    command: stdout goes to /dev/null from then on and the command still ends with its own status."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        _silence_stdout()
    except OSError as e:  # a full disk, /dev/full: the output is lost, which is this command's error
        _silence_stdout()
        raise OSError(e.errno, f"{e.strerror or e} (writing the output)") from None


def _train(args) -> int:
    from .learning.train import TrainConfig, train
    from .paper import TABLE3_HEADER, format_table3_row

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
    config = TrainConfig.preset(args.preset, model=args.model, **overrides)
    result = train(
        config, args.out, resume=not args.no_resume, progress=not args.quiet, cache_dir=args.cache_dir,
        threads=args.threads,
    )  # fmt: skip
    if result.rank != 0:  # under torchrun: rank 0 alone evaluates what it saves and reports it
        return 0
    last = result.history[-1] if result.history else None
    _out(f"checkpoint: {result.checkpoint}")
    if last and "trans_median_mm" in last:
        _out(TABLE3_HEADER)
        _out(format_table3_row(args.model, last))
    return 0


def _evaluate(args) -> int:
    from .learning.train import evaluate
    from .learning.weights import PRETRAINED, PRETRAINED_DIR, resolve_pretrained
    from .paper import TABLE3_HEADER, TEST_SEED, format_table3_row

    target, seed = args.checkpoint, args.seed
    if not os.path.exists(target) and (target == "best" or target in PRETRAINED):
        target = PRETRAINED_DIR / f"{resolve_pretrained(target)}.safetensors"
    if str(target).endswith(".safetensors") and seed is None:
        seed = TEST_SEED  # weights carry no test split: fresh poses of the paper's test seed
    m = evaluate(target, n_test=args.n_test, seed=seed, cache_dir=args.cache_dir)
    if args.json:
        _out(json.dumps(m, indent=2))
    else:
        _out(TABLE3_HEADER)
        _out(format_table3_row(m["model"], m))
        _out(f"E-trans {m['e_trans_mm']:.3f} mm, E-rot {m['e_rot_deg']:.3f} deg, n = {m['n']}")
    return 0


def _solve(args) -> int:
    import torch

    from .geometry import GSPGeometry
    from .rotations import matrix_to_quaternion
    from .solver.fk import forward_kinematics

    geom = GSPGeometry.paper(pivot=args.pivot)
    legs = torch.tensor(args.legs, dtype=torch.float64)
    init = args.init
    if init not in ("home", "randn"):
        from .learning.weights import load_model

        init = load_model(init)
    generator = torch.Generator().manual_seed(args.seed) if args.init == "randn" else None
    sol = forward_kinematics(geom, legs, init, tol_mm=args.tol_mm, max_iter=args.max_iter, generator=generator)
    out = {
        "converged": bool(sol.converged),
        "ambiguous": bool(sol.ambiguous),
        "iterations": int(sol.iterations),
        "residual_mm": float(sol.residual_mm),
        "position_mm": sol.position_mm.tolist(),
        "quaternion_wxyz": matrix_to_quaternion(sol.rotation).tolist(),
    }
    _out(json.dumps(out, indent=2))
    if not sol.converged:
        print(
            f"gspfk solve: no pose reproduces these legs to {args.tol_mm} mm (unreachable, or not found in "
            f"{args.max_iter} iterations); the last iterate is {sol.residual_mm:.3g} mm off",
            file=sys.stderr,
        )
    elif sol.ambiguous:
        print("gspfk solve: ambiguous: another pose with the same legs lies in the Table 1 box", file=sys.stderr)
    return 0 if sol.converged else 1


def _reproduce(args) -> int:
    from .report.reproduce import reproduce

    reproduce(args.out, args.preset, progress=not args.quiet, threads=args.threads)
    return 0


def _count(min_value: int):
    """argparse type: an integer >= ``min_value`` (a bad size is a usage error, exit 2)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < min_value:
            raise argparse.ArgumentTypeError(f"must be >= {min_value}, got {v}")
        return v

    return parse


def _number(min_value: float = -math.inf, *, strict: bool = False):
    """argparse type: a finite float >= ``min_value`` (> with ``strict``); NaN and inf are usage errors."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(v) or v < min_value or (strict and v == min_value):
            bound = f"{'>' if strict else '>='} {min_value:g}"
            raise argparse.ArgumentTypeError(f"must be a finite number {bound}, got {text}")
        return v

    return parse


def _threads_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--threads", type=_count(1), help="torch threads (default: one per core; 1 on a busy machine avoids stalls)"
    )


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gspfk", description=DESCRIPTION)
    sub = p.add_subparsers(dest="command", required=True)
    _add_reproduce(sub)
    _add_train(sub)
    _add_evaluate(sub)
    _add_solve(sub)
    return p


def _add_reproduce(sub) -> None:
    r = sub.add_parser(
        "reproduce",
        help="the paper's Tables 3-7 and Figs. 6-8 beside ours, in DIR/report.md and report.html (resumable)",
        description="Tables 3-7 and Figs. 6-8 of the paper, ours beside theirs. The cpu preset takes "
        "minutes on 2 CPU cores (shipped weights, plus short equal-step runs for Tables 6-7; the report's "
        "header gives the time); an interrupted run resumes from DIR. Example: gspfk reproduce --out results",
    )
    r.add_argument("--out", required=True, help="output directory: report.md, report.html, fig6-8.png, steps/, runs/")
    r.add_argument(
        "--preset",
        default="cpu",
        choices=["cpu", "fast", "paper"],
        help="cpu (default, minutes on 2 cores), fast (tiny models, for tests), paper (the paper's scale: a GPU job)",
    )
    r.add_argument("--quiet", action="store_true", help="no progress bars")
    _threads_option(r)
    r.set_defaults(func=_reproduce)


def _add_train(sub) -> None:
    from .learning.train import PRESETS
    from .nn.models import MODEL_NAMES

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
    t.add_argument("--out", required=True, help="output directory (checkpoint.pt, metrics.csv)")
    t.add_argument(
        "--preset",
        default="cpu",
        choices=list(PRESETS),
        help="cpu (default: 15 epochs of 40k poses), laptop (the recipe of the shipped weights), paper "
        "(section 4.3: 800 epochs, batch 4000) or fast (tiny models, for tests)",
    )
    t.add_argument("--epochs", type=_count(1), help="passes over the training poses (preset's default)")
    t.add_argument("--batch-size", type=_count(1), help="poses per optimiser step")
    t.add_argument(
        "--lr", type=_number(0, strict=True), help="learning rate (peak of the one-cycle schedule in the laptop preset)"
    )
    t.add_argument("--beta", type=_number(0), help="weight of the rotation term of eq. (19) (the paper: 200)")
    t.add_argument("--n-total", type=_count(2), help="poses generated (8:2 train/test)")
    t.add_argument("--n-train", type=_count(1), help="training poses used (default: the whole training split)")
    t.add_argument("--n-eval", type=_count(0), help="test poses evaluated after every epoch")
    t.add_argument("--seed", type=int, help="seed of the initial weights and the shuffles")
    t.add_argument("--data-seed", type=int, help="seed of the generated poses")
    t.add_argument("--device", help="auto (default), cpu, cuda, mps")
    t.add_argument("--cache-dir", help="dataset cache (default $GSPFK_CACHE or ~/.cache/gspfk)")
    t.add_argument("--no-resume", action="store_true", help="start afresh even if DIR holds a checkpoint")
    _threads_option(t)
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
    e.add_argument("--n-test", type=_count(1), help="number of test poses (default: the run's test split)")
    e.add_argument("--seed", type=int, help="evaluate on fresh poses drawn with this seed")
    e.add_argument("--cache-dir", help="dataset cache (default $GSPFK_CACHE or ~/.cache/gspfk)")
    e.add_argument("--json", action="store_true", help="print the pose_metrics dict as JSON")
    e.set_defaults(func=_evaluate)


def _add_solve(sub) -> None:
    s = sub.add_parser(
        "solve",
        help="forward kinematics of six leg lengths (mm)",
        description="Forward kinematics of six leg lengths in mm; prints the pose as JSON (position mm, wxyz "
        "quaternion). Example: gspfk solve 1306.7 1306.7 1306.7 1306.7 1306.7 1306.7",
    )
    s.add_argument("legs", type=float, nargs=6, metavar="L_MM", help="the six leg lengths, mm")
    s.add_argument(
        "--init",
        default="home",
        help="initial value: home (default), randn, a shipped name (best, resmlp-fast, ...), a checkpoint.pt or a "
        ".safetensors file",
    )
    s.add_argument("--seed", type=int, default=0, help="seed of the randn initial value (0)")
    s.add_argument(
        "--tol-mm", type=_number(0, strict=True), default=1e-4, help="precision on the max leg residual, mm (1e-4)"
    )
    s.add_argument("--max-iter", type=_count(1), default=50, help="Newton iteration cap (50)")
    s.add_argument("--pivot", default="base", choices=["base", "platform"])
    s.set_defaults(func=_solve)


def _message(e: BaseException) -> str:
    """One line: a KeyError's text without its quotes, an OSError's with its file name."""
    text = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
    if isinstance(e, OSError) and e.strerror:
        text = f"{e.strerror}: {e.filename}" if e.filename else e.strerror
    return " ".join(str(text).split()) or type(e).__name__


def _silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's last flush of an unwritable stdout
    (a closed pipe, a full disk) neither fails nor prints a traceback."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    rc = None
    try:
        rc = args.func(args)
        sys.stdout.flush()  # inside the try: a failed write of the output is this command's error
        return rc
    except BrokenPipeError:  # the reader left (outside _out: a progress bar, a library's print)
        _silence_stdout()
        return 141 if rc is None else rc  # the command's own status where it had finished
    except KeyboardInterrupt:
        print(f"gspfk {args.command}: interrupted", file=sys.stderr)
        return 130
    except (ValueError, TypeError, KeyError, OSError) as e:  # includes CheckpointMismatchError
        if isinstance(e, OSError) and rc is not None:
            _silence_stdout()  # stdout itself could not be written (/dev/full)
        print(f"gspfk {args.command}: error: {_message(e)}", file=sys.stderr)
        return 2
    except Exception as e:  # noqa: BLE001 - a one-line report, never a traceback
        print(f"gspfk {args.command}: unexpected error: {type(e).__name__}: {_message(e)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
