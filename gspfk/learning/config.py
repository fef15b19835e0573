"""What determines a training run: :class:`TrainConfig` and the trainer's :data:`PRESETS`.

Presets: ``"paper"`` is section 4.3 (Adam, lr 1e-3, batch 4000, 800 epochs, 400k/100k poses;
``tests/test_records.py`` ties it to :data:`gspfk.paper.SECTION_4_3` and :data:`gspfk.paper.TABLE1`);
``"cpu"`` (the default) trains in minutes on a laptop CPU; ``"fast"`` is for tests and notebooks;
``"laptop"`` is the recipe of the shipped weights. Importable from :mod:`gspfk.learning.train` too.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import torch

from ..data import MAX_POSES, DatasetSpec, check_seed
from ..geometry import GSPGeometry
from ..nn.losses import DEFAULT_BETA
from ..nn.models import TINY_KWARGS, model_family, model_spec
from ..platform import Platform
from .optim import MuonWithAdamW, muon_parameter_groups

__all__ = [
    "MAX_LR",
    "OPTIMIZERS",
    "PRESETS",
    "SCHEDULES",
    "TrainConfig",
    "check_recipe",
    "make_onecycle",
    "make_optimizer",
]

OPTIMIZERS = ("adam", "adamw", "muon", "muon-stacked")
SCHEDULES = ("constant", "onecycle")


#: The largest learning rate a trainer takes (every model here diverges far below it, and a float32
#: optimiser state cannot even hold a rate such as 1e300).
MAX_LR = 10.0


def check_recipe(config, extra_numbers: tuple[str, ...] = ()) -> None:
    """The checks every trainer's configuration shares: ``lr`` (in ``(0, MAX_LR]``), ``weight_decay``
    and ``extra_numbers`` (finite, >= 0), ``optimizer``, ``grad_clip``, ``warmup_fraction`` and the
    seeds (``seed``, ``data_seed`` where the configuration has one: :func:`gspfk.sampling.check_seed`).

    Raises:
        ValueError: naming the first bad field and its value.
        TypeError: a seed that is not an integer.
    """
    for name in ("seed", "data_seed"):
        if hasattr(config, name):
            check_seed(getattr(config, name), name)
    for name in ("lr", *extra_numbers, "weight_decay"):
        v = getattr(config, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
            raise ValueError(f"{name} must be a finite number >= 0, got {v!r}")
    if not 0 < config.lr <= MAX_LR:
        raise ValueError(f"lr must be a number in (0, {MAX_LR:g}] (gspfk.learning.config.MAX_LR), got {config.lr}")
    if config.optimizer not in OPTIMIZERS:
        raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {config.optimizer!r}")
    if not 0 < config.warmup_fraction < 1:
        raise ValueError(f"warmup_fraction must be in (0, 1), got {config.warmup_fraction}")
    if config.grad_clip is not None and not 0 < config.grad_clip < math.inf:
        raise ValueError(f"grad_clip must be positive or None, got {config.grad_clip}")


def make_optimizer(name: str, model: torch.nn.Module, lr: float, weight_decay: float = 0.0):
    """Adam as in the paper, AdamW, or ``"muon"``: Muon on the hidden weight matrices and AdamW on
    the rest (:class:`gspfk.learning.optim.MuonWithAdamW`); ``"muon-stacked"`` also on the graph
    convolutions' stacks of per-term weight matrices (``muon_parameter_groups(stacked=True)``)."""
    if name == "adam":
        return torch.optim.Adam(model.parameters(), lr=lr, weight_decay=weight_decay)
    if name in ("muon", "muon-stacked"):
        groups = muon_parameter_groups(model, stacked=name == "muon-stacked")
        return MuonWithAdamW(groups, lr=lr, weight_decay=weight_decay)
    if name == "adamw":
        return torch.optim.AdamW(model.parameters(), lr=lr, weight_decay=weight_decay)
    raise ValueError(f"optimizer must be one of {OPTIMIZERS}, got {name!r}")


def make_onecycle(opt, lr: float, total_steps: int, warmup_fraction: float = 0.1):
    """One-cycle: linear warm-up over ``warmup_fraction`` of the steps to ``lr``, then cosine
    annealing to ``lr / 1e4``. The warm-up takes at least 2 steps (torch's one-cycle divides by
    zero on a 1-step phase), so runs of fewer than 20 steps warm up a little longer."""
    total = max(int(total_steps), 4)
    return torch.optim.lr_scheduler.OneCycleLR(
        opt, max_lr=lr, total_steps=total, pct_start=min(max(warmup_fraction, 2.0 / total), 0.5),
        anneal_strategy="cos", div_factor=25.0, final_div_factor=400.0,
    )  # fmt: skip


