"""All 40 complex forward-kinematics solutions of a 6-6 platform by parameter homotopy, certified.

Method (coefficient-parameter continuation, Morgan & Sommese 1989, in the Study-coordinate
formulation of :mod:`gspfk.modes.track`):

1. **One generic start system, once** (:mod:`gspfk.modes.start`): random complex hinge points and
   legs with all 40 solutions, found by monodromy and stored as package data.
2. **One start per platform.** The 40 start paths are tracked to the platform's real hinge points
   with random complex legs (cached per geometry for the process).
3. **Every leg set.** The paths of step 2 are tracked to the real legs (the gamma trick), in
   one batched compiled call for many leg sets; failed paths are retried with a new gamma.

The certificate. A parameter homotopy's endpoints include every isolated solution of its target,
and no member of a family has more nonsingular isolated solutions than a generic member. Step 2
counts the platform's generic number ``n_generic``: the finite endpoints of the 40 paths from the
generic start system, verified only where every other path ran to infinity (``e . e -> 0``, a
rotation no real pose has). For leg sets of that platform, ``n_generic`` endpoints that are finite
(``|e . e| / |e|^2 > 1e-8``), nonsingular (the Jacobian's pivot ratio above ``1e-12``), solve the
system to ``1e-9`` (scaled units) after Newton and are pairwise distinct (``1e-6`` relative) are
*all* the solutions: every real assembly mode is among them, and a leg set with none has no real
pose at all. Where a path fails, two endpoints meet (after retries with new gammas), or the legs
are singular (a double mode on det J = 0), ``complete`` is False. This is a numerical certificate
(floating-point tests, not interval arithmetic or Smale's alpha theory).

What step 2 counts at infinity: paths that run off towards ``e . e = 0``, and endpoints within
``NULL_CONE`` of it (``|e . e| / |e|^2 <= 1e-6``; 1 at every real pose). Platforms close to one
with fewer solutions (most of the design family, near the paper's 28) have generic solutions just
above and below that, nearly double: single runs counted 34 to 40 from one run to the next, and
the count claimed a certificate while up to 2 of them were missing. Step 2 now pools
``START_RUNS`` runs: on 48 design- and calibration-family platforms the count is the same for
three different start legs, and on 24 the pooled runs find what 18 find. What "complete" then promises: every solution
farther than ``1e-6`` from the null cone at the start legs, continued to the target legs.

Counts measured: 40 for random general and random planar platforms (all real on Dietmaier's); 28
for the paper's (its hexagons are mirror-symmetric about one plane; 12 paths run to ``e . e = 0``).

Planar base and top: the reflection through the base plane maps solutions to solutions
(:mod:`gspfk.modes.mirror`), so they come in mirror pairs and only one of each pair is tracked (half the work).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from .mirror import mirror_matrix_of, mirror_pairs
from .mirror import reflect as _mirror
from .start import N_SOLUTIONS, _crand, _gammas, _qmul, leg_params, start_system
from .track import track

__all__ = ["HomotopyResult", "N_SOLUTIONS", "PlatformStart", "check_platform", "platform_start", "solve_all"]

#: Legs longer than this many platform sizes (the largest hinge radius, the system's scale) are
#: refused: the platform is then a needle whose pose the legs barely determine (equal legs of 1e6 mm
#: on the paper's platform gave duplicated, uncertified "modes"), far from any built platform.
MAX_LEG_TO_SIZE = 100.0
#: Newton's residual in float64 stops at a few ulps of the lengths involved: a ``tol_mm`` below this
#: many ulps of (longest leg + platform size + pivot) cannot be met and is refused.
RESOLUTION_ULPS = 8
#: A platform whose column-scaled Jacobian has ``s_min / s_max`` below this at every one of a few
#: random poses is architecturally singular (det J = 0 identically): measured ~1e-16 for congruent or
#: similar hexagons and collinear hinges, above 0.03 for general platforms and Dietmaier's.
ARCHITECTURE_RTOL = 1e-10


def check_platform(base_mm, top_rel_mm, pivot_mm, legs_mm, tol_mm: float) -> None:
    """Refuse what has no finite set of modes to find, before any path is tracked: legs that float64
    cannot resolve to ``tol_mm`` on this platform, legs of no platform's proportions, and an
    architecturally singular platform (a continuum of solutions).

    Raises:
        ValueError: naming ``leg_lengths_mm``, ``tol_mm`` or ``geom`` and what would be accepted.
    """
    size = float(max(np.linalg.norm(base_mm, axis=-1).max(), np.linalg.norm(top_rel_mm, axis=-1).max()))
    longest = float(np.max(legs_mm)) if np.size(legs_mm) else 0.0
    if longest > MAX_LEG_TO_SIZE * size:
        raise ValueError(
            f"leg_lengths_mm up to {longest:.3g} mm exceed {MAX_LEG_TO_SIZE:g} x the platform's size of {size:.4g} "
            f"mm (gspfk.modes.homotopy.MAX_LEG_TO_SIZE): give legs up to {MAX_LEG_TO_SIZE * size:.4g} mm"
        )
    floor = RESOLUTION_ULPS * np.finfo(np.float64).eps * (longest + size + float(np.linalg.norm(pivot_mm)))
    if tol_mm < floor:
        raise ValueError(
            f"tol_mm={tol_mm:g} is below float64's resolution for leg_lengths_mm up to {longest:.4g} mm on this "
            f"platform ({RESOLUTION_ULPS} ulps: {floor:.2g} mm): give tol_mm >= {floor:.2g}"
        )
    pts = tuple(np.ascontiguousarray(a, dtype=np.float64) for a in (base_mm, top_rel_mm, pivot_mm))
    if _singular_cached(*(a.tobytes() for a in pts), size):
        raise ValueError(
            "geom is architecturally singular (det J = 0 at every pose: congruent or similar hexagons, collinear "
            "hinges, ...): its solution set is a continuum, not a finite set of modes; give a platform whose "
            "Jacobian is regular somewhere"
        )


@functools.lru_cache(maxsize=64)
def _singular_cached(base: bytes, top_rel: bytes, pivot: bytes, size: float) -> bool:
    # (per platform, not per call: assembly_modes on one leg set spent a sixth of its time here)
    base_mm, top_mm = (np.frombuffer(b, dtype=np.float64).reshape(6, 3) for b in (base, top_rel))
    return _architecturally_singular(base_mm, top_mm, np.frombuffer(pivot, dtype=np.float64), size)


def _architecturally_singular(base, top_rel, pivot, size: float, n: int = 8) -> bool:
    """Whether the column-scaled Jacobian ``[u_i, (r_i x u_i) / size]`` is singular at ``n`` seeded
    random poses above the base (rotations up to ~30 deg)."""
    u = np.random.default_rng(0).uniform(-1.0, 1.0, (n, 6))
    q = np.concatenate([np.ones((n, 1)), 0.25 * u[:, 3:]], 1)
    w, x, y, z = (q / np.linalg.norm(q, axis=1, keepdims=True)).T
    R = np.stack([
        1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y),
    ], -1).reshape(n, 3, 3)  # fmt: skip
    arm = np.einsum("nij,kj->nki", R, top_rel)  # (n, 6, 3)
    leg = arm + (pivot + u[:, None, :3] * 0.3 * size + np.array([0.0, 0.0, 0.5 * size])) - base
    unit = leg / np.linalg.norm(leg, axis=-1, keepdims=True)
    s = np.linalg.svd(np.concatenate([unit, np.cross(arm, unit) / size], -1), compute_uv=False)
    return not bool((s[:, -1] > ARCHITECTURE_RTOL * s[:, 0]).any())


@dataclass
class PlatformStart:
    """Step 2's result for one platform.

    Attributes:
        scale_mm: lengths are divided by it in the system.
        base: ``(6, 3)`` base hinge points over the scale.
        top: ``(6, 3)`` top hinge points, relative to the pivot, over the scale.
        params: ``(6, 7)`` complex, the start parameters (complex legs).
        solutions: ``(n, 8)`` complex, the finite solutions for ``params``.
        n_generic: ``n`` where every one of the 40 paths from the generic start system ended at one
            of these solutions or at infinity (``e . e -> 0``): the verified number of finite
            solutions of this platform for generic legs (40 for a general platform, 28 for the
            paper's). ``-1`` where that could not be verified: nothing is then certified.
        mirror: the ``(8, 8)`` matrix of ``_mirror`` for planar base and top, else None.
        tracked: indices into ``solutions``, the paths tracked for each leg set.
        partner: for a mirror platform the partner (reflection) of each tracked path, else empty.
    """

    scale_mm: float
    base: np.ndarray
    top: np.ndarray
    params: np.ndarray
    solutions: np.ndarray
    n_generic: int
    mirror: np.ndarray | None
    tracked: np.ndarray
    partner: np.ndarray


_PLATFORMS: dict[bytes, PlatformStart] = {}


#: Step 2 pools the finite endpoints of this many runs of the 40 paths, each with its own gamma. One
#: run can end a path at a finite solution close to the null cone (``e . e`` ~ 1e-6, nearly double)
#: with a step-size underflow, which looks like a path to infinity. On 6 design-family platforms
#: single runs counted 34 to 40, where 3 pooled runs find what 18 pooled runs find (24 platforms).
START_RUNS = 3
#: Step 2 counts a generic solution within this of the null cone (``|e . e| / |e|^2``; 1 for every
#: real pose) at infinity. Platforms close to one with fewer than 40 solutions (a calibrated copy of
#: the paper's 28, most of the design family) have solutions at ~1e-6 that are nearly double, which
#: no run reaches reliably (counts of 34 to 40 from run to run); they are complex rotations scaled
#: by ~1e6, so far from any real pose that their continuations are taken to stay complex.
NULL_CONE = 1e-6


def _distinct(keep, Z1):
    """``keep`` with the rows of ``Z1`` that are not within ``1e-6`` (relative) of a row before them."""
    for z in Z1:
        if not keep.shape[0] or np.abs(keep - z).max(-1).min() > 1e-6 * (1 + np.abs(z).max()):
            keep = np.concatenate([keep, z[None]])
    return keep


def _one_count(S, P, rng, tries: int = 4):
    """One run of step 2's count with one gamma (retries with new gammas for the paths that failed or
    met another); returns ``(finite solutions, every path ended at one or at infinity)``."""
    Z, todo = S["solutions"], np.arange(N_SOLUTIONS)
    keep = np.zeros((0, 8), np.complex128)
    for _ in range(tries):
        n = todo.size
        gam = np.full(n, _gammas(rng, 1)[0])
        Z1, st, _, res, ratio = track(Z[todo], S["params"][None], P[None], np.zeros(n, np.int64), np.zeros(n, np.int64),
                                      gam, S["patch"])  # fmt: skip
        e = Z1[:, :4]
        fin = np.abs((e * e).sum(-1)) / (np.abs(e) ** 2).sum(-1)
        ok = (st == 0) & (res < 1e-9) & (ratio > 1e-12) & (fin > NULL_CONE)
        # at infinity: ran off towards the null cone, or ended within NULL_CONE of it (there, with
        # coordinates ~1e3, the residual need not reach 1e-9)
        done = ok | ((st != 0) & (fin < 1e-3) & (np.abs(Z1).max(-1) > 5.0)) | ((st == 0) & (fin <= NULL_CONE))
        for i in np.flatnonzero(ok):
            grown = _distinct(keep, Z1[i : i + 1])
            done[i] = grown.shape[0] > keep.shape[0]  # two paths met: jumped, try again
            keep = grown
        todo = todo[~done]
        if todo.size == 0:
            break
    return keep, todo.size == 0


def _generic_count(S, P, rng, runs: int = START_RUNS):
    """Step 2's count: the distinct finite solutions over ``runs`` independent runs of the 40 paths;
    returns ``(solutions, paths at infinity = 40 - found, every run ended)``. A path one run counts at
    infinity but another ends at a new finite solution was a finite one (the pooled count can only
    grow towards the truth; above 40 it fails the check of :func:`platform_start`)."""
    keep, ended = np.zeros((0, 8), np.complex128), True
    for _ in range(runs):
        sols, ok = _one_count(S, P, rng)
        keep, ended = _distinct(keep, sols), ended and ok
    return keep, N_SOLUTIONS - len(keep), ended


def _mirror_completion(S, P, sols, mirror, rng):
    """The mirror images of ``sols`` that are missing from it, polished on ``P`` and kept where they
    are solutions. A finite solution close to the null cone can end a failing path that looks as if
    it ran off to infinity (the small hexapod's 40th); its mirror partner, tracked fine, gives it back."""
    M = _mirror(sols, mirror, S["patch"])
    d = np.abs(M[:, None] - sols[None]).max(-1).min(-1)
    miss = M[d > 1e-6 * (1 + np.abs(M).max(-1))]
    if not miss.shape[0]:
        return np.zeros((0, 8), np.complex128)
    n = miss.shape[0]
    # a constant homotopy (P to P): the tracker's endpoint Newton polishes the candidate
    Z1, st, _, res, ratio = track(miss, P[None], P[None], np.zeros(n, np.int64), np.zeros(n, np.int64),
                                  np.full(n, _gammas(rng, 1)[0]), S["patch"])  # fmt: skip
    ok = (st == 0) & (res < 1e-9) & (ratio > 1e-12)
    return _distinct(sols, Z1[ok])[len(sols) :]


def platform_start(base_mm: np.ndarray, top_rel_mm: np.ndarray) -> PlatformStart:
    """Step 2 for the platform with base points ``(6, 3)`` and top points relative to the pivot
    ``(6, 3)`` (mm), cached for the process. Deterministic (fixed seeds)."""
    key = np.concatenate([base_mm, top_rel_mm]).astype(np.float64).tobytes()
    if key in _PLATFORMS:
        return _PLATFORMS[key]
    S = start_system()
    rng = np.random.default_rng(1)
    scale = float(max(np.linalg.norm(base_mm, axis=1).max(), np.linalg.norm(top_rel_mm, axis=1).max()))
    base, top = base_mm / scale, top_rel_mm / scale
    home_sq = ((top - base) ** 2).sum(-1)
    P = leg_params(base, top, home_sq.mean() * (1 + 0.5 * _crand(rng, 6)))
    sols, n_inf, ended = _generic_count(S, P, rng)
    mirror = mirror_matrix_of(base, top)
    if mirror is not None:
        if len(sols):
            found = _mirror_completion(S, P, sols, mirror, rng)
            # each one found was a path wrongly counted at infinity (the total stays 40)
            sols, n_inf = np.concatenate([sols, found]), n_inf - len(found)
    verified = ended and n_inf >= 0 and len(sols) + n_inf == N_SOLUTIONS
    tracked, partner = (np.arange(len(sols)), np.zeros(0, np.int64))
    if mirror is not None and len(sols):
        tracked, partner = mirror_pairs(sols, mirror, S["patch"])
    out = PlatformStart(scale, base, top, P, sols, len(sols) if verified else -1, mirror, tracked, partner)
    if len(_PLATFORMS) >= 16:
        _PLATFORMS.pop(next(iter(_PLATFORMS)))
    _PLATFORMS[key] = out
    return out


@dataclass
class HomotopyResult:
    """The ``K`` finite endpoints of each of ``B`` leg sets (``K = n_generic`` of the platform).

    Attributes:
        position_mm: ``(B, K, 3)`` complex, the pose convention of :class:`gspfk.geometry.GSPGeometry`.
        rotation: ``(B, K, 3, 3)`` complex (``R^T R = I`` over the complex numbers).
        good: ``(B, K)`` bool: converged, finite, nonsingular, and not a duplicate of an earlier one.
        real: ``(B, K)`` bool: good and real (imaginary parts below ``1e-8``).
        complete: ``(B,)`` bool: ``K`` good endpoints and ``K`` verified (the certificate).
        n_complex: ``(B,)`` int: the number of good endpoints (distinct complex solutions found).
        n_generic: the platform's verified count (see :class:`PlatformStart`).
    """

    position_mm: np.ndarray
    rotation: np.ndarray
    good: np.ndarray
    real: np.ndarray
    complete: np.ndarray
    n_complex: np.ndarray
    n_generic: int


def _poses(Z, ps: PlatformStart, pivot_mm):
    """Complex ``(x_mm, R)`` of endpoints ``Z (..., 8)`` and ``|e . e| / |e|^2`` (0 at infinity)."""
    e, g = Z[..., :4], Z[..., 4:]
    ee = (e * e).sum(-1)
    w, x, y, z = e[..., 0], e[..., 1], e[..., 2], e[..., 3]
    R = np.stack([
        w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y),
        2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x),
        2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z,
    ], -1).reshape(Z.shape[:-1] + (3, 3)) / ee[..., None, None]  # fmt: skip
    conj = e * np.array([1, -1, -1, -1])
    t = 2 * _qmul(g, conj)[..., 1:] / ee[..., None]
    return t * ps.scale_mm - pivot_mm, R, np.abs(ee) / (np.abs(e) ** 2).sum(-1)


