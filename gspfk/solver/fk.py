"""Forward kinematics (leg lengths -> pose): one entry point, :func:`forward_kinematics`.

A batched Newton-Raphson solve on the six leg-length residuals with the analytic Jacobian of
:mod:`gspfk.ik`, updating the rotation on SO(3) (``R <- exp([dw]x) R``, never on Euler angles),
from initial values chosen by one contract (``init``, :mod:`gspfk.solver.initial`): ``"home"``,
``"randn"``, a ``(position_mm, rotation)`` pair, or any object with ``predict(leg_lengths_mm) ->
(position_mm, rotation)`` (a trained model of :mod:`gspfk.nn`, the paper's "learned initial value
+ Newton-Raphson" of section 4.4(b), or your own). This module never imports the learning stack.

:func:`pick_backend` says which loop runs a call: the compiled kernel of :mod:`gspfk.newton.kernel`
(float64 CPU tensors, numba present), the torch loop of :mod:`gspfk.newton.loop`, or for one pose
without gradient the one-pose shortcut (kernel, or the float64 NumPy twin
:class:`gspfk.solver.single.SinglePoseSolver`). The second tries and the ambiguity flag are
:mod:`gspfk.solver.policy`. :func:`gspfk.solver.trajectory.solve_trajectory` warm-starts each step of a
trajectory from the previous solution.
"""

from __future__ import annotations

import functools
import math
import numbers
from typing import NamedTuple

import torch

from ..geometry import GSPGeometry
from ..ik import (
    SUPPORTED_DTYPES,
    as_rotation_matrix,
    broadcast_shapes,
    check_dtype,
    check_leg_lengths,
    check_position,
    leg_vectors,
)
from ..newton import kernel as newton_kernel
from ..newton.loop import METHODS, newton_solve
from ..newton.workers import workers_for
from ..platform import as_geometry, limit_margins
from ..settings import intra_op_threads
from ..workspace import TABLE1_BOX, WorkspaceBox
from .branch import in_workspace, kernel_edges
from .implicit import implicit_function_steps
from .initial import initial_pose
from .one_pose import solve_one_pose
from .policy import SINGULAR_DET as SINGULAR_DET
from .policy import SuccessMasks as SuccessMasks
from .policy import apply_policy
from .policy import success_mask as success_mask  # (documented in gspfk.learning.metrics)
from .single import _check_settings, scalar_tol
from .solution import FKSolution

__all__ = ["Backend", "forward_kinematics", "initial_pose", "pick_backend"]


# ---------------------------------------------------------------------------- backend
#: Batches up to this many poses are solved with one intra-op thread by default (``threads=None``):
#: small tensors gain nothing from a second thread and lose much beside a busy process
#: (``python -m benchmarks.bench_fk``).
SMALL_SOLVE_POSES = 16384


def _thread_policy(fn):
    """Run ``fn`` on the intra-op threads its ``threads`` keyword asks for: ``None``, one thread up
    to ``SMALL_SOLVE_POSES`` poses and torch's setting above (and the compiled kernels' own worker
    threads, which do not spin-wait, one per core: :func:`gspfk.newton.workers.kernel_workers`); an
    integer >= 1, that many for both. The whole call (checks, solve, box and ambiguity tests) runs
    inside; ``fn`` never sees ``threads``."""

    @functools.wraps(fn)
    def wrapper(geom, leg_lengths_mm, *args, threads=None, **kwargs):
        workers = threads  # the compiled kernels' threads: one per core unless threads= says
        if threads is None:
            n = leg_lengths_mm.numel() // 6 if isinstance(leg_lengths_mm, torch.Tensor) else 0
            if n == 1:  # (one pose: no tensor is large enough for intra-op threads; switching costs)
                return fn(geom, leg_lengths_mm, *args, **kwargs)
            threads = 1 if n <= SMALL_SOLVE_POSES else torch.get_num_threads()
        elif isinstance(threads, bool) or not isinstance(threads, numbers.Integral) or threads < 1:
            raise ValueError(f"threads must be None or an integer >= 1, got {threads!r}")
        with intra_op_threads(int(threads)), workers_for(workers):
            return fn(geom, leg_lengths_mm, *args, **kwargs)

    return wrapper


