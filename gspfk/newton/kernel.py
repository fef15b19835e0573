"""The batched Newton loop of :func:`gspfk.newton.loop.newton_solve` as one compiled kernel (numba).

Torch runs the loop as ~150 tensor operations an iteration, each a pass over ``(n, 6, 3)`` tensors
in memory, of which the arithmetic (~600 flops a pose) is a small part. This kernel runs the same
algorithm pose by pose in registers and a few bytes of scratch: the analytic Jacobian with rotation
columns divided by the platform radius, the partial-pivoting LU and ``|det|`` test, the damped step
where ``|det| <= det_min``, the update ``R <- exp([dw]x) R``, the stopping rules, and the adaptive
Levenberg-Marquardt of ``method="lm"``; results agree with the torch loop to rounding (tested).
Float64, CPU, rotations acting on the hinge points relative to the pivot. Plain Newton on many
poses runs :mod:`gspfk.newton.lanes` (32 poses at once, vectorized) first, then this kernel for
the poses it leaves and every answer's standing. The one-pose kernel of :mod:`gspfk.newton.lean`
lives here: numba's disk cache watches only the file of the function it compiles.

numba compiles on first use (seconds; a notice on stderr past one, :mod:`~gspfk.newton.first_call`)
and caches the machine code next to this file (or in the user's cache directory), so later
processes load it in milliseconds. Without numba, or with ``GSPFK_NO_NUMBA=1``, the torch loop runs.
"""

from __future__ import annotations

import functools
import importlib.util
import math

import numpy as np
import torch

from ..settings import numba_disabled
from . import lanes
from .first_call import announced
from .workers import kernel_workers, run_chunks

__all__ = ["AVAILABLE", "CONVERGED", "IN_BOX", "NEAR", "KernelGeometry", "enabled", "newton_solve_kernel",
           "so3_exp_entries"]  # fmt: skip

#: True where numba is installed (imported on first use, not with gspfk, as ``import numba`` is slow).
AVAILABLE = importlib.util.find_spec("numba") is not None

#: A standing bit (``flags`` of :func:`newton_solve_kernel`, codes of :mod:`gspfk.newton.lean`): converged.
CONVERGED = 1
#: The standing bit of an answer inside the box.
IN_BOX = 2
#: The standing bit of an answer inside the grown box of :func:`gspfk.solver.branch.grown_box`.
NEAR = 4


def enabled() -> bool:
    """Whether :func:`gspfk.newton.loop.newton_solve` uses this kernel: numba present and ``GSPFK_NO_NUMBA``
    off (:func:`gspfk.settings.numba_disabled`: unset, ``0`` or ``false``)."""
    return AVAILABLE and not numba_disabled()


def so3_exp_entries(wx: float, wy: float, wz: float) -> tuple:
    """The nine entries (row-major) of ``exp([w]x) = I + a [w]x + b (w w^T - |w|^2 I)`` for one
    rotation vector, as plain floats: the kernel compiles this very function and the NumPy twin of
    :mod:`gspfk.solver.single` calls it as Python. A rotation vector that is not finite gives NaN
    entries (never ``math``'s domain error), which the callers' finiteness tests reject."""
    th2 = wx * wx + wy * wy + wz * wz
    if not th2 < 1e300:  # inf, NaN or about to overflow: sin and cos would raise in Python
        nan = math.nan
        return (nan, nan, nan, nan, nan, nan, nan, nan, nan)
    if th2 < 1e-8:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = math.sqrt(th2)
        a, b = math.sin(th) / th, (1.0 - math.cos(th)) / th2
    c = 1.0 - b * th2
    return (
        c + b * wx * wx, b * wx * wy - a * wz, b * wx * wz + a * wy,
        b * wx * wy + a * wz, c + b * wy * wy, b * wy * wz - a * wx,
        b * wx * wz - a * wy, b * wy * wz + a * wx, c + b * wz * wz,
    )  # fmt: skip


