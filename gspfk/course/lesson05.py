"""Exercises of lesson 05: the gradient of a Huber variant of the pose loss of eqs. (17)-(19), the
ratio of E-trans (eq. (20)) to Table 3's per-axis statistics in d dimensions, and an accuracy under
the per-pose worst-axis convention with the bound that Table 3's per-axis accuracy implies."""

from __future__ import annotations

import math

import torch

from ..nn.losses import pose_loss
from ..rotations import so3_exp
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson05 as solutions

__all__ = ["check_huber_pose_loss_grad", "check_isotropic_ratios", "check_worst_axis_accuracy"]


def _predictions(g: torch.Generator, n: int, scale_mm: float, dim: int = 3):
    gt = (torch.rand(n, dim, generator=g, dtype=torch.float64) * 2 - 1) * 50.0
    # anisotropic errors, so that per-axis and per-pose statistics differ in more than a constant
    sigma = (0.5 + torch.rand(dim, generator=g, dtype=torch.float64)) * scale_mm
    return gt + sigma * torch.randn(n, dim, generator=g, dtype=torch.float64), gt


# ---------------------------------------------------------------------------- Exercise 1: d L / d prediction
def _grad_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for n in (64, 7, 200):
        p, gt = _predictions(g, n, 2.0)
        R_gt = so3_exp(torch.randn(n, 3, generator=g, dtype=torch.float64))
        R = R_gt @ so3_exp(0.05 * torch.randn(n, 3, generator=g, dtype=torch.float64))
        beta = float(20.0 + 280.0 * torch.rand((), generator=g))
        delta = float(1.5 + 2.5 * torch.rand((), generator=g))  # some poses inside, some outside
        cases.append(Case((p, R, gt, R_gt, beta, delta)))
    return cases


def _parts(p, R, gt, R_gt):
    e = p - gt
    D = R - R_gt
    return e, torch.linalg.norm(e, dim=-1, keepdim=True), D, torch.linalg.norm(D, dim=(-2, -1))[..., None, None]


def _grad(p, R, gt, R_gt, beta, delta, *, inside=None, outside=None, rot=None, scale=None):
    """The reference gradient with one piece replaced (for the mistakes)."""
    e, r, D, nD = _parts(p, R, gt, R_gt)
    B = p.shape[0] if scale is None else scale
    g_in = e if inside is None else inside(e, r, delta)
    g_out = delta * e / r if outside is None else outside(e, r, delta)
    g_R = beta * D / nD if rot is None else rot(D, nD, beta)
    return torch.where(r <= delta, g_in, g_out) / B, g_R / B


def _autograd_of_package_loss(p, R, gt, R_gt, beta, delta):
    """Autograd of the package's plain eq. (19) loss (no Huber term), in one call."""
    p, R = p.clone().requires_grad_(True), R.clone().requires_grad_(True)
    return tuple(torch.autograd.grad(pose_loss(p, R, gt, R_gt, beta=beta), (p, R)))


