"""The calibration's least squares: Levenberg-Marquardt, made robust to outlying measurements by
iteratively reweighted least squares (IRLS), and the list of measurements whose residuals stand out.

One gross error (a leg misread by 100 mm, a tracker on the wrong target) pulls a least-squares fit
by the share of the cost it carries, which is nearly all of it: tens of mm in the hinge points.
A robust loss :math:`\\rho` grows slower than :math:`r^2` beyond a few noise levels, so a residual
far out carries a bounded (Huber) or vanishing (Cauchy) pull. IRLS minimises
:math:`\\sum_k \\rho(r_k / s)` as a sequence of weighted least squares, each solved by
Levenberg-Marquardt from the last, with weights :math:`w_k = \\psi(u_k) / u_k` at
:math:`u_k = r_k / s`; the scale :math:`s = 1.4826\\,\\mathrm{median}|r_k|` (the noise's standard
deviation for Gaussian residuals, blind to up to half of them being outliers) is re-estimated each
round. The first round is the plain least-squares fit.
"""

from __future__ import annotations

from typing import NamedTuple

import torch

__all__ = [
    "LOSSES",
    "OUTLIER_SIGMAS",
    "SCALE_FLOOR_MM",
    "Outlier",
    "find_outliers",
    "levenberg_marquardt",
    "robust_scale",
    "robust_fit",
]

#: The losses :func:`robust_fit` knows: plain least squares, Huber's (k = 1.345: 95% efficient on
#: Gaussian noise) and Cauchy's (c = 2.385, same efficiency; a gross outlier's weight goes to zero).
LOSSES = {"l2": None, "huber": 1.345, "cauchy": 2.385}
#: A measurement is an outlier when one of its residuals exceeds this many robust scales.
OUTLIER_SIGMAS = 5.0
#: The robust scale is never below this many mm, as exact synthetic measurements have residuals at
#: rounding level, and a residual under a micrometre is not worth naming.
SCALE_FLOOR_MM = 1e-6
#: IRLS rounds at most; it stops earlier when no unknown moves by more than ``1e-10`` mm.
IRLS_ROUNDS = 30


class Outlier(NamedTuple):
    """A measurement whose residual stands out: its index (0-based, in the order given), the name of
    its worst residual (``l1``..``l6`` for leg residuals, ``x``, ``y``, ``z``, ``rx``, ``ry``, ``rz``
    for pose residuals), that residual (mm; rotation residuals in mm through ``rotation_scale_mm``)
    and its size in robust scales."""

    index: int
    component: str
    residual_mm: float
    sigmas: float


def levenberg_marquardt(residual_and_jacobian, theta, *, max_iter, tol, damping):
    """Minimise ``|r(theta)|^2`` by Levenberg-Marquardt with Marquardt's diagonal scaling: a step is
    kept only if it lowers the cost; the damping shrinks after a kept step and grows otherwise.

    Returns ``(theta, history of the rms residual, iterations, converged, Jacobian at theta)``."""
    r, J = residual_and_jacobian(theta)
    cost = float(r @ r)
    history = [(cost / r.numel()) ** 0.5]
    lam, converged, it = damping, False, 0
    if J is None:
        raise ValueError("the residual cannot be evaluated at the nominal platform")
    for it in range(1, max_iter + 1):  # noqa: B007  (the count is returned)
        JtJ, Jtr = J.T @ J, J.T @ r
        diag = JtJ.diagonal().clamp_min(1e-12)
        for _ in range(20):
            step = torch.linalg.solve(JtJ + lam * torch.diag(diag), -Jtr)
            r_new, J_new = residual_and_jacobian(theta + step)
            cost_new = float(r_new @ r_new) if torch.isfinite(r_new).all() else float("inf")
            if cost_new <= cost:
                break
            lam *= 10.0
        else:
            break  # no step lowers the cost: at a minimum to machine precision
        decrease = (cost - cost_new) / max(cost, 1e-300)
        theta, r, J, cost = theta + step, r_new, J_new, cost_new
        lam = max(lam / 10.0, 1e-12)
        history.append((cost / r.numel()) ** 0.5)
        if decrease < tol:
            converged = True
            break
    return theta, history, it, converged, J


def robust_scale(r: torch.Tensor) -> float:
    """``1.4826 median |r|`` (mm), at least :data:`SCALE_FLOOR_MM`."""
    return max(1.4826 * float(r.detach().abs().median()), SCALE_FLOOR_MM) if r.numel() else SCALE_FLOOR_MM


def _weights(u: torch.Tensor, loss: str) -> torch.Tensor:
    a, k = u.abs(), LOSSES[loss]
    if loss == "huber":
        return torch.where(a <= k, torch.ones_like(a), k / a.clamp_min(1e-300))
    return 1.0 / (1.0 + (a / k) ** 2)


def _weighted(residual_and_jacobian, sqrt_w: torch.Tensor):
    def f(theta):
        r, J = residual_and_jacobian(theta)
        if J is None or r.shape != sqrt_w.shape:
            return r, J
        return r * sqrt_w, J * sqrt_w[:, None]

    return f


def robust_fit(residual_and_jacobian, theta, *, loss: str, max_iter: int, tol: float, damping: float):
    """:func:`levenberg_marquardt`, then, unless ``loss="l2"``, IRLS rounds of it on the robust loss.

    Returns ``(theta, history, iterations, converged, weighted Jacobian, residual, weights, scale_mm)``:
    the history holds the plain rms residual (mm) before and after each iteration of the first round,
    then after each IRLS round; ``weights`` are the final IRLS weights (ones for ``"l2"``)."""
    if loss not in LOSSES:
        raise ValueError(f"loss must be one of {', '.join(LOSSES)}, got {loss!r}")
    theta, history, it, converged, J = levenberg_marquardt(
        residual_and_jacobian, theta, max_iter=max_iter, tol=tol, damping=damping
    )
    r, _ = residual_and_jacobian(theta)
    w = torch.ones_like(r)
    if loss != "l2":
        for _ in range(IRLS_ROUNDS):
            w = _weights(r / robust_scale(r), loss)
            new, _, k, converged, J = levenberg_marquardt(
                _weighted(residual_and_jacobian, w.sqrt()), theta, max_iter=max_iter, tol=tol, damping=damping
            )
            moved = float((new - theta).abs().max())
            theta, it = new, it + k
            r, _ = residual_and_jacobian(theta)
            history.append(float(r.square().mean().sqrt()))
            if moved < 1e-10:
                break
    inliers = r[w > 0.5]
    return theta, history, it, converged, J, r.detach(), w, robust_scale(inliers if inliers.numel() else r)


def find_outliers(residual: torch.Tensor, n_measurements: int, components, scale_mm: float) -> tuple[Outlier, ...]:
    """The measurements whose largest residual exceeds :data:`OUTLIER_SIGMAS` robust scales, worst first.

    Args:
        residual: ``(n_measurements * len(components),)`` the residuals, measurement by measurement.
        n_measurements: N.
        components: the names of one measurement's residuals.
        scale_mm: the robust scale (:func:`~gspfk.calibration.robust.robust_scale` of the inliers' residuals).
    """
    u = (residual.detach().reshape(n_measurements, len(components)) / scale_mm).abs()
    worst, j = u.max(dim=1)
    found = (worst > OUTLIER_SIGMAS).nonzero().flatten().tolist()
    r = residual.detach().reshape(n_measurements, -1)
    out = [Outlier(k, components[int(j[k])], float(r[k, j[k]]), float(worst[k])) for k in found]
    return tuple(sorted(out, key=lambda o: -o.sigmas))