#: A fixed unit direction in the 16 real coordinates of an endpoint. Two endpoints within ``r`` of
#: each other have projections within ``r``, so sets whose sorted projections are all farther apart
#: have no close pair and skip the pairwise test (nearly every set; 1000 sets 6x faster).
_PROBE = np.random.default_rng(16).normal(size=16)
_PROBE /= np.linalg.norm(_PROBE)


def _duplicates(Z, good, rel=1e-6, both=False):
    """``(B, K)`` bool: good endpoints within ``rel`` of an earlier good endpoint of the same set
    (``both``: of any other one, so that both ends of a meeting are tracked again)."""
    X = np.concatenate([Z.real, Z.imag], -1)
    with np.errstate(invalid="ignore", over="ignore"):
        nrm = np.where(good, (X * X).sum(-1), 0.0)
        key = np.sort(np.where(good, X @ _PROBE, np.inf), axis=-1)
        maybe = (np.diff(key, axis=-1) <= (rel * np.sqrt(1 + nrm.max(-1, initial=0.0)))[:, None]).any(-1)
    out = np.zeros(good.shape, bool)
    if not maybe.any():
        return out
    X, nrm, g = X[maybe], nrm[maybe], good[maybe]
    # |z_i - z_j|^2 from the Gram matrix of the real and imaginary parts: one real batched matmul
    d2 = nrm[:, :, None] + nrm[:, None, :] - 2 * (X @ X.transpose(0, 2, 1))
    close = np.tril((d2 < (rel**2) * (1 + nrm[:, :, None])) & g[:, :, None] & g[:, None, :], -1)
    out[maybe] = (close.any(-1) | close.any(-2)) if both else close.any(-1)
    return out


