"""Plain Newton on many poses at once, lane by lane, so that the compiler vectorizes across poses.

The batched kernel of :mod:`gspfk.newton.kernel` solves one pose after another: each iteration is a
chain of dependent scalar operations (legs, Jacobian, a pivoting LU, the SO(3) update), a few
hundred flops that the CPU's vector units do not share. This kernel lays :data:`LANES` poses side by
side (structure of arrays, the pose index last) and runs every step as a loop over the lanes, which
LLVM turns into AVX instructions: 4000 Table 1 poses on one core in about a third of the scalar
kernel's time (2.8-3.4 ms against 8.7-9.2 in one process; ``python -m benchmarks.bench_fk``).

It is the same algorithm on the common path only, the first pass of
:func:`gspfk.newton.kernel.newton_solve_kernel` for ``method="newton"``; two things differ so that
no lane branches:

* the LU pivots without swapping rows per lane (which would not vectorize): the rows come in one
  fixed order (partial pivoting's at the platform's home pose, :func:`row_order`), and where a
  lane's pivot is below :data:`PIVOT_RATIO` times the largest entry under it in its column, that
  row is added to the pivot row, signed so that the two add up: ``det J`` is unchanged and every
  multiplier is at most 1, as with partial pivoting (a fixed order alone left 2-12% of Table 1
  poses with pivots below a hundredth of their column);
* ``exp([w]x)`` comes from the series of ``sin t / t`` and ``(1 - cos t) / t^2`` (exact to rounding
  for rotation steps up to 2 rad, :data:`MAX_STEP_RAD`; no ``sin`` or ``cos`` call, which would not
  vectorize).

A lane that leaves that path (a zero pivot, ``|det J| <= det_min`` where the scalar kernel damps the
step, a larger rotation step, a residual that is not finite or runs off, or no convergence within
``max_iter``) is marked, and the scalar kernel solves that pose again from its start, so that every
pose gets the scalar kernel's answer within rounding (``tests/test_lanes.py``). The stopping rule, the
iteration count and the ``|det J|`` of the last step are the scalar kernel's; the scalar kernel's
second pass from the lanes' answers then measures every answer's residual and standing itself.

Units and conventions are those of :mod:`gspfk.newton.kernel`: float64, mm, rotation columns of J
divided by the platform radius, ``R <- exp([dw]x) R``.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np

from .first_call import announced

__all__ = ["LANES", "MAX_STEP_RAD", "PIVOT_RATIO", "LanePlan", "plan", "row_order", "solve_lanes"]

#: Poses solved side by side. The lane loops must not be fully unrolled for LLVM to vectorize them
#: (a constant 8 were not; a run-time 32 ran ~3x faster than the scalar kernel, 64 no faster), so
#: the width is an argument.
LANES = 32
#: A lane's pivot below this fraction of the largest entry under it in its column takes that row in.
PIVOT_RATIO = 0.5
#: Rotation steps up to this angle take the series form of ``exp([w]x)`` (12 terms each, exact to rounding).
MAX_STEP_RAD = 2.0
_TERMS = 12
# Horner coefficients of sin t / t = 1 - t^2 / (2 3) (1 - t^2 / (4 5) (...)) and of
# 2 (1 - cos t) / t^2 = 1 - t^2 / (3 4) (1 - t^2 / (5 6) (...)), the innermost first
_SIN_C = np.array([1.0 / ((2 * m) * (2 * m + 1)) for m in range(_TERMS, 0, -1)])
_COS_C = np.array([1.0 / ((2 * m + 1) * (2 * m + 2)) for m in range(_TERMS, 0, -1)])


def row_order(arm0: np.ndarray, base: np.ndarray, pivot: np.ndarray, radius: float) -> np.ndarray:
    """``(6,)`` int64: the rows of the column-scaled Jacobian at home (``x = 0, R = I``) in the order
    partial pivoting takes them as pivots; a platform singular at home keeps the legs' order."""
    leg = arm0 + pivot - base
    u = leg / np.linalg.norm(leg, axis=1, keepdims=True)
    A = np.concatenate([u, np.cross(arm0, u) / radius], 1)
    rows = list(range(6))
    for k in range(6):
        p = k + int(np.argmax(np.abs(A[rows[k:], k])))
        rows[k], rows[p] = rows[p], rows[k]
        if A[rows[k], k] == 0.0 or not np.isfinite(A).all():
            return np.arange(6, dtype=np.int64)
        f = A[rows[k + 1 :], k] / A[rows[k], k]
        A[rows[k + 1 :]] -= f[:, None] * A[rows[k]]
    return np.array(rows, dtype=np.int64)


