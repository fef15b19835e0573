"""All 40 complex forward-kinematics solutions of a 6-6 platform by parameter homotopy, certified.

Method (coefficient-parameter continuation, Morgan & Sommese 1989, in the Study-coordinate
formulation of :mod:`gspfk.modes_track`):

1. **One generic start system, once.** For random complex hinge points and leg lengths, a random
   complex pose is a solution by construction; monodromy loops (the legs moved around random
   complex triangles and back) carry it to the other solutions until all 40 are known (the count
   of Raghavan 1993; Husty 1996). The result is stored in ``modes_start.json`` beside this file and
   regenerated from its seed where that file is missing (about 1 s after compilation;
   :func:`write_start_file` rewrites it).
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

Counts measured: 40 for random general and random planar platforms (all real on Dietmaier's); 28
for the paper's (its hexagons are mirror-symmetric about one plane; 12 paths run to ``e . e = 0``).

Planar base and top: the reflection through the base plane maps solutions to solutions
(:func:`_mirror`), so they come in mirror pairs and only one of each pair is tracked (half the work).
"""

from __future__ import annotations

import functools
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .modes_track import track

__all__ = ["HomotopyResult", "N_SOLUTIONS", "generate_start", "solve_all"]

#: The number of complex FK solutions of a general 6-6 platform (Raghavan 1993; Husty 1996).
N_SOLUTIONS = 40
START_FILE = Path(__file__).with_name("modes_start.json")
_START_SEED = 20260101


def _crand(rng, *shape):
    return rng.normal(size=shape) + 1j * rng.normal(size=shape)


def _qmul(p, q):
    """Quaternion products ``p q`` over the last axis (complex allowed; written out: ``np.cross``
    costs more than the arithmetic on these small arrays)."""
    p0, p1, p2, p3 = p[..., 0], p[..., 1], p[..., 2], p[..., 3]
    q0, q1, q2, q3 = q[..., 0], q[..., 1], q[..., 2], q[..., 3]
    return np.stack([
        p0 * q0 - p1 * q1 - p2 * q2 - p3 * q3,
        p0 * q1 + q0 * p1 + p2 * q3 - p3 * q2,
        p0 * q2 + q0 * p2 + p3 * q1 - p1 * q3,
        p0 * q3 + q0 * p3 + p1 * q2 - p2 * q1,
    ], -1)  # fmt: skip


def leg_params(base, top, legs_sq):
    """Parameters ``(..., 6, 7)`` = ``(d = b - a, m = a + b, L^2)`` of the polynomial system."""
    base, top = np.broadcast_arrays(base, top)
    legs_sq = np.asarray(legs_sq)
    shape = np.broadcast_shapes(base.shape[:-2], legs_sq.shape[:-1])
    d = np.broadcast_to(top - base, shape + (6, 3))
    m = np.broadcast_to(top + base, shape + (6, 3))
    return np.concatenate([d, m, np.broadcast_to(legs_sq, shape + (6,))[..., None]], -1).astype(np.complex128)


def legs_sq_of(z, base, top):
    """``L_i^2`` for which ``z (..., 8)`` solves the system (used to build start systems)."""
    e, g = z[..., None, :4], z[..., None, 4:]
    pure = np.zeros(base.shape[:-1] + (4,), np.complex128)
    a, b = pure.copy(), pure.copy()
    a[..., 1:], b[..., 1:] = base, top
    w = _qmul(e, b) - _qmul(a, e) + 2 * g
    return (w * w).sum(-1) / (e * e).sum(-1)


def random_pose_point(rng, patch):
    """A random complex ``z = (e, g)`` on Study's quadric and the chart ``patch . e = 1``."""
    e = _crand(rng, 4)
    e = e / (patch @ e)
    g = _crand(rng, 4)
    return np.concatenate([e, g - (e @ g) / (e @ e) * e])


def _distinct(Z, rel=1e-6):
    """Indices of pairwise-distinct rows of ``Z (n, 8)`` (first kept)."""
    keep = []
    for i in range(Z.shape[0]):
        if all(np.abs(Z[i] - Z[j]).max() > rel * (1 + np.abs(Z[j]).max()) for j in keep):
            keep.append(i)
    return keep


def _gammas(rng, n):
    """Random ``gamma = exp(i theta)`` with ``0.1 <= |theta| <= 1.2``: off the real axis (where the
    homotopy's arc would pass through real singular parameters) and away from ``-1`` (where
    ``tau(t) = t / (t + gamma (1 - t))`` has a pole and the arc runs off to infinity)."""
    theta = rng.uniform(0.1, 1.2, n) * rng.choice([-1.0, 1.0], n)
    return np.exp(1j * theta)


def _track_rows(Z, P0, P1, patch, rng):
    n = Z.shape[0]
    gam = np.full(n, _gammas(rng, 1)[0])
    Z1, st, _, res, ratio = track(Z, P0[None], P1[None], np.zeros(n, np.int64), np.zeros(n, np.int64), gam, patch)
    return Z1, (st == 0) & (res < 1e-9) & (ratio > 1e-12)


