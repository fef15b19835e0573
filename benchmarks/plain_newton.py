"""A plain Newton loop for exact FK, the yardstick of ``bench_fk`` (issue 30): not part of gspfk.

numba, float64, ``prange`` over poses, from home, no box, no ambiguity test, no second tries, no
singular-step damping: the least a scalar Newton loop of 4000 leg sets costs on this machine (the
package's vectorized lanes, :mod:`gspfk.newton.lanes`, run several poses at once and beat it). The
package's default path (``gspfk.forward_kinematics``) is measured beside it in the same process,
so that the ratio says what the checks and the policy cost. Same conventions as
:mod:`gspfk.newton.kernel`: rotation columns of J scaled by the platform radius, the SO(3) update
``R <- exp([dw]x) R``, stop when the max leg residual is below ``tol_mm``.
"""

from __future__ import annotations

import math

import numba
import numpy as np

# numba picks its fastest threading layer (OpenMP or TBB where installed; ``workqueue`` measured 12 ms
# against 7 here). An OpenMP layer is a second OpenMP runtime beside torch's, so import this module
# only in a benchmark's own process: in a test process, torch's flush-to-zero then missed its pool.


@numba.njit(cache=True, nogil=True)
def _solve6(A, b):
    # Gaussian elimination with partial pivoting, in place
    for k in range(6):
        p = k
        for i in range(k + 1, 6):
            if abs(A[i, k]) > abs(A[p, k]):
                p = i
        for j in range(6):
            A[k, j], A[p, j] = A[p, j], A[k, j]
        b[k], b[p] = b[p], b[k]
        for i in range(k + 1, 6):
            f = A[i, k] / A[k, k]
            for j in range(k, 6):
                A[i, j] -= f * A[k, j]
            b[i] -= f * b[k]
    for k in range(5, -1, -1):
        s = b[k]
        for j in range(k + 1, 6):
            s -= A[k, j] * b[j]
        b[k] = s / A[k, k]


@numba.njit(cache=True, nogil=True, parallel=True)
def plain_newton(arm0, base, pivot, radius, target, tol_mm, max_iter, x_out, R_out, iters_out):
    """Solve ``target (n, 6)`` from home; poses into ``x_out (n, 3)``, ``R_out (n, 3, 3)``."""
    for p in numba.prange(target.shape[0]):
        x = np.zeros(3)
        R = np.eye(3)
        J = np.empty((6, 6))
        r = np.empty(6)
        leg = np.empty(3)
        arm = np.empty(3)
        it = 0
        while it <= max_iter:
            err = 0.0
            for i in range(6):
                for a in range(3):
                    arm[a] = R[a, 0] * arm0[i, 0] + R[a, 1] * arm0[i, 1] + R[a, 2] * arm0[i, 2]
                    leg[a] = arm[a] + pivot[a] + x[a] - base[i, a]
                L = math.sqrt(leg[0] ** 2 + leg[1] ** 2 + leg[2] ** 2)
                r[i] = target[p, i] - L
                err = max(err, abs(r[i]))
                for a in range(3):
                    J[i, a] = leg[a] / L
                # d l_i / d w = (arm x leg) / L, scaled by the radius
                J[i, 3] = (arm[1] * leg[2] - arm[2] * leg[1]) / L / radius
                J[i, 4] = (arm[2] * leg[0] - arm[0] * leg[2]) / L / radius
                J[i, 5] = (arm[0] * leg[1] - arm[1] * leg[0]) / L / radius
            if err < tol_mm or it == max_iter:
                break
            _solve6(J, r)
            for a in range(3):
                x[a] += r[a]
            w0, w1, w2 = r[3] / radius, r[4] / radius, r[5] / radius
            t = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
            s = math.sin(t) / t if t > 1e-12 else 1.0
            c = (1 - math.cos(t)) / (t * t) if t > 1e-12 else 0.5
            E = np.array(
                [
                    [1 - c * (w1 * w1 + w2 * w2), c * w0 * w1 - s * w2, c * w0 * w2 + s * w1],
                    [c * w0 * w1 + s * w2, 1 - c * (w0 * w0 + w2 * w2), c * w1 * w2 - s * w0],
                    [c * w0 * w2 - s * w1, c * w1 * w2 + s * w0, 1 - c * (w0 * w0 + w1 * w1)],
                ]
            )
            R = E @ R
            it += 1
        x_out[p] = x
        R_out[p] = R
        iters_out[p] = it


def solve(geom, leg_lengths_mm, *, tol_mm: float = 1e-9, max_iter: int = 50):
    """:func:`plain_newton` on a ``GSPGeometry`` and ``(n, 6)`` legs (torch or NumPy); NumPy out."""
    base = np.ascontiguousarray(geom.base_points_mm.double().numpy())
    pivot = np.ascontiguousarray(geom.pivot_mm.double().numpy())
    arm0 = np.ascontiguousarray((geom.top_points_mm - geom.pivot_mm).double().numpy())
    radius = float(np.linalg.norm(arm0, axis=1).mean())
    target = np.ascontiguousarray(np.asarray(leg_lengths_mm, dtype=np.float64))
    n = target.shape[0]
    x, R, iters = np.empty((n, 3)), np.empty((n, 3, 3)), np.empty(n, np.int64)
    plain_newton(arm0, base, pivot, radius, target, float(tol_mm), int(max_iter), x, R, iters)
    return x, R, iters
