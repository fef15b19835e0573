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
(:mod:`gspfk.solver.one_pose`); costs: ``python -m benchmarks.bench_fk``. The compiled function
itself (``_lean``) sits in :mod:`gspfk.newton.kernel`, beside the Newton kernel it runs: numba's
disk cache watches only the file of the function it compiles, and would otherwise keep a stale
copy of the kernel after an edit there.
"""

from __future__ import annotations

import numpy as np

from . import kernel as _kernel_module
from .kernel import CONVERGED as CONVERGED
from .kernel import IN_BOX as IN_BOX
from .kernel import NEAR as NEAR

__all__ = ["BAD_INPUT", "box_edges", "solve_lean", "solve_one"]

BAD_INPUT = -1


def box_edges(box, grown) -> np.ndarray:
    """``(4, 6)`` float64: the edges (lo, hi) of ``box`` and of ``grown`` as ``contains`` tests them
    (x, y, z mm, rx, ry, rz rad; slack 1e-9), as the kernels read them; NaN where ``box`` is
    ``None`` (no test)."""
    if box is None:
        return np.full((4, 6), np.nan)
    return np.array([*box._edges_cached(1e-9), *grown._edges_cached(1e-9)], dtype=np.float64)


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
    kernel = _kernel_module._compiled_lean()  # (in kernel.py: numba's cache watches one file a function)
    code = kernel(kg.arm0, kg.base, kg.pivot, kg.radius, legs, x, R, check_start, rot_tol, settings, edges, out)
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
                               _kernel_module._NO_BOX, err, iters, det, flags)  # fmt: skip
    return float(err[0]), int(iters[0]), float(det[0])
