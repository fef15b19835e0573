"""Reference solutions for lesson 05 (the gradient of a Huber variant of eq. (19), E-trans against
Table 3's per-axis statistics in d dimensions, the worst-axis accuracy and its Table 3 bound)."""

from __future__ import annotations

import math
from statistics import NormalDist

import torch


def huber_pose_loss_grad(
    position_mm: torch.Tensor,
    rotation: torch.Tensor,
    gt_position_mm: torch.Tensor,
    gt_rotation: torch.Tensor,
    beta: float,
    delta_mm: float,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The gradient of ``L = mean_b(h(||x_b - x_gt,b||_2) + beta ||R_b - R_gt,b||_F)`` with respect to
    the predicted positions and the 9 entries of the predicted rotations, where ``h(r) = r^2 / 2`` for
    ``r <= delta`` and ``delta (r - delta / 2)`` above. ``(B, 3), (B, 3, 3), ... -> ((B, 3), (B, 3, 3))``."""
    B = position_mm.shape[0]
    e = position_mm - gt_position_mm
    r = torch.linalg.norm(e, dim=-1, keepdim=True)
    # h'(r) dr/de: r * e / r = e inside, delta * e / r outside (continuous at r = delta)
    g_x = torch.where(r <= delta_mm, e, delta_mm * e / r) / B
    D = rotation - gt_rotation
    g_R = beta * D / torch.linalg.norm(D, dim=(-2, -1))[..., None, None] / B  # d||D||_F / dD = D / ||D||_F
    return g_x, g_R


def isotropic_ratios(d: int) -> tuple[float, float]:
    """For errors ``e ~ N(0, s^2 I_d)`` in ``d`` dimensions: ``(E||e|| / E|e_1|, E||e|| / median|e_1|)``,
    E-trans of eq. (20) over Table 3's per-axis mean and median (independent of ``s``)."""
    mean_norm = math.sqrt(2.0) * math.exp(math.lgamma((d + 1) / 2) - math.lgamma(d / 2))  # E chi_d, s = 1
    mean_abs = math.sqrt(2.0 / math.pi)  # half-normal mean
    median_abs = NormalDist().inv_cdf(0.75)  # P(|z| < m) = 2 Phi(m) - 1 = 1/2
    return mean_norm / mean_abs, mean_norm / median_abs


def worst_axis_accuracy(
    position_mm: torch.Tensor, gt_position_mm: torch.Tensor, thresholds_mm: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """For each threshold ``t`` of ``(K,)``: the percentage of poses whose *largest* per-axis error is
    below ``t``, and the lower bound ``max(0, D A - 100 (D - 1))`` on it that Table 3's per-axis
    accuracy ``A`` (percent, over the ``N x D`` errors) implies by itself. ``(N, D), (N, D), (K,) -> ((K,), (K,))``."""
    err = (position_mm - gt_position_mm).abs()
    D = err.shape[-1]
    t = thresholds_mm[:, None]
    pose = 100.0 * (err.amax(dim=-1)[None, :] < t).double().mean(-1)
    axis = 100.0 * (err.flatten()[None, :] < t).double().mean(-1)
    # at most N D (1 - a) failing entries, each spoils at most one pose: pose fraction >= 1 - D (1 - a)
    bound = (D * axis - 100.0 * (D - 1)).clamp_min(0.0)
    return pose, bound