def _legs(arm0, off, x, R, arm, leg, ln, W):
    """Leg vectors and lengths of every lane: ``arm = R b``, ``leg = arm + x + (p - a)``."""
    for k in range(6):
        for r in range(3):
            a0, a1, a2, o = arm0[k, 0], arm0[k, 1], arm0[k, 2], off[k, r]
            for l in range(W):
                v = R[r, 0, l] * a0 + R[r, 1, l] * a1 + R[r, 2, l] * a2
                arm[k, r, l] = v
                leg[k, r, l] = v + o + x[r, l]
        for l in range(W):
            ln[k, l] = math.sqrt(leg[k, 0, l] ** 2 + leg[k, 1, l] ** 2 + leg[k, 2, l] ** 2)


def _eliminate(J, ip, f, c, bad, W, det_min, det):
    """Gaussian elimination of the augmented ``J (6, 7, W)``; ``ip`` the pivots' inverses, ``det``
    ``|det J|``; lanes with a zero pivot or ``|det| <= det_min`` marked. Pivoting without a
    per-lane row swap (which would not vectorize): where a lane's pivot is below half its column's
    largest entry below it, that row is added to the pivot row, signed to add up (``det`` unchanged,
    multipliers at most 1, as with partial pivoting)."""
    for l in range(W):
        det[l] = 1.0
    for k in range(6):
        for l in range(W):
            big = 0.0
            for i in range(k + 1, 6):
                big = max(big, abs(J[i, k, l]))
            f[l] = big if abs(J[k, k, l]) < PIVOT_RATIO * big else -1.0  # (-1: no row added)
        for i in range(k + 1, 6):
            for l in range(W):
                v = J[i, k, l]
                same = (v >= 0.0) == (J[k, k, l] >= 0.0)
                c[i, l] = (1.0 if same else -1.0) if abs(v) == f[l] else 0.0
            for j in range(k, 7):
                for l in range(W):
                    J[k, j, l] += c[i, l] * J[i, j, l]
        for l in range(W):
            p = J[k, k, l]
            zero = not abs(p) > 0.0
            bad[l] = 1 if zero else bad[l]
            ip[k, l] = 1.0 / (1.0 if zero else p)
            det[l] *= abs(p)
        for i in range(k + 1, 6):
            for l in range(W):
                f[l] = J[i, k, l] * ip[k, l]
            for j in range(k + 1, 7):
                for l in range(W):
                    J[i, j, l] -= f[l] * J[k, j, l]
    for l in range(W):
        bad[l] = 1 if not det[l] > det_min else bad[l]


def _back(J, ip, act, st, s, W):
    """The step ``st (6, W)`` from the eliminated system, zero on inactive lanes."""
    for i in range(5, -1, -1):
        for l in range(W):
            s[l] = J[i, 6, l]
        for j in range(i + 1, 6):
            for l in range(W):
                s[l] -= J[i, j, l] * st[j, l]
        for l in range(W):
            st[i, l] = s[l] * ip[i, l] * act[l]


def _move(x, R, st, inv_r, sin_c, cos_c, bad, th2, a, b, E, W):
    """``x += dx``, ``R <- exp([dw]x) R`` on every lane (a zero step leaves a lane as it is)."""
    lim = MAX_STEP_RAD * MAX_STEP_RAD
    for l in range(W):
        st[3, l] *= inv_r
        st[4, l] *= inv_r
        st[5, l] *= inv_r
        t2 = st[3, l] ** 2 + st[4, l] ** 2 + st[5, l] ** 2
        th2[l] = t2
        bad[l] = 1 if not t2 <= lim else bad[l]  # (NaN too)
        a[l] = 1.0
        b[l] = 1.0
    for m in range(_TERMS):
        ca, cb = sin_c[m], cos_c[m]
        for l in range(W):
            a[l] = 1.0 - th2[l] * ca * a[l]
            b[l] = 1.0 - th2[l] * cb * b[l]
    for l in range(W):
        wx, wy, wz, s, h = st[3, l], st[4, l], st[5, l], a[l], 0.5 * b[l]
        c = 1.0 - h * th2[l]
        E[0, l], E[1, l], E[2, l] = c + h * wx * wx, h * wx * wy - s * wz, h * wx * wz + s * wy
        E[3, l], E[4, l], E[5, l] = h * wx * wy + s * wz, c + h * wy * wy, h * wy * wz - s * wx
        E[6, l], E[7, l], E[8, l] = h * wx * wz - s * wy, h * wy * wz + s * wx, c + h * wz * wz
    for cc in range(3):
        for l in range(W):
            r0, r1, r2 = R[0, cc, l], R[1, cc, l], R[2, cc, l]
            R[0, cc, l] = E[0, l] * r0 + E[1, l] * r1 + E[2, l] * r2
            R[1, cc, l] = E[3, l] * r0 + E[4, l] * r1 + E[5, l] * r2
            R[2, cc, l] = E[6, l] * r0 + E[7, l] * r1 + E[8, l] * r2
    for r in range(3):
        for l in range(W):
            x[r, l] += st[r, l]


