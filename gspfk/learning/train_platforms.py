"""Seeded, resumable training of the networks conditioned on the platform (:mod:`gspfk.nn.conditioned`).

:func:`gspfk.learning.train.train` learns one platform; :func:`train_platforms` learns many at once: every
training pose comes with its own platform's 36 hinge coordinates (:mod:`gspfk.platforms.data`). The
budget is counted in optimiser steps (so a result does not depend on what else the machine runs),
with the recipe of :mod:`gspfk.learning.config` (Muon on the hidden matrices and AdamW on the rest,
one-cycle, clipping). Every ``eval_every`` steps the run appends a row to its history (train loss,
wall time, validation medians on unseen platforms of each regime) and, with ``out_dir``, rewrites
``checkpoint.pt`` and ``metrics.csv`` atomically, so an interrupted run loses at most
``eval_every`` steps and the same call resumes it exactly (batch order seeded from ``(seed,
epoch)``). One process: these models have no BatchNorm, but DDP is not wired here.
"""

from __future__ import annotations

import dataclasses
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

import torch
from tqdm.auto import tqdm

from ..nn.conditioned import ConditionedRegressor
from ..nn.models import build_model, model_spec
from ..platforms.data import PlatformSplitSpec, load_or_make_platform_splits
from ..platforms.family import PlatformDataset
from ..settings import flush_denormal, intra_op_threads
from ..version import __version__
from .checkpoint import CheckpointMismatchError, config_diff, read_checkpoint, write_checkpoint, write_metrics_csv
from .config import check_recipe, make_onecycle, make_optimizer
from .lock import folder_lock
from .metrics import pose_metrics

__all__ = ["PlatformTrainConfig", "PlatformTrainResult", "evaluate_platforms", "train_platforms"]


@dataclass
class PlatformTrainConfig:
    """Everything that determines a run of :func:`train_platforms` (stored in its checkpoint).

    ``data`` holds the :class:`~gspfk.platforms.data.PlatformSplitSpec` arguments (the default spec
    when empty); ``n_eval`` is the number of validation poses per regime behind each history row.
    """

    model: str = "resmlp-any"
    model_kwargs: dict = field(default_factory=dict)
    data: dict = field(default_factory=dict)
    steps: int = 2000
    batch_size: int = 512
    lr: float = 2e-3
    optimizer: str = "muon"
    weight_decay: float = 1e-5
    grad_clip: float | None = 1.0
    warmup_fraction: float = 0.1
    seed: int = 0
    dtype: str = "float32"
    eval_every: int = 250
    n_eval: int = 2000

    def __post_init__(self) -> None:
        if not model_spec(self.model).conditioned:  # (ValueError for an unknown name)
            raise ValueError(f"{self.model!r} knows one platform: train it with gspfk.learning.train.train")
        for name in ("steps", "batch_size", "eval_every", "n_eval"):
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        check_recipe(self)
        if self.dtype not in ("float32", "float64"):
            raise ValueError(f"dtype must be 'float32' or 'float64', got {self.dtype!r}")
        self.split_spec()  # bad data arguments fail here, not after the model is built

    def split_spec(self) -> PlatformSplitSpec:
        try:
            return PlatformSplitSpec(**self.data)
        except TypeError as e:
            raise ValueError(f"data: {e}") from None

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


class PlatformTrainResult(NamedTuple):
    """What :func:`train_platforms` returns: the model (eval mode), its history (one row per
    ``eval_every`` steps) and the checkpoint path (``None`` without ``out_dir``)."""

    model: ConditionedRegressor
    history: list[dict]
    checkpoint: Path | None


class _Targets(NamedTuple):
    position_mm: torch.Tensor
    rotation: torch.Tensor


def evaluate_platforms(model: ConditionedRegressor, datasets: dict[str, PlatformDataset], n: int | None = None):
    """``{name: pose_metrics}`` of ``model`` on each dataset's first ``n`` poses (all by default),
    each pose predicted on its own platform (net only, no solver). A one-platform model ignores the
    platforms: its numbers are the bias of applying it blindly."""
    out = {}
    for name, ds in datasets.items():
        k = len(ds.leg_lengths_mm) if n is None else min(n, len(ds.leg_lengths_mm))
        pos, rot = model.predict(ds.leg_lengths_mm[:k], geometry=ds.hinge_points_mm()[:k])
        out[name] = pose_metrics(pos, rot, ds.position_mm[:k], ds.rotation[:k])
    return out


def _val_row(model, val: dict, n_eval: int) -> dict:
    row = {}
    for regime, m in evaluate_platforms(model, val, n_eval).items():
        row[f"{regime}_trans_median_mm"] = m["trans_median_mm"]
        row[f"{regime}_rot_median_deg"] = m["rot_median_deg"]
    return row


def _resume(path: Path | None, config: PlatformTrainConfig, model, opt, sched) -> tuple[int, list]:
    """``(step, history)`` of a checkpoint loaded into ``model``, ``opt`` and ``sched``, or ``(0, [])``."""
    if path is None or not path.is_file():
        return 0, []
    old = read_checkpoint(path)
    diffs = config_diff(old.get("platform_train_config", {}), config.as_dict(), ignore=("eval_every",))
    if diffs:
        raise CheckpointMismatchError(
            f"{path} was written by a run with other settings ({'; '.join(diffs)}); "
            "use another output directory or resume=False"
        )
    model.load_state_dict(old["state_dict"])
    opt.load_state_dict(old["optimizer"])
    sched.load_state_dict(old["schedule"])
    return int(old["step"]), list(old["history"])


