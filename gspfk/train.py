"""Seeded, resumable training and evaluation of the models of :mod:`gspfk.nn`.

Presets: ``"paper"`` is section 4.3 (Adam, lr 1e-3, batch 4000, 800 epochs, 400k/100k poses);
``"cpu"`` (the default) trains in minutes on a laptop CPU; ``"fast"`` is for tests and notebooks.

Every epoch rewrites ``checkpoint.pt`` (model, optimiser, history, the model/dataset/training
configuration) and ``metrics.csv`` atomically, so an interrupted run loses at most one epoch and the
same command resumes it. Differences from the authors' code that we do *not* copy: Adam's state is
kept across epochs (they re-create the optimiser every epoch), batches are shuffled (they never
shuffle), and no "best" checkpoint is picked on the training loss.
"""

from __future__ import annotations

import csv
import dataclasses
import io
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import torch
from tqdm.auto import tqdm

from .data import DatasetSpec, atomic_write, load_or_make_dataset, make_dataset
from .geometry import GSPGeometry
from .losses import DEFAULT_BETA
from .metrics import pose_metrics
from .nn.base import PoseRegressor
from .nn.models import TINY_KWARGS, build_model, model_family
from .optim import MuonWithAdamW, muon_parameter_groups
from .settings import intra_op_threads
from .version import __version__

__all__ = [
    "PRESETS",
    "CheckpointMismatchError",
    "LoadedCheckpoint",
    "TrainConfig",
    "TrainResult",
    "evaluate",
    "load_checkpoint",
    "resolve_device",
    "steps_per_epoch",
    "train",
]

CHECKPOINT_FORMAT = "gspfk-checkpoint-v1"

OPTIMIZERS = ("adam", "adamw", "muon")
SCHEDULES = ("constant", "onecycle")

#: Training presets. ``"fast"`` also shrinks the model (:data:`gspfk.nn.models.TINY_KWARGS`) unless
#: ``model_kwargs`` are given: it is what tests and notebooks in fast mode (``gspfk.FAST``) run.
PRESETS = {
    "paper": dict(epochs=800, batch_size=4000, lr=1e-3, n_total=500_000, n_eval=100_000),
    "cpu": dict(epochs=15, batch_size=500, lr=1e-3, n_total=50_000, n_eval=10_000),
    "fast": dict(epochs=3, batch_size=200, lr=1e-3, n_total=4_000, n_eval=800),
    # the recipe beyond the paper (issue "learned FK on a laptop"): AdamW, one-cycle, clipping,
    # standardisation fitted on the training split; sized for about 15 minutes on 2 CPU cores
    "laptop": dict(
        epochs=40, batch_size=1024, lr=2e-3, n_total=500_000, n_eval=20_000, optimizer="adamw",
        weight_decay=1e-5, schedule="onecycle", grad_clip=1.0, standardize=True,
    ),
}  # fmt: skip


class CheckpointMismatchError(ValueError):
    """A checkpoint does not belong to the model or training run asked for."""


