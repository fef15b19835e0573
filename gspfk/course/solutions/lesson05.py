"""Reference solutions for lesson 05 (the loss of eqs. (17)-(19), E-trans of eq. (20), Table 3)."""

from __future__ import annotations

import torch


def e_trans(position_mm: torch.Tensor, gt_position_mm: torch.Tensor) -> torch.Tensor:
    """Eq. (20): the mean over poses of the Euclidean error ``||x - x_gt||_2``; ``(N, 3), (N, 3) -> ()`` mm."""
    return torch.linalg.norm(position_mm - gt_position_mm, dim=-1).mean()


def pose_loss_eq19(
    position_mm: torch.Tensor,
    rotation: torch.Tensor,
    gt_position_mm: torch.Tensor,
    gt_rotation: torch.Tensor,
    beta: float,
) -> torch.Tensor:
    """Eqs. (17)-(19) averaged over the batch: ``mean(||x - x_gt||_2 + beta ||R - R_gt||_F)``.
    ``(B, 3), (B, 3, 3), (B, 3), (B, 3, 3), float -> ()``."""
    l_trans = torch.linalg.norm(position_mm - gt_position_mm, dim=-1)  # eq. (17), not squared
    l_rot = torch.linalg.norm(rotation - gt_rotation, dim=(-2, -1))  # eq. (18), not squared
    return (l_trans + beta * l_rot).mean()  # eq. (19)


def table3_accuracy(position_mm: torch.Tensor, gt_position_mm: torch.Tensor, threshold_mm: float) -> torch.Tensor:
    """Table 3's translation accuracy: the percentage (0-100) of the ``N x 3`` per-axis absolute errors
    ``|x_pred - x_gt|`` below ``threshold_mm``. ``(N, 3), (N, 3), float -> ()``."""
    return 100.0 * ((position_mm - gt_position_mm).abs() < threshold_mm).double().mean()
