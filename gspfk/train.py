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
import math
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

import torch
from tqdm.auto import tqdm

from . import __version__
from .data import DatasetSpec, FKDataset, atomic_write, load_or_make_dataset
from .geometry import GSPGeometry
from .kinematics import leg_displacements
from .losses import DEFAULT_BETA, mse_pose_loss, pose_loss
from .metrics import TABLE3_KEYS, pose_metrics
from .nn.models import MLPBaseline, build_model
from .rotations import representation_to_matrix, rotation_euler_to_matrix

__all__ = [
    "PRESETS",
    "CheckpointMismatchError",
    "TrainConfig",
    "TrainResult",
    "evaluate",
    "fast_mode",
    "format_table3_row",
    "load_checkpoint",
    "predict",
    "resolve_device",
    "train",
]

CHECKPOINT_FORMAT = "gspfk-checkpoint-v1"

PRESETS = {
    "paper": dict(epochs=800, batch_size=4000, lr=1e-3, n_total=500_000, n_eval=100_000),
    "cpu": dict(epochs=15, batch_size=500, lr=1e-3, n_total=50_000, n_eval=10_000),
    "fast": dict(epochs=2, batch_size=256, lr=1e-3, n_total=2_500, n_eval=500),
}


def fast_mode() -> bool:
    """True when ``GSPFK_FAST`` is set to a true value (tests and notebooks under nbval)."""
    return os.environ.get("GSPFK_FAST", "").strip().lower() not in ("", "0", "false", "no")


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

    @classmethod
    def preset(cls, name: str, **overrides) -> TrainConfig:
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; choose from {list(PRESETS)}")
        return cls(**{**PRESETS[name], **{k: v for k, v in overrides.items() if v is not None}})

    def dataset_spec(self) -> DatasetSpec:
        return DatasetSpec(n=self.n_total, seed=self.data_seed, geometry=GSPGeometry.paper(pivot=self.pivot).as_dict())

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)


@dataclass
class TrainResult:
    model: torch.nn.Module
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


