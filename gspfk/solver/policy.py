"""What ``forward_kinematics`` promises beyond plain Newton, beside :mod:`gspfk.modes.assembly`: second
tries, the ambiguity flag, and how a solve is scored against the truth.

* **Second tries** (:func:`second_tries`): a pose that did not converge, or converged outside the
  workspace box, is solved again by Levenberg-Marquardt from home, then from starts spread through
  the box (Newton from home can run off, or jump to a far assembly mode, for a few poses in 10^6;
  ``tests/test_assembly.py``). Their work is bounded whatever the caller's ``max_iter``: at most
  :data:`RESCUE_MAX_ITER` iterations a start, and none for leg lengths that no pose produces
  (:func:`reachable`, a necessary condition from the triangle inequality).
* **Ambiguity** (:func:`ambiguous_mask`): a converged pose near the singular surface det J = 0 is
  searched for a second solution with the same legs inside the box (:func:`gspfk.solver.nearby.nearby_modes`);
  on the surface itself the legs do not fix the pose even locally.
* **Scoring** (:func:`success_mask`): converged *and* near the ground truth (Table 5's "< 1 mm and
  < 1 deg"), or converged to another assembly mode. Its documented home is :mod:`gspfk.learning.metrics`,
  which re-exports it; it lives in the core so that ``gspfk.success_mask`` needs no learning stack.

The batched solver (:mod:`gspfk.solver.fk`) and the one-pose twin (:mod:`gspfk.solver.single`) share all of it.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch

from ..ik import jacobian_from_vectors, leg_vectors
from ..newton.loop import newton_solve
from ..rotations import euler_to_matrix, geodesic_angle
from ..workspace import WorkspaceBox
from .nearby import nearby_modes

__all__ = [
    "AMBIGUITY_DET",
    "RESCUE_MAX_ITER",
    "RESCUE_STARTS",
    "SINGULAR_DET",
    "SuccessMasks",
    "ambiguous_mask",
    "box_leg_bounds",
    "reachable",
    "scaled_abs_det",
    "second_tries",
    "success_mask",
]

#: ``|det|`` of the column-scaled Jacobian (rows O(1), ``|det| <= 8``) below which a converged pose
#: is searched for a second solution nearby. On 10^6 Table 1 poses every pose with a second in-box
#: solution had ``|det| <= 0.082`` at the solution found (``tests/test_assembly.py`` re-checks the
#: known ones); 0.25 leaves a margin of 3 and sends about 0.1% of the poses to the search.
AMBIGUITY_DET = 0.25
#: Below this ``|det|`` the pose is on the singular surface: the legs do not fix it locally.
SINGULAR_DET = 1e-6
#: Levenberg-Marquardt iterations a second-try start runs at most (fewer where the caller's
#: ``max_iter`` is smaller), so that an unreachable pose costs the same whatever ``max_iter``.
RESCUE_MAX_ITER = 50
#: Starts spread through the box for the second tries, besides home.
RESCUE_STARTS = 32


def scaled_abs_det(g, x: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """``(n,)`` ``|det|`` of the Jacobian with its rotation columns divided by the platform radius."""
    scale = torch.ones(6, dtype=x.dtype, device=x.device)
    scale[3:] = g.platform_radius_mm
    return torch.linalg.det(jacobian_from_vectors(leg_vectors(g, x, R)) / scale).abs()


def ambiguous_mask(g, target, x, R, converged, box: WorkspaceBox, det=None) -> torch.Tensor:
    """``(n,)`` bool: converged poses whose legs do not determine them (flat batches, no autograd).

    Args:
        g: the platform, on the poses' dtype and device.
        target: ``(n, 6)`` leg lengths; x, R: ``(n, 3)``, ``(n, 3, 3)`` the solutions.
        converged: ``(n,)`` bool; box: where a second solution counts.
        det: ``(n,)`` ``|det|`` at each pose's last Newton step where known (NaN elsewhere; it
            lies within ``tol_mm`` of the solution, and the threshold's margin of 3 covers that).
    """
    if det is None:
        det = scaled_abs_det(g, x, R)
    else:
        fresh = torch.isnan(det)
        if bool(fresh.any()):
            det = det.clone()
            det[fresh] = scaled_abs_det(g, x[fresh], R[fresh])
    ambiguous = converged & (det < SINGULAR_DET)
    suspect = (converged & (det < AMBIGUITY_DET) & ~ambiguous).nonzero().squeeze(-1)
    if suspect.numel():
        found, _, _ = nearby_modes(g, target[suspect], x[suspect], R[suspect], box=box)
        ambiguous[suspect] = found.to(ambiguous.device)
    return ambiguous


def reachable(g, target: torch.Tensor) -> torch.Tensor:
    """``(n,)`` bool: leg lengths that pass a necessary test for *some* pose producing them.

    For legs i and j, ``(c_i - a_i) - (c_j - a_j) = (c_i - c_j) - (a_i - a_j)`` and the triangle
    inequality give ``|l_i - l_j| <= |b_i - b_j| + |a_i - a_j|`` and ``l_i + l_j >= ||a_i - a_j| -
    |b_i - b_j||`` (the platform is rigid: ``|c_i - c_j| = |b_i - b_j|``). A pose failing either has
    no solution, so no second try can find one. (Passing is no proof of a solution.)
    """
    base = torch.cdist(g.base_points_mm, g.base_points_mm)
    top = torch.cdist(g.top_points_mm, g.top_points_mm)
    li, lj = target[:, :, None], target[:, None, :]
    slack = 1e-9 * (1 + target.abs().amax(-1))[:, None, None]  # rounding, never a real pose
    ok = ((li - lj).abs() <= base + top + slack) & (li + lj >= (base - top).abs() - slack)
    return ok.flatten(1).all(-1)


def box_leg_bounds(g, box: WorkspaceBox, cells: int = 12) -> tuple[torch.Tensor, torch.Tensor]:
    """``(low, high)``, ``(6,)`` each: every pose in the box has leg lengths within these bounds.

    The Euler box is cut into ``cells^3`` cubes of half-width h; at a cube's centre R_c,
    ``|R v - R_c v| <= 3 h |v|`` (each Euler angle turns ``v = b_i - p`` at most ``|v|`` per rad),
    and a position in the box moves a hinge point by at most ``sqrt(3)`` times its half-width; a
    leg length is 1-Lipschitz in both.
    """
    h = math.radians(box.angle_range_deg) / cells
    c = -math.radians(box.angle_range_deg) + h * (2 * torch.arange(cells, dtype=torch.float64) + 1)
    eul = torch.cartesian_prod(c, c, c)
    gd = g.to(dtype=torch.float64, device="cpu")
    lengths = leg_vectors(gd, torch.zeros(1, 3, dtype=torch.float64), euler_to_matrix(eul)).lengths_mm
    arm = torch.linalg.norm(gd.top_points_mm - gd.pivot_mm, dim=-1)
    slack = 3 * h * arm + math.sqrt(3) * box.position_range_mm
    return lengths.amin(0) - slack, lengths.amax(0) + slack


def _spread_starts(box: WorkspaceBox, dtype, device):
    """Home, then :data:`RESCUE_STARTS` seeded poses spread through the box."""
    gen = torch.Generator().manual_seed(0)
    u = 2 * torch.rand(RESCUE_STARTS, 6, generator=gen, dtype=torch.float64) - 1
    sx = torch.cat([torch.zeros(1, 3, dtype=torch.float64), u[:, :3] * box.position_range_mm])
    sR = torch.cat(
        [torch.eye(3, dtype=torch.float64)[None], euler_to_matrix(u[:, 3:] * math.radians(box.angle_range_deg))]
    )
    return sx.to(dtype=dtype, device=device), sR.to(dtype=dtype, device=device)


def second_tries(g, target, x, R, err, iters, box: WorkspaceBox, *, tol_mm: float, max_iter: int):
    """Solve again the poses that did not converge or converged outside the box (flat batches,
    updated in place): Levenberg-Marquardt from home and from the spread starts, at most
    ``min(max_iter, RESCUE_MAX_ITER)`` iterations each; the first start (home first) that converges
    inside the box replaces what the first solve found. Legs that fail :func:`reachable` or lie
    outside :func:`box_leg_bounds` have no solution in the box and are not tried.

    Returns:
        ``(x, R, err, iterations, rescued)``: ``rescued`` the indices of the replaced poses.
    """
    bad = ((err >= tol_mm) | ~box.contains(x, R)).nonzero().squeeze(-1)
    if bad.numel():  # only where a solution in the box may exist
        low, high = (t.to(target) for t in box_leg_bounds(g, box))
        t = target[bad]
        bad = bad[reachable(g, t) & ((t >= low) & (t <= high)).all(-1)]
    if bad.numel() == 0:
        return x, R, err, iters, bad
    n, dev = bad.numel(), x.device
    sx, sR = _spread_starts(box, x.dtype, dev)
    m = sx.shape[0]
    tgt = target[bad].repeat_interleave(m, 0)
    xs, Rs = sx.repeat(n, 1), sR.repeat(n, 1, 1)
    cap = min(max_iter, RESCUE_MAX_ITER)
    xs, Rs, es, its = newton_solve(g, tgt, xs, Rs, tol_mm=tol_mm, max_iter=cap, method="lm")
    good = ((es < tol_mm) & box.contains(xs, Rs)).reshape(n, m)
    has = good.any(-1)
    first = good.to(torch.uint8).argmax(-1)  # home first, then the spread starts
    pick = torch.arange(n, device=dev) * m + first
    sel = bad[has]
    x[sel], R[sel], err[sel] = xs[pick[has]], Rs[pick[has]], es[pick[has]]
    # the iterations of the solve that produced the returned pose: never above max_iter
    iters[sel] = its[pick[has]].to(iters.dtype)
    return x, R, err, iters, sel


class SuccessMasks(NamedTuple):
    """What :func:`success_mask` returns, both ``(...)`` bool."""

    success: torch.Tensor
    other_mode: torch.Tensor


def success_mask(sol, gt_position_mm: torch.Tensor, gt_rotation: torch.Tensor, *, tol_mm: float = 1.0,
                 tol_deg: float = 1.0) -> SuccessMasks:  # fmt: skip
    """Which solves found the ground truth (documented in :mod:`gspfk.learning.metrics`).

    Args:
        sol: a solution batched like the ground truth (anything with ``position_mm``, ``rotation``
            and ``converged``, e.g. :class:`gspfk.solver.fk.FKSolution`).
        gt_position_mm: ``(..., 3)``; gt_rotation: ``(..., 3, 3)``.
        tol_mm, tol_deg: Table 5's "<1 mm and <1 deg" by default.

    Returns:
        :class:`SuccessMasks` ``(success, other_mode)``: converged *and* within the tolerances of
        the ground truth; converged to another pose with the same legs (another assembly mode).
    """
    near = (torch.linalg.norm(sol.position_mm.double() - gt_position_mm.double(), dim=-1) < tol_mm) & (
        geodesic_angle(sol.rotation.double(), gt_rotation.double()) < math.radians(tol_deg)
    )
    return SuccessMasks(sol.converged & near, sol.converged & ~near)