class Backend(NamedTuple):
    """What :func:`pick_backend` chose: ``one_pose`` (the one-pose shortcut, which hands a pose it
    cannot vouch for to the batched solve) and ``loop``: ``"kernel"``, ``"numpy"`` or ``"torch"``."""

    one_pose: bool
    loop: str


def pick_backend(
    leg_lengths_mm: torch.Tensor,
    init="home",
    *,
    method: str = "newton",
    dtype: torch.dtype | None = torch.float64,
    max_iter: int = 50,
    needs_grad: bool = False,
) -> Backend:
    """The loop that runs a :func:`forward_kinematics` call (arguments as there).

    * One pose ``(6,)``, no gradient, ``method="newton"`` in float64 on the CPU, from home or a
      one-pose ``(position (3,), rotation)`` pair: the one-pose shortcut of
      :func:`gspfk.solver.one_pose.solve_one_pose`, through the compiled kernel (``"kernel"``) or, with numba
      absent or off, the NumPy twin (``"numpy"``). A pose it hands back takes the batched path.
    * Everything else is batched: the compiled kernel on float64 CPU tensors with numba on (both
      methods, and the Levenberg-Marquardt second tries), the torch loop (``"torch"``) otherwise.
    """
    cdtype = leg_lengths_mm.dtype if dtype is None else dtype
    kernel = newton_kernel.enabled()
    cpu64 = leg_lengths_mm.device.type == "cpu" and cdtype == torch.float64
    one = (
        leg_lengths_mm.dim() == 1
        and cpu64
        and method == "newton"
        and not needs_grad
        and max_iter >= 1
        and _one_pose_start(init)
    )
    if one:
        return Backend(True, "kernel" if kernel else "numpy")
    return Backend(False, "kernel" if kernel and cpu64 else "torch")


def _one_pose_start(init) -> bool:
    """``"home"``, or a ``(position (3,), rotation (3, 3) | (4,))`` pair of CPU tensors for one pose."""
    if isinstance(init, str):
        return init == "home"
    return (
        isinstance(init, (tuple, list))
        and len(init) == 2
        and all(isinstance(t, torch.Tensor) and t.device.type == "cpu" and not t.requires_grad for t in init)
        and tuple(init[0].shape) == (3,)
        and tuple(init[1].shape) in ((3, 3), (4,))
    )


def _check_arguments(leg_lengths_mm, *, tol_mm, max_iter, method, dtype, det_min, damping, across_boundary=True):
    if not isinstance(across_boundary, bool):
        raise TypeError(f"across_boundary must be True or False, got {across_boundary!r}")
    if isinstance(leg_lengths_mm, torch.Tensor) and tuple(leg_lengths_mm.shape) == (6,):
        check_dtype(leg_lengths_mm, "leg_lengths_mm")  # (values: the one-pose path checks them in NumPy)
    else:
        check_leg_lengths(leg_lengths_mm)
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    _check_settings(tol_mm, max_iter)
    if dtype is not None and dtype not in SUPPORTED_DTYPES:
        raise ValueError(f"dtype must be None, torch.float32 or torch.float64, got {dtype}")
    for name, v, low in (("det_min", det_min, 0.0), ("damping", damping, 1e-300)):
        if isinstance(v, bool) or not (isinstance(v, numbers.Real) and low <= v < math.inf):
            raise ValueError(f"{name} must be a finite number >= {low:g}, got {v!r}")


def _needs_grad(geom: GSPGeometry, leg_lengths_mm: torch.Tensor) -> bool:
    return torch.is_grad_enabled() and (
        leg_lengths_mm.requires_grad
        or any(t.requires_grad for t in (geom.base_points_mm, geom.top_points_mm, geom.pivot_mm))
    )


