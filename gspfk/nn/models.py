"""GCT-FKP (section 3.3, 4.3), its variants (Tables 6-7) and the MLP baselines (Table 3).

Every model is a :class:`~gspfk.nn.base.PoseRegressor`: ``predict(leg_lengths_mm)`` gives
``(position_mm, rotation)``; ``encode`` builds the network input (the graph-geometric message for
GCT-FKP, leg displacements for the MLPs), ``forward`` maps it to raw outputs, ``decode`` maps raw
outputs to the pose.

GCT-FKP's scaling (the paper does not say): the leg column of the message is fed as
``(l - l_home) / 100 mm`` and the constant edge columns as ``e / 1000 mm``; the raw position output is
multiplied by 50 mm, the half-width of Table 1's range. The MLPs take raw displacements in mm and
output mm and rad, as the paper's baselines do (identity scaling). All scales are buffers, so a
checkpoint carries them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import torch
from torch import nn

from .. import graph
from ..data import FKDataset
from ..geometry import GSPGeometry
from ..graph import graph_geometric_message
from ..ik import Pose, leg_displacements
from ..losses import DEFAULT_BETA, mse_pose_loss
from ..rotations import representation_dim, representation_to_matrix, rotation_euler_to_matrix
from .authors import GCTFKPAuthors
from .base import PoseRegressor
from .layers import ChebGAC, ChebGConv, GraAttention, ResSemGConv, SemGConvBlock
from .resmlp import ResMLP  # (documented in gspfk.nn.resmlp; importable from here as before)

__all__ = [
    "GCTFKP",
    "MODEL_NAMES",
    "REGISTRY",
    "TINY_KWARGS",
    "MLPBaseline",
    "ModelSpec",
    "build_model",
    "model_family",
    "model_spec",
]


class MLPBlock(nn.Sequential):
    """Decoder MLP block (Fig. 5): Linear -> ReLU -> Linear."""

    def __init__(self, in_features: int, hidden: int, out_features: int):
        super().__init__(nn.Linear(in_features, hidden), nn.ReLU(), nn.Linear(hidden, out_features))


class GCTFKP(PoseRegressor):
    """Graph convolution transformer for FKP regression (Fig. 3).

    Encoder: ChebGAC (3 -> 12, eqs. (9)-(12)), a SemGConv block (12 -> ``hidden``), then ``blocks``
    times [residual SemGConv block, GraAttention layer with ``heads`` heads]. Dual decoder: per head a
    ChebGConv (``hidden`` -> 3 for position, -> 9 for orientation) and an MLP block on the flattened
    12 x c features. Section 4.3: hidden 96, 4 blocks, 4 heads; the small model of 4.4(b) has 2 blocks.

    Args:
        geometry: the platform (sets the input scaling buffers).
        rotation: output representation, one of ``euler, quaternion, 6d, 10d, 9d`` (Table 7).
        use_chebgac: ``False`` is the "w/o ChebGAC" ablation of Table 6 (the message enters the
            SemGConv block directly).
        dual_decoder: ``False`` is the "w/o dual-decoder" ablation: one Linear from the flattened
            12 x ``hidden`` encoder features to position and rotation together.
    """

    def __init__(
        self,
        geometry: GSPGeometry | None = None,
        hidden: int = 96,
        blocks: int = 4,
        heads: int = 4,
        rotation: str = "9d",
        use_chebgac: bool = True,
        dual_decoder: bool = True,
        decoder_hidden: int = 256,
        position_scale_mm: float = 50.0,
    ):
        super().__init__()
        geometry = geometry or GSPGeometry.paper()
        self.config = dict(
            hidden=hidden,
            blocks=blocks,
            heads=heads,
            rotation=rotation,
            use_chebgac=use_chebgac,
            dual_decoder=dual_decoder,
            decoder_hidden=decoder_hidden,
            position_scale_mm=position_scale_mm,
        )
        self.rotation = rotation
        self.rot_dim = representation_dim(rotation)
        self.geometry = geometry.to(dtype=torch.float64, device="cpu")
        X_home = graph_geometric_message(self.geometry, self.geometry.home_leg_lengths_mm)
        shift = torch.zeros(12, 3, dtype=torch.float64)
        shift[:, 0] = X_home[:, 0]
        scale = torch.tensor([100.0, 1000.0, 1000.0], dtype=torch.float64).expand(12, 3)
        self.register_buffer("input_shift", shift.float())
        self.register_buffer("input_scale", scale.float().clone())
        self.register_buffer("position_scale_mm", torch.tensor(float(position_scale_mm)))

        A_phys = graph.adjacency()
        self.chebgac = ChebGAC(3, 12) if use_chebgac else None
        self.embed = SemGConvBlock(12 if use_chebgac else 3, hidden)
        self.res_blocks = nn.ModuleList(ResSemGConv(hidden) for _ in range(blocks))
        self.attn_blocks = nn.ModuleList(GraAttention(hidden, heads) for _ in range(blocks))
        if dual_decoder:
            self.pos_gconv = ChebGConv(hidden, 3, A_phys, K=2)
            self.pos_mlp = MLPBlock(12 * 3, decoder_hidden, 3)
            self.rot_gconv = ChebGConv(hidden, 9, A_phys, K=2)
            self.rot_mlp = MLPBlock(12 * 9, decoder_hidden, self.rot_dim)
        else:
            self.head = nn.Linear(12 * hidden, 3 + self.rot_dim)

    def encode(self, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
        """``(B, 6)`` mm -> the scaled message ``(B, 12, 3)`` in the model's dtype."""
        X = graph_geometric_message(self.geometry.to(device=leg_lengths_mm.device), leg_lengths_mm.double())
        return ((X - self.input_shift.double()) / self.input_scale.double()).to(self.input_scale.dtype)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, 12, 3)`` scaled message -> ``(raw position (B, 3), raw rotation (B, rot_dim))``."""
        if x.dim() != 3 or x.shape[1:] != (12, 3):
            raise ValueError(f"GCT-FKP takes scaled messages of shape (B, 12, 3), got {tuple(x.shape)}")
        x = x.transpose(0, 1).contiguous()  # node-major (12, B, C): every graph product is one GEMM
        if self.chebgac is not None:
            x = self.chebgac(x)
        x = self.embed(x)
        for res, att in zip(self.res_blocks, self.attn_blocks, strict=True):
            x = att(res(x))
        # back to batch-major for the flattening decoders: (N, B, c) -> (B, N * c)
        if self.config["dual_decoder"]:
            p = self.pos_mlp(self.pos_gconv(x).transpose(0, 1).flatten(1))
            r = self.rot_mlp(self.rot_gconv(x).transpose(0, 1).flatten(1))
        else:
            out = self.head(x.transpose(0, 1).flatten(1))
            p, r = out[:, :3], out[:, 3:]
        return p, r

    def decode(self, raw) -> Pose:
        p, r = raw
        return Pose(p * self.position_scale_mm, representation_to_matrix(self.rotation, r))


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
    """

    family: str
    builder: Callable[..., PoseRegressor]
    defaults: dict = field(default_factory=dict)
    tiny: dict = field(default_factory=dict)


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
