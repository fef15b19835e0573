"""What the measurements determine: the rank of the calibration's Jacobian, the unknowns it leaves
free, the redundancy (residuals beyond the determined unknowns), and the frame-turn gauge of a
calibration from positions only (:func:`align_top_points`)."""

from __future__ import annotations

import torch

from ..geometry import GSPGeometry

__all__ = [
    "MIN_REDUNDANCY_RATIO",
    "PARAMETER_NAMES",
    "RANK_RTOL",
    "align_top_points",
    "hinge_error_mm",
    "identifiability",
    "perturbed_geometry",
]

#: The unknowns in order, base hinge points, top hinge points (mm), leg offsets (mm).
PARAMETER_NAMES = tuple(f"{p}{i}.{c}" for p in "AB" for i in range(1, 7) for c in "xyz") + tuple(
    f"o{i}" for i in range(1, 7)
)
#: A singular value of the Jacobian below this fraction of the largest counts as zero (good
#: calibrations sit above 1e-4, undetermined directions near 1e-16).
RANK_RTOL = 1e-8
#: Below this many residuals beyond the rank per determined unknown a calibration warns, as the fit
#: then absorbs a large share of the measurement noise into the hinge points (least squares leaves
#: ``redundancy / n_residuals`` of the noise's variance in the residuals, the rest moves the
#: unknowns), and a small residual proves little. At zero redundancy every residual is zero whatever
#: the noise, and the result is not ``converged``.
MIN_REDUNDANCY_RATIO = 1.0


def hinge_error_mm(a: GSPGeometry, b: GSPGeometry, *, align_top: bool = False) -> torch.Tensor:
    """``(12,)`` Euclidean distance between corresponding hinge points of two platforms, mm
    (A_1..A_6, then B_1..B_6). ``align_top``: first turn ``a``'s top points about the pivot onto
    ``b``'s (:func:`align_top_points`), the comparison for a calibration from positions only."""
    if align_top:
        a = align_top_points(a, b)
    return torch.linalg.norm(a.points_mm - b.points_mm.to(a.points_mm), dim=-1)


def top_turn_gauge(g0: GSPGeometry, n: int) -> torch.Tensor:
    """``(n, 3)`` orthonormal: the unknowns' change when the top points turn about the pivot."""
    arm = (g0.top_points_mm - g0.pivot_mm).double()
    G = torch.zeros(n, 3, dtype=torch.float64)
    for k in range(3):
        w = torch.zeros(3, dtype=torch.float64)
        w[k] = 1.0
        G[18:36, k] = torch.linalg.cross(w.expand(6, 3), arm).reshape(-1)
    return torch.linalg.qr(G)[0]


def identifiability(J: torch.Tensor, gauge: torch.Tensor | None) -> tuple[int, tuple[str, ...]]:
    """``(rank of J, unknowns in the null space of J that the gauge does not explain)`` of a
    ``(n_residuals, n_unknowns)`` Jacobian; ``gauge`` is ``(n_unknowns, k)`` or None."""
    J = J.detach().double()
    n = J.shape[1]
    s = torch.linalg.svdvals(J)
    rank = int((s > RANK_RTOL * s[0]).sum()) if s.numel() and s[0] > 0 else 0
    # the gauge fixed by rows of its own: what stays free is undetermined by the measurements
    A = J if gauge is None else torch.cat([J, float(s[0]) * gauge.T])
    _, sa, Vh = torch.linalg.svd(A, full_matrices=True)
    free = Vh[int((sa > RANK_RTOL * sa[0]).sum()) :]
    weight = free.norm(dim=0) if free.shape[0] else torch.zeros(n, dtype=torch.float64)
    return rank, tuple(PARAMETER_NAMES[j] for j in range(n) if weight[j] > 1e-6)


def align_top_points(geom: GSPGeometry, reference: GSPGeometry) -> GSPGeometry:
    """``geom`` with its top hinge points turned about the pivot to best match ``reference``'s (Kabsch).

    Turning every top point about the pivot by one rotation Q changes the platform frame, not the
    platform: the same legs give the same positions (and rotations R Q^T). Positions alone cannot
    see Q, so :func:`~gspfk.calibration.fit.calibrate_from_fk` without rotations returns the
    representative nearest the nominal platform."""
    p = geom.pivot_mm
    P = geom.top_points_mm - p
    Qn = reference.top_points_mm.to(P) - p
    U, _, Vh = torch.linalg.svd(P.T @ Qn)
    D = torch.ones(3, dtype=P.dtype)
    D[2] = torch.sign(torch.linalg.det(Vh.T @ U.T))
    Q = Vh.T @ torch.diag(D) @ U.T
    return GSPGeometry(geom.base_points_mm, P @ Q.T + p, p)


def perturbed_geometry(geom: GSPGeometry, sigma_mm: float, generator: torch.Generator | None = None) -> GSPGeometry:
    """A built platform: every hinge coordinate of ``geom`` off by ``N(0, sigma_mm^2)`` (manufacturing
    and assembly error), float64."""
    g = geom.to(dtype=torch.float64)
    noise = torch.randn(2, 6, 3, generator=generator, dtype=torch.float64) * sigma_mm
    return GSPGeometry(g.base_points_mm + noise[0], g.top_points_mm + noise[1], g.pivot_mm)