# ---------------------------------------------------------------------------- the entry point
@_thread_policy
def forward_kinematics(
    geom: GSPGeometry,
    leg_lengths_mm: torch.Tensor,
    init="home",
    *,
    tol_mm: float = 1e-4,
    max_iter: int = 50,
    method: str = "newton",
    generator: torch.Generator | None = None,
    dtype: torch.dtype | None = torch.float64,
    box: WorkspaceBox | None = TABLE1_BOX,
    det_min: float = 1e-8,
    damping: float = 1e-3,
    threads: int | None = None,
    strict: bool = True,
    across_boundary: bool = True,
) -> FKSolution:
    """Solve the FKP: the pose whose six leg lengths are ``leg_lengths_mm``.

    Every pose of the batch stops as soon as its max leg residual is below ``tol_mm`` (it then no
    longer moves), when ``max_iter`` steps are spent, or when a step is not finite or runs off.

    Args:
        geom: the platform, a :class:`~gspfk.geometry.GSPGeometry` or a :class:`~gspfk.platform.Platform`
            (whose workspace is then the default ``box``).
        leg_lengths_mm: ``(..., 6)`` target leg lengths of eq. (3), mm, positive, float32 or
            float64 (add the home lengths to displacements first,
            :func:`gspfk.ik.leg_lengths_from_displacements`).
        init: initial values, see the module docstring (``"home"`` by default).
        tol_mm: precision level on the max leg residual, mm, finite and > 0 (the paper's 1e-1 ... 1e-4;
            a number or a 0-d tensor).
        max_iter: iteration cap (the paper's 50), an integer >= 0.
        method: ``"newton"``: the plain Newton step, replaced by a Levenberg-Marquardt step
            ``(J^T J + damping diag(J^T J)) d = -J^T r`` only where ``abs(det)`` of the column-scaled
            Jacobian (rows O(1)) is below ``det_min``; ``"lm"``: adaptive Levenberg-Marquardt (a step
            is taken only if it lowers the residual), more robust from poor initial values.
        generator: random generator for ``init="randn"``.
        dtype: computation dtype (float64 by default; ``None`` keeps the input's). Results are cast
            back to the dtype of ``leg_lengths_mm``.
        box: the workspace the platform works in (Table 1 by default; a Platform's own workspace
            where ``geom`` is one and ``box`` is left at its default). A pose that did not converge,
            or converged far outside the workspace, is solved again from starts inside it (a
            bounded amount of work); an answer whose branch is not certain is decided by the
            certified modes (:mod:`gspfk.solver.policy`); ``ambiguous`` says where another solution
            lies within reach (in the workspace, or just outside it where the certified modes
            decided), ``in_workspace`` where the answer does. ``None``: plain
            Newton, no second tries, ``ambiguous`` all False.
        det_min: singularity threshold of ``method="newton"`` (see above).
        damping: Levenberg-Marquardt damping where a step is damped.
        threads: torch intra-op threads for the whole call (restored afterwards). ``None``: one
            thread up to ``SMALL_SOLVE_POSES`` poses, torch's setting above, and one per core for
            the compiled kernels (whose threads do not spin-wait); an integer >= 1: that many for
            both. The result does not depend on it.
        strict: with a Platform that has a stroke, leg lengths outside it are refused (a
            ``ValueError`` naming the pose and the leg); ``False`` solves them anyway, and the
            answer's ``feasible`` says it is out of the limits.
        across_boundary: ``False``: the branch threshold of mode pairs inside the box only, as
            ``BranchSurvey.det_threshold_box``: faster where pairs straddle the boundary, no promise just outside.

    Returns:
        :class:`~gspfk.solver.solution.FKSolution`. Unreachable leg lengths (no pose produces them) give
        ``converged = False`` with finite values, never an exception or NaN.

    Gradients: the solve runs without autograd; the returned pose carries the implicit-function
    derivatives (``d pose / d l* = J^{-1}``, and exact second derivatives under
    ``create_graph=True``; two differentiable Newton steps at the solution), so a loss on the pose
    back-propagates into ``leg_lengths_mm`` and the geometry's hinge points (and into the initial
    pose not at all, as it should for a converged solve). A pose that did not converge is returned
    as without gradients, with a zero gradient and a warning: the derivative holds only at a solution.
    """
    geom, box, _limits = as_geometry(geom, box)  # a Platform: its workspace is the box (limits: gspfk.platform)
    tol_mm = scalar_tol(tol_mm)
    _check_arguments(leg_lengths_mm, tol_mm=tol_mm, max_iter=max_iter, method=method, dtype=dtype,
                     det_min=det_min, damping=damping, across_boundary=across_boundary)  # fmt: skip
    _check_stroke(leg_lengths_mm, _limits, strict)
    solver = dict(tol_mm=tol_mm, max_iter=max_iter, method=method, det_min=det_min, damping=damping,
                  across_boundary=across_boundary)  # fmt: skip
    sol = _forward_kinematics(geom, leg_lengths_mm, init, generator=generator, dtype=dtype, box=box, limits=_limits,
                              **solver)  # fmt: skip
    return _with_margins(sol, geom, _limits)


