"""The model registry: GCT-FKP's variants (Tables 6-7), the MLP baselines (Table 3), the models
beyond the paper and those conditioned on the platform.

Every model is a :class:`~gspfk.nn.base.PoseRegressor`: ``predict(leg_lengths_mm)`` gives
``(position_mm, rotation)``; ``encode`` builds the network input (the graph-geometric message for
GCT-FKP, leg displacements for the MLPs), ``forward`` maps it to raw outputs, ``decode`` maps raw
outputs to the pose.

GCT-FKP itself lives in :mod:`gspfk.nn.gctfkp` (importable from here as before). The MLPs take raw
displacements in mm and output mm and rad, as the paper's baselines do (identity scaling), in
buffers, so a checkpoint carries them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import nn

from ..data import FKDataset
from ..geometry import GSPGeometry
from ..ik import Pose, leg_displacements
from ..rotations import rotation_euler_to_matrix
from .authors import GCTFKPAuthors
from .base import PoseRegressor
from .conditioned import AnyPlatformGCTFKP, AnyPlatformMLP, AnyPlatformResMLP
from .gctfkp import GCTFKP  # (documented in gspfk.nn.gctfkp; importable from here as before)
from .losses import DEFAULT_BETA, mse_pose_loss
from .resmlp import ResMLP  # (documented in gspfk.nn.resmlp; importable from here as before)

__all__ = [
    "MODEL_NAMES",
    "REGISTRY",
    "TINY_KWARGS",
    "MLPBaseline",
    "ModelSpec",
    "build_model",
    "model_family",
    "model_spec",
]


class MLPBaseline(PoseRegressor):
    r"""The paper's MLP baseline: :math:`\mathbb R^6 \to (\mathrm{Linear + BN + ReLU}) \times N \to \mathbb R^6`.

    Input: the six actuator displacements l_oi of eq. (2) in mm. Output: position in mm and Euler
    angles in rad (XYZ), trained with MSE on that raw 6-vector, as in the paper's baselines.

    Width: 1000, the "previous work" architecture of section 4.4(a): a re-run of it (1 hidden layer
    of 1000, BatchNorm, ReLU, Adam 1e-3, batch 4000, 100 epochs) came closer to Table 3's 1-layer
    row with the literal pivot of eq. (4) than with a platform-centred one. Table 4's parameter
    counts (0.10/0.18/0.27/0.36M for N = 1..4) do not follow from "N layers of width w" for any w:
    their increments (~0.09M a layer) imply w ~ 300, and 0.10M for N = 1 is what width 300 gives with
    *two* hidden layers, so the paper seems to count hidden-to-hidden layers. ``width=300`` with
    ``layers=N + 1`` reproduces those counts.
    """

    #: Poses per ONNX Runtime piece (256; the graph networks take 64, and wide GEMMs like bigger pieces).
    ort_chunk = 256

    def __init__(self, geometry: GSPGeometry | None = None, layers: int = 1, width: int = 1000):
        super().__init__()
        geometry = geometry or GSPGeometry.paper()
        self.config = dict(layers=layers, width=width)
        self.rotation = "euler"
        self.geometry = geometry.to(dtype=torch.float64, device="cpu")
        mods, d = [], 6
        for _ in range(layers):
            mods += [nn.Linear(d, width), nn.BatchNorm1d(width), nn.ReLU()]
            d = width
        mods.append(nn.Linear(d, 6))
        self.net = nn.Sequential(*mods)
        # Identity scaling (the paper's baselines see raw mm and emit mm and rad); buffers so that
        # a standardised model carries its constants in its weights.
        self.register_buffer("input_shift", torch.zeros(6))
        self.register_buffer("input_scale", torch.ones(6))
        self.register_buffer("output_shift", torch.zeros(6))
        self.register_buffer("output_scale", torch.ones(6))

    def encode(self, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
        """``(B, 6)`` mm -> scaled actuator displacements ``(B, 6)`` in the model's dtype."""
        d = leg_displacements(self.geometry.to(device=leg_lengths_mm.device), leg_lengths_mm.double())
        return ((d - self.input_shift.double()) / self.input_scale.double()).to(self.input_scale.dtype)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """``(B, 6)`` scaled displacements -> ``(B, 6)`` raw outputs."""
        if x.dim() != 2 or x.shape[1] != 6:
            raise ValueError(f"the MLP takes leg displacements of shape (B, 6), got {tuple(x.shape)}")
        return self.net(x)

    def _unscale(self, raw: torch.Tensor) -> torch.Tensor:
        return raw * self.output_scale + self.output_shift  # (x, y, z mm, rx, ry, rz rad)

    def decode(self, raw: torch.Tensor) -> Pose:
        out = self._unscale(raw)
        return Pose(out[:, :3], rotation_euler_to_matrix(out[:, 3:]))

    def loss(self, raw, target: FKDataset, *, beta: float = DEFAULT_BETA) -> torch.Tensor:
        """The baselines' MSE on ``(x, y, z mm, rx, ry, rz rad)`` (``beta`` is not used)."""
        return mse_pose_loss(self._unscale(raw), target.position_mm, target.euler_rad)

    def extra_repr(self) -> str:
        return f"layers={self.config['layers']}, width={self.config['width']}"