def _residuals(ln, tg, act, err, bad, tol, diverged, W):
    """Each lane's max leg residual; lanes below ``tol`` stop, lanes not finite or run off are marked."""
    for l in range(W):
        err[l] = 0.0
    for k in range(6):
        for l in range(W):
            d = abs(ln[k, l] - tg[k, l])
            err[l] = d if d > err[l] else err[l]
            err[l] = d if d != d else err[l]
    n_active = 0
    for l in range(W):
        bad[l] = 1 if not err[l] <= diverged else bad[l]
        go = act[l] > 0.0 and err[l] >= tol and bad[l] == 0
        act[l] = 1.0 if go else 0.0
        n_active += 1 if go else 0
    return n_active


def _block(arm0, off, radius, tgt, x, R, tol, max_iter, det_min, diverged, sin_c, cos_c, w, it, det, bad):
    """Newton on the lanes of one block; ``w`` the work arrays."""
    W = tgt.shape[1]
    arm, leg, ln, J, st, ip, f, s, act, err, th2, a, b, E, dd, c = w
    inv_r = 1.0 / radius
    for l in range(W):
        act[l], it[l], det[l], bad[l] = 1.0, 0, math.nan, 0
    for itr in range(max_iter + 1):
        _legs(arm0, off, x, R, arm, leg, ln, W)
        if _residuals(ln, tgt, act, err, bad, tol, diverged, W) == 0:
            return
        if itr == max_iter:
            break
        for k in range(6):
            for l in range(W):
                il = 1.0 / ln[k, l]
                ux, uy, uz = leg[k, 0, l] * il, leg[k, 1, l] * il, leg[k, 2, l] * il
                ax, ay, az = arm[k, 0, l], arm[k, 1, l], arm[k, 2, l]
                J[k, 0, l], J[k, 1, l], J[k, 2, l] = ux, uy, uz
                J[k, 3, l] = (ay * uz - az * uy) * inv_r
                J[k, 4, l] = (az * ux - ax * uz) * inv_r
                J[k, 5, l] = (ax * uy - ay * ux) * inv_r
                J[k, 6, l] = tgt[k, l] - ln[k, l]
        _eliminate(J, ip, f, c, bad, W, det_min, dd)
        for l in range(W):
            act[l] = act[l] if bad[l] == 0 else 0.0
            det[l] = dd[l] if act[l] > 0.0 else det[l]
            it[l] += 1 if act[l] > 0.0 else 0
        _back(J, ip, act, st, s, W)
        _move(x, R, st, inv_r, sin_c, cos_c, bad, th2, a, b, E, W)
    for l in range(W):
        bad[l] = 1 if act[l] > 0.0 else bad[l]  # (not converged within max_iter)


