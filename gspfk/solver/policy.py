"""What ``forward_kinematics`` promises beyond plain Newton: second tries, the ambiguity flag, where
each answer stands, and how a solve is scored against the truth.

:func:`apply_policy` runs after the first Newton solve, on flat batches:

* **Second tries** (:func:`second_tries`) where the first answer cannot stand: it did not converge,
  or converged *far* outside the workspace (beyond the box grown by
  :data:`gspfk.solver.branch.NEAR_MARGIN`; Newton from home can run off, or jump to a mode 1.6 m
  away, for a few poses in 10^6, ``tests/test_assembly.py``). Levenberg-Marquardt from home, then
  from starts spread through the box (in the compiled kernel on float64 CPU tensors); the first
  that converges in the workspace is the answer, else the first that converges just outside it
  (legs whose pose lies just outside get that pose, not "not converged"). The later starts run
  only where the first :data:`RESCUE_FIRST_STARTS` found neither. Their work is bounded
  whatever the caller's ``max_iter``: at most :data:`RESCUE_MAX_ITER` iterations a start, and
  none for legs that no pose of the box produces (:func:`reachable`, :func:`box_leg_bounds`).
* **The branch** (:mod:`gspfk.solver.branch`): a converged answer in the box whose scaled
  ``|det J|`` is below the platform's threshold (its own scale, surveyed once per box), or in the
  band above it where the local search finds another mode within reach, and one just outside the
  box (in the grown box) below the threshold (where the survey says ``search_outside``, only where
  the local search finds a mode *in* the box: :func:`gspfk.solver.branch.local_suspects`), are
  decided by the certified modes: ``ambiguous`` where another mode lies within reach (in the
  workspace, or just outside it in the grown box), and an answer just outside it replaced by the
  workspace mode nearest to it, where there is one (then ambiguous: the answer it replaced lies
  within reach). Every other converged answer keeps its branch: that costs nothing beyond the solve. On
  the singular surface (``|det J| <`` :data:`SINGULAR_DET`) the legs do not fix the pose even locally: ambiguous too.
* **Outside the workspace** (``_settle_outside``): a converged answer still outside the grown
  box after all that (it converged far outside, and the restarts from the box did not bring it in),
  whose legs pass the cheap tests for a pose in the box, is decided by the certified modes too:
  replaced by the workspace mode nearest to it where there is one (``ambiguous`` where another
  lies within reach). An answer just outside (inside the grown box) keeps its answer, marked
  ``in_workspace`` False, where its branch is certain (the survey's threshold says no other mode
  lies within reach, on the evidence of its sample: :mod:`gspfk.solver.branch` says how far that
  holds) or, where the survey says ``search_outside``, the local search finds no mode in the box
  beside it: outside the workspace no branch is promised, and only a mode in the box could change
  the answer. So poses just outside the box cost about what poses inside it cost (``python -m
  benchmarks.bench_fk --only-outside``); an in-box mode the search misses leaves the answer where it
  is, marked outside, never silent.
* **Polish**: the answers settled by the second tries or the certified modes (near the singular
  surface, or restarted) take :data:`gspfk.newton.loop.POLISH_STEPS` more Newton steps past
  ``tol_mm``, kept where they lower the residual: a pose's error there is its residual over a
  small singular value.
* **Where it stands**: ``in_workspace`` (the box, and the stroke and joint limits where given) and
  ``second_tries`` (restarted, or decided by the certified modes) for every pose.
* **Scoring** (:func:`success_mask`): converged *and* near the ground truth (Table 5's "< 1 mm and
  < 1 deg"), or converged to another assembly mode. Its documented home is :mod:`gspfk.learning.metrics`,
  which re-exports it; it lives in the core so that ``gspfk.success_mask`` needs no learning stack.

The batched solver (:mod:`gspfk.solver.fk`) and the one-pose twin (:mod:`gspfk.solver.single`) share all of it.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import torch

from ..ik import leg_vectors
from ..newton.kernel import IN_BOX, NEAR
from ..newton.loop import newton_solve, polish
from ..rotations import euler_to_matrix, geodesic_angle
from ..workspace import WorkspaceBox
from .branch import (
    AMBIGUITY_MARGIN,
    branch_survey,
    certified_check,
    grown_box,
    in_search_band,
    in_workspace,
    local_suspects,
    scaled_abs_det,
)
from .cache import cache_key, remember

__all__ = [
    "RESCUE_FIRST_STARTS",
    "RESCUE_MAX_ITER",
    "RESCUE_STARTS",
    "SINGULAR_DET",
    "PolicyResult",
    "SuccessMasks",
    "apply_policy",
    "box_leg_bounds",
    "reachable",
    "scaled_abs_det",
    "second_tries",
    "success_mask",
]

#: Below this ``|det|`` of the column-scaled Jacobian the pose is on the singular surface: the legs
#: do not fix it locally.
SINGULAR_DET = 1e-6
#: Levenberg-Marquardt iterations a second-try start runs at most (fewer where the caller's
#: ``max_iter`` is smaller), so that an unreachable pose costs the same whatever ``max_iter``.
RESCUE_MAX_ITER = 50
#: Starts spread through the box for the second tries, besides home.
RESCUE_STARTS = 32
#: The second tries' first round of starts (home and the first spread ones); the rest run only where
#: none of these converged in or just outside the workspace.
RESCUE_FIRST_STARTS = 9
#: Rounds in which a batch's own ambiguous answers may raise the threshold (``apply_policy``).
_MAX_RAISES = 3


class PolicyResult(NamedTuple):
    """What :func:`apply_policy` returns, flat ``(n, ...)``: the answers and their standing."""

    position_mm: torch.Tensor
    rotation: torch.Tensor
    residual_mm: torch.Tensor
    iterations: torch.Tensor
    ambiguous: torch.Tensor
    in_workspace: torch.Tensor
    second_tries: torch.Tensor


def apply_policy(g, target, x, R, err, iters, det, box: WorkspaceBox, limits=None, *, tol_mm: float, max_iter: int,
                 flags=None, across_boundary: bool = True) -> PolicyResult:  # fmt: skip
    """Second tries, branch decisions and standing of a first solve (see the module docstring).

    Args:
        g: the platform, on the poses' dtype and device; target: ``(n, 6)`` leg lengths.
        x, R, err, iters: ``(n, 3)``, ``(n, 3, 3)``, ``(n,)``, ``(n,)``: the first solve (updated in place).
        det: ``(n,)`` scaled ``|det J|`` at each pose's last Newton step, NaN where unknown (it lies
            within ``tol_mm`` of the solution; the threshold's margin covers that).
        box: the workspace box; limits: :class:`gspfk.platform.Limits` or ``None``.
        tol_mm, max_iter: the caller's.
        flags: ``(n,)`` the first solve's standing bits from the Newton kernel (``IN_BOX`` and ``NEAR``
            of :mod:`gspfk.newton.kernel`, measured in the solve's own pass), or ``None``: tested here.
        across_boundary: the survey's threshold with mode pairs across the box's boundary (default),
            or of pairs inside it only (``forward_kinematics(across_boundary=False)``).
    """
    n, dev = target.shape[0], x.device
    tries = torch.zeros(n, dtype=torch.bool)
    st = _Standing(box, x, R, flags)
    redo = ~(err < tol_mm).cpu() | ~st.near
    x, R, err, iters, rescued, tried = second_tries(g, target, x, R, err, iters, box, tol_mm=tol_mm,
                                                    max_iter=max_iter, only=redo, limits=limits)  # fmt: skip
    st.update(rescued, x, R)
    tries[tried.cpu()] = True
    det = det.detach().clone().cpu()
    det[rescued.cpu()] = math.nan
    conv = (err < tol_mm).cpu()
    fresh = (conv & torch.isnan(det)).nonzero().squeeze(-1)
    if fresh.numel():
        det[fresh] = scaled_abs_det(g, x[fresh.to(dev)], R[fresh.to(dev)]).cpu().to(det.dtype)
    ambiguous = torch.zeros(n, dtype=torch.bool)
    done = _decide_branches(g, target, x, R, err, det, conv, st, limits, tol_mm, ambiguous, tries, across_boundary)
    _settle_outside(g, target, x, R, err, det, conv, st, limits, tol_mm, ambiguous, tries, done)
    conv = (err < tol_mm).cpu()
    polish(g, target, x, R, err, conv & tries)  # (lowers residuals only: conv stands)
    ambiguous |= conv & (det < SINGULAR_DET)
    inside = st.workspace(g, x, R, limits)
    return PolicyResult(x, R, err, iters, ambiguous.to(dev), inside.to(dev), tries.to(dev))


class _Standing:
    """Where every answer lies, kept as answers change: ``in_box`` and ``near`` (the grown box),
    ``(n,)`` bool on the CPU; from the Newton kernel's flags where given."""

    def __init__(self, box: WorkspaceBox, x, R, flags=None):
        self.box, self.grown = box, grown_box(box)
        if flags is None:
            self.in_box, self.near = box.contains(x, R).cpu(), self.grown.contains(x, R).cpu()
        else:
            f = flags.cpu()
            self.in_box, self.near = (f & IN_BOX) != 0, (f & NEAR) != 0

    def update(self, idx, x, R) -> None:
        """The answers ``idx`` changed: test them again."""
        if idx.numel():
            d, c = idx.to(x.device), idx.cpu()
            self.in_box[c] = self.box.contains(x[d], R[d]).cpu()
            self.near[c] = self.grown.contains(x[d], R[d]).cpu()

    def workspace(self, g, x, R, limits) -> torch.Tensor:
        """``(n,)`` in the box and within ``limits`` (:func:`gspfk.solver.branch.in_workspace`)."""
        return self.in_box.clone() if limits is None else self.in_box & in_workspace(g, x, R, None, limits)