#: Training presets. ``"fast"`` also shrinks the model (:data:`gspfk.nn.models.TINY_KWARGS`) unless
#: ``model_kwargs`` are given: it is what tests and notebooks in fast mode (``gspfk.FAST``) run.
PRESETS = {
    "paper": dict(epochs=800, batch_size=4000, lr=1e-3, n_total=500_000, n_eval=100_000),
    "cpu": dict(epochs=15, batch_size=500, lr=1e-3, n_total=50_000, n_eval=10_000),
    "fast": dict(epochs=3, batch_size=200, lr=1e-3, n_total=4_000, n_eval=800),
    # the recipe beyond the paper (issue "learned FK on a laptop"): AdamW, one-cycle, clipping,
    # standardisation fitted on the training split; sized for a laptop CPU (each shipped run's wall
    # time is its metadata's train_wall_s)
    "laptop": dict(
        epochs=40, batch_size=1024, lr=2e-3, n_total=500_000, n_eval=20_000, optimizer="adamw",
        weight_decay=1e-5, schedule="onecycle", grad_clip=1.0, standardize=True,
    ),
}  # fmt: skip


@dataclass
class TrainConfig:
    """Everything that determines a training run (stored in its checkpoint).

    ``n_total`` poses are generated (train/test 8:2, section 4.1); ``n_train`` (default: all of the
    training split) are used for training and ``n_eval`` test poses for the per-epoch metrics.

    ``platform``: ``None`` (the paper's platform with ``pivot``, Table 1 poses) or the platform to
    learn, a :class:`~gspfk.platform.Platform` (stored as :func:`gspfk.platform.platform_dict`,
    plain data): the model is built on its geometry and its poses are drawn from its own workspace
    box within its stroke and joint limits (:meth:`gspfk.data.DatasetSpec.for_platform`).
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
    platform: dict | None = None

    def __post_init__(self) -> None:
        if self.platform is not None:
            from ..platform import platform_dict, platform_from_dict

            p = self.platform if isinstance(self.platform, Platform) else platform_from_dict(self.platform)
            self.platform = platform_dict(p)  # (plain data: a checkpoint and a weights JSON carry it)
            if self.pivot != "base":
                raise ValueError(f"pivot applies to the paper's platform; a platform sets its own, got {self.pivot!r}")
        if model_spec(self.model).conditioned:  # (raises ValueError for an unknown model)
            raise ValueError(
                f"{self.model!r} is conditioned on the platform and trains on many platforms: "
                "use gspfk.learning.train_platforms.train_platforms"
            )
        for name in ("epochs", "batch_size", "n_total"):
            v = getattr(self, name)
            if not (isinstance(v, int) and v >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        if not 3 <= self.n_total <= MAX_POSES:
            raise ValueError(
                f"n_total must be in [3, {MAX_POSES:,}] (gspfk.data.MAX_POSES): its 8:2 split needs a test pose, "
                f"got {self.n_total}"
            )
        if self.n_train is not None and not (isinstance(self.n_train, int) and self.n_train >= 1):
            raise ValueError(
                f"n_train must be an integer >= 1 (or None: the whole training split), got {self.n_train!r}"
            )
        if not (isinstance(self.n_eval, int) and self.n_eval >= 0):
            raise ValueError(f"n_eval must be an integer >= 0, got {self.n_eval!r}")
        check_recipe(self, extra_numbers=("beta",))
        if self.schedule not in SCHEDULES:
            raise ValueError(f"schedule must be one of {SCHEDULES}, got {self.schedule!r}")
        if self.ema_decay is not None and not 0 < self.ema_decay < 1:
            raise ValueError(f"ema_decay must be in (0, 1) or None, got {self.ema_decay}")

    def make_optimizer(self, model: torch.nn.Module):
        """The optimiser of the recipe (:func:`make_optimizer`)."""
        return make_optimizer(self.optimizer, model, self.lr, self.weight_decay)

    def make_schedule(self, opt, total_steps: int):
        """``None`` (constant rate) or one-cycle (:func:`make_onecycle`)."""
        if self.schedule == "constant":
            return None
        return make_onecycle(opt, self.lr, total_steps, self.warmup_fraction)

    @classmethod
    def preset(cls, name: str, **overrides) -> TrainConfig:
        """The preset ``name`` (see :data:`PRESETS`) with ``overrides`` (``None`` values ignored)."""
        if name not in PRESETS:
            raise ValueError(f"unknown preset {name!r}; choose from {list(PRESETS)}")
        overrides = {k: v for k, v in overrides.items() if v is not None}
        if name == "fast" and "model_kwargs" not in overrides:
            overrides["model_kwargs"] = dict(TINY_KWARGS[model_family(overrides.get("model", cls.model))])
        return cls(**{**PRESETS[name], **overrides})

    def get_platform(self) -> Platform:
        """The platform learned: ``platform``'s, or the paper's (Table 2 with ``pivot``, Table 1, no limits)."""
        if self.platform is None:
            return Platform("paper", GSPGeometry.paper(pivot=self.pivot))
        from ..platform import platform_from_dict

        return platform_from_dict(self.platform)

    def dataset_spec(self) -> DatasetSpec:
        if self.platform is not None:
            return DatasetSpec.for_platform(self.get_platform(), self.n_total, self.data_seed)
        return DatasetSpec(n=self.n_total, seed=self.data_seed, geometry=GSPGeometry.paper(pivot=self.pivot).as_dict())

    def as_dict(self) -> dict:
        return dataclasses.asdict(self)