def _lanes(arm0, off, order, radius, target, x_all, R_all, tol, max_iter, det_min, diverged, sin_c, cos_c, W,
           it_out, det_out, bad_out):  # fmt: skip
    n = target.shape[0]
    w = (np.empty((6, 3, W)), np.empty((6, 3, W)), np.empty((6, W)), np.empty((6, 7, W)), np.empty((6, W)),
         np.empty((6, W)), np.empty(W), np.empty(W), np.empty(W), np.empty(W), np.empty(W), np.empty(W),
         np.empty(W), np.empty((9, W)), np.empty(W), np.empty((6, W)))  # fmt: skip
    tg, x, R = np.empty((6, W)), np.empty((3, W)), np.empty((3, 3, W))
    it, det, bad = np.empty(W, np.int64), np.empty(W), np.empty(W, np.int64)
    for b0 in range(0, n - W + 1, W):
        for l in range(W):
            for k in range(6):
                tg[k, l] = target[b0 + l, order[k]]
            for r in range(3):
                x[r, l] = x_all[b0 + l, r]
                for c in range(3):
                    R[r, c, l] = R_all[b0 + l, r, c]
        _block(arm0, off, radius, tg, x, R, tol, max_iter, det_min, diverged, sin_c, cos_c, w, it, det, bad)
        for l in range(W):
            p = b0 + l
            ok = bad[l] == 0
            it_out[p], det_out[p], bad_out[p] = (it[l], det[l], 0) if ok else (0, math.nan, 1)
            if ok:
                for r in range(3):
                    x_all[p, r] = x[r, l]
                    for c in range(3):
                        R_all[p, r, c] = R[r, c, l]
    for p in range(n - n % W, n):  # (the tail, fewer than a block: the scalar kernel's)
        it_out[p], det_out[p], bad_out[p] = 0, math.nan, 1


@functools.cache
def _compiled():
    import numba

    g = globals()
    try:
        numba.njit(cache=True)(_legs)  # (raises where no cache folder is writable)
        cache = True
    except RuntimeError:
        cache = False
    # "contract" lets LLVM fuse multiply-adds (rounding differs from the scalar kernel's in the last bits)
    opts = dict(cache=cache, nogil=True, error_model="numpy", fastmath={"contract"})
    # (inlined in numba's IR, the helpers' loops are optimized together: ~10% faster, same compile time)
    for name in ("_legs", "_eliminate", "_back", "_move", "_residuals", "_block"):
        g[name] = numba.njit(inline="always", **opts)(g[name])
    return announced(numba.njit(**opts)(_lanes), "the vectorized Newton kernel of exact FK")


class LanePlan(NamedTuple):
    """The platform as the lanes read it (rows in :func:`row_order`) and the compiled kernel."""

    kernel: object
    order: np.ndarray
    arm0: np.ndarray
    off: np.ndarray
    radius: float


def plan(kg) -> LanePlan:
    """The :class:`LanePlan` of a :class:`gspfk.newton.kernel.KernelGeometry`, in the calling thread (the
    kernel compiles on first use; the worker threads only run it), made once per platform (cached on
    its values: a batched call of 4000 poses would spend 5% of its time on the row order)."""
    return _plan(kg.arm0.tobytes(), kg.base.tobytes(), kg.pivot.tobytes(), kg.radius)


@functools.lru_cache(maxsize=16)
def _plan(arm0_b: bytes, base_b: bytes, pivot_b: bytes, radius: float) -> LanePlan:
    # (copies: np.frombuffer is read-only, and numba compiles read-only arrays as another type)
    arm0, base, pivot = (np.frombuffer(b).reshape(-1, 3).copy() for b in (arm0_b, base_b, pivot_b))
    order = row_order(arm0, base, pivot[0], radius)
    arm, off = np.ascontiguousarray(arm0[order]), np.ascontiguousarray(pivot - base[order])
    return LanePlan(_compiled(), order, arm, off, radius)


def solve_lanes(lp: LanePlan, target, x, R, *, tol_mm: float, max_iter: int, det_min: float, diverged: float):
    """Newton from ``x (n, 3), R (n, 3, 3)`` (float64 C-contiguous, overwritten with the answers of
    the lanes that stayed on the common path) to legs ``target (n, 6)``, on the platform of ``lp``
    (:func:`plan`).

    Returns:
        ``(iterations (n,) int64, det (n,), left (n,) bool)``: ``left`` marks the poses this kernel
        left to the scalar kernel (``x``, ``R`` untouched there), the tail of fewer than
        :data:`LANES` poses among them.
    """
    n = target.shape[0]
    it, det, bad = np.empty(n, np.int64), np.empty(n), np.empty(n, np.int64)
    lp.kernel(lp.arm0, lp.off, lp.order, lp.radius, target, x, R, float(tol_mm), int(max_iter), float(det_min),
              float(diverged), _SIN_C, _COS_C, LANES, it, det, bad)  # fmt: skip
    return it, det, bad != 0