def _save(path: Path, config, model, opt, sched, step: int, history: list) -> None:
    write_checkpoint(path, {
        "gspfk_version": __version__, "platform_train_config": config.as_dict(), "step": step,
        "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
        "optimizer": opt.state_dict(), "schedule": sched.state_dict(), "history": history,
    })  # fmt: skip
    write_metrics_csv(path.with_name("metrics.csv"), history)


def train_platforms(
    config: PlatformTrainConfig | None = None,
    out_dir: str | os.PathLike | None = None,
    *,
    resume: bool = True,
    progress: bool = True,
    cache_dir=None,
    threads: int | None = None,
    until_step: int | None = None,
) -> PlatformTrainResult:
    """Train ``config.model`` on the platform splits of ``config.data`` for ``config.steps`` steps.

    Args:
        config: the run (default :class:`PlatformTrainConfig()`).
        out_dir: where ``checkpoint.pt`` and ``metrics.csv`` go; the run resumes from them.
        resume: ``False`` starts afresh even when ``out_dir`` holds a checkpoint.
        progress: a tqdm bar over the steps.
        cache_dir: the platform splits' cache (:func:`gspfk.platforms.data.load_or_make_platform_splits`).
        threads: torch intra-op threads for the run (the results do not depend on it).
        until_step: stop this call at that step (a checkpoint is written there) and resume later:
            the run is the same as one uninterrupted call.

    Raises:
        gspfk.learning.checkpoint.CheckpointMismatchError: ``out_dir`` holds a run with other settings.
        gspfk.learning.lock.FolderLockedError: another process trains into ``out_dir``.
    """
    config = config or PlatformTrainConfig()
    with intra_op_threads(threads), folder_lock(out_dir, "training run"), flush_denormal():
        return _train(config, out_dir, resume, progress, cache_dir, until_step or config.steps)


def _train(config: PlatformTrainConfig, out_dir, resume, progress, cache_dir, stop: int) -> PlatformTrainResult:
    splits = load_or_make_platform_splits(config.split_spec(), cache_dir)
    torch.manual_seed(config.seed)
    model = build_model(config.model, **config.model_kwargs).to(dtype=getattr(torch, config.dtype))
    opt = make_optimizer(config.optimizer, model, config.lr, config.weight_decay)
    sched = make_onecycle(opt, config.lr, config.steps, config.warmup_fraction)
    ckpt = None
    if out_dir is not None:
        Path(out_dir).mkdir(parents=True, exist_ok=True)
        ckpt = Path(out_dir) / "checkpoint.pt"
    step, history = _resume(ckpt, config, model, opt, sched) if resume else (0, [])
    tr = splits.train
    hinges = tr.hinge_points_mm()
    if step == 0:
        model.fit_platform_scaling(tr.leg_lengths_mm, hinges, tr.position_mm)
    inputs = model.encode(tr.leg_lengths_mm, hinges)
    dt = inputs.dtype
    targets = _Targets(tr.position_mm.to(dt), tr.rotation.to(dt))
    n, bs = len(inputs), config.batch_size
    per_epoch = max(n // bs, 1)  # full batches only: every step sees batch_size poses
    bar = tqdm(total=config.steps, initial=step, desc=config.model, disable=not progress, unit="step")
    wall0, loss_sum, loss_n = (history[-1]["wall_s"] if history else 0.0), 0.0, 0
    t0 = time.perf_counter()
    model.train()
    while step < min(stop, config.steps):
        epoch, offset = divmod(step, per_epoch)
        perm = torch.randperm(n, generator=torch.Generator().manual_seed(config.seed * 1_000_003 + epoch))
        idx = perm[offset * bs : (offset + 1) * bs]
        opt.zero_grad(set_to_none=True)
        loss = model.loss(model(inputs[idx]), _Targets(targets.position_mm[idx], targets.rotation[idx]))
        loss.backward()
        if config.grad_clip is not None:
            torch.nn.utils.clip_grad_norm_(model.parameters(), config.grad_clip)
        opt.step()
        sched.step()
        step += 1
        loss_sum, loss_n = loss_sum + float(loss.detach()), loss_n + 1
        bar.update(1)
        if step % config.eval_every == 0 or step in (config.steps, stop):
            row = {"step": step, "train_loss": loss_sum / loss_n, "wall_s": wall0 + time.perf_counter() - t0}
            row.update(_val_row(model, splits.val, config.n_eval))
            model.train()
            history.append(row)
            loss_sum, loss_n = 0.0, 0
            bar.set_postfix_str(", ".join(f"{k.split('_')[0]} {v:.3g}" for k, v in row.items() if "median" in k))
            if ckpt is not None:
                _save(ckpt, config, model, opt, sched, step, history)
    bar.close()
    return PlatformTrainResult(model.eval(), history, ckpt)
