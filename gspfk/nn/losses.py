"""Training losses: the pose loss of eqs. (17)-(19) and the MSE of the MLP baselines."""

from __future__ import annotations

import torch

__all__ = ["DEFAULT_BETA", "mse_pose_loss", "pose_loss", "rotation_loss", "translation_loss"]

#: beta of eq. (19), section 4.3.
DEFAULT_BETA = 200.0


def translation_loss(position_mm: torch.Tensor, gt_position_mm: torch.Tensor) -> torch.Tensor:
    """Eq. (17): ``||x - x_gt||_2`` per pose, ``(..., 3) -> (...,)`` mm."""
    return torch.linalg.norm(position_mm - gt_position_mm, dim=-1)


def rotation_loss(rotation: torch.Tensor, gt_rotation: torch.Tensor) -> torch.Tensor:
    """Eq. (18): ``||R - R_gt||_F`` per pose, ``(..., 3, 3) -> (...,)``; for rotations it equals
    ``sqrt(4 - 4 cos(angle))`` (the paper writes the square, ``4 - 4 cos``)."""
    return torch.linalg.norm(rotation - gt_rotation, dim=(-2, -1))


def pose_loss(
    position_mm: torch.Tensor,
    rotation: torch.Tensor,
    gt_position_mm: torch.Tensor,
    gt_rotation: torch.Tensor,
    beta: float = DEFAULT_BETA,
) -> torch.Tensor:
    """Eq. (19), averaged over the batch: ``mean(L_trans + beta * L_rotation)``, a scalar (mm)."""
    return (translation_loss(position_mm, gt_position_mm) + beta * rotation_loss(rotation, gt_rotation)).mean()


def mse_pose_loss(raw: torch.Tensor, gt_position_mm: torch.Tensor, gt_euler_rad: torch.Tensor) -> torch.Tensor:
    """The baselines' MSE on the 6-vector ``(x, y, z mm, rx, ry, rz rad)`` (section 4.4): ``raw (B, 6)``,
    ``gt_position_mm (B, 3)``, ``gt_euler_rad (B, 3)`` -> a scalar."""
    return torch.mean((raw - torch.cat([gt_position_mm, gt_euler_rad], dim=-1)) ** 2)