def _lu_solve6(A, b, out):
    """Solve ``A out = b`` for one 6x6 system by Gaussian elimination with partial pivoting, in
    place on ``A`` and ``b``; returns ``|det A|`` (0 where a pivot is exactly 0, as LAPACK's
    ``info != 0``)."""
    det = 1.0
    for k in range(6):
        p, best = k, abs(A[k, k])
        for i in range(k + 1, 6):
            v = abs(A[i, k])
            if v > best:
                p, best = i, v
        if best == 0.0:
            for i in range(6):
                out[i] = math.nan
            return 0.0
        if p != k:
            for j in range(6):
                A[k, j], A[p, j] = A[p, j], A[k, j]
            b[k], b[p] = b[p], b[k]
        piv = A[k, k]
        det *= piv
        for i in range(k + 1, 6):
            f = A[i, k] / piv
            if f != 0.0:
                for j in range(k + 1, 6):
                    A[i, j] -= f * A[k, j]
                b[i] -= f * b[k]
    for i in range(5, -1, -1):
        s = b[i]
        for j in range(i + 1, 6):
            s -= A[i, j] * out[j]
        out[i] = s / A[i, i]
    return abs(det)


def _legs(arm0, base, pivot, x, R, arm, leg, lengths):
    """Leg vectors of one pose: ``arm_i = R (b_i - p)``, ``leg_i = arm_i + p + x - a_i``."""
    for k in range(6):
        for r in range(3):
            arm[k, r] = R[r, 0] * arm0[k, 0] + R[r, 1] * arm0[k, 1] + R[r, 2] * arm0[k, 2]
            leg[k, r] = arm[k, r] + pivot[r] + x[r] - base[k, r]
        lengths[k] = math.sqrt(leg[k, 0] * leg[k, 0] + leg[k, 1] * leg[k, 1] + leg[k, 2] * leg[k, 2])


def _scaled_jacobian(arm, leg, lengths, radius, J):
    """Rows ``[u_i, r_i x u_i]``, rotation columns divided by the radius (rows O(1), ``|det| <= 8``)."""
    for k in range(6):
        ux, uy, uz = leg[k, 0] / lengths[k], leg[k, 1] / lengths[k], leg[k, 2] / lengths[k]
        ax, ay, az = arm[k, 0], arm[k, 1], arm[k, 2]
        J[k, 0], J[k, 1], J[k, 2] = ux, uy, uz
        J[k, 3] = (ay * uz - az * uy) / radius
        J[k, 4] = (az * ux - ax * uz) / radius
        J[k, 5] = (ax * uy - ay * ux) / radius


def _damped(J, res, lam, A, rhs, step):
    """The damped least-squares step ``(J^T J + lam diag(J^T J) + 1e-12 lam I) step = -J^T res``
    (the torch loop's ``_lm_step``, Marquardt scaling), in scaled units."""
    for i in range(6):
        s = 0.0
        for k in range(6):
            s -= J[k, i] * res[k]
        rhs[i] = s
        for j in range(6):
            t = 0.0
            for k in range(6):
                t += J[k, i] * J[k, j]
            A[i, j] = t
    for i in range(6):
        A[i, i] += lam * A[i, i] + 1e-12 * lam
    _lu_solve6(A, rhs, step)


def _unscaled(step, radius):
    """The step in (mm, rad); zeros where it is not finite. Returns whether it was finite."""
    ok = True
    for i in range(6):
        if i >= 3:
            step[i] /= radius
        if not math.isfinite(step[i]):
            ok = False
    if not ok:
        for i in range(6):
            step[i] = 0.0
    return ok


def _step(J, res, radius, det_min, damping, A, rhs, step):
    """The Newton step ``J step = -res`` (the damped least-squares step where ``|det| <= det_min``),
    unscaled to (mm, rad); zeros where it is not finite. Returns ``(|det J|, finite)``."""
    for i in range(6):
        rhs[i] = -res[i]
        for j in range(6):
            A[i, j] = J[i, j]
    det = _lu_solve6(A, rhs, step)
    if not det > det_min:
        _damped(J, res, damping, A, rhs, step)  # near-singular: one damped least-squares step
    return det, _unscaled(step, radius)