def _decide_branches(g, target, x, R, err, det, conv, st, limits, tol_mm, ambiguous, tries, across=True):
    """The certified modes decide the uncertain answers (in place). A batch whose ambiguous answers
    have modes with ``|det J|`` above the survey's threshold raises it for its other answers.
    Returns the ``(n,)`` mask of the answers decided."""
    near, box, g64 = st.near.clone(), st.box, g.to(dtype=torch.float64, device="cpu")
    survey = branch_survey(g64, box)
    threshold = survey.threshold(across)
    done = torch.zeros_like(conv)
    # answers in the box in the band above the threshold: where the local search finds another mode within reach
    suspect = torch.zeros_like(conv)
    band = (conv & st.in_box & in_search_band(det, threshold)).nonzero().squeeze(-1)
    if band.numel():
        d = band.to(x.device)
        suspect[band] = local_suspects(g64, target[d], x[d], R[d], box)
    # an uncertain answer just outside the box: only a mode in the box can change it (outside the
    # workspace no branch is promised). Where the survey saw the search find every pair across the
    # boundary from outside, the certified modes decide it only where the search finds one
    by_search = ~st.in_box if survey.search_outside else torch.zeros_like(conv)
    searched = ~by_search
    for _ in range(_MAX_RAISES + 1):
        look = (conv & near & (det < threshold) & ~searched).nonzero().squeeze(-1)
        if look.numel():
            d = look.to(x.device)
            suspect[look], searched[look] = local_suspects(g64, target[d], x[d], R[d], box, inside=False), True
        idx = (conv & near & (((det < threshold) & ~by_search) | suspect) & ~done).nonzero().squeeze(-1)
        if idx.numel() == 0:
            break
        r = _certified(g64, target, x, R, idx, box, limits, st)
        done[idx], tries[idx], ambiguous[idx] = True, True, r.ambiguous
        _replace(g, target, x, R, err, det, idx, r, tol_mm, st)
        raised = AMBIGUITY_MARGIN * r.max_ambiguous_det
        if raised <= threshold:
            break
        threshold = raised
    return done


