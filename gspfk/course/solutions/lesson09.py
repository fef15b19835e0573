"""Reference solutions for lesson 09 (beyond the paper: the strong model, the hybrid solver, the
ambiguous corners)."""

from __future__ import annotations

import math

import torch

from ...geometry import GSPGeometry
from ...ik import leg_jacobian
from ...rotations import geodesic_angle, so3_exp, so3_log

#: The 8 poses of ``sample_poses(100_000, seed 0)`` whose leg Jacobian has the largest condition
#: number (``tests/test_exercises_lesson09.py`` recomputes the list).
AMBIGUITY_CANDIDATES = (10261, 13131, 15620, 40587, 46402, 69512, 86444, 95901)


def newton_iterations(start_error_mm: torch.Tensor, tol_mm: float, c_per_mm: float) -> torch.Tensor:
    """The number of Newton steps ``(N,)`` (int64) that the model ``e_{k+1} = c e_k^2`` needs to
    bring each start error ``e_0`` (``(N,)`` mm, ``c e_0 < 1``) to ``e_k <= tol_mm``.

    Unrolled, ``c e_k = (c e_0)^(2^k)``; ``e_k <= tol`` once ``2^k log(c e_0) <= log(c tol)``, so
    ``k = ceil(log2(log(c tol) / log(c e_0)))``, and 0 where the start is already within ``tol``."""
    e0 = start_error_mm.double()
    ratio = math.log(c_per_mm * tol_mm) / torch.log(c_per_mm * e0)
    k = torch.ceil(torch.log2(ratio))
    return torch.where(e0 <= tol_mm, torch.zeros_like(k), k.clamp_min(0)).to(torch.int64)


def path_pose(x0, R0, x1, R1, s):
    """The pose at ``s`` of the path linear in position and along the geodesic in rotation."""
    s = torch.as_tensor(s, dtype=torch.float64).reshape(-1)
    x = x0 + s[:, None] * (x1 - x0)
    R = R0 @ so3_exp(s[:, None] * so3_log(R0.T @ R1))
    return x, R


def singular_crossing(
    geom: GSPGeometry,
    start_position_mm: torch.Tensor,
    start_rotation: torch.Tensor,
    end_position_mm: torch.Tensor,
    end_rotation: torch.Tensor,
) -> float:
    """The parameter ``s`` in ``(0, 1)`` where ``det J`` changes sign on the path
    ``x(s) = x_0 + s (x_1 - x_0)``, ``R(s) = R_0 Exp(s Log(R_0^T R_1))`` (one crossing): a grid to
    bracket the sign change, then bisection to ``1e-13``."""

    def det(s):
        x, R = path_pose(start_position_mm, start_rotation, end_position_mm, end_rotation, s)
        return torch.linalg.det(leg_jacobian(geom, x, R))

    grid = torch.linspace(0.0, 1.0, 65, dtype=torch.float64)
    sign = det(grid).sign()
    k = int((sign != sign[0]).nonzero()[0])  # the first grid point past the crossing
    lo, hi, s_lo = float(grid[k - 1]), float(grid[k]), float(sign[0])
    while hi - lo > 1e-13:
        mid = 0.5 * (lo + hi)
        if float(det(mid).sign()) == s_lo:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)


def pick_branch(
    candidates_position_mm: torch.Tensor,
    candidates_rotation: torch.Tensor,
    previous_position_mm: torch.Tensor,
    previous_rotation: torch.Tensor,
    radius_mm: float,
) -> int:
    """The index of the candidate pose ``(M, 3), (M, 3, 3)`` nearest the previous pose in the
    distance ``|x - x_prev| + radius_mm * angle(R, R_prev)`` (angle in radians)."""
    moved_mm = torch.linalg.norm(candidates_position_mm - previous_position_mm, dim=-1)
    turned_rad = geodesic_angle(candidates_rotation, previous_rotation.expand_as(candidates_rotation))
    return int(torch.argmin(moved_mm + radius_mm * turned_rad))


def branch_probability(
    true_position_mm: torch.Tensor, other_position_mm: torch.Tensor, start_covariance_mm2: torch.Tensor
) -> torch.Tensor:
    """``(N,)``: the probability that a start ``x_true + e``, ``e ~ N(0, Sigma)``, lies nearer the
    true mode than the other one (positions ``(N, 3)`` mm, ``Sigma`` ``(N, 3, 3)`` mm^2).

    Nearer ``x_true`` means ``e . u < d / 2`` with ``d = |x_other - x_true|`` and ``u`` the unit
    vector towards the other mode; ``e . u ~ N(0, u^T Sigma u)``, so the answer is
    ``Phi(d / (2 sqrt(u^T Sigma u)))``."""
    diff = other_position_mm - true_position_mm
    d = torch.linalg.norm(diff, dim=-1)
    u = diff / d[..., None]
    sigma_u = torch.einsum("ni,nij,nj->n", u, start_covariance_mm2, u).sqrt()
    return 0.5 * torch.erfc(-d / (2 * sigma_u) / math.sqrt(2.0))