def _moved(x, R, step, x_n, R_n):
    """``x_n = x + dx``, ``R_n = exp([dw]x) R``."""
    e = so3_exp_entries(step[3], step[4], step[5])
    for r in range(3):
        x_n[r] = x[r] + step[r]
        for c in range(3):
            R_n[r, c] = e[3 * r] * R[0, c] + e[3 * r + 1] * R[1, c] + e[3 * r + 2] * R[2, c]


def _max_abs_residual(lengths, target, p):
    err = 0.0
    for k in range(6):
        a = abs(lengths[k] - target[p, k])
        if a > err or a != a:
            err = a
    return err


def _kernel(arm0, base, pivot, radius, target, x_all, R_all, tol, max_iter, det_min, damping, diverged, lm, edges,
            err_out, iters_out, det_out, flags_out):  # fmt: skip
    n = target.shape[0]
    arm, leg, lengths = np.empty((6, 3)), np.empty((6, 3)), np.empty(6)
    arm_n, leg_n, len_n = np.empty((6, 3)), np.empty((6, 3)), np.empty(6)
    res, rhs, step = np.empty(6), np.empty(6), np.empty(6)
    J, A = np.empty((6, 6)), np.empty((6, 6))
    x, R, x_n, R_n = np.empty(3), np.empty((3, 3)), np.empty(3), np.empty((3, 3))
    for p in range(n):
        x[:] = x_all[p]
        R[:, :] = R_all[p]
        _legs(arm0, base, pivot, x, R, arm, leg, lengths)
        for k in range(6):
            res[k] = lengths[k] - target[p, k]
        err = _max_abs_residual(lengths, target, p)
        it = 0
        last_det = math.nan
        lam = damping
        while err >= tol and it < max_iter:
            _scaled_jacobian(arm, leg, lengths, radius, J)
            if lm:  # adaptive Levenberg-Marquardt: every step damped, taken only if it lowers |res|^2
                _damped(J, res, lam, A, rhs, step)
                ok = _unscaled(step, radius)
            else:
                last_det, ok = _step(J, res, radius, det_min, damping, A, rhs, step)
            _moved(x, R, step, x_n, R_n)
            _legs(arm0, base, pivot, x_n, R_n, arm_n, leg_n, len_n)
            e_new = _max_abs_residual(len_n, target, p)
            it += 1
            if lm:
                ss, ss_new = 0.0, 0.0
                for k in range(6):
                    ss += res[k] * res[k]
                    d = len_n[k] - target[p, k]
                    ss_new += d * d
                accept = ok and ss_new < ss
                lam = max(lam / 10.0, 1e-12) if accept else lam * 10.0
                stop = lam > 1e12  # (stalled)
            else:
                accept = ok and math.isfinite(e_new)
                stop = not accept or e_new > diverged  # a plain Newton iterate that has run off will not come back
            if accept:
                x[:] = x_n
                R[:, :] = R_n
                arm[:, :] = arm_n
                leg[:, :] = leg_n
                for k in range(6):
                    lengths[k] = len_n[k]
                    res[k] = len_n[k] - target[p, k]
                err = e_new
            if stop:
                break
        x_all[p] = x
        R_all[p] = R
        err_out[p] = err
        iters_out[p] = it
        det_out[p] = last_det
        flags_out[p] = _standing(x, R, err < tol, edges)


def _inside(c, edges, row):
    for k in range(6):
        if not (edges[row, k] <= c[k] <= edges[row + 1, k]):
            return False
    return True


def _standing(x, R, converged, edges):
    """The answer's :data:`CONVERGED`, :data:`IN_BOX` and :data:`NEAR` bits (the box tests of
    :meth:`gspfk.workspace.WorkspaceBox.contains` on the XYZ Euler angles, on ``edges``)."""
    code = CONVERGED if converged else 0
    if not math.isnan(edges[0, 0]):
        c = (x[0], x[1], x[2], math.atan2(-R[1, 2], R[2, 2]), math.asin(max(-1.0, min(1.0, R[0, 2]))),
             math.atan2(-R[0, 1], R[0, 0]))  # fmt: skip
        if _inside(c, edges, 0):
            code |= IN_BOX
        if _inside(c, edges, 2):
            code |= NEAR
    return code