def _settle_outside(g, target, x, R, err, det, conv, st, limits, tol_mm, ambiguous, tries, done) -> None:
    """Converged answers still outside the workspace (not yet decided) whose legs may have a
    pose in the box: the certified modes replace each by the workspace mode nearest to it, where
    there is one (ambiguous where another lies within reach), in place. An answer outside the workspace
    is thus one whose legs have no (feasible) pose in it: never a wrong branch beside the true one."""
    box = st.box  # (near and certain: no other mode within reach, keep it)
    idx = (conv & ~st.near & ~st.workspace(g, x, R, limits) & ~done).nonzero().squeeze(-1)
    if idx.numel():
        low, high = (t.to(target) for t in box_leg_bounds(g, box))
        t = target[idx.to(x.device)]
        idx = idx[(reachable(g, t) & ((t >= low) & (t <= high)).all(-1)).cpu()]
    if idx.numel() == 0:
        return
    r = _certified(g.to(dtype=torch.float64, device="cpu"), target, x, R, idx, box, limits, st)
    tries[idx] = True
    ambiguous[idx] = r.ambiguous
    _replace(g, target, x, R, err, det, idx, r, tol_mm, st)


def _certified(g64, target, x, R, idx, box, limits, st):
    d, inside = idx.to(x.device), st.in_box[idx.cpu()] if limits is None else None  # (the standing kept)
    return certified_check(g64, *(t[d].double().cpu() for t in (target, x, R)), box, limits, inside)


