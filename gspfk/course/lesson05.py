"""Exercises of lesson 05: E-trans of eq. (20) against Table 3's per-axis metric, the pose loss of
eqs. (17)-(19), and Table 3's accuracy under a threshold."""

from __future__ import annotations

import torch

from ..rotations import so3_exp
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson05 as solutions

__all__ = ["check_e_trans", "check_pose_loss_eq19", "check_table3_accuracy"]


def _predictions(g: torch.Generator, n: int, scale_mm: float):
    gt = (torch.rand(n, 3, generator=g, dtype=torch.float64) * 2 - 1) * 50.0
    # anisotropic errors, so that per-axis and Euclidean statistics differ in more than a constant
    sigma = torch.tensor([1.0, 0.6, 1.5], dtype=torch.float64) * scale_mm
    return gt + sigma * torch.randn(n, 3, generator=g, dtype=torch.float64), gt


# ---------------------------------------------------------------------------- Exercise: eq. (20)
def _e_trans_cases(g: torch.Generator) -> list[Case]:
    return [Case(_predictions(g, n, s)) for n, s in ((500, 1.0), (37, 3.0), (2000, 0.2))]


def _diff(p, gt):
    return p - gt


check_e_trans = register(
    Exercise(
        "e_trans",
        "E-trans, the mean Euclidean translation error of eq. (20)",
        solutions.e_trans,
        _e_trans_cases,
        compare=allclose(atol=1e-9, rtol=1e-9),
        mistakes=[
            Mistake(
                "per_axis",
                "that is Table 3's per-axis statistic (mean of |dx|, |dy|, |dz| pooled); eq. (20) averages "
                "the Euclidean norm ||x - x_gt||_2 of each pose.",
                lambda p, gt: _diff(p, gt).abs().mean(),
            ),
            Mistake(
                "sum_not_mean",
                "eq. (20) divides by N, the number of test poses: a mean, not a sum.",
                lambda p, gt: torch.linalg.norm(_diff(p, gt), dim=-1).sum(),
            ),
            Mistake(
                "squared_norm",
                "average the norm itself, not its square (that would be mm^2).",
                lambda p, gt: (_diff(p, gt) ** 2).sum(-1).mean(),
            ),
            Mistake(
                "rms",
                "that is the root-mean-square error sqrt(mean ||dx||^2); eq. (20) is the plain mean of ||dx||.",
                lambda p, gt: (_diff(p, gt) ** 2).sum(-1).mean().sqrt(),
            ),
            Mistake(
                "median",
                "E-trans is a mean; Table 3's 'Md' column is the median.",
                lambda p, gt: torch.linalg.norm(_diff(p, gt), dim=-1).median(),
            ),
        ],
        hint="torch.linalg.norm(position_mm - gt_position_mm, dim=-1).mean()",
    )
)


# ---------------------------------------------------------------------------- Exercise: eq. (19)
def _loss_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for n in (64, 5):
        p, gt = _predictions(g, n, 2.0)
        R_gt = so3_exp(torch.randn(n, 3, generator=g, dtype=torch.float64))
        R = R_gt @ so3_exp(0.05 * torch.randn(n, 3, generator=g, dtype=torch.float64))
        beta = float(50.0 + 250.0 * torch.rand((), generator=g))
        cases.append(Case((p, R, gt, R_gt, beta)))
    return cases


def _terms(p, R, gt, R_gt):
    return torch.linalg.norm(p - gt, dim=-1), torch.linalg.norm(R - R_gt, dim=(-2, -1))


check_pose_loss_eq19 = register(
    Exercise(
        "pose_loss_eq19",
        "the weighted pose loss of eqs. (17)-(19)",
        solutions.pose_loss_eq19,
        _loss_cases,
        compare=allclose(atol=1e-9, rtol=1e-9),
        mistakes=[
            Mistake(
                "squared_translation",
                "eq. (17) is the norm ||x - x_gt||_2, not its square (that is an MSE-style loss).",
                lambda p, R, gt, R_gt, b: (_terms(p, R, gt, R_gt)[0] ** 2 + b * _terms(p, R, gt, R_gt)[1]).mean(),
            ),
            Mistake(
                "squared_frobenius",
                "eq. (18) is ||R - R_gt||_F, not its square 4 - 4 cos(theta) (the paper's text blurs the two).",
                lambda p, R, gt, R_gt, b: (_terms(p, R, gt, R_gt)[0] + b * _terms(p, R, gt, R_gt)[1] ** 2).mean(),
            ),
            Mistake(
                "beta_on_translation",
                "beta multiplies the rotation term: L_p = L_trans + beta L_rotation (eq. (19)).",
                lambda p, R, gt, R_gt, b: (b * _terms(p, R, gt, R_gt)[0] + _terms(p, R, gt, R_gt)[1]).mean(),
            ),
            Mistake(
                "sum_not_mean",
                "average the per-pose losses over the batch; a sum grows with the batch size.",
                lambda p, R, gt, R_gt, b: (_terms(p, R, gt, R_gt)[0] + b * _terms(p, R, gt, R_gt)[1]).sum(),
            ),
        ],
        hint="per pose: ||x - x_gt||_2 + beta * ||R - R_gt||_F (norm over both matrix axes); then the mean.",
    )
)


# ---------------------------------------------------------------------------- Exercise: Table 3
def _accuracy_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for n, s, t in ((1000, 1.0, 0.5), (1000, 1.0, 1.0), (333, 0.4, 0.5)):
        cases.append(Case(_predictions(g, n, s) + (t,)))
    return cases


check_table3_accuracy = register(
    Exercise(
        "table3_accuracy",
        "Table 3's translation accuracy under a threshold (per-axis, percent)",
        solutions.table3_accuracy,
        _accuracy_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "euclidean",
                "Table 3 pools the N x 3 per-axis errors |dx|, |dy|, |dz|; you counted poses by their "
                "Euclidean error (that would match eq. (20), not Table 3).",
                lambda p, gt, t: 100.0 * (torch.linalg.norm(p - gt, dim=-1) < t).double().mean(),
            ),
            Mistake(
                "all_axes",
                "each axis counts on its own (N x 3 values); you counted a pose only when all three axes "
                "were under the threshold.",
                lambda p, gt, t: 100.0 * ((p - gt).abs() < t).all(-1).double().mean(),
            ),
            Mistake(
                "fraction_not_percent",
                "Table 3 prints percentages: multiply the fraction by 100.",
                lambda p, gt, t: ((p - gt).abs() < t).double().mean(),
            ),
            Mistake(
                "signed_error",
                "take the absolute error |x_pred - x_gt|: a large negative error is not 'below' the threshold.",
                lambda p, gt, t: 100.0 * ((p - gt) < t).double().mean(),
            ),
        ],
        hint="100 * ((position_mm - gt_position_mm).abs() < threshold_mm).double().mean()",
    )
)
