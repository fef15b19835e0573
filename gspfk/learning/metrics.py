"""Evaluation metrics exactly as the paper defines them (section 4.2, Tables 3-4, Fig. 7).

* Table 3, translation: per-axis absolute errors ``|x_pred - x_gt|`` (N x 3 values pooled; the
  authors' code takes ``abs(pred - gt)`` per component): median, mean, and the percentage below
  0.5 mm and 1 mm.
* Table 3, rotation: geodesic angles (eq. (21)) in degrees: median, mean, % below 0.5 and 1 deg.
* Table 4: E-trans, the mean *Euclidean* translation error (eq. (20)), mm; E-rot, the mean
  geodesic angle (eq. (21)), deg.
* Table 5 and the Newton study: :func:`success_mask`, which solves found the ground truth
  (converged and within 1 mm and 1 deg) and which converged to another assembly mode. It is
  implemented in the core (:mod:`gspfk.solver.policy`, so that ``gspfk.success_mask`` loads no
  learning stack) and documented here, its home.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from ..rotations import geodesic_angle
from ..solver.policy import SuccessMasks, success_mask

__all__ = [
    "TABLE3_KEYS",
    "PoseErrors",
    "SuccessMasks",
    "accuracy_curve",
    "pose_errors",
    "pose_metrics",
    "success_mask",
]

#: The eight Table 3 columns, in the paper's order (translation Md, Mn, Acc 0.5, Acc 1; rotation ...).
TABLE3_KEYS = (
    "trans_median_mm",
    "trans_mean_mm",
    "trans_acc_0.5mm",
    "trans_acc_1mm",
    "rot_median_deg",
    "rot_mean_deg",
    "rot_acc_0.5deg",
    "rot_acc_1deg",
)


class PoseErrors(NamedTuple):
    """Per-pose errors, float64: ``axis_abs_mm (N, 3)`` (Table 3), ``euclid_mm (N,)`` (eq. (20)) and
    ``rot_deg (N,)`` (eq. (21))."""

    axis_abs_mm: torch.Tensor
    euclid_mm: torch.Tensor
    rot_deg: torch.Tensor


def pose_errors(
    position_mm: torch.Tensor, rotation: torch.Tensor, gt_position_mm: torch.Tensor, gt_rotation: torch.Tensor
) -> PoseErrors:
    """Errors of predicted poses against the ground truth.

    Args:
        position_mm, gt_position_mm: ``(..., 3)`` mm.
        rotation, gt_rotation: ``(..., 3, 3)``.

    Returns:
        :class:`PoseErrors`, flattened over the leading shape.
    """
    position_mm, gt_position_mm = position_mm.double().reshape(-1, 3), gt_position_mm.double().reshape(-1, 3)
    rotation, gt_rotation = rotation.double().reshape(-1, 3, 3), gt_rotation.double().reshape(-1, 3, 3)
    if (
        position_mm.shape != gt_position_mm.shape
        or rotation.shape != gt_rotation.shape
        or rotation.shape[0] != position_mm.shape[0]
    ):
        raise ValueError(
            "predictions and ground truth must have matching shapes (..., 3) and (..., 3, 3); got "
            f"{tuple(position_mm.shape)}, {tuple(rotation.shape)} vs {tuple(gt_position_mm.shape)}, "
            f"{tuple(gt_rotation.shape)}"
        )
    d = position_mm - gt_position_mm
    return PoseErrors(d.abs(), torch.linalg.norm(d, dim=-1), geodesic_angle(rotation, gt_rotation) * (180.0 / math.pi))


def _pct_below(x: torch.Tensor, t: float) -> float:
    return 100.0 * float((x < t).double().mean())


def pose_metrics(
    position_mm: torch.Tensor, rotation: torch.Tensor, gt_position_mm: torch.Tensor, gt_rotation: torch.Tensor
) -> dict[str, float]:
    """All Table 3 columns plus E-trans / E-rot (Table 4) for a test set, as a plain dict.

    Args:
        position_mm, gt_position_mm: ``(..., 3)`` mm; rotation, gt_rotation: ``(..., 3, 3)``.

    Returns:
        ``trans_median_mm, trans_mean_mm, trans_acc_0.5mm, trans_acc_1mm, rot_median_deg,
        rot_mean_deg, rot_acc_0.5deg, rot_acc_1deg, e_trans_mm, e_rot_deg, n`` (accuracies in percent).

    Raises:
        ValueError: an empty test set (every statistic would be NaN).
    """
    e = pose_errors(position_mm, rotation, gt_position_mm, gt_rotation)
    if e.rot_deg.numel() == 0:
        raise ValueError("pose_metrics needs at least one pose")
    ax, rot = e.axis_abs_mm.flatten(), e.rot_deg
    return {
        "trans_median_mm": float(ax.median()),
        "trans_mean_mm": float(ax.mean()),
        "trans_acc_0.5mm": _pct_below(ax, 0.5),
        "trans_acc_1mm": _pct_below(ax, 1.0),
        "rot_median_deg": float(rot.median()),
        "rot_mean_deg": float(rot.mean()),
        "rot_acc_0.5deg": _pct_below(rot, 0.5),
        "rot_acc_1deg": _pct_below(rot, 1.0),
        "e_trans_mm": float(e.euclid_mm.mean()),
        "e_rot_deg": float(rot.mean()),
        "n": int(rot.numel()),
    }


def accuracy_curve(errors: torch.Tensor, thresholds) -> list[float]:
    """Percentage of ``errors`` (any shape, flattened) below each threshold: the y values of Fig. 7."""
    errors = errors.flatten().double()
    return [_pct_below(errors, float(t)) for t in thresholds]