def _lean(arm0, base, pivot, radius, legs, x, R, check_start, rot_tol, settings, edges, out):
    """One pose, its input checks first: :func:`gspfk.newton.lean.solve_lean` documents it."""
    longest = 0.0
    for k in range(6):
        if not (legs[k] > 0.0 and legs[k] < math.inf):
            return -1
        longest = max(longest, legs[k])
    if check_start:
        for r in range(3):
            if not math.isfinite(x[r]):
                return -1
            for c in range(3):
                s = R[0, r] * R[0, c] + R[1, r] * R[1, c] + R[2, r] * R[2, c]
                if not abs(s - (1.0 if r == c else 0.0)) <= rot_tol:  # (NaN fails too)
                    return -1
        det_r = (R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1]) - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
                 + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0]))  # fmt: skip
        if not det_r > 0.0:
            return -1
    err, iters, det, flags = np.empty(1), np.empty(1, dtype=np.int64), np.empty(1), np.empty(1, dtype=np.int64)
    tol, cap, det_min, damping = settings[0], int(settings[1]), settings[2], settings[3]
    _kernel(arm0, base, pivot, radius, legs.reshape((1, 6)), x.reshape((1, 3)), R.reshape((1, 3, 3)), tol, cap,
            det_min, damping, 1e3 * max(longest, 1.0), False, edges, err, iters, det, flags)  # fmt: skip
    d = det[0]
    if flags[0] & CONVERGED and math.isnan(d):  # converged without a step: |det J| at the answer itself
        arm, leg, lengths, J, step = np.empty((6, 3)), np.empty((6, 3)), np.empty(6), np.empty((6, 6)), np.empty(6)
        _legs(arm0, base, pivot, x, R, arm, leg, lengths)
        _scaled_jacobian(arm, leg, lengths, radius, J)
        d = _lu_solve6(J, np.zeros(6), step)
    out[0], out[1], out[2] = err[0], iters[0], d
    return flags[0]


@functools.cache
def _compiled():
    """The kernel, compiled (or loaded from numba's cache) on first use. The helpers are compiled
    first and rebound in this module, where the kernel's compilation looks them up."""
    import numba

    g = globals()
    try:
        numba.njit(cache=True)(_legs)  # (raises where neither this folder nor a user cache folder is writable)
        cache = True
    except RuntimeError:
        cache = False  # compile in every process rather than fail
    opts = dict(cache=cache, nogil=True, error_model="numpy")
    for name in ("_lu_solve6", "_legs", "so3_exp_entries", "_scaled_jacobian", "_damped", "_unscaled", "_step",
                 "_moved", "_max_abs_residual", "_inside", "_standing"):  # fmt: skip
        g[name] = numba.njit(**opts)(g[name])
    g["_kernel"] = numba.njit(**opts)(_kernel)  # (rebound too: the one-pose kernel calls it)
    g["_lean_compiled"] = announced(numba.njit(**opts)(_lean), "the one-pose kernel of exact FK")
    return announced(g["_kernel"], "the Newton kernel of exact FK")


def _compiled_lean():
    """The one-pose kernel (:mod:`gspfk.newton.lean`), compiled on first use after the kernel."""
    _compiled()
    return _lean_compiled


class KernelGeometry:
    """The platform as the kernel reads it: float64 NumPy arrays, made once per geometry."""

    __slots__ = ("arm0", "base", "pivot", "radius")

    def __init__(self, g):
        self.base = np.ascontiguousarray(g.base_points_mm.detach().cpu().numpy(), dtype=np.float64)
        self.pivot = np.ascontiguousarray(g.pivot_mm.detach().cpu().numpy(), dtype=np.float64)
        self.arm0 = np.ascontiguousarray((g.top_points_mm - g.pivot_mm).detach().cpu().numpy(), dtype=np.float64)
        self.radius = float(np.linalg.norm(self.arm0, axis=1).mean())