# ---------------------------------------------------------------------------- model I/O helpers
def model_input(model: torch.nn.Module, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
    """What ``model.forward`` takes: displacements for the MLPs, messages for GCT-FKP."""
    if isinstance(model, MLPBaseline):
        return leg_displacements(model.geometry, leg_lengths_mm.double())
    return model.message(leg_lengths_mm.double())


def _outputs_to_pose(model, out):
    if isinstance(model, MLPBaseline):
        return out[:, :3], rotation_euler_to_matrix(out[:, 3:])
    p, r = out
    return p, representation_to_matrix(model.rotation, r)


def _loss(model, inp, pos, R, eul, beta):
    out = model(inp)
    if isinstance(model, MLPBaseline):
        return mse_pose_loss(out, pos, eul)
    p, Rp = _outputs_to_pose(model, out)
    return pose_loss(p, Rp, pos, R, beta)


@torch.no_grad()
def predict(model: torch.nn.Module, leg_lengths_mm: torch.Tensor, batch_size: int = 4000):
    """Batched eval-mode prediction: ``(N, 6)`` mm -> ``(position_mm (N, 3), R (N, 3, 3))`` float64."""
    was = model.training
    model.eval()
    p_dtype = next(model.parameters()).dtype
    dev = next(model.parameters()).device
    ps, Rs = [], []
    for legs in leg_lengths_mm.reshape(-1, 6).split(batch_size):
        p, R = _outputs_to_pose(model, model(model_input(model, legs).to(dtype=p_dtype, device=dev)))
        ps.append(p.double().cpu())
        Rs.append(R.double().cpu())
    model.train(was)
    return torch.cat(ps), torch.cat(Rs)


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


def load_checkpoint(path, model: str | None = None, map_location="cpu", **model_overrides):
    """Load a checkpoint written by :func:`train`; returns ``(model, checkpoint_dict)``.

    Args:
        model: if given, the model name the checkpoint must hold.
        model_overrides: constructor arguments the checkpoint's model config must agree with.

    Raises:
        FileNotFoundError: no such file.
        CheckpointMismatchError: not a gspfk checkpoint, another model, or weights that do not fit.
    """
    path = Path(path)
    if not path.exists():
        raise FileNotFoundError(f"no checkpoint at {path}")
    ckpt = torch.load(path, map_location=map_location, weights_only=False)
    if not isinstance(ckpt, dict) or ckpt.get("format") != CHECKPOINT_FORMAT:
        raise CheckpointMismatchError(f"{path} is not a gspfk checkpoint (format {CHECKPOINT_FORMAT})")
    cfg = ckpt["train_config"]
    if model is not None and cfg["model"] != model:
        raise CheckpointMismatchError(f"{path} holds model {cfg['model']!r}, not {model!r}")
    kwargs = {**cfg["model_kwargs"], **model_overrides}
    diffs = _diff(cfg["model_kwargs"], kwargs)
    if diffs:
        raise CheckpointMismatchError(f"{path}: model configuration differs: " + "; ".join(diffs))
    net = build_model(cfg["model"], GSPGeometry.from_dict(ckpt["geometry"]), **kwargs)
    try:
        net.load_state_dict(ckpt["state_dict"])
    except RuntimeError as e:
        raise CheckpointMismatchError(f"{path}: weights do not fit model {cfg['model']!r}: {e}") from None
    net.eval()
    return net, ckpt


# ---------------------------------------------------------------------------- training
def _prepare(config: TrainConfig, model, device, dtype, cache_dir):
    train_set, test_set = load_or_make_dataset(config.dataset_spec(), cache_dir)
    if config.n_train is not None:
        if config.n_train > len(train_set):
            raise ValueError(f"n_train={config.n_train} exceeds the {len(train_set)} training poses of n_total")
        train_set = train_set[: config.n_train]
    test_set = test_set[: config.n_eval]

    def tensors(ds: FKDataset):
        return (
            model_input(model, ds.leg_lengths_mm).to(dtype=dtype, device=device),
            ds.position_mm.to(dtype=dtype, device=device),
            ds.rotation.to(dtype=dtype, device=device),
            ds.euler_rad.to(dtype=dtype, device=device),
        )

    return tensors(train_set), test_set


def train(
    config: TrainConfig | None = None,
    out_dir: str | os.PathLike | None = None,
    *,
    resume: bool = True,
    progress: bool = True,
    cache_dir=None,
) -> TrainResult:
    """Train ``config.model``; with ``out_dir``, checkpoint every epoch and resume from it.

    Resuming continues exactly where the run stopped (same weights, optimiser state and per-epoch
    shuffles as an uninterrupted run). A checkpoint in ``out_dir`` from a run with other settings
    (anything but ``epochs`` and ``device``) raises :class:`CheckpointMismatchError`.
    """
    config = config or TrainConfig()
    device = resolve_device(config.device)
    dtype = getattr(torch, config.dtype)
    geom = GSPGeometry.paper(pivot=config.pivot)
    torch.manual_seed(config.seed)
    model = build_model(config.model, geom, **config.model_kwargs).to(dtype=dtype, device=device)
    opt = torch.optim.Adam(model.parameters(), lr=config.lr)
    history: list[dict] = []
    start_epoch = 0
    ckpt_path = csv_path = None
    if out_dir is not None:
        out = Path(out_dir)
        out.mkdir(parents=True, exist_ok=True)
        ckpt_path, csv_path = out / "checkpoint.pt", out / "metrics.csv"
        if resume and ckpt_path.exists():
            old = torch.load(ckpt_path, map_location="cpu", weights_only=False)
            diffs = _diff(old.get("train_config", {}), config.as_dict(), ignore=("epochs", "device"))
            if diffs:
                raise CheckpointMismatchError(
                    f"{ckpt_path} was written by a run with other settings ({'; '.join(diffs)}); "
                    "use another output directory or resume=False (--no-resume)"
                )
            model.load_state_dict(old["state_dict"])
            opt.load_state_dict(old["optimizer"])
            history = old["history"]
            start_epoch = old["epoch"] + 1

    (X, pos, R, eul), test_set = _prepare(config, model, device, dtype, cache_dir)
    n = X.shape[0]
    steps = math.ceil(n / config.batch_size)

    def save(epoch: int) -> None:
        if ckpt_path is None:
            return
        blob = {
            "format": CHECKPOINT_FORMAT,
            "gspfk_version": __version__,
            "train_config": config.as_dict(),
            "geometry": geom.as_dict(),
            "dataset_spec": config.dataset_spec().as_dict(),
            "epoch": epoch,
            "state_dict": {k: v.detach().cpu() for k, v in model.state_dict().items()},
            "optimizer": opt.state_dict(),
            "history": history,
        }
        atomic_write(ckpt_path, lambda p: torch.save(blob, p))
        _write_csv(csv_path, history)

    bar = tqdm(total=(config.epochs - start_epoch) * steps, disable=not progress, desc=config.model, unit="step")
    try:
        for epoch in range(start_epoch, config.epochs):
            model.train()
            t0 = time.perf_counter()
            # A generator per epoch, seeded from (seed, epoch): a resumed run shuffles identically.
            perm = torch.randperm(n, generator=torch.Generator().manual_seed(config.seed * 1_000_003 + epoch))
            total = 0.0
            for idx in perm.to(device).split(config.batch_size):
                opt.zero_grad(set_to_none=True)
                loss = _loss(model, X[idx], pos[idx], R[idx], eul[idx], config.beta)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * idx.numel()
                bar.update(1)
            row = {"epoch": epoch, "train_loss": total / n, "epoch_s": time.perf_counter() - t0}
            if len(test_set):
                p, Rp = predict(model, test_set.leg_lengths_mm)
                row.update(pose_metrics(p, Rp, test_set.position_mm, test_set.rotation))
            history.append(row)
            bar.set_postfix(loss=f"{row['train_loss']:.4g}", trans_mm=f"{row.get('trans_mean_mm', float('nan')):.3g}")
            save(epoch)
    except KeyboardInterrupt:
        bar.close()
        done = history[-1]["epoch"] if history else -1
        print(f"\ninterrupted: the last checkpoint holds epoch {done}; run the same command again to resume")
        raise
    bar.close()
    model.eval()
    return TrainResult(model, history, ckpt_path)


def evaluate(checkpoint, n_test: int | None = None, seed: int | None = None, cache_dir=None) -> dict:
    """``pose_metrics`` of a checkpoint on its own test split, or, with ``seed``, on ``n_test``
    fresh Table 1 poses drawn with that seed."""
    from .data import make_dataset

    model, ckpt = load_checkpoint(checkpoint)
    geom = GSPGeometry.from_dict(ckpt["geometry"])
    if seed is not None:
        test = make_dataset(geom, n_test or 10_000, seed=seed)
    else:
        _, test = load_or_make_dataset(DatasetSpec(**ckpt["dataset_spec"]), cache_dir)
        if n_test is not None:
            test = test[:n_test]
    p, R = predict(model, test.leg_lengths_mm)
    m = pose_metrics(p, R, test.position_mm, test.rotation)
    m["model"] = ckpt["train_config"]["model"]
    m["epoch"] = ckpt["epoch"]
    return m


def format_table3_row(name: str, m: dict) -> str:
    """One Table 3-style line: translation Md, Mn, Acc0.5, Acc1 | rotation Md, Mn, Acc0.5, Acc1."""
    v = [m[k] for k in TABLE3_KEYS]
    return (
        f"{name:<24} {v[0]:7.2f} {v[1]:7.2f} {v[2]:7.1f} {v[3]:7.1f} | {v[4]:7.2f} {v[5]:7.2f} {v[6]:7.1f} {v[7]:7.1f}"
    )


TABLE3_HEADER = (
    f"{'method':<24} {'Md mm':>7} {'Mn mm':>7} {'<0.5mm':>7} {'<1mm':>7} | "
    f"{'Md deg':>7} {'Mn deg':>7} {'<0.5d':>7} {'<1deg':>7}"
)
