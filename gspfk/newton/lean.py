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
from .kernel import CONVERGED as CONVERGED
from .kernel import IN_BOX as IN_BOX
from .kernel import NEAR as NEAR
from .kernel import box_edges

__all__ = ["BAD_INPUT", "solve_lean", "solve_one"]

BAD_INPUT = -1
#: the Newton kernel and its helpers, bound by :func:`_compiled` to their compiled forms
_kernel = _legs = _scaled_jacobian = _lu_solve6 = None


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
    err, iters, det, flags = np.empty(1), np.empty(1, dtype=np.int64), np.empty(1), np.empty(1, dtype=np.int64)
    _kernel(arm0, base, pivot, radius, legs.reshape((1, 6)), x.reshape((1, 3)), R.reshape((1, 3, 3)), tol, max_iter,
            det_min, damping, 1e3 * max(longest, 1.0), False, edges, err, iters, det, flags)  # fmt: skip
    d = det[0]
    if flags[0] & 1 and math.isnan(d):  # converged without a step: |det J| at the answer itself
        arm, leg, lengths = np.empty((6, 3)), np.empty((6, 3)), np.empty(6)
        J, rhs, step = np.empty((6, 6)), np.zeros(6), np.empty(6)
        _legs(arm0, base, pivot, x, R, arm, leg, lengths)
        _scaled_jacobian(arm, leg, lengths, radius, J)
        d = _lu_solve6(J, rhs, step)
    out[0], out[1], out[2] = err[0], iters[0], d
    return flags[0]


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
        fn = numba.njit(cache=True, nogil=True, error_model="numpy")(_lean)
    except RuntimeError:  # no writable cache folder: compile in every process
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
        edges: :func:`gspfk.newton.kernel.box_edges`.
        check_start: test the start (finite, a rotation within ``rot_tol``); False for home.

    Returns:
        ``(code, err_mm, iterations, det)``.
    """
    out = np.empty(3)
    code = _compiled()(kg.arm0, kg.base, kg.pivot, kg.radius, legs, x, R, check_start, rot_tol, settings, edges, out)
    return int(code), float(out[0]), int(out[1]), float(out[2])


def solve_one(kg, leg_lengths_mm: np.ndarray, x: np.ndarray, R: np.ndarray, *, tol_mm: float, max_iter: int,
              det_min: float = 1e-8, damping: float = 1e-3) -> tuple[float, int, float]:  # fmt: skip
    """One pose through the Newton kernel with any settings, NumPy in and out, no checks (the
    one-pose paths where :func:`solve_lean` does not apply: settings given per call, stroke and
    joint limits, or numba's absence upstream).

    Args:
        kg: :class:`gspfk.newton.kernel.KernelGeometry`.
        leg_lengths_mm: ``(6,)`` float64.
        x, R: ``(3,)``, ``(3, 3)`` float64 start, overwritten with the result.

    Returns:
        ``(err_mm, iterations, det)`` as Python numbers; the pose is in ``x`` and ``R``.
    """
    tgt = leg_lengths_mm.reshape(1, 6)
    err, iters, det, flags = np.empty(1), np.empty(1, dtype=np.int64), np.empty(1), np.empty(1, dtype=np.int64)
    diverged = 1e3 * max(float(np.abs(tgt).max()), 1.0)
    _kernel_module._compiled()(kg.arm0, kg.base, kg.pivot, kg.radius, tgt, x.reshape(1, 3), R.reshape(1, 3, 3),
                               float(tol_mm), int(max_iter), float(det_min), float(damping), diverged, False,
                               _NO_BOX, err, iters, det, flags)  # fmt: skip
    return float(err[0]), int(iters[0]), float(det[0])


_NO_BOX = box_edges(None, None)
