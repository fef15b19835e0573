"""Step 1 of :mod:`gspfk.modes.homotopy`: one generic start system with its 40 solutions, and the
polynomial helpers both steps share.

For random complex hinge points and leg lengths, a random complex pose is a solution by
construction; monodromy loops (the legs moved around random complex triangles and back) carry it
to the other solutions until all 40 are known (the count of Raghavan 1993; Husty 1996). The result
is stored in ``start.json`` beside this file (:func:`write_start_file`) and regenerated from
its seed where that file is missing (quick once the kernel is compiled).
"""

from __future__ import annotations

import functools
import json
from pathlib import Path

import numpy as np

from .track import track

__all__ = ["N_SOLUTIONS", "START_FILE", "generate_start", "leg_params", "start_system", "write_start_file"]

#: The number of complex FK solutions of a general 6-6 platform (Raghavan 1993; Husty 1996).
N_SOLUTIONS = 40
START_FILE = Path(__file__).with_name("start.json")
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
    """Regenerate ``start.json``: the start system of step 1 (40 solutions ``(e, g)``, random parameters)."""
    s = generate_start(seed)
    info = {
        "seed": seed,
        **{k: {"shape": list(np.shape(s[k])), "re_im": _to_json(s[k])} for k in ("params", "patch", "solutions")},
    }
    from ..files import atomic_write

    atomic_write(path, json.dumps(info) + "\n")
    return path


@functools.cache
def start_system():
    """The generic start system (from ``start.json``, or generated where it is missing)."""
    if not START_FILE.exists():
        return generate_start()
    info = json.loads(START_FILE.read_text())
    out = {"seed": info["seed"]}
    for k in ("params", "patch", "solutions"):
        v = np.asarray(info[k]["re_im"], dtype=np.float64)
        out[k] = (v[:, 0] + 1j * v[:, 1]).reshape(info[k]["shape"])
    return out