def _replace(g, target, x, R, err, det, idx, r, tol_mm, st) -> None:
    """The workspace modes of a :func:`certified_check` replace the answers it says (in place)."""
    rep = r.replaced.nonzero().squeeze(-1)
    if rep.numel() == 0:
        return
    i = idx[rep].to(x.device)
    xn, Rn = r.position_mm[rep].to(x), r.rotation[rep].to(R)
    en = (leg_vectors(g, xn, Rn).lengths_mm - target[i]).abs().amax(-1)
    ok = en < tol_mm  # (in float32 a mode may not round to tol_mm: the first answer stays)
    x[i[ok]], R[i[ok]], err[i[ok]] = xn[ok], Rn[ok], en[ok]
    det[idx[rep][ok.cpu()]] = scaled_abs_det(g, xn[ok], Rn[ok]).cpu().to(det.dtype)
    st.update(i[ok], x, R)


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
    leg length is 1-Lipschitz in both. Cached per platform and box (copies are returned).
    """
    bounds = remember(_BOUNDS, (cache_key(g, box), cells), lambda: _leg_bounds(g, box, cells))
    return tuple(t.clone() for t in bounds)


_BOUNDS: dict = {}


def _leg_bounds(g, box: WorkspaceBox, cells: int) -> tuple[torch.Tensor, torch.Tensor]:
    h = math.radians(box.angle_range_deg) / cells
    c = -math.radians(box.angle_range_deg) + h * (2 * torch.arange(cells, dtype=torch.float64) + 1)
    eul = torch.cartesian_prod(c, c, c)
    gd = g.to(dtype=torch.float64, device="cpu")
    lengths = leg_vectors(gd, torch.zeros(1, 3, dtype=torch.float64), euler_to_matrix(eul)).lengths_mm
    arm = torch.linalg.norm(gd.top_points_mm - gd.pivot_mm, dim=-1)
    slack = 3 * h * arm + math.sqrt(3) * box.position_range_mm
    return lengths.amin(0) - slack, lengths.amax(0) + slack


@functools.lru_cache(maxsize=32)
def _spread_starts(box: WorkspaceBox, dtype, device):
    """Home, then :data:`RESCUE_STARTS` seeded poses spread through the box (cached: never written to)."""
    gen = torch.Generator().manual_seed(0)
    x, eul = box.map_unit(torch.rand(RESCUE_STARTS, 6, generator=gen, dtype=torch.float64))
    sx = torch.cat([torch.zeros(1, 3, dtype=torch.float64), x])
    sR = torch.cat([torch.eye(3, dtype=torch.float64)[None], euler_to_matrix(eul)])
    return sx.to(dtype=dtype, device=device), sR.to(dtype=dtype, device=device)


def second_tries(g, target, x, R, err, iters, box: WorkspaceBox, *, tol_mm: float, max_iter: int, only=None,
                 limits=None):  # fmt: skip
    """Solve again the poses of ``only`` (default: those that did not converge or converged outside
    the box; flat batches, updated in place): Levenberg-Marquardt from home and from the spread
    starts, at most ``min(max_iter, RESCUE_MAX_ITER)`` iterations each; the first start (home first)
    that converges inside the workspace (the box and ``limits``) replaces what the first solve found,
    or, where none does, the first that converges just outside it (in
    :func:`gspfk.solver.branch.grown_box`). In two rounds: the first :data:`RESCUE_FIRST_STARTS`
    starts, then the others only for the poses that none of those brought in or just outside the
    workspace (a pose the first round brings just outside keeps that answer, and the branch
    decisions that follow look for a mode in the box beside it).
    Legs that fail :func:`reachable` or lie outside :func:`box_leg_bounds` have no solution in the
    box and are not tried.

    Returns:
        ``(x, R, err, iterations, rescued, tried)``: the indices of the replaced poses and of those tried.
    """
    if only is None:
        only = (err >= tol_mm) | ~box.contains(x, R)
    bad = only.to(x.device).nonzero().squeeze(-1)
    if bad.numel():  # only where a solution in the box may exist
        low, high = (t.to(target) for t in box_leg_bounds(g, box))
        t = target[bad]
        bad = bad[reachable(g, t) & ((t >= low) & (t <= high)).all(-1)]
    if bad.numel() == 0:
        return x, R, err, iters, bad, bad
    sx, sR = _spread_starts(box, x.dtype, x.device)
    cap = min(max_iter, RESCUE_MAX_ITER)
    # home and the first spread starts, then the rest only for the poses that none of those brought
    # in or just outside the workspace: the later starts cost three quarters of the work, and on poses
    # just outside the box (issue 30) nearly always find what the first ones found
    first = _rescue(g, target, bad, sx[:RESCUE_FIRST_STARTS], sR[:RESCUE_FIRST_STARTS], box, limits, tol_mm, cap)
    rest = bad[~first[0]]
    later = _rescue(g, target, rest, sx[RESCUE_FIRST_STARTS:], sR[RESCUE_FIRST_STARTS:], box, limits, tol_mm, cap)
    sel = torch.cat([bad[first[0]], rest[later[0]]])
    for i, (has, xs, Rs, es, its) in zip((bad, rest), (first, later), strict=True):
        x[i[has]], R[i[has]], err[i[has]] = xs, Rs, es
        iters[i[has]] = its.to(iters.dtype)  # (of the solve that produced the pose: never above max_iter)
    return x, R, err, iters, sel, bad


def _rescue(g, target, bad, sx, sR, box, limits, tol_mm: float, cap: int):
    """Levenberg-Marquardt for the legs ``target[bad]`` from each start ``sx (m, 3), sR (m, 3, 3)``:
    ``(has (n,), x, R, err, iterations)`` of the poses it found (the first start, in order, that
    converges in the workspace, else the first that converges in the grown box)."""
    n, m, dev = bad.numel(), sx.shape[0], sx.device
    if n == 0 or m == 0:
        e = torch.zeros(0, dtype=sx.dtype, device=dev)
        return torch.zeros(n, dtype=torch.bool, device=dev), sx[:0], sR[:0], e, e.long()
    tgt = target[bad].repeat_interleave(m, 0)
    xs, Rs, es, its = newton_solve(g, tgt, sx.repeat(n, 1), sR.repeat(n, 1, 1), tol_mm=tol_mm, max_iter=cap,
                                   method="lm")  # fmt: skip
    conv = (es < tol_mm).cpu()
    good = (conv & in_workspace(g, xs, Rs, box, limits)).to(dev).reshape(n, m)
    # where no start converges in the workspace, one just outside it (the grown box) is the answer:
    # its legs are valid, and the branch decisions that follow treat it as any answer there
    near = (conv & grown_box(box).contains(xs, Rs).cpu()).to(dev).reshape(n, m)
    good = torch.where(good.any(-1, keepdim=True), good, near)
    has = good.any(-1)
    pick = (torch.arange(n, device=dev) * m + good.to(torch.uint8).argmax(-1))[has]
    return has, xs[pick], Rs[pick], es[pick], its[pick]


class SuccessMasks(NamedTuple):
    """What :func:`success_mask` returns, both ``(...)`` bool."""

    success: torch.Tensor
    other_mode: torch.Tensor


def success_mask(sol, gt_position_mm: torch.Tensor, gt_rotation: torch.Tensor, *, tol_mm: float = 1.0,
                 tol_deg: float = 1.0) -> SuccessMasks:  # fmt: skip
    """Which solves found the ground truth (documented in :mod:`gspfk.learning.metrics`).

    Args:
        sol: a solution batched like the ground truth (anything with ``position_mm``, ``rotation``
            and ``converged``, e.g. :class:`gspfk.solver.solution.FKSolution`).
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