def _with_margins(sol: FKSolution, geom, limits) -> FKSolution:
    if limits is not None:
        with torch.no_grad():
            sol.limit_margins = limit_margins(limits, geom, sol.position_mm.detach(), sol.rotation.detach())
        sol.feasible = sol.limit_margins.feasible
    return sol


def _check_stroke(leg_lengths_mm: torch.Tensor, limits, strict) -> None:
    """Leg lengths outside the platform's stroke (where ``strict``): one line naming the first pose and leg."""
    if not isinstance(strict, bool):
        raise TypeError(f"strict must be True or False, got {strict!r}")
    if not strict or limits is None:
        return
    legs = leg_lengths_mm.detach().reshape(-1, 6).cpu()
    inf = torch.full((6,), torch.inf, dtype=legs.dtype)
    lo = torch.tensor(limits.leg_min_mm, dtype=legs.dtype) if limits.leg_min_mm else torch.zeros_like(inf)
    hi = torch.tensor(limits.leg_max_mm, dtype=legs.dtype) if limits.leg_max_mm else inf
    out = (legs < lo) | (legs > hi)
    if bool(out.any()):
        k, i = (int(v) for v in out.nonzero()[0])
        raise ValueError(
            f"leg_lengths_mm: pose {k} leg {i + 1} is {float(legs[k, i]):.6g} mm, outside the platform's stroke "
            f"[{float(lo[i]):.6g}, {float(hi[i]):.6g}] mm ({int(out.any(-1).sum())} of {len(legs)} poses); pass "
            "strict=False to solve them anyway (feasible False)"
        )


def _forward_kinematics(geom, leg_lengths_mm, init, *, generator, dtype, box, limits, **solver) -> FKSolution:
    method, max_iter = solver["method"], solver["max_iter"]
    needs_grad = _needs_grad(geom, leg_lengths_mm)
    backend = pick_backend(leg_lengths_mm, init, method=method, dtype=dtype, max_iter=max_iter, needs_grad=needs_grad)
    del solver["method"]
    if backend.one_pose:
        one = _solve_one_pose(geom, leg_lengths_mm, init, box=box, limits=limits, **solver)
        if one is not None:
            return one
    return _solve_batched(geom, leg_lengths_mm, init, backend, generator=generator, dtype=dtype, box=box,
                          limits=limits, needs_grad=needs_grad, method=method, **solver)  # fmt: skip


def _solve_one_pose(geom, leg_lengths_mm, init, *, box, limits, **solver) -> FKSolution | None:
    x0, R0 = (None, None) if isinstance(init, str) else init
    if R0 is not None and tuple(R0.shape) != (3, 3):
        R0 = as_rotation_matrix(R0)  # a quaternion, normalised and checked in torch
    elif R0 is not None:
        check_dtype(R0, "rotation")  # (its values: solve_one_pose checks them in NumPy, cheaper)
    s = solve_one_pose(geom, leg_lengths_mm, x0, R0, box=box, limits=limits, **solver)
    if s is None:
        return None
    dt = leg_lengths_mm.dtype
    # one small tensor's views for the four flags, from_numpy and scalar_tensor: cheaper than
    # torch.tensor (this path is all overhead)
    converged, ambiguous, in_workspace, second_tries = _ONE_POSE_FLAGS[bool(s.in_workspace)].clone().unbind()
    return FKSolution(
        position_mm=torch.from_numpy(s.position_mm).to(dt),
        rotation=torch.from_numpy(s.rotation).to(dt),
        converged=converged,
        iterations=torch.scalar_tensor(s.iterations, dtype=torch.long),
        residual_mm=torch.scalar_tensor(s.residual_mm, dtype=dt),
        ambiguous=ambiguous,
        in_workspace=in_workspace,
        second_tries=second_tries,
    )