check_huber_pose_loss_grad = register(
    Exercise(
        "huber_pose_loss_grad",
        "the gradient of eq. (19) with a Huber translation term, with respect to the prediction",
        solutions.huber_pose_loss_grad,
        _grad_cases,
        compare=allclose(atol=1e-10, rtol=1e-8),
        mistakes=[
            Mistake(
                "plain_eq19",
                "inside the Huber radius the translation term is r^2 / 2, not r: differentiate each branch "
                "of h separately (section 4, 'neither term is squared', is about eq. (19), not this loss).",
                lambda p, R, gt, R_gt, b, d: _grad(p, R, gt, R_gt, b, d, inside=lambda e, r, d: e / r),
                recipe="chain rule: dL/dx_b = h'(r_b) (x_b - x_gt,b) / r_b / B with h'(r) = r for r <= delta, "
                "delta above.",
            ),
            Mistake(
                "outer_slope_one",
                "above delta the Huber term is delta (r - delta / 2): its slope in r is delta, not 1 "
                "(the two branches must join with the same slope at r = delta).",
                lambda p, R, gt, R_gt, b, d: _grad(p, R, gt, R_gt, b, d, outside=lambda e, r, d: e / r),
            ),
            Mistake(
                "smooth_l1",
                "that is PyTorch's SmoothL1 convention (r^2 / (2 delta) inside, r - delta / 2 outside); "
                "the exercise defines h(r) = r^2 / 2 inside and delta (r - delta / 2) outside.",
                lambda p, R, gt, R_gt, b, d: _grad(
                    p, R, gt, R_gt, b, d, inside=lambda e, r, d: e / d, outside=lambda e, r, d: e / r
                ),
            ),
            Mistake(
                "squared_frobenius",
                "eq. (18) is ||R - R_gt||_F, not its square: differentiate the norm itself (section 4: the "
                "gradient of a norm has constant size, whatever the size of the error).",
                lambda p, R, gt, R_gt, b, d: _grad(p, R, gt, R_gt, b, d, rot=lambda D, nD, b: 2 * b * D),
                recipe="with D = R - R_gt, d||D||_F / dD = D / ||D||_F (a unit-size direction), so dL/dR_b = "
                "beta D_b / ||D_b||_F / B.",
            ),
            Mistake(
                "sum_not_mean",
                "the loss is a mean over the batch, so every per-pose derivative carries a factor 1 / B.",
                lambda p, R, gt, R_gt, b, d: _grad(p, R, gt, R_gt, b, d, scale=1),
            ),
            Mistake(
                "wrong_sign",
                "the gradient points uphill: moving x away from x_gt increases the loss.",
                lambda p, R, gt, R_gt, b, d: tuple(-t for t in solutions.huber_pose_loss_grad(p, R, gt, R_gt, b, d)),
            ),
        ],
        idea="differentiate the loss by hand: the chain rule through r = ||x - x_gt||_2 for the Huber term, "
        "and d||D||_F / dD for eq. (18) (section 4); check your result with torch.autograd on the loss you "
        "write yourself.",
        recipe="e = x - x_gt, r = ||e||; dL/dx = (e if r <= delta else delta e / r) / B; "
        "dL/dR = beta (R - R_gt) / ||R - R_gt||_F / B; return both.",
        forbidden=(_autograd_of_package_loss,),
    )
)


# ---------------------------------------------------------------------------- Exercise 2: ratios in d dims
def _ratio_cases(g: torch.Generator) -> list[Case]:
    ds = [1, 2] + [int(x) for x in torch.randint(4, 60, (3,), generator=g)]
    return [Case((d,)) for d in ds]


def _chi_mean(d: int) -> float:
    return math.sqrt(2.0) * math.exp(math.lgamma((d + 1) / 2) - math.lgamma(d / 2))


_HALF_NORMAL_MEAN = math.sqrt(2.0 / math.pi)
_HALF_NORMAL_MEDIAN = solutions.NormalDist().inv_cdf(0.75)

check_isotropic_ratios = register(
    Exercise(
        "isotropic_ratios",
        "E-trans over Table 3's per-axis mean and median, for isotropic Gaussian errors in d dimensions",
        solutions.isotropic_ratios,
        _ratio_cases,
        compare=allclose(atol=1e-9, rtol=1e-7),
        mistakes=[
            Mistake(
                "three_dims",
                "that is the value for d = 3 whatever d is: the norm of a d-dimensional error follows the "
                "chi distribution with d degrees of freedom (section 6).",
                lambda d: solutions.isotropic_ratios(3),
            ),
            Mistake(
                "rms_for_mean",
                "sqrt(d) s is the root-mean-square of ||e||, sqrt(E||e||^2); E-trans is the mean E||e||, "
                "which is smaller (Jensen).",
                lambda d: (math.sqrt(d) / _HALF_NORMAL_MEAN, math.sqrt(d) / _HALF_NORMAL_MEDIAN),
                recipe="E||e|| = s sqrt(2) Gamma((d + 1) / 2) / Gamma(d / 2) (use math.lgamma for large d).",
            ),
            Mistake(
                "mean_for_median",
                "Table 3's 'Md' column is the median of |e_1|, not its mean: solve P(|e_1| < m) = 1/2.",
                lambda d: (solutions.isotropic_ratios(d)[0],) * 2,
                recipe="P(|z| < m) = 2 Phi(m) - 1 for z ~ N(0, 1), so m = Phi^{-1}(3/4) s "
                "(statistics.NormalDist().inv_cdf).",
            ),
            Mistake(
                "median_as_sigma",
                "the median of |e_1| is not s: |e_1| is half-normal, solve P(|e_1| < m) = 1/2.",
                lambda d: (solutions.isotropic_ratios(d)[0], _chi_mean(d)),
            ),
            Mistake(
                "inverted",
                "the ratios are E-trans divided by the per-axis statistic, not the other way round.",
                lambda d: tuple(1.0 / x for x in solutions.isotropic_ratios(d)),
            ),
        ],
        idea="derive both ratios from the distributions (section 6 does the mean for d = 3): the norm of "
        "e ~ N(0, s^2 I_d) is s times a chi variable with d degrees of freedom, and |e_1| is half-normal.",
        recipe="E||e|| = s sqrt(2) Gamma((d+1)/2) / Gamma(d/2); E|e_1| = s sqrt(2/pi); "
        "median |e_1| = s Phi^{-1}(3/4); return (E||e|| / E|e_1|, E||e|| / median|e_1|) as floats.",
    )
)


