"""One pose in one compiled call: the input checks, the Newton loop of :mod:`gspfk.newton.kernel`,
the box tests and the scaled ``|det J|`` (issue 30's lean path for a controller loop).

A one-pose solve is a few microseconds of arithmetic; in Python around the kernel, the checks of
the legs and the start, the Euler angles of the box test and the determinant cost several times
that. Here they all run inside one numba call, which returns a status code:

* ``BAD_INPUT`` (-1): a leg length that is not finite and positive, or a start that is not a
  finite rotation (``max |R^T R - I| > rot_tol`` or ``det R <= 0``). The caller re-runs its own
  Python checks, which raise the ``ValueError`` that names the problem.
* otherwise the bits ``CONVERGED`` (max leg residual below ``tol_mm``), ``IN_BOX`` (inside the
  box, with the slack of :meth:`gspfk.workspace.WorkspaceBox.contains`) and ``NEAR`` (inside the
  grown box of :func:`gspfk.solver.branch.grown_box`).

``out`` receives ``(err_mm, iterations, det)``: ``det`` is the scaled ``|det J|`` at the last Newton
step, or at the answer where no step was taken (the batched policy's convention). Callers:
:class:`gspfk.solver.single.SinglePoseSolver` and ``forward_kinematics``' one-pose shortcut
(:mod:`gspfk.solver.one_pose`); costs: ``python -m benchmarks.bench_fk``.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from . import kernel as _kernel_module
from .first_call import announced

__all__ = ["BAD_INPUT", "CONVERGED", "IN_BOX", "NEAR", "box_edges", "solve_lean"]

BAD_INPUT = -1
CONVERGED, IN_BOX, NEAR = 1, 2, 4
#: the Newton kernel and its helpers, bound by :func:`_compiled` to their compiled forms
_kernel = _legs = _scaled_jacobian = _lu_solve6 = None


def box_edges(box, grown) -> np.ndarray:
    """``(4, 6)`` float64: the edges (lo, hi) of ``box`` and of ``grown`` as ``contains`` tests them
    (x, y, z mm, rx, ry, rz rad; slack 1e-9); NaN rows where ``box`` is ``None`` (no test)."""
    if box is None:
        return np.full((4, 6), np.nan)
    rows = [*box._edges_cached(1e-9), *grown._edges_cached(1e-9)]
    return np.array(rows, dtype=np.float64)


def _inside(c, edges, row):
    for k in range(6):
        if not (edges[row, k] <= c[k] <= edges[row + 1, k]):
            return False
    return True


def _lean(arm0, base, pivot, radius, legs, x, R, check_start, rot_tol, settings, edges, out):
    longest = 0.0
    for k in range(6):
        v = legs[k]
        if not (v > 0.0 and v < math.inf):
            return -1
        longest = max(longest, v)
    if check_start:
        for r in range(3):
            if not math.isfinite(x[r]):
                return -1
            for c in range(3):
                if not math.isfinite(R[r, c]):
                    return -1
        for r in range(3):
            for c in range(3):
                s = R[0, r] * R[0, c] + R[1, r] * R[1, c] + R[2, r] * R[2, c]
                if not abs(s - (1.0 if r == c else 0.0)) <= rot_tol:
                    return -1
        det_r = (R[0, 0] * (R[1, 1] * R[2, 2] - R[1, 2] * R[2, 1]) - R[0, 1] * (R[1, 0] * R[2, 2] - R[1, 2] * R[2, 0])
                 + R[0, 2] * (R[1, 0] * R[2, 1] - R[1, 1] * R[2, 0]))  # fmt: skip
        if not det_r > 0.0:
            return -1
    tol, max_iter, det_min, damping = settings[0], int(settings[1]), settings[2], settings[3]
    err, iters, det = np.empty(1), np.empty(1, dtype=np.int64), np.empty(1)
    _kernel(arm0, base, pivot, radius, legs.reshape((1, 6)), x.reshape((1, 3)), R.reshape((1, 3, 3)), tol, max_iter,
            det_min, damping, 1e3 * max(longest, 1.0), False, err, iters, det)  # fmt: skip
    code = 1 if err[0] < tol else 0
    d = det[0]
    if code and math.isnan(d):  # no step taken: |det J| at the answer itself
        arm, leg, lengths = np.empty((6, 3)), np.empty((6, 3)), np.empty(6)
        J, A, rhs, step = np.empty((6, 6)), np.empty((6, 6)), np.zeros(6), np.empty(6)
        _legs(arm0, base, pivot, x, R, arm, leg, lengths)
        _scaled_jacobian(arm, leg, lengths, radius, J)
        A[:, :] = J
        d = _lu_solve6(A, rhs, step)
    if not math.isnan(edges[0, 0]):
        c = np.empty(6)
        c[0], c[1], c[2] = x[0], x[1], x[2]
        c[3] = math.atan2(-R[1, 2], R[2, 2])
        c[4] = math.asin(max(-1.0, min(1.0, R[0, 2])))
        c[5] = math.atan2(-R[0, 1], R[0, 0])
        if _inside(c, edges, 0):
            code |= 2
        if _inside(c, edges, 2):
            code |= 4
    out[0], out[1], out[2] = err[0], iters[0], d
    return code


@functools.cache
def _compiled():
    """Compiled on first use, after (and from) the Newton kernel's own helpers."""
    import numba

    _kernel_module._compiled()
    g = globals()
    for name in ("_legs", "_scaled_jacobian", "_lu_solve6"):
        g[name] = getattr(_kernel_module, name)
    g["_kernel"] = _kernel_module._compiled().__wrapped__
    try:
        g["_inside"] = numba.njit(cache=True, nogil=True, error_model="numpy")(_inside)
        fn = numba.njit(cache=True, nogil=True, error_model="numpy")(_lean)
    except RuntimeError:  # no writable cache folder: compile in every process
        g["_inside"] = numba.njit(nogil=True, error_model="numpy")(_inside)
        fn = numba.njit(nogil=True, error_model="numpy")(_lean)
    return announced(fn, "the one-pose kernel of exact FK")


def solve_lean(kg, legs: np.ndarray, x: np.ndarray, R: np.ndarray, settings: np.ndarray, edges: np.ndarray, *,
               check_start: bool, rot_tol: float = 1e-6) -> tuple[int, float, int, float]:  # fmt: skip
    """One pose, no Python checks: see the module docstring.

    Args:
        kg: :class:`gspfk.newton.kernel.KernelGeometry`.
        legs: ``(6,)`` float64 C-contiguous; x, R: ``(3,)``, ``(3, 3)`` float64 C-contiguous start,
            overwritten with the answer.
        settings: ``(4,)`` float64 ``(tol_mm, max_iter, det_min, damping)``.
        edges: :func:`box_edges`.
        check_start: test the start (finite, a rotation within ``rot_tol``); False for home.

    Returns:
        ``(code, err_mm, iterations, det)``.
    """
    out = np.empty(3)
    code = _compiled()(kg.arm0, kg.base, kg.pivot, kg.radius, legs, x, R, check_start, rot_tol, settings, edges, out)
    return code, float(out[0]), int(out[1]), float(out[2])