@dataclass(frozen=True)
class ModelSpec:
    """One entry of :data:`REGISTRY`: how a model name is built.

    Attributes:
        family: ``"gct-fkp"``, ``"gct-fkp-authors"``, ``"mlp"`` or ``"resmlp"`` (models of a family
            share a class and its tiny settings).
        builder: the :class:`~gspfk.nn.base.PoseRegressor` subclass, called as ``builder(geometry, **kwargs)``.
        defaults: the constructor arguments that make this name (``{"blocks": 2}`` for ``gct-fkp-small``).
        tiny: constructor overrides that make it tiny (the trainer's ``fast`` preset).
        conditioned: ``predict`` takes the platform too (:mod:`gspfk.nn.conditioned`); such models
            train on many platforms (:mod:`gspfk.learning.train_platforms`), not with
            :func:`gspfk.learning.train.train`.
    """

    family: str
    builder: Callable[..., PoseRegressor]
    defaults: dict = field(default_factory=dict)
    tiny: dict = field(default_factory=dict)
    conditioned: bool = False


_TINY_GCT = {"hidden": 32, "blocks": 1}


def _gct(**defaults) -> ModelSpec:
    return ModelSpec("gct-fkp", GCTFKP, defaults, _TINY_GCT)


def _mlp(layers: int) -> ModelSpec:
    return ModelSpec("mlp", MLPBaseline, {"layers": layers}, {"width": 64})


#: The one model table, registry name to :class:`ModelSpec`. Adding a model is one entry here.
#: ``mlp-N`` for any N >= 1 builds too (:func:`model_spec`); the table lists the paper's five.
REGISTRY: dict[str, ModelSpec] = {
    "gct-fkp": _gct(),
    "gct-fkp-small": _gct(blocks=2),
    "gct-fkp-no-chebgac": _gct(use_chebgac=False),
    "gct-fkp-single-decoder": _gct(dual_decoder=False),
    "gct-fkp-euler": _gct(rotation="euler"),
    "gct-fkp-quaternion": _gct(rotation="quaternion"),
    "gct-fkp-6d": _gct(rotation="6d"),
    "gct-fkp-10d": _gct(rotation="10d"),
    "gct-fkp-authors": ModelSpec("gct-fkp-authors", GCTFKPAuthors, {}, {"hidden": 32, "blocks": 2}),
    **{f"mlp-{n}": _mlp(n) for n in range(1, 6)},
    "resmlp": ModelSpec("resmlp", ResMLP, {}, {"width": 32, "blocks": 1}),
    # conditioned on the platform (gspfk.nn.conditioned): predict(leg_lengths_mm, geometry)
    "gct-fkp-any": ModelSpec("gct-fkp-any", AnyPlatformGCTFKP, {}, _TINY_GCT, conditioned=True),
    "mlp-any": ModelSpec("mlp-any", AnyPlatformMLP, {}, {"width": 64, "layers": 2}, conditioned=True),
    "resmlp-any": ModelSpec("resmlp-any", AnyPlatformResMLP, {}, {"width": 32, "blocks": 1}, conditioned=True),
}

#: Every registered model name (the CLI's ``--model`` choices).
MODEL_NAMES = list(REGISTRY)

#: Constructor overrides that make a model of each family tiny (the trainer's ``fast`` preset), read
#: from :data:`REGISTRY`.
TINY_KWARGS = {spec.family: spec.tiny for spec in REGISTRY.values()}


def model_spec(name: str) -> ModelSpec:
    """The :class:`ModelSpec` of a registered name (``mlp-N`` for any N >= 1 included).

    Raises:
        ValueError: an unknown name, listing the known ones.
    """
    if name in REGISTRY:
        return REGISTRY[name]
    if isinstance(name, str) and name.startswith("mlp-") and name[4:].isdigit() and int(name[4:]) >= 1:
        return _mlp(int(name[4:]))
    raise ValueError(f"unknown model {name!r}; choose from {MODEL_NAMES}")


def model_family(name: str) -> str:
    """``"gct-fkp"``, ``"gct-fkp-authors"``, ``"mlp"`` or ``"resmlp"`` for a registered model name."""
    return model_spec(name).family


def build_model(name: str, geometry: GSPGeometry | None = None, **overrides) -> PoseRegressor:
    """A model by its registry name (see :data:`REGISTRY`).

    Args:
        name: e.g. ``"gct-fkp"``, ``"gct-fkp-small"``, ``"mlp-1"``.
        geometry: the platform (Table 2 by default).
        overrides: constructor arguments (``hidden=48`` for a small GCT-FKP, ``width=256`` for an MLP).
    """
    spec = model_spec(name)
    layers = spec.defaults.get("layers")
    if spec.family == "mlp" and overrides.get("layers", layers) != layers:
        raise ValueError(f"model {name!r} has {layers} hidden layers, not layers={overrides['layers']}")
    return spec.builder(geometry, **{**spec.defaults, **overrides})