def generate_start(seed: int = _START_SEED, max_loops: int = 200):
    """Step 1: a generic complex start system and its 40 solutions, by monodromy.

    Returns:
        dict with ``params (6, 7)``, ``patch (4,)``, ``solutions (40, 8)`` complex128 and ``seed``.
    """
    rng = np.random.default_rng(seed)
    base, top, patch = _crand(rng, 6, 3), _crand(rng, 6, 3), _crand(rng, 4)
    z0 = random_pose_point(rng, patch)
    P0 = leg_params(base, top, legs_sq_of(z0, base, top))
    known = z0[None]
    for _ in range(max_loops):
        P1, P2 = P0.copy(), P0.copy()
        P1[:, 6], P2[:, 6] = _crand(rng, 6), _crand(rng, 6)
        Z, ok1 = _track_rows(known, P0, P1, patch, rng)
        Z, ok2 = _track_rows(Z, P1, P2, patch, rng)
        Z, ok3 = _track_rows(Z, P2, P0, patch, rng)
        both = np.concatenate([known, Z[ok1 & ok2 & ok3]])
        known = both[_distinct(both)]
        if known.shape[0] >= N_SOLUTIONS:
            break
    if known.shape[0] != N_SOLUTIONS:
        raise RuntimeError(f"monodromy found {known.shape[0]} solutions of the generic start system, not 40")
    return {"params": P0, "patch": patch, "solutions": known, "seed": seed}


def _to_json(a):
    return [[float(v.real), float(v.imag)] for v in np.asarray(a).ravel()]


def write_start_file(path: Path = START_FILE, seed: int = _START_SEED) -> Path:
    """Regenerate ``modes_start.json``: the start system of step 1 (40 solutions ``(e, g)``, random parameters)."""
    s = generate_start(seed)
    info = {
        "seed": seed,
        **{k: {"shape": list(np.shape(s[k])), "re_im": _to_json(s[k])} for k in ("params", "patch", "solutions")},
    }
    path.write_text(json.dumps(info) + "\n")
    return path


@functools.cache
def start_system():
    """The generic start system (from ``modes_start.json``, or generated where it is missing)."""
    if not START_FILE.exists():
        return generate_start()
    info = json.loads(START_FILE.read_text())
    out = {"seed": info["seed"]}
    for k in ("params", "patch", "solutions"):
        v = np.asarray(info[k]["re_im"], dtype=np.float64)
        out[k] = (v[:, 0] + 1j * v[:, 1]).reshape(info[k]["shape"])
    return out


def _plane(points):
    """``(unit normal, offset)`` of the plane through ``points (6, 3)``, or None where they are not coplanar."""
    c = points.mean(0)
    _, sv, vt = np.linalg.svd(points - c)
    return (vt[-1], float(vt[-1] @ c)) if sv[-1] <= 1e-9 * max(sv[0], 1e-300) else None


def _mirror(Z, mirror, patch):
    """The reflection of solutions ``Z (..., 8)`` through a planar base, for a planar top.

    With ``c -> M_b c + m_b`` the reflection in the base plane and ``b -> M_t b + m_t`` the one in
    the top plane (which fixes the top points), the pose ``(R, x)`` maps to
    ``(M_b R M_t, M_b (R m_t + x) + m_b)``; in Study coordinates that is linear:
    ``e' = q_b e q_t``, ``g' = -q_b (g + e m_t / 2) q_t + m_b e' / 2`` (``q`` the unit normals as
    pure quaternions), rescaled to the chart.
    """
    qb, qt, mb, mt = mirror
    e, g = Z[..., :4], Z[..., 4:]
    e2 = _qmul(_qmul(qb, e), qt)
    g2 = -_qmul(_qmul(qb, g + _qmul(e, mt) / 2), qt) + _qmul(mb, e2) / 2
    out = np.concatenate([e2, g2], -1)
    return out / (out[..., :4] @ patch)[..., None]


@dataclass
class PlatformStart:
    """Step 2's result for one platform.

    Attributes:
        scale_mm: lengths are divided by it in the system.
        base, top: ``(6, 3)`` hinge points (top relative to the pivot) over the scale.
        params: ``(6, 7)`` complex, the start parameters (complex legs).
        solutions: ``(n, 8)`` complex, the finite solutions for ``params``.
        n_generic: ``n`` where every one of the 40 paths from the generic start system ended at one
            of these solutions or at infinity (``e . e -> 0``): the verified number of finite
            solutions of this platform for generic legs (40 for a general platform, 28 for the
            paper's). ``-1`` where that could not be verified: nothing is then certified.
        mirror: the reflection data of :func:`_mirror` for planar base and top, else None.
        tracked, partner: indices into ``solutions``: the paths tracked for each leg set, and for a
            mirror platform the partner of each tracked one (its reflection), else empty.
    """

    scale_mm: float
    base: np.ndarray
    top: np.ndarray
    params: np.ndarray
    solutions: np.ndarray
    n_generic: int
    mirror: tuple | None
    tracked: np.ndarray
    partner: np.ndarray


