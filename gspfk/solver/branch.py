"""Is the branch of an FK answer certain? The platform's own threshold, and the certified modes where it is not.

Six leg lengths can have several poses (assembly modes) in one workspace. ``forward_kinematics``
answers with one and flags ``ambiguous`` where another lies in the workspace. No local test sees
every such case: how far from the singular surface ``det J = 0`` a second in-box solution can sit
depends on the platform and its box. On the paper's platform every Table 1 pose with a second in-box
solution had scaled ``|det J| <= 0.082`` at its solutions; on the same platform at 0.3x its height a
quarter of the box is ambiguous, at ``|det J|`` up to 0.49; on Dietmaier's every ``|det J|`` is ten
times smaller (``python -m benchmarks.bench_heldout``). So the test is in the platform's own scale:

* :func:`branch_survey` looks at the platform once per box (cached for the process):
  :data:`SURVEY_POSES` seeded poses of the box, every real mode of their legs by the certified
  homotopy (:mod:`gspfk.modes.homotopy`). A converged answer's branch is *uncertain* below the
  threshold: the largest of :data:`AMBIGUITY_FRACTION` times the median scaled ``|det J|`` of the
  box, :data:`AMBIGUITY_MARGIN` times the largest ``|det J|`` at an in-box mode of a surveyed leg
  set with two or more modes in the box, and the margin times the largest at an in-box mode of a
  set with a second mode just outside it (in the grown box): a pair *across* the box's boundary,
  which makes an answer in the box ambiguous as a pair inside it does. Scaled ``|det J|`` is
  dimensionless (the rows' translation parts are unit vectors, the rotation columns are divided by
  the platform radius): the same platform in metres gets the same threshold. The survey is
  geometric (box only, no limits), which can only make more answers uncertain.
* :func:`certified_check` decides the uncertain answers: every real mode of their legs, certified
  ``complete`` (no real mode missing). The answer is ambiguous when another mode lies within
  reach: in the workspace (the box and, where given, the stroke and joint limits of
  :mod:`gspfk.platform`) or just outside it (the box grown by :data:`NEAR_MARGIN`, within the
  limits), where a platform that strays from its box may be: on poses just outside the box, an
  answer in it that a second mode outside shadowed was the silent failure of the held-out
  platforms (up to 5%, ``python -m benchmarks.bench_heldout``). An answer outside the workspace
  is replaced by the workspace mode nearest to it, where there is one (ambiguous when another mode,
  such as the one it replaced, is within reach). Pairs across the boundary are why the survey
  counts the modes just outside too: with its pivot at the platform, the paper's Table 1 box has
  well-conditioned ones (6 of its survey's 256 leg sets, ``|det J|`` up to 1.26 at the in-box mode,
  against an in-box threshold of 0.73), and a threshold of in-box pairs alone left 18 of 4000 answers
  for poses just outside silently on the wrong mode; covering them makes most of that box's answers
  uncertain (a certified call each), which is the price of the promise there. (A batch's own
  ambiguous answers raise the threshold for in-box pairs only, :mod:`gspfk.solver.policy`.)
  The survey is a sample, and a pair across the boundary is rare: ``python -m
  benchmarks.bench_survey`` (20,000 leg sets a platform) finds the margin of 3 at 1.2-2.3 against
  the larger sample on most platforms, and below 1 for pairs across the boundary on the non-planar
  platform (1 set in 20,000 above its threshold, 2 in 200,000) and on the paper's (4 in 200,000, ``|det J|`` up to
  0.29 against 0.24; the survey's 256 sets hold none). Such a pair left an answer for a pose just
  outside the box silently on the in-box mode: 1 of 400,000 poses just outside the paper's box
  (``bench_heldout --n-outside 400000 --band 1``, record ``heldout_outside_400k_band_1``).
* :func:`local_suspects` is the net for what the sample misses: an answer in the box above the
  threshold but below :data:`LOCAL_SEARCH_BAND` times it takes the local search of
  :mod:`gspfk.solver.nearby` (Levenberg-Marquardt from offsets along the Jacobian's weak
  directions, a few starts, no certificate), and where that finds another mode within reach the
  certified modes decide it as an uncertain answer. Every pair ``bench_survey`` finds above the
  threshold lies below 1.25 times it (``survey_200k``), and the search found the second mode of 43
  of 43 pairs of the paper's platform in a sample of 100,000 leg sets and 12 of 13 of the non-planar
  one. With it: 0 silent of those 400,000 (``heldout_outside_400k``), and in the box 0 in 10^6
  (``heldout_million``). On Table 1 about 0.3% of answers lie in the band (13 of 4000); its one
  search call (about 1.4 ms) costs 5-31% of the default path's 4000 poses (``python -m benchmarks.bench_fk
  --only-outside --band 1``). An answer whose second mode the search misses stays as before.
  An answer just outside the box below the threshold takes the same search for a mode *in* the box
  (the only kind that can change it: no branch is promised outside), and the certified modes only
  where it finds one, where the survey saw the search find, from the mode outside, the in-box mode
  of every pair across the boundary in its sample (``search_outside``: the paper's, the non-planar,
  the small hexapods). On 4000 poses just outside the Table 1 box: 115 such answers, none with a mode
  in the box, 5 ms of search against 37-49 of certified modes. Elsewhere the certified modes decide
  at once (the search first left 154 and 183 of 10,000 in-box poses of the 0.3x and 3x platforms outside).
  Where the count cannot be certified (legs on the singular surface, or a platform whose generic
  count cannot be verified), the local search of :mod:`gspfk.solver.nearby` decides instead.

A certified call costs a few ms a leg set (``python -m benchmarks.bench_modes``); only uncertain
answers pay it. Orchestration (which answers are checked, second tries) is :mod:`gspfk.solver.policy`.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
import torch

from ..ik import inverse_kinematics, jacobian_from_vectors, leg_vectors
from ..modes import real as modes_real
from ..modes.real import RealModes
from ..newton.lean import box_edges
from ..platform import limit_margins
from ..rotations import euler_to_matrix
from ..workspace import AXES, WorkspaceBox
from .cache import cache_key, remember
from .nearby import nearby_modes, pose_distance

__all__ = [
    "AMBIGUITY_FRACTION",
    "AMBIGUITY_MARGIN",
    "LOCAL_SEARCH_BAND",
    "NEAR_MARGIN",
    "SURVEY_POSES",
    "SURVEY_SEED",
    "BranchSurvey",
    "CheckResult",
    "ModePairs",
    "branch_survey",
    "certified_check",
    "grown_box",
    "in_search_band",
    "in_workspace",
    "kernel_edges",
    "local_suspects",
    "mode_pairs",
    "scaled_abs_det",
]

#: Leg sets (seeded poses of the box) a survey solves for all their modes, ~1 s once per platform and box.
SURVEY_POSES = 256
#: The threshold's floor as a fraction of the box's median scaled ``|det J|`` (0.23 on the paper's
#: platform and Table 1 box, three times the largest ``|det J|`` of an ambiguous pose in 10^6).
AMBIGUITY_FRACTION = 0.25
#: The threshold is at least this times the largest ``|det J|`` at an in-box mode of an ambiguous survey set.
AMBIGUITY_MARGIN = 3.0
#: An answer within the box grown by this fraction of its half-width on every side is "just outside the workspace".
NEAR_MARGIN = 0.25
#: Answers with ``threshold <= |det J| <`` this times the threshold take :func:`local_suspects` first.
LOCAL_SEARCH_BAND = 1.5
#: Relative leg residual to which the homotopy's modes are polished (of the longest leg).
_POLISH_REL = 1e-11
_CACHE: dict = {}


def scaled_abs_det(g, x: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """``(n,)`` ``|det|`` of the Jacobian with its rotation columns divided by the platform radius."""
    scale = torch.ones(6, dtype=x.dtype, device=x.device)
    scale[3:] = g.platform_radius_mm
    return torch.linalg.det(jacobian_from_vectors(leg_vectors(g, x, R)) / scale).abs()


@functools.lru_cache(maxsize=64)  # (a box is frozen and hashable; the one-pose path asks on every call)
def grown_box(box: WorkspaceBox, margin: float = NEAR_MARGIN) -> WorkspaceBox:
    """``box`` with every axis widened by ``margin`` times its half-width on each side (angles
    kept within +-89 deg, where Euler XYZ is unique)."""
    out = {}
    for k in AXES:
        lo, hi = getattr(box, k)
        w = margin * (hi - lo) / 2
        lo, hi = lo - w, hi + w
        out[k] = (max(lo, -89.0), min(hi, 89.0)) if k.endswith("_deg") else (lo, hi)
    return WorkspaceBox.from_bounds(out)


@functools.lru_cache(maxsize=64)
def kernel_edges(box: WorkspaceBox | None):
    """``(4, 6)``: the edges of ``box`` and of its :func:`grown_box` as the compiled kernels test them
    (:func:`gspfk.newton.lean.box_edges`), made once per box; NaN for no box."""
    return box_edges(box, None if box is None else grown_box(box))


def in_workspace(g, x: torch.Tensor, R: torch.Tensor, box: WorkspaceBox | None, limits=None) -> torch.Tensor:
    """``(n,)`` bool: inside ``box`` (everywhere where ``None``) and within ``limits`` (where given)."""
    ok = torch.ones(x.shape[:-1], dtype=torch.bool) if box is None else box.contains(x, R).cpu()
    if limits is not None and x.numel():
        ok = ok & limit_margins(limits, g.to(dtype=x.dtype, device=x.device), x, R).feasible.cpu()
    return ok


def real_modes(g, legs: torch.Tensor, box: WorkspaceBox | None = None) -> RealModes:
    """Every real mode of each leg set ``legs (B, 6)`` (float64 CPU), polished to
    :data:`_POLISH_REL` of the longest leg (:func:`gspfk.modes.real.real_modes`), the modes that
    miss it left out (their sets not ``complete``); with ``box``, where each mode lies (in ``box``
    and in its :func:`grown_box`)."""
    tol = _POLISH_REL * float(legs.abs().max()) if legs.numel() else 1.0
    m = modes_real.real_modes(g, legs, tol, None if box is None else (box, grown_box(box)))
    if bool(m.ok.all()):
        return m
    keep = m.ok
    pick = [None if t is None else t[keep] for t in (m.in_box, m.near)]
    return m._replace(position_mm=m.position_mm[keep], rotation=m.rotation[keep], owner=m.owner[keep],
                      ok=m.ok[keep], in_box=pick[0], near=pick[1])  # fmt: skip


class BranchSurvey(NamedTuple):
    """What :func:`branch_survey` found for a platform and box.

    Attributes:
        det_threshold: scaled ``|det J|`` below which a converged answer's branch is uncertain.
        median_det: the median scaled ``|det J|`` over the surveyed poses.
        n_poses: surveyed leg sets; n_ambiguous: of them, with two or more modes in the box;
        n_uncertified: of them, whose count the homotopy could not certify.
        max_ambiguous_det: the largest ``|det J|`` at an in-box mode of an ambiguous set (0 where none).
        n_across: surveyed leg sets with a mode in the box and another just outside it (in the grown
            box): pairs across the box's boundary. 0 on the paper's platform; 6 of 256 with its pivot
            at the platform (``gspfk platform check --survey`` reports it).
        max_across_det: the largest ``|det J|`` at an in-box mode of such a set (0 where none).
        det_threshold_box: the threshold without the pairs across the boundary (pairs inside the
            box only, as before stop 40), for ``SinglePoseSolver(across_boundary=False)``.
        search_outside: the local search from each such set's mode just outside found its mode in
            the box (True where there is no such set): then an uncertain answer just outside the
            box takes the search first (:func:`local_suspects`), else the certified modes at once.
    """

    det_threshold: float
    median_det: float
    n_poses: int
    n_ambiguous: int
    n_uncertified: int
    max_ambiguous_det: float
    n_across: int = 0
    max_across_det: float = 0.0
    det_threshold_box: float = 0.0
    search_outside: bool = True

    def threshold(self, across_boundary: bool = True) -> float:
        """``det_threshold``, or without the pairs across the boundary ``det_threshold_box``."""
        return self.det_threshold if across_boundary else self.det_threshold_box


class ModePairs(NamedTuple):
    """Every real mode of ``n`` seeded leg sets of a box (:func:`mode_pairs`), and the pairs they form.

    Attributes:
        legs: ``(n, 6)``; sample_det: ``(n,)`` scaled ``|det J|`` at the sampled poses.
        modes: :class:`gspfk.modes.real.RealModes` (``M`` modes, where each lies); det: ``(M,)`` at each.
        pair_inside: ``(M,)`` an in-box mode of a complete set with two or more in the box.
        across_inside: an in-box mode of a complete set with another just outside it (in the grown box).
        across_outside: the just-outside mode of such a set: the other side of a pair across the boundary.
    """

    legs: torch.Tensor
    sample_det: torch.Tensor
    modes: RealModes
    det: torch.Tensor
    pair_inside: torch.Tensor
    across_inside: torch.Tensor
    across_outside: torch.Tensor

    def n_sets(self, mask: torch.Tensor) -> int:
        """The leg sets owning the modes of ``mask``."""
        return int(self.modes.owner[mask].unique().numel())

    def max_det(self, mask: torch.Tensor) -> float:
        """The largest ``|det J|`` at the modes of ``mask`` (0 where none)."""
        return float(self.det[mask].max()) if bool(mask.any()) else 0.0


SURVEY_SEED = 20270  #: the seed of the survey's leg sets


def mode_pairs(g, box: WorkspaceBox, n: int, seed: int) -> ModePairs:
    """``n`` poses uniform in ``box`` (seeded), their legs and every real mode of those (float64 CPU ``g``)."""
    x, eul = box.map_unit(torch.rand(n, 6, generator=torch.Generator().manual_seed(seed), dtype=torch.float64))
    R = euler_to_matrix(eul)
    with torch.no_grad():
        legs = inverse_kinematics(g, x, R)
        m = real_modes(g, legs, box)
        det = scaled_abs_det(g, m.position_mm, m.rotation)
        ok, owner, ring = m.complete[m.owner], m.owner, m.near & ~m.in_box
        n_in = torch.zeros(n, dtype=torch.long).index_add_(0, owner, m.in_box.long())[owner]
        n_ring = torch.zeros(n, dtype=torch.long).index_add_(0, owner, ring.long())[owner]
        return ModePairs(legs, scaled_abs_det(g, x, R), m, det, m.in_box & (n_in >= 2) & ok,
                         m.in_box & (n_ring >= 1) & ok, ring & (n_in >= 1) & ok)  # fmt: skip


def branch_survey(geom, box: WorkspaceBox) -> BranchSurvey:
    """The platform's branch threshold for ``box`` (see the module docstring), cached per geometry
    values and box for the process (:mod:`gspfk.solver.cache`). Deterministic (a fixed seed)."""
    return remember(_CACHE, cache_key(geom, box), lambda: _survey(geom, box))


def _survey(geom, box: WorkspaceBox) -> BranchSurvey:
    g = geom.to(dtype=torch.float64, device="cpu")
    p = mode_pairs(g, box, SURVEY_POSES, SURVEY_SEED)
    median = float(p.sample_det.median())
    top, top_across = p.max_det(p.pair_inside), p.max_det(p.across_inside)
    # the other side of those pairs: does the local search from the mode outside find one inside?
    side, m = p.across_outside, p.modes
    found = local_suspects(g, p.legs[m.owner[side]], m.position_mm[side], m.rotation[side], box, inside=False)
    in_box_only = max(AMBIGUITY_FRACTION * median, AMBIGUITY_MARGIN * top)
    threshold = max(in_box_only, AMBIGUITY_MARGIN * top_across)
    return BranchSurvey(threshold, median, SURVEY_POSES, p.n_sets(p.pair_inside), int((~m.complete).sum()), top,
                        p.n_sets(p.across_inside), top_across, in_box_only, bool(found.all()))  # fmt: skip


def local_suspects(g, target: torch.Tensor, x: torch.Tensor, R: torch.Tensor, box: WorkspaceBox, *,
                   inside: bool = True) -> torch.Tensor:  # fmt: skip
    """``(n,)`` bool on the CPU: answers ``x (n, 3), R (n, 3, 3)`` of legs ``target (n, 6)`` beside
    which :func:`gspfk.solver.nearby.nearby_modes` finds another mode within reach (float64 on the
    CPU inside, whatever the inputs), which the certified modes then decide.

    ``inside`` (answers in the box, in the band above the threshold, :data:`LOCAL_SEARCH_BAND`):
    another mode in the :func:`grown_box` of ``box`` makes them ambiguous. Otherwise (answers just
    outside the box, below the threshold): only a mode in ``box`` can change such an answer (the
    certified modes would put it in its place), so the search looks there."""
    found, _, _ = nearby_modes(g, target, x, R, box=grown_box(box) if inside else box)
    return found


def in_search_band(det, threshold: float):
    """``threshold <= det <`` :data:`LOCAL_SEARCH_BAND` ``* threshold`` (NaN: no), elementwise: ``(n,)``
    bool for a tensor ``det``, a bool for a float."""
    return (det >= threshold) & (det < LOCAL_SEARCH_BAND * threshold)


class CheckResult(NamedTuple):
    """What :func:`certified_check` decided for ``n`` converged answers (all ``(n,)`` unless said).

    Attributes:
        ambiguous: another solution lies within reach (or, uncertified, the local search found one).
        replaced: the answer lay outside the workspace and a workspace mode replaces it.
        position_mm: ``(n, 3)``, the answers after replacement.
        rotation: ``(n, 3, 3)``, the answers after replacement.
        certified: the set's modes were certified complete and the answer matched one of them.
        max_ambiguous_det: the largest ``|det J|`` at an in-box mode of a set with two or more
            modes in the box (a float; 0 where none): what the threshold must exceed.
    """

    ambiguous: torch.Tensor
    replaced: torch.Tensor
    position_mm: torch.Tensor
    rotation: torch.Tensor
    certified: torch.Tensor
    max_ambiguous_det: float


def _first_per_owner(owner: np.ndarray, key: np.ndarray, n: int) -> np.ndarray:
    """``(n,)`` index of the mode with the smallest ``key`` of each set (the first of equal ones; -1
    for a set without modes)."""
    out = np.full(n, -1, dtype=np.int64)
    if owner.size:
        order = np.lexsort((key, owner))
        sets, first = np.unique(owner[order], return_index=True)
        out[sets] = order[first]
    return out


def _count(owner: np.ndarray, mask: np.ndarray, n: int) -> np.ndarray:
    return np.bincount(owner[mask], minlength=n)


def _per_owner_min(owner: np.ndarray, d: np.ndarray, n: int) -> np.ndarray:
    out = np.full(n, math.inf)
    np.minimum.at(out, owner, d)
    return out


def certified_check(g, target, x, R, box: WorkspaceBox, limits=None, inside=None) -> CheckResult:
    """Decide answers ``x (n, 3), R (n, 3, 3)`` of legs ``target (n, 6)`` by every real mode.

    ``g`` float64 on the CPU (as the poses); ``inside``: ``(n,)`` bool, the answers in the workspace where the
    caller knows it (else tested here). An answer inside the workspace is ambiguous when another mode lies
    within reach (the workspace, or the grown box within the limits); one outside it is replaced by the
    workspace mode nearest to it (ambiguous when another is within reach). Sets whose modes are not
    certified, or whose answer matches no mode, fall back on :func:`gspfk.solver.nearby.nearby_modes`
    (from the answer as replaced, in the grown box). (NumPy: a few dozen modes, where torch costs more.)
    """
    n = target.shape[0]
    if n == 0:
        none = torch.zeros(0, dtype=torch.bool)
        return CheckResult(none, none, x, R, none, 0.0)
    modes = real_modes(g, target, box)
    own, complete = modes.owner.numpy(), modes.complete.numpy()
    mx, mR = modes.position_mm.numpy(), modes.rotation.numpy()
    geo, near = modes.in_box.numpy(), modes.near.numpy()
    if limits is None:
        ws, reach = geo, geo | near
    else:
        feasible = limit_margins(limits, g, modes.position_mm, modes.rotation).feasible.numpy()
        ws, reach = geo & feasible, (geo | near) & feasible
    radius = float(g.platform_radius_mm)
    d = pose_distance(radius, mx, mR, x.detach().numpy()[own], R.detach().numpy()[own])
    near_i = _first_per_owner(own, d, n)
    has = near_i >= 0
    nearest = np.zeros(own.size, bool)
    nearest[near_i[has]] = True
    # the answer is its nearest mode when close to it and much closer to it than to any other
    first, second = _per_owner_min(own, d, n), _per_owner_min(own, np.where(nearest, math.inf, d), n)
    matched = has & (first < 1e-3 * radius) & (first < 0.25 * second)
    certified = complete & matched
    same = nearest & matched[own]
    # within reach: the workspace, or just outside it (the grown box, within the limits), where a
    # platform that strays from its box may be: a second mode there makes the answer ambiguous
    inside = (in_workspace(g, x, R, box, limits) if inside is None else inside.cpu()).numpy()
    n_ws, n_reach, n_other = _count(own, ws, n), _count(own, reach, n), _count(own, reach & ~same, n)
    # an answer outside the workspace: the workspace mode nearest to it, where there is one
    pick = _first_per_owner(own, np.where(ws, d, math.inf), n)
    replaced = ~inside & (n_ws >= 1) & (pick >= 0)
    # (a replaced answer is ambiguous where another mode is within reach: the one it replaced, if near)
    ambiguous = torch.from_numpy(np.where(inside, n_other >= 1, replaced & (n_reach >= 2)))
    x_out, R_out = x.clone(), R.clone()
    rep = torch.from_numpy(replaced)
    if replaced.any():
        x_out[rep], R_out[rep] = modes.position_mm[pick[replaced]], modes.rotation[pick[replaced]]
    fall = torch.from_numpy((inside & ~certified) | (replaced & ~complete))
    if bool(fall.any()):
        found, _, _ = nearby_modes(g, target[fall], x_out[fall], R_out[fall], box=grown_box(box))
        ambiguous[fall] = ambiguous[fall] | found
    sel = torch.from_numpy(geo & (_count(own, geo, n) >= 2)[own] & complete[own])
    top = float(scaled_abs_det(g, modes.position_mm[sel], modes.rotation[sel]).max()) if bool(sel.any()) else 0.0
    return CheckResult(ambiguous, rep, x_out, R_out, torch.from_numpy(certified), top)