_NO_BOX = np.full((4, 6), np.nan)  # (edges of no box: gspfk.newton.lean.box_edges)
_lean_compiled = None  # (set by _compiled)


def newton_solve_kernel(g, target, x, R, *, tol_mm, max_iter, det_min=1e-8, damping=1e-3, method="newton",
                        edges=None):  # fmt: skip
    """:func:`gspfk.newton.loop.newton_solve` (``return_det=True``) through the kernel.

    Args:
        g: the platform (float64, CPU).
        target: ``(n, 6)`` float64 leg lengths, mm.
        x, R: ``(n, 3)``, ``(n, 3, 3)`` float64 initial poses; not modified.
        tol_mm, max_iter, det_min, damping, method: as :func:`gspfk.solver.fk.forward_kinematics`
            (``"lm"``: adaptive Levenberg-Marquardt from ``lam = damping``, as the torch loop).
        edges: :func:`gspfk.newton.lean.box_edges` of the workspace box, or ``None``.

    Returns:
        ``(x (n, 3), R (n, 3, 3), err_mm (n,), iterations (n,) int64, det (n,))`` torch tensors
        (``det`` NaN for ``"lm"``), and with ``edges`` the answers' standing, ``flags (n,)`` int64
        (:data:`CONVERGED`, :data:`IN_BOX`, :data:`NEAR`), measured in the same pass.
    """
    if not AVAILABLE:  # pragma: no cover
        raise RuntimeError("numba is not installed")
    n = target.shape[0]
    tgt = np.ascontiguousarray(target.detach().numpy(), dtype=np.float64)
    x_np = np.array(x.detach().numpy(), dtype=np.float64, order="C")  # copies: the kernel writes in place
    R_np = np.array(R.detach().numpy(), dtype=np.float64, order="C")
    kg = KernelGeometry(g)
    diverged = 1e3 * max(float(np.abs(tgt).max()), 1.0) if n else 1.0
    err, iters, det, flags, kernel = np.empty(n), np.empty(n, np.int64), np.empty(n), np.empty(n, np.int64), _compiled()
    box = _NO_BOX if edges is None else edges
    settings = (float(tol_mm), int(max_iter), float(det_min), float(damping), diverged, method == "lm", box)

    # (from the answers lanes.py converged, this kernel takes 0 iterations: it measures their standing)
    many = method != "lm" and n >= 2 * lanes.LANES
    lp, L = (lanes.plan(kg), lanes.LANES) if many else (None, 1)

    def run(lo, hi):
        if many:
            it0, det0, _ = lanes.solve_lanes(lp, tgt[lo:hi], x_np[lo:hi], R_np[lo:hi], tol_mm=tol_mm,
                                             max_iter=max_iter, det_min=det_min, diverged=diverged)  # fmt: skip
        kernel(kg.arm0, kg.base, kg.pivot, kg.radius, tgt[lo:hi], x_np[lo:hi], R_np[lo:hi], *settings,
               err[lo:hi], iters[lo:hi], det[lo:hi], flags[lo:hi])  # fmt: skip
        if many:
            iters[lo:hi] += it0
            np.copyto(det[lo:hi], det0, where=np.isnan(det[lo:hi]) & (it0 > 0))

    workers = kernel_workers(n)
    if workers <= 1:
        run(0, n)
    else:  # the kernels release the GIL; small chunks (of whole blocks), so that a core held elsewhere takes fewer
        bounds = np.append(np.linspace(0, n // L, 4 * workers + 1).astype(int)[:-1] * L, n)
        run_chunks(run, bounds, workers)
    out = tuple(torch.from_numpy(a) for a in (x_np, R_np, err, iters, det))
    return out if edges is None else out + (torch.from_numpy(flags),)
