"""ResMLP: the strong model beyond the paper (a residual MLP with standardised inputs and outputs
and a 6D or 9D rotation head); registered as ``resmlp`` in :data:`gspfk.nn.models.REGISTRY`."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import nn

from ..data import FKDataset
from ..geometry import GSPGeometry
from ..ik import Pose
from ..rotations import representation_dim, representation_to_matrix
from .base import PoseRegressor
from .losses import DEFAULT_BETA

__all__ = ["ResMLP", "ResidualBlock"]


class ResidualBlock(nn.Module):
    r"""Pre-norm residual block: :math:`h + W_2\,\mathrm{SiLU}(W_1\,\mathrm{LN}(h))`."""

    def __init__(self, width: int, expansion: int = 2):
        super().__init__()
        self.norm = nn.LayerNorm(width)
        self.fc1 = nn.Linear(width, expansion * width)
        self.fc2 = nn.Linear(expansion * width, width)

    def forward(self, h: torch.Tensor) -> torch.Tensor:
        return h + self.fc2(F.silu(self.fc1(self.norm(h))))


class ResMLP(PoseRegressor):
    r"""A residual MLP with a 9D SVD rotation head: the strong model beyond the paper.

    .. math::

        \tilde l = (l - \mu_l) / \sigma_l \;\to\; \mathrm{Linear}(6, w) \;\to\;
        \mathrm{ResidualBlock}^{\times b} \;\to\; \mathrm{LN} \;\to\; \mathrm{Linear}(w, 3 + 9)

    The position head is de-standardised (``position_mm = raw * sigma_x + mu_x``) and the 9 rotation
    outputs are orthogonalised by eq. (16). The loss is the mean squared standardised position error
    plus ``rotation_weight`` times the mean squared Frobenius rotation error. Scaling constants are
    buffers: fitted on the training split by :meth:`fit_scaling` (the trainer's ``standardize``),
    defaulting to the home legs and 100 mm, and Table 1's 50 / sqrt(3) mm.

    Args:
        geometry: the platform (Table 2 by default; only for the default scaling).
        width: hidden width; blocks: residual blocks; expansion: inner width factor of a block.
        rotation_weight: weight of the rotation term of the loss.
        rotation: the rotation head (``"9d"``, eq. (16); ``"6d"`` is cheaper at inference: Gram-Schmidt
            instead of an SVD, for the fast initialiser of the hybrid solver).
        rotation_loss: ``"head"`` puts the head's matrix in the loss (the SVD of eq. (16) and its
            backward in every step); ``"raw"`` (9D only) regresses the 9 raw outputs onto the
            target matrix and leaves the SVD to prediction, Levinson et al.'s "SVD-inference".
            At the precision this model reaches the two agree (the raw outputs are then within
            1e-3 of a rotation), and ``"raw"`` makes a training step cheaper on a CPU (more epochs
            in the same minutes: the ``+raw-loss`` run of ``python -m benchmarks.bench_strong``).
    """

    #: One chunk for a whole batch of 4000 (MLPs are compute-bound, unlike the memory-bound GCT-FKP).
    inference_chunk = 8192
    ort_chunk = 256

    def __init__(
        self,
        geometry: GSPGeometry | None = None,
        width: int = 192,
        blocks: int = 3,
        expansion: int = 2,
        rotation_weight: float = 1.0,
        rotation: str = "9d",
        rotation_loss: str = "head",
    ):
        super().__init__()
        geometry = geometry or GSPGeometry.paper()
        if rotation_loss not in ("head", "raw"):
            raise ValueError(f"rotation_loss must be 'head' or 'raw', got {rotation_loss!r}")
        if rotation_loss == "raw" and rotation != "9d":
            raise ValueError(f"rotation_loss='raw' regresses a 3x3 matrix: it needs rotation='9d', not {rotation!r}")
        self.config = dict(
            width=width, blocks=blocks, expansion=expansion, rotation_weight=rotation_weight, rotation=rotation,
            rotation_loss=rotation_loss,
        )  # fmt: skip
        self.rotation = rotation
        self.rot_dim = representation_dim(rotation)
        self.geometry = geometry.to(dtype=torch.float64, device="cpu")
        self.register_buffer("input_shift", self.geometry.home_leg_lengths_mm.float().clone())
        self.register_buffer("input_scale", torch.full((6,), 100.0))
        self.register_buffer("position_shift_mm", torch.zeros(3))
        self.register_buffer("position_scale_mm", torch.full((3,), 50.0 / math.sqrt(3.0)))
        self.embed = nn.Linear(6, width)
        self.blocks = nn.ModuleList(ResidualBlock(width, expansion) for _ in range(blocks))
        self.norm = nn.LayerNorm(width)
        self.head = nn.Linear(width, 3 + self.rot_dim)

    def fit_scaling(self, train: FKDataset) -> None:
        legs, pos = train.leg_lengths_mm.double(), train.position_mm.double()
        self.input_shift.copy_(legs.mean(0))
        self.input_scale.copy_(legs.std(0).clamp_min(1e-6))
        self.position_shift_mm.copy_(pos.mean(0))
        self.position_scale_mm.copy_(pos.std(0).clamp_min(1e-6))

    def encode(self, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
        """``(B, 6)`` mm -> standardised leg lengths ``(B, 6)`` in the model's dtype."""
        x = (leg_lengths_mm.double() - self.input_shift.double()) / self.input_scale.double()
        return x.to(self.input_scale.dtype)

    def forward(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(B, 6)`` standardised legs -> ``(standardised position (B, 3), raw 9D rotation (B, 9))``."""
        if x.dim() != 2 or x.shape[1] != 6:
            raise ValueError(f"ResMLP takes standardised leg lengths of shape (B, 6), got {tuple(x.shape)}")
        h = self.embed(x)
        for block in self.blocks:
            h = block(h)
        out = self.head(self.norm(h))
        return out[:, :3], out[:, 3:]

    def decode(self, raw) -> Pose:
        p, r = raw
        return Pose(p * self.position_scale_mm + self.position_shift_mm, representation_to_matrix(self.rotation, r))

    def loss(self, raw, target: FKDataset, *, beta: float = DEFAULT_BETA) -> torch.Tensor:
        """Mean squared standardised position error + ``rotation_weight`` x mean squared Frobenius
        rotation error, of the head's rotation or of the raw 3x3 (``rotation_loss``; ``beta`` is
        not used)."""
        p, r = raw
        dp = p - (target.position_mm - self.position_shift_mm) / self.position_scale_mm
        if self.config["rotation_loss"] == "raw":
            R = r.reshape(r.shape[:-1] + (3, 3))
        else:
            R = representation_to_matrix(self.rotation, r)
        return (dp * dp).sum(-1).mean() + self.config["rotation_weight"] * ((R - target.rotation) ** 2).sum(
            (-2, -1)
        ).mean()