def _repeated(Z, good, ps, patch):
    """``(B, T)`` bool: tracked endpoints that meet another one or (mirror platforms) its reflection."""
    if not ps.partner.size:
        return _duplicates(Z, good, both=True)
    T = Z.shape[1]
    dup = _duplicates(np.concatenate([Z, _mirror(Z, ps.mirror, patch)], 1), np.concatenate([good, good], 1), both=True)
    return dup[:, :T] | dup[:, T:]


def _track_sets(ps, S, P1, B, rng, retries):
    """Step 3's tracking: ``(Z (B, T, 8), good (B, T))`` for the platform's tracked start solutions."""
    T = ps.tracked.size
    start = np.repeat(ps.solutions[ps.tracked][None], B, 0).reshape(-1, 8)
    Z = start.copy()
    i1 = np.repeat(np.arange(B), T)
    gam = np.repeat(_gammas(rng, B), T)
    good = np.zeros(B * T, bool)
    todo = np.arange(B * T)
    for attempt in range(retries + 1):
        Z1, st, _, res, ratio = track(start[todo], ps.params[None], P1, np.zeros(todo.size, np.int64), i1[todo],
                                      gam[todo], S["patch"])  # fmt: skip
        Z[todo] = Z1
        good[todo] = (st == 0) & (res < 1e-9) & (ratio > 1e-12)
        e = Z[:, :4]
        fin = np.abs((e * e).sum(-1)) / (np.abs(e) ** 2).sum(-1)
        good &= fin > 1e-8
        good &= ~_repeated(Z.reshape(B, T, 8), good.reshape(B, T), ps, S["patch"]).reshape(-1)
        todo = np.flatnonzero(~good)
        if todo.size == 0 or attempt == retries:
            break
        gam[todo] = _gammas(rng, todo.size)
    return Z.reshape(B, T, 8), good.reshape(B, T)