#: (converged, ambiguous, in_workspace, second_tries) of a one-pose answer, by its in_workspace
_ONE_POSE_FLAGS = (torch.tensor([True, False, False, False]), torch.tensor([True, False, True, False]))


def _solve_batched(geom, leg_lengths_mm, init, backend, *, generator, dtype, box, limits, needs_grad,
                   **solver) -> FKSolution:  # fmt: skip
    x0, R0 = initial_pose(init, geom, leg_lengths_mm, generator=generator)
    out_dtype, dev = leg_lengths_mm.dtype, leg_lengths_mm.device
    cdtype = dtype or out_dtype
    # a learned start was just projected onto SO(3) by initial_pose, and home is the identity: no
    # need to check them again
    checked = hasattr(init, "predict") or (isinstance(init, str) and init == "home")
    R0 = (R0 if checked else as_rotation_matrix(R0)).to(dtype=cdtype, device=dev)
    x0 = check_position(x0).to(dtype=cdtype, device=dev)
    batch = broadcast_shapes(leg_lengths_mm.shape[:-1], x0.shape[:-1], R0.shape[:-2])
    g = geom.to(dtype=cdtype, device=dev)
    target = leg_lengths_mm.detach().to(cdtype).expand(batch + (6,)).reshape(-1, 6)
    x = x0.detach().expand(batch + (3,)).reshape(-1, 3).clone()
    R = R0.detach().expand(batch + (3, 3)).reshape(-1, 3, 3).clone()
    with torch.no_grad():
        x, R, err, iters, ambiguous, inside, tries = _solve_with_policy(g, target, x, R, box, limits,
                                                                        backend.loop == "kernel", **solver)  # fmt: skip
    converged = err < solver["tol_mm"]
    x_out, R_out = x, R
    if needs_grad:
        tgt = leg_lengths_mm.to(cdtype).expand(batch + (6,)).reshape(-1, 6)
        x_out, R_out = implicit_function_steps(g, tgt, x, R, converged, ambiguous)
    x_out, R_out = x_out.to(out_dtype), R_out.to(out_dtype)
    if out_dtype != cdtype:
        # The residual of the pose handed back, not of the float64 iterate it was rounded from.
        with torch.no_grad():
            err = leg_vectors(g, x_out.detach().to(cdtype), R_out.detach().to(cdtype)).lengths_mm - target
            err = err.abs().amax(-1)
    # (FKSolution's fields in order: position_mm, rotation, converged, iterations, residual_mm,
    # ambiguous, in_workspace, second_tries)
    flat = (converged, iters, err.to(out_dtype), ambiguous, inside, tries)
    return FKSolution(x_out.reshape(batch + (3,)), R_out.reshape(batch + (3, 3)), *(t.reshape(batch) for t in flat))


def _solve_with_policy(g, target, x, R, box, limits, kernel: bool, *, tol_mm, max_iter, method, det_min, damping,
                       across_boundary=True):  # fmt: skip
    """Newton (flat batches, no autograd), then :func:`gspfk.solver.policy.apply_policy` where there
    is a box: ``(x, R, err, iterations, ambiguous, in_workspace, second_tries)``."""
    settings = dict(tol_mm=tol_mm, max_iter=max_iter, method=method, det_min=det_min, damping=damping)
    flags = None
    if kernel and box is not None:  # the kernel tests the box in the solve's own pass
        x, R, err, iters, det, flags = newton_kernel.newton_solve_kernel(g, target, x, R, edges=kernel_edges(box),
                                                                         **settings)  # fmt: skip
    else:
        x, R, err, iters, det = newton_solve(g, target, x, R, return_det=True, kernel=None if kernel else False,
                                             **settings)  # fmt: skip
    if box is not None and target.shape[0] and max_iter > 0:
        return tuple(apply_policy(g, target, x, R, err, iters, det, box, limits, tol_mm=tol_mm, max_iter=max_iter,
                                  flags=flags, across_boundary=across_boundary))  # fmt: skip
    ambiguous = torch.zeros_like(err, dtype=torch.bool)
    inside = in_workspace(g, x, R, box, limits).to(err.device)
    return x, R, err, iters, ambiguous, inside, torch.zeros_like(ambiguous)