_PLATFORMS: dict[bytes, PlatformStart] = {}


def _generic_count(S, P, rng, tries: int = 4):
    """Track the 40 generic start solutions to parameters ``P``; returns ``(finite solutions, verified)``."""
    Z, todo = S["solutions"], np.arange(N_SOLUTIONS)
    keep, at_inf = np.zeros((0, 8), np.complex128), np.zeros(N_SOLUTIONS, bool)
    for _ in range(tries):
        n = todo.size
        gam = np.full(n, _gammas(rng, 1)[0])
        Z1, st, _, res, ratio = track(Z[todo], S["params"][None], P[None], np.zeros(n, np.int64), np.zeros(n, np.int64),
                                      gam, S["patch"])  # fmt: skip
        e = Z1[:, :4]
        fin = np.abs((e * e).sum(-1)) / (np.abs(e) ** 2).sum(-1)
        ok = (st == 0) & (res < 1e-9) & (ratio > 1e-12) & (fin > 1e-6)
        inf = (st != 0) & (fin < 1e-3) & (np.abs(Z1).max(-1) > 5.0)  # ran off towards the null cone
        at_inf[todo[inf]] = True
        done = ok | inf
        for i in np.flatnonzero(ok):
            if not keep.shape[0] or np.abs(keep - Z1[i]).max(-1).min() > 1e-6 * (1 + np.abs(Z1[i]).max()):
                keep = np.concatenate([keep, Z1[i : i + 1]])
            else:
                done[i] = False  # two paths met: jumped, try again
        todo = todo[~done]
        if todo.size == 0:
            break
    return keep, todo.size == 0 and keep.shape[0] + int(at_inf.sum()) == N_SOLUTIONS


def _pairs(Z, mirror, patch):
    """``(tracked, partner)``: one solution of each mirror pair and its partner (empty where unpaired)."""
    M = _mirror(Z, mirror, patch)
    d = np.abs(M[:, None] - Z[None]).max(-1)
    j = d.argmin(-1)
    if not (np.sort(j) == np.arange(len(Z))).all() or (j == np.arange(len(Z))).any() or (d.min(-1) > 1e-6).any():
        return np.arange(len(Z)), np.zeros(0, np.int64)
    rep = np.array([i for i in range(len(Z)) if i < j[i]])
    return rep, j[rep]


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
    sols, verified = _generic_count(S, P, rng)
    pb, pt = _plane(base), _plane(top)
    mirror = None
    if pb is not None and pt is not None:
        q = [np.concatenate([[0.0], v[0]]).astype(np.complex128) for v in (pb, pt)]
        m = [np.concatenate([[0.0], 2 * v[1] * v[0]]).astype(np.complex128) for v in (pb, pt)]
        mirror = (q[0], q[1], m[0], m[1])
    tracked, partner = (np.arange(len(sols)), np.zeros(0, np.int64))
    if mirror is not None and len(sols):
        tracked, partner = _pairs(sols, mirror, S["patch"])
    out = PlatformStart(scale, base, top, P, sols, len(sols) if verified else -1, mirror, tracked, partner)
    if len(_PLATFORMS) >= 16:
        _PLATFORMS.pop(next(iter(_PLATFORMS)))
    _PLATFORMS[key] = out
    return out


@dataclass
class HomotopyResult:
    """The ``K`` finite endpoints of each of ``B`` leg sets (``K = n_generic`` of the platform).

    Attributes:
        position_mm: ``(B, K, 3)`` complex, the pose convention of :class:`gspfk.GSPGeometry`.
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


def _duplicates(Z, good, rel=1e-6, both=False):
    """``(B, K)`` bool: good endpoints within ``rel`` of an earlier good endpoint of the same set
    (``both``: of any other one, so that both ends of a meeting are tracked again)."""
    nrm = (np.abs(Z) ** 2).sum(-1)
    d2 = nrm[:, :, None] + nrm[:, None, :] - 2 * np.einsum("bik,bjk->bij", Z, Z.conj()).real
    close = (d2 < (rel**2) * (1 + nrm[:, :, None])) & good[:, :, None] & good[:, None, :]
    close = np.tril(close, -1)
    return (close.any(-1) | close.any(-2)) if both else close.any(-1)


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
        fin = _poses(Z.reshape(B, T, 8), ps, np.zeros(3))[2].reshape(-1)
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
        Z = np.concatenate([Z, _mirror(Z, ps.mirror, S["patch"])], 1)
        good = np.concatenate([good, good], 1)
        good &= ~_duplicates(Z, good)
    x, R, _ = _poses(Z, ps, pivot_mm)
    imag = np.maximum(np.abs(R.imag).max((-1, -2)), np.abs(x.imag).max(-1) / ps.scale_mm)
    n = good.sum(-1)
    complete = (n == ps.n_generic) & (ps.n_generic > 0)
    return HomotopyResult(x, R, good, good & (imag < 1e-8), complete, n, ps.n_generic)