def solve_all(base_mm, top_rel_mm, pivot_mm, legs_mm: np.ndarray, *, retries: int = 2, seed: int = 0) -> HomotopyResult:
    """Steps 2-3: every finite complex solution of each leg set ``legs_mm (B, 6)`` (float64), certified.

    On a mirror platform only one solution of each mirror pair is tracked; its reflection gives the
    other (half the work)."""
    ps = platform_start(base_mm, top_rel_mm)
    S = start_system()
    rng = np.random.default_rng(seed)
    B = legs_mm.shape[0]
    P1 = leg_params(ps.base, ps.top, (legs_mm / ps.scale_mm) ** 2)
    Z, good = _track_sets(ps, S, P1, B, rng, retries)
    if ps.partner.size:
        # no duplicate test here: _repeated already took out every tracked endpoint that meets another
        # endpoint or reflection, so the good ones and their reflections are distinct
        Z = np.concatenate([Z, _mirror(Z, ps.mirror, S["patch"])], 1)
        good = np.concatenate([good, good], 1)
    x, R, _ = _poses(Z, ps, pivot_mm)
    imag = np.maximum(np.abs(R.imag).max((-1, -2)), np.abs(x.imag).max(-1) / ps.scale_mm)
    n = good.sum(-1)
    complete = (n == ps.n_generic) & (ps.n_generic > 0)
    return HomotopyResult(x, R, good, good & (imag < 1e-8), complete, n, ps.n_generic)