# ---------------------------------------------------------------------------- Exercise 3: worst-axis accuracy
def _accuracy_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for n, dim, s in ((1000, 3, 1.0), (400, 2, 0.7), (600, 6, 1.5), (250, 3, 0.3)):
        p, gt = _predictions(g, n, s, dim)
        # thresholds from far inside the errors (bound 0) to far outside (all poses pass)
        t = s * torch.tensor([0.2, 0.6, 1.0, 2.0, 4.0], dtype=torch.float64)
        t = t * (0.8 + 0.4 * torch.rand(5, generator=g, dtype=torch.float64))
        cases.append(Case((p, gt, t)))
    return cases


def _acc(p, gt, t, *, pose=None, bound=None):
    """The reference with one part replaced: ``pose(err, t)`` in percent, ``bound(axis_pct, D)``."""
    err = (p - gt).abs()
    D = err.shape[-1]
    ref_pose, ref_bound = solutions.worst_axis_accuracy(p, gt, t)
    axis = 100.0 * (err.flatten()[None, :] < t[:, None]).double().mean(-1)
    return (ref_pose if pose is None else pose(err, t)), (ref_bound if bound is None else bound(axis, D))


def _share(mask):
    return 100.0 * mask.double().mean(-1)


check_worst_axis_accuracy = register(
    Exercise(
        "worst_axis_accuracy",
        "the per-pose worst-axis accuracy, and the bound Table 3's per-axis accuracy implies",
        solutions.worst_axis_accuracy,
        _accuracy_cases,
        compare=allclose(atol=1e-9),
        mistakes=[
            Mistake(
                "per_axis",
                "that is Table 3's per-axis accuracy over the N x D errors (section 6); this exercise counts "
                "poses, each by its worst axis.",
                lambda p, gt, t: _acc(p, gt, t, pose=lambda e, t: _share(e.flatten()[None, :] < t[:, None])),
            ),
            Mistake(
                "any_axis",
                "a pose passes when all its axes are under the threshold, i.e. when its largest error is; "
                "you counted a pose when one axis was.",
                lambda p, gt, t: _acc(p, gt, t, pose=lambda e, t: _share(e.amin(-1)[None, :] < t[:, None])),
            ),
            Mistake(
                "euclidean",
                "you counted poses by their Euclidean error (eq. (20)'s norm); the convention here is the "
                "largest per-axis absolute error of each pose.",
                lambda p, gt, t: _acc(p, gt, t, pose=lambda e, t: _share(e.norm(dim=-1)[None, :] < t[:, None])),
            ),
            Mistake(
                "fraction_not_percent",
                "both outputs are percentages (0 to 100), as in Table 3.",
                lambda p, gt, t: tuple(x / 100.0 for x in solutions.worst_axis_accuracy(p, gt, t)),
            ),
            Mistake(
                "unclamped_bound",
                "a share of poses cannot be negative: where the bound you derived goes below 0, the best bound is 0.",
                lambda p, gt, t: _acc(p, gt, t, bound=lambda a, D: D * a - 100.0 * (D - 1)),
            ),
            Mistake(
                "three_axes_bound",
                "your bound is right for D = 3 only: redo the count of failing entries with D errors per pose.",
                lambda p, gt, t: _acc(p, gt, t, bound=lambda a, D: (3 * a - 200.0).clamp_min(0.0)),
            ),
            Mistake(
                "independence",
                "A^D assumes the axes fail independently; a bound must hold for any errors, including "
                "errors that fail on one axis at a time.",
                lambda p, gt, t: _acc(p, gt, t, bound=lambda a, D: 100.0 * (a / 100.0) ** D),
                recipe="count failing entries: N D (1 - a) of them at most spoil as many poses, so the share of "
                "good poses is at least 1 - D (1 - a), and at least 0.",
            ),
        ],
        idea="count poses by their largest per-axis error; for the bound, ask how many poses the failing "
        "per-axis entries of Table 3 can spoil at most (a union bound), whatever the errors are.",
        recipe="err = |x - x_gt| (N, D); pose = 100 * mean(max over axes < t) for each t; A = Table 3's "
        "per-axis percentage at t; bound = max(0, D A - 100 (D - 1)); return (pose, bound), each (K,).",
    )
)