@dataclass
class TrainConfig:
    """Everything that determines a training run (stored in its checkpoint).

    ``n_total`` poses are generated (train/test 8:2, section 4.1); ``n_train`` (default: all of the
    training split) are used for training and ``n_eval`` test poses for the per-epoch metrics.
    """

    model: str = "gct-fkp"
    model_kwargs: dict = field(default_factory=dict)
    epochs: int = PRESETS["cpu"]["epochs"]
    batch_size: int = PRESETS["cpu"]["batch_size"]
    lr: float = 1e-3
    beta: float = DEFAULT_BETA
    n_total: int = PRESETS["cpu"]["n_total"]
    n_train: int | None = None
    n_eval: int = PRESETS["cpu"]["n_eval"]
    seed: int = 0
    data_seed: int = 0
    pivot: str = "base"
    device: str = "auto"
    dtype: str = "float32"
    # the recipe (the paper's defaults: Adam at a constant rate, no clipping, fixed scaling)
    optimizer: str = "adam"
    weight_decay: float = 0.0
    schedule: str = "constant"
    warmup_fraction: float = 0.1
    grad_clip: float | None = None
    standardize: bool = False
    #: exponential moving average of the weights (``torch.optim.swa_utils``), updated every step:
    #: ``w_ema <- d w_ema + (1 - d) w``; evaluation, the checkpoint's weights and the returned model
    #: are the average. ``None``: no averaging.
    ema_decay: float | None = None

    def __post_init__(self) -> None:
        model_family(self.model)  # raises ValueError for an unknown model
        for name in ("epochs", "batch_size", "n_total"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if self.n_total < 2:
            raise ValueError(f"n_total must be >= 2 (a training and a test split), got {self.n_total}")
        if self.n_train is not None and not (isinstance(self.n_train, int) and self.n_train >= 1):
            raise ValueError(
                f"n_train must be an integer >= 1 (or None: the whole training split), got {self.n_train!r}"
            )
        if not (isinstance(self.n_eval, int) and self.n_eval >= 0):
            raise ValueError(f"n_eval must be an integer >= 0, got {self.n_eval!r}")
        if not self.lr > 0:
            raise ValueError(f"lr must be positive, got {self.lr}")
        if self.optimizer not in OPTIMIZERS:
            raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {self.optimizer!r}")
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if not 0 < self.warmup_fraction < 1:
            raise ValueError(f"warmup_fraction must be in (0, 1), got {self.warmup_fraction}")
        if self.grad_clip is not None and not self.grad_clip > 0:
            raise ValueError(f"grad_clip must be positive or None, got {self.grad_clip}")
        if self.ema_decay is not None and not 0 < self.ema_decay < 1:
            raise ValueError(f"ema_decay must be in (0, 1) or None, got {self.ema_decay}")

    def make_optimizer(self, model: torch.nn.Module):
        """The optimiser of the recipe: Adam as in the paper, AdamW, or ``"muon"``: Muon on the
        hidden weight matrices and AdamW on the rest (:class:`gspfk.optim.MuonWithAdamW`)."""
        if self.optimizer == "adam":
            return torch.optim.Adam(model.parameters(), lr=self.lr, weight_decay=self.weight_decay)
        if self.optimizer == "muon":
            return MuonWithAdamW(muon_parameter_groups(model), lr=self.lr, weight_decay=self.weight_decay)
        return torch.optim.AdamW(model.parameters(), lr=self.lr, weight_decay=self.weight_decay)

    def make_schedule(self, opt, total_steps: int):
        """``None`` (constant rate) or one-cycle: linear warm-up over ``warmup_fraction`` of the
        steps to ``lr``, then cosine annealing to ``lr / 1e4``."""
        if self.schedule == "constant":
            return None
        return torch.optim.lr_scheduler.OneCycleLR(
            opt, max_lr=self.lr, total_steps=max(total_steps, 1), pct_start=self.warmup_fraction,
            anneal_strategy="cos", div_factor=25.0, final_div_factor=400.0,
        )  # fmt: skip

    @classmethod
    def preset(cls, name: str, **overrides) -> TrainConfig:
        """The preset ``name`` (see :data:`PRESETS`) with ``overrides`` (``None`` values ignored)."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; choose from {list(PRESETS)}")
        overrides = {k: v for k, v in overrides.items() if v is not None}
        if name == "fast" and "model_kwargs" not in overrides:
            overrides["model_kwargs"] = dict(TINY_KWARGS[model_family(overrides.get("model", cls.model))])
        return cls(**{**PRESETS[name], **overrides})

    def dataset_spec(self) -> DatasetSpec:
        return DatasetSpec(n=self.n_total, seed=self.data_seed, geometry=GSPGeometry.paper(pivot=self.pivot).as_dict())

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class TrainResult:
    """What :func:`train` returns.

    Attributes:
        model: the trained model, in eval mode.
        history: one dict per epoch (``epoch``, ``train_loss``, ``epoch_s`` and the Table 3 metrics).
        checkpoint: path of ``checkpoint.pt``, or ``None`` without ``out_dir``.
    """

    model: PoseRegressor
    history: list[dict]
    checkpoint: Path | None


def resolve_device(device: str = "auto") -> torch.device:
    """``"auto"``: cuda, then mps, then cpu."""
    if device == "auto":
        if torch.cuda.is_available():
            return torch.device("cuda")
        if getattr(torch.backends, "mps", None) is not None and torch.backends.mps.is_available():
            return torch.device("mps")
        return torch.device("cpu")
    return torch.device(device)


def _write_csv(path: Path, history: list[dict]) -> None:
    if not history:
        return
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(history[-1].keys()))
    w.writeheader()
    w.writerows(history)
    atomic_write(path, lambda p: p.write_text(buf.getvalue()))


def _diff(a: dict, b: dict, ignore=()) -> list[str]:
    keys = sorted(set(a) | set(b))
    return [f"{k}: {a.get(k)!r} != {b.get(k)!r}" for k in keys if k not in ignore and a.get(k) != b.get(k)]


def _read_checkpoint(path: Path) -> dict:
    """``torch.load`` with ``weights_only=True`` (tensors and plain containers only: a crafted file
    cannot run code), every failure turned into :class:`CheckpointMismatchError` naming the path."""
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}")
    if not path.is_file():
        raise CheckpointMismatchError(f"{path} is not a file")
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # truncated, empty, text, or a pickle that asks for code
        msg = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise CheckpointMismatchError(f"{path} cannot be read as a gspfk checkpoint ({msg})") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointMismatchError(f"{path} is not a gspfk checkpoint (format {CHECKPOINT_FORMAT})")
    return ckpt


class LoadedCheckpoint(NamedTuple):
    """What :func:`load_checkpoint` returns: the model (eval mode) and the checkpoint's dict."""

    model: PoseRegressor
    checkpoint: dict


def load_checkpoint(path, model: str | None = None, map_location="cpu", **model_overrides) -> LoadedCheckpoint:
    """Load a checkpoint written by :func:`train`; returns :class:`LoadedCheckpoint` ``(model, checkpoint)``.

    Loading never unpickles code (``weights_only=True``).

    Args:
        path: the ``checkpoint.pt`` file.
        model: if given, the model name the checkpoint must hold.
        map_location: device for the weights.
        model_overrides: constructor arguments the checkpoint's model config must agree with.

    Raises:
        FileNotFoundError: no such file.
        CheckpointMismatchError: unreadable, not a gspfk checkpoint, another model, or weights that do not fit.
    """
    path = Path(path)
    ckpt = _read_checkpoint(path)
    try:
        cfg = ckpt["train_config"]
        name, saved_kwargs, geometry = cfg["model"], cfg["model_kwargs"], ckpt["geometry"]
        state = ckpt["state_dict"]
    except (KeyError, TypeError) as e:
        raise CheckpointMismatchError(f"{path}: checkpoint lacks {e}") from None
    if model is not None and name != model:
        raise CheckpointMismatchError(f"{path} holds model {name!r}, not {model!r}")
    kwargs = {**saved_kwargs, **model_overrides}
    diffs = _diff(saved_kwargs, kwargs)
    if diffs:
        raise CheckpointMismatchError(f"{path}: model configuration differs: " + "; ".join(diffs))
    try:
        net = build_model(name, GSPGeometry.from_dict(geometry), **kwargs)
        net.load_state_dict(state)
    except (RuntimeError, ValueError, TypeError) as e:
        raise CheckpointMismatchError(f"{path}: weights do not fit model {name!r}: {e}") from None
    net.to(map_location).eval()
    return LoadedCheckpoint(net, ckpt)


# ---------------------------------------------------------------------------- training
def _train_split(config: TrainConfig, cache_dir, progress: bool = False):
    train_set, _ = load_or_make_dataset(config.dataset_spec(), cache_dir, progress=progress)
    if config.n_train is not None:
        if config.n_train > len(train_set):
            raise ValueError(f"n_train={config.n_train} exceeds the {len(train_set)} training poses of n_total")
        train_set = train_set[: config.n_train]
    return train_set


def _prepare(config: TrainConfig, model: PoseRegressor, device, dtype, cache_dir, progress: bool = False):
    train_set = _train_split(config, cache_dir, progress)
    _, test_set = load_or_make_dataset(config.dataset_spec(), cache_dir)
    test_set = test_set[: config.n_eval]
    inputs = model.encode(train_set.leg_lengths_mm.to(device=device))
    return inputs, train_set.to(dtype=dtype, device=device), test_set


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

    ``threads``: torch intra-op threads for the run (default: torch's, one per core). On a machine
    whose cores are busy, 1 avoids OpenMP's spin-waiting (see :class:`gspfk.settings.intra_op_threads`);
    the results do not depend on it.

    Resuming continues exactly where the run stopped (same weights, optimiser state and per-epoch
    shuffles as an uninterrupted run). A checkpoint in ``out_dir`` from a run with other settings
    (anything but ``epochs`` and ``device``) raises :class:`CheckpointMismatchError`.

    Under ``torchrun --nproc-per-node W`` the same call trains with DistributedDataParallel: every
    global batch of ``batch_size`` poses (the same seeded batches as one process) is cut into W
    equal shards, one per rank, and DDP averages the gradients, so the run follows the
    single-process one step for step (exactly so for models without BatchNorm: ResMLP; BatchNorm
    statistics stay per rank). Rank 0 writes the checkpoint and the log; both record the world size.
    """
    with intra_op_threads(threads):
        return _train(config or TrainConfig(), out_dir, resume=resume, progress=progress, cache_dir=cache_dir)


def _train(config: TrainConfig, out_dir, *, resume: bool, progress: bool, cache_dir) -> TrainResult:
    rank, world, device = _distributed(resolve_device(config.device))
    dtype = getattr(torch, config.dtype)
    geom = GSPGeometry.paper(pivot=config.pivot)
    torch.manual_seed(config.seed)
    model: PoseRegressor = build_model(config.model, geom, **config.model_kwargs).to(dtype=dtype, device=device)
    opt = config.make_optimizer(model)
    history: list[dict] = []
    start_epoch = 0
    ckpt_path = csv_path = None
    if out_dir is not None:
        out = Path(out_dir)
        if rank == 0:
            out.mkdir(parents=True, exist_ok=True)
        ckpt_path, csv_path = out / "checkpoint.pt", out / "metrics.csv"
        if resume and ckpt_path.exists():
            old = _read_checkpoint(ckpt_path)
            diffs = _diff(old.get("train_config", {}), config.as_dict(), ignore=("epochs", "device"))
            if diffs:
                raise CheckpointMismatchError(
                    f"{ckpt_path} was written by a run with other settings ({'; '.join(diffs)}); "
                    "use another output directory or resume=False (--no-resume)"
                )
            # with averaging, "state_dict" holds the average and "train_state_dict" the iterate
            model.load_state_dict(old.get("train_state_dict") or old["state_dict"])
            opt.load_state_dict(old["optimizer"])
            history = old["history"]
            start_epoch = old["epoch"] + 1
            resumed_schedule = old.get("schedule")
        else:
            old = resumed_schedule = None
    else:
        old = resumed_schedule = None

    train_set = _train_split(config, cache_dir)
    if config.standardize and start_epoch == 0:
        model.fit_scaling(train_set)  # buffers: saved with the weights, restored on resume
    inputs, targets, test_set = _prepare(config, model, device, dtype, cache_dir, progress and rank == 0)
    ema = None
    if config.ema_decay is not None:
        from torch.optim.swa_utils import AveragedModel, get_ema_multi_avg_fn

        # use_buffers: BatchNorm statistics and scaling buffers follow the average too
        ema = AveragedModel(model, multi_avg_fn=get_ema_multi_avg_fn(config.ema_decay), use_buffers=True)
        if old is not None and "train_state_dict" in old:
            ema.module.load_state_dict(old["state_dict"])
            ema.n_averaged.fill_(int(old.get("ema_n_averaged", 1)))
    evaluated = model if ema is None else ema.module
    n = inputs.shape[0]
    steps = steps_per_epoch(n, config.batch_size)
    sched = config.make_schedule(opt, config.epochs * steps)
    if sched is not None and resumed_schedule is not None:
        sched.load_state_dict(resumed_schedule)

    def save(epoch: int) -> None:
        if ckpt_path is None or rank != 0:
            return
        blob = {
            "format": CHECKPOINT_FORMAT,
            "gspfk_version": __version__,
            "train_config": config.as_dict(),
            "geometry": geom.as_dict(),
            "dataset_spec": config.dataset_spec().as_dict(),
            "epoch": epoch,
            "state_dict": {k: v.detach().cpu() for k, v in evaluated.state_dict().items()},
            "optimizer": opt.state_dict(),
            "schedule": sched.state_dict() if sched is not None else None,
            "history": history,
            "world_size": world,
        }
        if ema is not None:
            blob["train_state_dict"] = {k: v.detach().cpu() for k, v in model.state_dict().items()}
            blob["ema_n_averaged"] = int(ema.n_averaged)
        atomic_write(ckpt_path, lambda p: torch.save(blob, p))
        _write_csv(csv_path, history)

    net = model
    if world > 1:
        from torch.nn.parallel import DistributedDataParallel

        net = DistributedDataParallel(model)
    bar = tqdm(
        total=(config.epochs - start_epoch) * steps, disable=not progress or rank != 0, desc=config.model, unit="step"
    )
    try:
        for epoch in range(start_epoch, config.epochs):
            model.train()
            t0 = time.perf_counter()
            # A generator per epoch, seeded from (seed, epoch): a resumed run shuffles identically.
            perm = torch.randperm(n, generator=torch.Generator().manual_seed(config.seed * 1_000_003 + epoch))
            total = 0.0
            for idx in _batches(perm.to(device), config.batch_size):
                if world > 1:  # this rank's equal shard of the global batch
                    idx = idx[: idx.numel() - idx.numel() % world].chunk(world)[rank]
                opt.zero_grad(set_to_none=True)
                loss = model.loss(net(inputs[idx]), targets[idx], beta=config.beta)
                loss.backward()
                if config.grad_clip is not None:
                    torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
                opt.step()
                if sched is not None:
                    sched.step()
                if ema is not None:
                    ema.update_parameters(model)
                value = loss.detach()
                if world > 1:  # the global batch's mean loss, for the log
                    import torch.distributed as dist

                    dist.all_reduce(value)
                    value = value / world
                total += float(value) * idx.numel() * world
                bar.update(1)
            row = {"epoch": epoch, "train_loss": total / n, "epoch_s": time.perf_counter() - t0}
            row["wall_s"] = (history[-1]["wall_s"] if history else 0.0) + row["epoch_s"]
            row["lr"] = opt.param_groups[0]["lr"]
            row["world_size"] = world
            if len(test_set):
                bar.set_postfix_str(f"epoch {epoch + 1}: evaluating {len(test_set):,} test poses")
                position_mm, rotation = evaluated.predict(test_set.leg_lengths_mm, batch_size=4000)
                row.update(pose_metrics(position_mm, rotation, test_set.position_mm, test_set.rotation))
            history.append(row)
            bar.set_postfix(loss=f"{row['train_loss']:.4g}", trans_mm=f"{row.get('trans_mean_mm', float('nan')):.3g}")
            save(epoch)
    except KeyboardInterrupt:
        bar.close()
        done = history[-1]["epoch"] if history else -1
        print(f"\ninterrupted: the last checkpoint holds epoch {done}; run the same command again to resume")
        raise
    bar.close()
    evaluated.eval()
    return TrainResult(evaluated, history, ckpt_path)


def evaluate(checkpoint, n_test: int | None = None, seed: int | None = None, cache_dir=None) -> dict:
    """Table 3 / Table 4 metrics (:func:`gspfk.metrics.pose_metrics`) of a checkpoint.

    Args:
        checkpoint: path of a ``checkpoint.pt``.
        n_test: number of test poses (default: the whole test split, or 10,000 fresh poses).
        seed: if given, evaluate on ``n_test`` fresh Table 1 poses drawn with this seed instead of
            the checkpoint's own test split.
        cache_dir: dataset cache directory.

    Returns:
        The metrics dict plus ``model`` and ``epoch``.
    """
    if n_test is not None and not (isinstance(n_test, int) and n_test >= 1):
        raise ValueError(f"n_test must be an integer >= 1, got {n_test!r}")
    model, ckpt = load_checkpoint(checkpoint)
    geom = GSPGeometry.from_dict(ckpt["geometry"])
    if seed is not None:
        test = make_dataset(geom, n_test or 10_000, seed=seed)
    else:
        _, test = load_or_make_dataset(DatasetSpec(**ckpt["dataset_spec"]), cache_dir)
        if n_test is not None:
            test = test[:n_test]
    position_mm, rotation = model.predict(test.leg_lengths_mm, batch_size=4000)
    m = pose_metrics(position_mm, rotation, test.position_mm, test.rotation)
    m["model"] = ckpt["train_config"]["model"]
    m["epoch"] = ckpt["epoch"]
    return m
