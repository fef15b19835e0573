"""Seeded, resumable training and evaluation of the models of :mod:`gspfk.nn`.

The run's settings are a :class:`~gspfk.learning.config.TrainConfig`, usually one of the
:data:`~gspfk.learning.config.PRESETS` (``"cpu"``, the default, trains in minutes on a laptop CPU).

Every epoch rewrites ``checkpoint.pt`` (model, optimiser, history, the model/dataset/training
configuration) and ``metrics.csv`` atomically, so an interrupted run loses at most one epoch and the
same command resumes it. Differences from the authors' code that we do *not* copy: Adam's state is
kept across epochs (they re-create the optimiser every epoch), batches are shuffled (they never
shuffle), and no "best" checkpoint is picked on the training loss.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from pathlib import Path

import torch
from tqdm.auto import tqdm

from ..data import load_or_make_dataset
from ..nn.base import PoseRegressor
from ..nn.models import build_model
from ..settings import flush_denormal, intra_op_threads, max_threads, pick_threads
from ..version import __version__
from .checkpoint import (
    CheckpointMismatchError,
    LoadedCheckpoint,  # noqa: F401 (re-exported: importable from gspfk.learning.train as before)
    config_diff,
    load_checkpoint,  # noqa: F401 (importable from here as before)
    read_checkpoint,
    write_checkpoint,
    write_metrics_csv,
)
from .config import OPTIMIZERS, PRESETS, SCHEDULES, TrainConfig  # noqa: F401 (importable from here)
from .evaluation import evaluate  # (documented in gspfk.learning.evaluation; importable from here as before)
from .lock import folder_lock
from .metrics import pose_metrics

# CheckpointMismatchError, LoadedCheckpoint and load_checkpoint (gspfk.learning.checkpoint), TrainConfig and
# PRESETS (gspfk.learning.config) stay importable from here; they are documented where they live.
__all__ = [
    "TrainResult",
    "evaluate",
    "resolve_device",
    "steps_per_epoch",
    "train",
]


@dataclass
class TrainResult:
    """What :func:`train` returns.

    Attributes:
        model: the trained model, in eval mode.
        history: one dict per epoch (``epoch``, ``train_loss``, ``epoch_s`` and the Table 3 metrics).
        checkpoint: path of ``checkpoint.pt``, or ``None`` without ``out_dir``.
        rank: the process's rank under ``torchrun`` (0 otherwise); only rank 0's history holds
            test metrics, and only rank 0 should report them.
    """

    model: PoseRegressor
    history: list[dict]
    checkpoint: Path | None
    rank: int = 0


def resolve_device(device: str = "auto") -> torch.device:
    """``"auto"``: cuda, then mps, then cpu; otherwise a torch device string (``"cpu"``, ``"cuda:1"``).

    Raises:
        ValueError: not a device string torch knows.
    """
    if device == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        if getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available():
            return torch.device("mps")
        return torch.device("cpu")
    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError):
        raise ValueError(f"device must be auto, cpu, cuda, cuda:N or mps, got {device!r}") from None
    if dev.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device {device!r} asked for, but torch sees no CUDA GPU here")
    if dev.type == "mps" and not (getattr(torch.backends, "mps", None) and torch.backends.mps.is_available()):
        raise ValueError(f"device {device!r} asked for, but MPS is not available here")
    return dev


# ---------------------------------------------------------------------------- training
def _load_splits(config: TrainConfig, cache_dir, progress: bool = False):
    """The run's training poses (``n_train`` of the training split) and its ``n_eval`` test poses,
    from one (cached) dataset load."""
    train_set, test_set = load_or_make_dataset(config.dataset_spec(), cache_dir, progress=progress)
    if config.n_train is not None:
        if config.n_train > len(train_set):
            raise ValueError(f"n_train={config.n_train} exceeds the {len(train_set)} training poses of n_total")
        train_set = train_set[: config.n_train]
    return train_set, test_set[: config.n_eval]


def _batches(perm: torch.Tensor, batch_size: int) -> list[torch.Tensor]:
    """Index batches of an epoch; a last batch of one pose joins the one before it (BatchNorm
    cannot normalise a single sample)."""
    parts = list(perm.split(batch_size))
    if len(parts) > 1 and parts[-1].numel() == 1:
        parts[-2:] = [torch.cat(parts[-2:])]
    return parts


def steps_per_epoch(n_poses: int, batch_size: int) -> int:
    """Optimiser steps in one epoch over ``n_poses`` (the batches of :func:`train`: a last batch of one
    pose joins the one before)."""
    return len(_batches(torch.arange(n_poses), batch_size))


def _distributed(device: torch.device) -> tuple[int, int, torch.device]:
    """``(rank, world_size, device)``; under ``torchrun`` (``WORLD_SIZE`` > 1) the process group is
    initialised once, with NCCL on GPUs and gloo on CPUs, and each rank takes its local GPU."""
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1, device
    import torch.distributed as dist

    if device.type == "cuda":
        device = torch.device("cuda", int(os.environ.get("LOCAL_RANK", "0")))
        torch.cuda.set_device(device)
    if not dist.is_initialized():
        dist.init_process_group(backend="nccl" if device.type == "cuda" else "gloo")
    return dist.get_rank(), dist.get_world_size(), device


def train(
    config: TrainConfig | None = None,
    out_dir: str | os.PathLike | None = None,
    *,
    resume: bool = True,
    progress: bool = True,
    cache_dir=None,
    threads: int | None = None,
) -> TrainResult:
    """Train ``config.model``; with ``out_dir``, checkpoint every epoch and resume from it.

    ``threads``: torch intra-op threads for the run. ``None``: a resumed run's own count (saved in its
    checkpoint, so that the resume is bit-identical to an uninterrupted run), else
    :func:`gspfk.settings.default_threads`,
    one per core on a quiet machine and only the free cores where other processes keep some busy
    (small-batch steps beside a busy core lose more to OpenMP's spin-waiting than they gain); the
    results do not depend on it.

    Resuming continues exactly where the run stopped (same weights, optimiser state and per-epoch
    shuffles as an uninterrupted run). A checkpoint in ``out_dir`` from a run with other settings
    (anything but ``epochs`` and ``device``) raises :class:`gspfk.learning.checkpoint.CheckpointMismatchError`.

    Under ``torchrun --nproc-per-node W`` the same call trains with DistributedDataParallel: every
    global batch of ``batch_size`` poses (the same seeded batches as one process) is cut into W
    equal shards, one per rank, and DDP averages the gradients, so the run follows the
    single-process one step for step (exactly so for models without BatchNorm: ResMLP; BatchNorm
    statistics stay per rank). Rank 0 alone evaluates the model it saves, writes the checkpoint and
    the log, and its history holds the test metrics (``TrainResult.rank`` says which rank returned);
    every rank records the world size. One run at a time writes into ``out_dir``: a second is
    refused with :class:`gspfk.learning.lock.FolderLockedError`.
    """
    intra_op_threads(threads)  # (refuses a bad count before the run folder and its lock exist)
    with folder_lock(out_dir, "training run"):
        # the checkpoint is read once, under the lock: no other run can replace it in between
        old = _read_resume(out_dir) if resume else None
        if threads is None:  # (a resumed run keeps its first part's count: float bits depend on it)
            threads = _saved_threads(old)
        threads, note = pick_threads(threads)
        if note and progress:
            tqdm.write(f"gspfk: {note}")
        with intra_op_threads(threads), flush_denormal():
            return _train(config or TrainConfig(), out_dir, old=old, progress=progress, cache_dir=cache_dir)


def _read_resume(out_dir) -> dict | None:
    """The checkpoint in ``out_dir``, or ``None`` where there is none (or no ``out_dir``).

    Raises:
        CheckpointMismatchError: it cannot be read as a gspfk checkpoint.
    """
    path = Path(out_dir) / "checkpoint.pt" if out_dir is not None else None
    return read_checkpoint(path) if path is not None and path.exists() else None


def _saved_threads(old: dict | None) -> int | None:
    """The thread count a checkpoint was written with, or ``None`` (no checkpoint, or no valid count)."""
    n = None if old is None else old.get("threads")
    return n if isinstance(n, int) and 1 <= n <= max_threads() else None


def _resume(old: dict | None, ckpt_path: Path | None, config: TrainConfig, model, opt) -> dict | None:
    """Load a finished epoch's state from the checkpoint ``old`` (read from ``ckpt_path``) into
    ``model`` and ``opt``; ``old``, or ``None`` when there is nothing to resume."""
    if old is None:
        return None
    diffs = config_diff(old.get("train_config", {}), config.as_dict(), ignore=("epochs", "device"))
    if diffs:
        raise CheckpointMismatchError(
            f"{ckpt_path} was written by a run with other settings ({'; '.join(diffs)}); "
            "use another output directory or resume=False (--no-resume)"
        )
    # with averaging, "state_dict" holds the average and "train_state_dict" the iterate
    model.load_state_dict(old.get("train_state_dict") or old["state_dict"])
    opt.load_state_dict(old["optimizer"])
    return old


def _weight_average(config: TrainConfig, model, old: dict | None):
    """The EMA of the weights (``None`` without ``ema_decay``), restored from ``old``."""
    if config.ema_decay is None:
        return None
    from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

    # use_buffers: BatchNorm statistics and scaling buffers follow the average too
    ema = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(config.ema_decay), use_buffers=True)
    if old is not None and "train_state_dict" in old:
        ema.module.load_state_dict(old["state_dict"])
        ema.n_averaged.fill_(int(old.get("ema_n_averaged", 1)))
    return ema


@dataclass
class _Run:
    """The state one training run carries from epoch to epoch."""

    config: TrainConfig
    model: PoseRegressor
    net: torch.nn.Module  # the model, or its DDP wrapper
    opt: torch.optim.Optimizer
    sched: object
    ema: object
    inputs: torch.Tensor
    targets: object
    test_set: object
    rank: int
    world: int
    history: list

    @property
    def evaluated(self) -> PoseRegressor:
        return self.model if self.ema is None else self.ema.module


def _epoch(run: _Run, epoch: int, bar) -> dict:
    """One pass over the training poses; the log row (without test metrics)."""
    config, model, opt, world = run.config, run.model, run.opt, run.world
    model.train()
    t0 = time.perf_counter()
    n = run.inputs.shape[0]
    # A generator per epoch, seeded from (seed, epoch): a resumed run shuffles identically.
    perm = torch.randperm(n, generator=torch.Generator().manual_seed(config.seed * 1_000_003 + epoch))
    total = 0.0
    for idx in _batches(perm.to(run.inputs.device), config.batch_size):
        if world > 1:  # this rank's equal shard of the global batch
            idx = idx[: idx.numel() - idx.numel() % world].chunk(world)[run.rank]
        opt.zero_grad(set_to_none=True)
        loss = model.loss(run.net(run.inputs[idx]), run.targets[idx], beta=config.beta)
        loss.backward()
        if config.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        opt.step()
        if run.sched is not None:
            run.sched.step()
        if run.ema is not None:
            run.ema.update_parameters(model)
        value = loss.detach()
        if world > 1:  # the global batch's mean loss, for the log
            import torch.distributed as dist

            dist.all_reduce(value)
            value = value / world
        total += float(value) * idx.numel() * world
        bar.update(1)
    row = {"epoch": epoch, "train_loss": total / n, "epoch_s": time.perf_counter() - t0}
    row["wall_s"] = (run.history[-1]["wall_s"] if run.history else 0.0) + row["epoch_s"]
    row["lr"] = opt.param_groups[0]["lr"]
    row["world_size"] = world
    return row


def _evaluate_epoch(run: _Run, row: dict, bar) -> None:
    """Add the test metrics of the evaluated (saved) model to ``row``: on rank 0 alone."""
    test_set = run.test_set
    if run.rank != 0 or not len(test_set):
        return
    bar.set_postfix_str(f"epoch {row['epoch'] + 1}: evaluating {len(test_set):,} test poses")
    position_mm, rotation = run.evaluated.predict(test_set.leg_lengths_mm, batch_size=4000)
    row.update(pose_metrics(position_mm, rotation, test_set.position_mm, test_set.rotation))


def _save(run: _Run, ckpt_path: Path | None, csv_path: Path | None, geom, epoch: int) -> None:
    if ckpt_path is None or run.rank != 0:
        return
    blob = {
        "gspfk_version": __version__,
        "train_config": run.config.as_dict(),
        "geometry": geom.as_dict(),
        "dataset_spec": run.config.dataset_spec().as_dict(),
        "epoch": epoch,
        "state_dict": {k: v.detach().cpu() for k, v in run.evaluated.state_dict().items()},
        "optimizer": run.opt.state_dict(),
        "schedule": run.sched.state_dict() if run.sched is not None else None,
        "history": run.history,
        "world_size": run.world,
        "threads": torch.get_num_threads(),
    }
    if run.ema is not None:
        blob["train_state_dict"] = {k: v.detach().cpu() for k, v in run.model.state_dict().items()}
        blob["ema_n_averaged"] = int(run.ema.n_averaged)
    write_checkpoint(ckpt_path, blob)
    write_metrics_csv(csv_path, run.history)


def _train(config: TrainConfig, out_dir, *, old: dict | None, progress: bool, cache_dir) -> TrainResult:
    rank, world, device = _distributed(resolve_device(config.device))
    dtype = getattr(torch, config.dtype)
    geom = config.get_platform().geometry
    torch.manual_seed(config.seed)
    model: PoseRegressor = build_model(config.model, geom, **config.model_kwargs).to(dtype=dtype, device=device)
    opt = config.make_optimizer(model)
    ckpt_path = csv_path = None
    if out_dir is not None:
        out = Path(out_dir)
        if rank == 0:
            out.mkdir(parents=True, exist_ok=True)
        ckpt_path, csv_path = out / "checkpoint.pt", out / "metrics.csv"
    old = _resume(old, ckpt_path, config, model, opt)
    start_epoch = old["epoch"] + 1 if old is not None else 0
    train_set, test_set = _load_splits(config, cache_dir, progress and rank == 0)
    if config.standardize and start_epoch == 0:
        model.fit_scaling(train_set)  # buffers: saved with the weights, restored on resume
    inputs = model.encode(train_set.leg_lengths_mm.to(device=device))
    steps = steps_per_epoch(inputs.shape[0], config.batch_size)
    sched = config.make_schedule(opt, config.epochs * steps)
    if sched is not None and old is not None and old.get("schedule") is not None:
        sched.load_state_dict(old["schedule"])
    net = model
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel

        net = DistributedDataParallel(model)
    run = _Run(
        config, model, net, opt, sched, _weight_average(config, model, old), inputs,
        train_set.to(dtype=dtype, device=device), test_set, rank, world, old["history"] if old is not None else [],
    )  # fmt: skip
    total = (config.epochs - start_epoch) * steps
    bar = tqdm(total=total, disable=not progress or rank != 0, desc=config.model, unit="step")
    try:
        for epoch in range(start_epoch, config.epochs):
            row = _epoch(run, epoch, bar)
            _evaluate_epoch(run, row, bar)
            run.history.append(row)
            bar.set_postfix(loss=f"{row['train_loss']:.4g}", trans_mm=f"{row.get('trans_mean_mm', float('nan')):.3g}")
            _save(run, ckpt_path, csv_path, geom, epoch)
    except KeyboardInterrupt:
        bar.close()
        done = run.history[-1]["epoch"] if run.history else -1
        print(f"\ninterrupted: the last checkpoint holds epoch {done}; run the same command again to resume")
        raise
    bar.close()
    run.evaluated.eval()
    return TrainResult(run.evaluated, run.history, ckpt_path, rank)
