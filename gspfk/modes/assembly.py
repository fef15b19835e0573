"""All assembly modes: every real forward-kinematics solution for a set of six leg lengths.

A general 6-6 platform has 40 complex FK solutions (Raghavan 1993; Husty 1996); the real ones are
its *assembly modes*. Leg lengths alone cannot tell them apart. :func:`assembly_modes` finds them
two ways:

* ``method="homotopy"`` (default): parameter homotopy (:mod:`gspfk.modes.homotopy`): every complex
  solution is tracked from a start system whose solutions are known, batched over leg sets in one
  compiled call, and the real ones are polished by Newton to ``tol_mm``. The result is *certified*
  (``complete``) when all of the platform's complex solutions were found: finite, nonsingular,
  distinct. Then no real mode can be missing. The count is 40 for a general platform (all real on
  Dietmaier's 1998 platform) and 28 for the paper's Table 2 platform, whose mirror-symmetric
  hexagons send 12 of the 40 to infinity (measured: those paths run to ``e . e = 0``, rotations
  that no real pose has). Where the certificate fails (a path fails, two meet, legs on the
  singular surface) the random search below runs as well and the result says ``complete=False``.
* ``method="search"``: batched many-start Levenberg-Marquardt (starts spread over positions within
  a few platform sizes and rotations uniform on SO(3)), polished with Newton to ``tol_mm``, distinct
  ones kept. A search can miss modes; it never certifies.

Each mode carries ``det_sign``, the side of the singular surface det J = 0 it lies on, normalised
so that +1 is the side of the platform's home pose (x = 0, R = I; the raw sign of det J at home
depends on the hinge numbering and is negative on some platforms: ``home_det_sign`` keeps it), and
whether it lies inside a workspace box (Table 1 by default, a :class:`~gspfk.platform.Platform`'s own
workspace) and respects the platform's stroke and joint limits (``feasible``, ``limit_margins``).

Because the base hinge points of the Table 2 platform are coplanar, reflecting a solution through
the base plane gives another one (the platform below the base): modes come in such pairs.

:func:`gspfk.solver.nearby.nearby_modes` is the cheap, local version used by ``forward_kinematics`` to decide whether a
solution is *ambiguous*: it searches only around one solution, along the direction in which the
Jacobian is nearly singular, where a second solution with the same legs can hide a few mm away.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
import torch

from ..geometry import GSPGeometry
from ..ik import check_leg_lengths, jacobian_from_vectors, leg_vectors
from ..newton.loop import newton_solve
from ..platform import LimitMargins, Limits, as_geometry, limit_margins
from ..rotations import geodesic_angle, quaternion_to_matrix
from ..workspace import TABLE1_BOX, WorkspaceBox
from . import homotopy
from .real import real_modes

__all__ = ["MAX_STARTS", "AssemblyModes", "assembly_modes"]

#: The most search starts one call may run, all leg sets together. Each start costs about 3 kB in
#: the batched solve, so this bounds the search's memory to a few GB.
MAX_STARTS = 2_000_000


@dataclass
class AssemblyModes:
    """The distinct FK solutions of one set of leg lengths, ``M`` of them.

    Attributes:
        position_mm: ``(M, 3)``.
        rotation: ``(M, 3, 3)``.
        det_sign: ``(M,)`` int: +1 where ``det J`` has the sign it has at the home pose (the home
            side of the singular surface), -1 on the other side (0 on it). The raw sign of ``det J``
            is ``det_sign * home_det_sign``.
        in_box: ``(M,)`` bool: inside the workspace box asked for (all True with ``box=None``).
        residual_mm: ``(M,)`` max leg residual of each mode, mm, below the call's ``tol_mm``.
        complete: the certificate: True where the homotopy found every complex solution of the
            platform (``n_complex`` of them, each finite, nonsingular, polished by Newton and
            distinct from the others), so that no real mode is missing. Always False for the search.
        n_complex: distinct complex solutions (real ones included) the homotopy found; 0 for the search.
        feasible: ``(M,)`` bool: within the stroke and joint limits (all True without limits).
        limit_margins: the margins of each mode to the limits (:class:`~gspfk.platform.LimitMargins`,
            ``(M, 6)`` each; negative = violated), ``None`` without limits.
        home_det_sign: the raw sign of ``det J`` at the home pose of this platform (+1 or -1; +1 for
            a platform singular at home, where det_sign is then the raw sign).
    """

    position_mm: torch.Tensor
    rotation: torch.Tensor
    det_sign: torch.Tensor
    in_box: torch.Tensor
    residual_mm: torch.Tensor
    complete: bool = False
    n_complex: int = 0
    feasible: torch.Tensor | None = None
    limit_margins: LimitMargins | None = None
    home_det_sign: int = 1

    def __post_init__(self) -> None:
        if self.feasible is None:
            self.feasible = torch.ones(self.position_mm.shape[0], dtype=torch.bool)

    def __len__(self) -> int:
        return self.position_mm.shape[0]

    def __repr__(self) -> str:
        return (
            f"AssemblyModes(n={len(self)}, in_box={int(self.in_box.sum())}, feasible={int(self.feasible.sum())}, "
            f"det>0: {int((self.det_sign > 0).sum())}, det<0: {int((self.det_sign < 0).sum())}, "
            f"complete={self.complete}, n_complex={self.n_complex})"
        )


def _random_rotations(n: int, generator, dtype) -> torch.Tensor:
    q = torch.randn(n, 4, generator=generator, dtype=torch.float64)
    return quaternion_to_matrix(q / q.norm(dim=-1, keepdim=True)).to(dtype)


def _polish(g, target, x, R, tol_mm: float, max_iter: int = 20):
    """Plain Newton from nearby poses to ``tol_mm`` (flat batches), without autograd."""
    return newton_solve(g, target, x, R, tol_mm=tol_mm, max_iter=max_iter, method="newton", det_min=1e-12, damping=1e-3)


def _dedupe(x: torch.Tensor, R: torch.Tensor, tol_mm: float, tol_rad: float) -> torch.Tensor:
    """Indices of the distinct poses (greedy, first kept)."""
    keep: list[int] = []
    for i in range(x.shape[0]):
        if keep:
            k = torch.tensor(keep)
            same = (torch.linalg.norm(x[k] - x[i], dim=-1) < tol_mm) & (
                geodesic_angle(R[k], R[i].expand(len(keep), 3, 3)) < tol_rad
            )
            if bool(same.any()):
                continue
        keep.append(i)
    return torch.tensor(keep, dtype=torch.long)


def _modes_from_candidates(g, legs, x, R, ok, box, dedupe_mm=1e-3, dedupe_rad=1e-5) -> AssemblyModes:
    x, R = x[ok], R[ok]
    if x.shape[0]:
        idx = _dedupe(x, R, dedupe_mm, dedupe_rad)
        x, R = x[idx], R[idx]
    v = leg_vectors(g, x, R)
    det = torch.linalg.det(jacobian_from_vectors(v)) if x.shape[0] else x.new_zeros(0)
    res = (v.lengths_mm - legs).abs().amax(-1) if x.shape[0] else x.new_zeros(0)
    in_box = _in_box(box, x, R) if x.shape[0] else torch.zeros(0, dtype=torch.bool)
    # home side first, then by distance from home: a stable order for printing and tests
    order = sorted(range(x.shape[0]), key=lambda i: (-float(det[i].sign()), float(x[i].norm())))
    o = torch.tensor(order, dtype=torch.long)
    return AssemblyModes(x[o], R[o], det.sign().long()[o], in_box[o], res[o])


def _modes_batched(g, legs, x, R, owner, B, box, tol_mm) -> tuple[list[AssemblyModes], list[int]]:
    """:func:`_modes_from_candidates` for candidates already distinct (a certified set), all sets at
    once; also the sets with a mode that misses ``tol_mm``."""
    with torch.no_grad():
        v = leg_vectors(g, x, R)
        det = torch.linalg.det(jacobian_from_vectors(v))
        res = (v.lengths_mm - legs[owner]).abs().amax(-1)
        in_box = _in_box(box, x, R)
    sign = det.sign().long()
    # the same order as the search's: by set, home side first, then by distance from home
    o = torch.from_numpy(np.lexsort((x.norm(dim=-1).numpy(), -sign.numpy(), owner.numpy())))
    sizes = torch.bincount(owner, minlength=B).tolist()
    feasible = torch.ones(x.shape[0], dtype=torch.bool)  # (one tensor for all sets, not one each)
    cols = [t[o].split(sizes) for t in (x, R, sign, in_box, res)] + [feasible.split(sizes)]
    out = [AssemblyModes(*c[:5], feasible=c[5]) for c in zip(*cols, strict=True)]
    missing = owner[~(res < tol_mm)].unique().tolist()
    return out, missing


def _in_box(box: WorkspaceBox | None, x: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    """``(n,)`` bool: inside ``box``; every pose where there is no box (``None``)."""
    return torch.ones(x.shape[0], dtype=torch.bool) if box is None else box.contains(x, R)


def _within_tol(out: list[AssemblyModes], tol_mm: float, only=None) -> list[AssemblyModes]:
    """Each set (of ``only``, the indices of the sets that may miss, where given) without the modes
    whose legs miss ``tol_mm`` (NaN included), the last guard: a set that loses one is no longer
    certified (its count is then not all of the platform's)."""
    for m in out if only is None else (out[b] for b in only):
        keep = m.residual_mm < tol_mm
        if bool(keep.all()):
            continue
        for f in ("position_mm", "rotation", "det_sign", "in_box", "residual_mm"):
            setattr(m, f, getattr(m, f)[keep])
        m.complete = False
    return out


def _check_types(geom, box, generator, legs) -> None:
    if not isinstance(geom, GSPGeometry):
        raise TypeError(f"geom must be a GSPGeometry or a gspfk.platform.Platform, got {type(geom).__name__}")
    if box is not None and not isinstance(box, WorkspaceBox):
        raise TypeError(
            f"box must be a WorkspaceBox such as gspfk.TABLE1_BOX, or None for no box; got {type(box).__name__} "
            f"{box!r:.30}"
        )
    if generator is not None and not isinstance(generator, torch.Generator):
        kind = f"{type(generator).__module__}.{type(generator).__qualname__}"
        raise TypeError(f"generator must be a torch.Generator or None, got {kind}")
    if isinstance(legs, torch.Tensor) and legs.device.type == "meta":
        raise ValueError("leg_lengths_mm is on torch's meta device, which holds no values: give a CPU or GPU tensor")


def _check_args(legs, method, n_starts, tol_mm, position_spread_mm, extra_starts, *, geom=..., box=..., generator=None):
    """Everything :func:`assembly_modes` is given, checked before any work (issue 20's bounds; issue 31's
    types, float64's resolution and architecturally singular platforms where ``geom`` is given)."""
    if geom is not ...:
        _check_types(geom, box, generator, legs)
    check_leg_lengths(legs)
    if isinstance(tol_mm, torch.Tensor) and tol_mm.dim() == 0 and not tol_mm.dtype.is_complex:
        tol_mm = float(tol_mm)  # (a 0-d real tensor is a number)
    if legs.dim() > 2:
        raise ValueError(f"leg_lengths_mm must have shape (6,) or (B, 6), got {tuple(legs.shape)}")
    if method not in ("homotopy", "search"):
        raise ValueError(f"method must be 'homotopy' or 'search', got {method!r}")
    if not (isinstance(n_starts, int) and n_starts >= 1):
        raise ValueError(f"n_starts must be an integer >= 1, got {n_starts!r}")
    for name, v in (("tol_mm", tol_mm), ("position_spread_mm", position_spread_mm)):
        if not (isinstance(v, numbers.Real) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
            raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    n_extra = 0 if extra_starts is None else extra_starts[0].shape[-2]
    if n_starts + 1 + n_extra > MAX_STARTS:
        raise ValueError(
            f"{n_starts + 1 + n_extra} search starts a leg set exceed the limit of {MAX_STARTS} "
            "(gspfk.modes.assembly.MAX_STARTS): use fewer n_starts"
        )
    if geom is not ...:  # (float64's resolution, an architecturally singular platform: no modes to find)
        base, top, pivot = (
            t.detach().double().cpu().numpy() for t in (geom.base_points_mm, geom.top_points_mm, geom.pivot_mm)
        )
        homotopy.check_platform(base, top - pivot, pivot, legs.detach().double().cpu().numpy(), tol_mm)


def _search(g, legs, n_starts, position_spread_mm, tol_mm, gen, extra_starts):
    """The random search's candidates: ``(x (n, 3), R (n, 3, 3), ok (n,), owner (n,))`` for legs
    ``(B, 6)``, in chunks of leg sets of at most :data:`MAX_STARTS` starts together."""
    per_set = n_starts + 1 + (0 if extra_starts is None else extra_starts[0].shape[-2])
    step = max(1, MAX_STARTS // per_set)
    parts = []
    for lo in range(0, legs.shape[0], step):
        ex = extra_starts
        if ex is not None and ex[0].dim() == 3:
            ex = (ex[0][lo : lo + step], ex[1][lo : lo + step])
        x, R, ok, owner = _search_chunk(g, legs[lo : lo + step], n_starts, position_spread_mm, tol_mm, gen, ex)
        parts.append((x, R, ok, owner + lo))
    return tuple(torch.cat(c) for c in zip(*parts, strict=True))


def _search_chunk(g, legs, n_starts, position_spread_mm, tol_mm, gen, extra_starts):
    B = legs.shape[0]
    x0 = (2 * torch.rand(B, n_starts, 3, generator=gen, dtype=torch.float64) - 1) * position_spread_mm
    R0 = _random_rotations(B * n_starts, gen, torch.float64).reshape(B, n_starts, 3, 3)
    starts_x = [x0, torch.zeros(B, 1, 3, dtype=torch.float64)]
    starts_R = [R0, torch.eye(3, dtype=torch.float64).expand(B, 1, 3, 3)]
    if extra_starts is not None:
        ex, eR = extra_starts
        if ex.dim() == 2:  # the same extra starts for every set
            ex, eR = ex[None].expand(B, -1, 3), eR[None].expand(B, -1, 3, 3)
        starts_x.append(ex.double().cpu())
        starts_R.append(eR.double().cpu())
    x0, R0 = torch.cat(starts_x, 1), torch.cat(starts_R, 1)
    K = x0.shape[1]
    target = legs[:, None].expand(B, K, 6).reshape(-1, 6)
    with torch.no_grad():
        # LM from far away; then Newton polishes what came close (quadratic convergence near a root)
        x, R, err, _ = newton_solve(
            g, target, x0.reshape(-1, 3).clone(), R0.reshape(-1, 3, 3).clone(),
            tol_mm=1e-6, max_iter=200, method="lm", det_min=1e-8, damping=1e-3,
        )  # fmt: skip
        close = err < 1e-3
        x, R, err, _ = _polish(g, target[close], x[close], R[close], tol_mm)
    return x, R, err < tol_mm, torch.arange(B).repeat_interleave(K)[close]


def _homotopy(g, legs, tol_mm):
    """The homotopy's real modes, polished: ``(x, R, ok, owner, complete (B,), n_complex (B,))``."""
    m = real_modes(g, legs, tol_mm)
    return m.position_mm, m.rotation, m.ok, m.owner, m.complete, m.n_complex


def assembly_modes(
    geom: GSPGeometry,
    leg_lengths_mm: torch.Tensor,
    *,
    method: str = "homotopy",
    n_starts: int = 2000,
    box: WorkspaceBox | None = TABLE1_BOX,
    position_spread_mm: float = 1500.0,
    tol_mm: float = 1e-10,
    generator: torch.Generator | None = None,
    extra_starts: tuple[torch.Tensor, torch.Tensor] | None = None,
    limits: Limits | None = None,
) -> AssemblyModes | list[AssemblyModes]:
    """Every real FK solution of each set of leg lengths (certified where ``complete``).

    Args:
        geom: the platform, a ``GSPGeometry`` or a :class:`~gspfk.platform.Platform` (whose
            workspace is then the default ``box`` and whose limits give ``feasible``).
        leg_lengths_mm: ``(6,)`` or ``(B, 6)`` leg lengths, mm.
        method: ``"homotopy"`` (all complex solutions by parameter homotopy, certified; the search
            runs too for any set the certificate fails on) or ``"search"`` (random starts only).
        n_starts: random starts per set of legs for the search (positions uniform in
            ``+-position_spread_mm``, rotations uniform on SO(3)); the home pose is always added.
            ``B * n_starts`` is bounded by :data:`MAX_STARTS`.
        box: the workspace box that ``in_box`` refers to; ``None``: no box (every mode ``in_box``).
        position_spread_mm: half-width of the box the start positions are drawn from, > 0.
        tol_mm: every returned mode reproduces the legs to this max residual, mm (> 0; a number
            or a 0-d tensor). A mode that misses it is never returned (its set is then not
            ``complete``); a ``tol_mm`` below float64's resolution for the legs is refused.
        generator: random generator of the search's starts (seed it for reproducible searches).
        extra_starts: optional ``(position_mm, rotation)`` search starts added to every set's:
            ``(S, 3), (S, 3, 3)`` for all sets, or ``(B, S, 3), (B, S, 3, 3)`` one group per set.
        limits: stroke and joint limits of ``feasible`` and ``limit_margins`` (a Platform's own by
            default; ``None`` with a ``GSPGeometry``: every mode feasible).

    Returns:
        :class:`AssemblyModes` for ``(6,)`` input, a list of ``B`` of them for ``(B, 6)``.

    Raises:
        TypeError: ``geom`` not a geometry or Platform, ``box`` not a ``WorkspaceBox`` or None,
            ``generator`` not a ``torch.Generator``.
        ValueError: a bad shape, leg length, ``method``, ``n_starts``, ``tol_mm`` or
            ``position_spread_mm``, or more than :data:`MAX_STARTS` search starts a leg set (the
            search runs leg sets in chunks of at most that many starts); legs on torch's meta
            device; legs too long for the platform or for float64 at ``tol_mm``, and an
            architecturally singular platform, whose solutions are a continuum
            (:func:`gspfk.modes.homotopy.check_platform`). All before any path is tracked.

    Their costs (a set through the homotopy, its first call on a platform, which solves the start
    system and compiles or loads numba's kernel, and the search) are the record of
    ``python -m benchmarks.bench_modes``.
    """
    geom, box, limits = as_geometry(geom, box, limits)
    _check_args(leg_lengths_mm, method, n_starts, tol_mm, position_spread_mm, extra_starts, geom=geom, box=box,
                generator=generator)  # fmt: skip
    tol_mm = float(tol_mm)
    single = leg_lengths_mm.dim() == 1
    legs = leg_lengths_mm.detach().double().cpu().reshape(-1, 6)
    B = legs.shape[0]
    g = geom.to(dtype=torch.float64, device="cpu")
    gen = generator if generator is not None else torch.Generator().manual_seed(0)
    if method == "search":
        x, R, ok, owner = _search(g, legs, n_starts, float(position_spread_mm), tol_mm, gen, extra_starts)
        out = [_modes_from_candidates(g, legs[b], x[owner == b], R[owner == b], ok[owner == b], box) for b in range(B)]
        out = _home_side_and_limits(_within_tol(out, tol_mm), g, limits)
        return out[0] if single else out
    x, R, ok, owner, complete, n_complex = _homotopy(g, legs, tol_mm)
    sure = complete[owner]
    out, missing = _modes_batched(g, legs, x[sure], R[sure], owner[sure], B, box, tol_mm)
    bad = (~complete).nonzero().flatten()
    if bad.numel():  # uncertified sets: the search's modes join the homotopy's
        search = (n_starts, float(position_spread_mm), tol_mm, gen, extra_starts)
        _join_search(out, g, legs, bad, (x, R, ok, owner), search, box)
    for b, m in enumerate(out):
        m.complete, m.n_complex = bool(complete[b]), int(n_complex[b])
    check = sorted(set(missing) | set(bad.tolist()))  # (every other set's modes all meet tol_mm)
    out = _home_side_and_limits(_within_tol(out, tol_mm, check), g, limits)
    return out[0] if single else out


def _join_search(out: list, g: GSPGeometry, legs, bad, tracked, search, box) -> None:
    """The random search's modes join the homotopy's for the uncertified sets ``bad`` (in place)."""
    x, R, ok, owner = tracked
    n_starts, spread_mm, tol_mm, gen, ex = search
    if ex is not None and ex[0].dim() == 3:
        ex = (ex[0][bad], ex[1][bad])
    sx, sR, sok, sown = _search(g, legs[bad], n_starts, spread_mm, tol_mm, gen, ex)
    for k, b in enumerate(bad.tolist()):
        mine, theirs = owner == b, sown == k
        cx, cR = torch.cat([x[mine], sx[theirs]]), torch.cat([R[mine], sR[theirs]])
        cok = torch.cat([ok[mine], sok[theirs]])
        out[b] = _modes_from_candidates(g, legs[b], cx, cR, cok, box)


def _home_side_and_limits(out: list[AssemblyModes], g: GSPGeometry, limits) -> list[AssemblyModes]:
    """``det_sign`` relative to home (the modes reordered: home side first, then by distance from
    home), and ``feasible`` / ``limit_margins`` where there are limits."""
    with torch.no_grad():
        z, eye = torch.zeros(3, dtype=torch.float64), torch.eye(3, dtype=torch.float64)
        home = int(torch.linalg.det(jacobian_from_vectors(leg_vectors(g, z, eye))).sign())
    home = -1 if home < 0 else 1
    for m in out:
        m.home_det_sign = home
        if home < 0 and len(m):
            m.det_sign = -m.det_sign
            o = torch.from_numpy(np.lexsort((m.position_mm.norm(dim=-1).numpy(), -m.det_sign.numpy())))
            for f in ("position_mm", "rotation", "det_sign", "in_box", "residual_mm"):
                setattr(m, f, getattr(m, f)[o])
        if limits is not None:
            m.limit_margins = limit_margins(limits, g, m.position_mm, m.rotation)
            m.feasible = m.limit_margins.feasible
    return out
