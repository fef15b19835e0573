"""Forward kinematics (leg lengths -> pose): one entry point, :func:`forward_kinematics`.

A batched Newton-Raphson solve on the six leg-length residuals with the analytic Jacobian of
:mod:`gspfk.ik`, updating the rotation on SO(3) (``R <- exp([dw]x) R``, never on Euler angles),
from initial values chosen by one contract (``init``):

* ``"home"``: x = 0, R = I;
* ``"randn"``: the paper's random initial value, ``torch.randn`` for the position (mm) and for XYZ
  Euler angles (rad), i.e. about 1 mm and 1 rad off the origin;
* a ``(position_mm, rotation)`` pair, broadcastable to the batch (rotation as matrix or wxyz);
* any object with ``predict(leg_lengths_mm) -> (position_mm, rotation)``: a trained model of
  :mod:`gspfk.nn` (the paper's "learned initial value + Newton-Raphson", section 4.4(b)), or your
  own; its rotations are projected onto SO(3) (SVD) in the dtype of the leg lengths. Weights on
  disk become such an object through ``gspfk.load_model(path)``; this module never imports the
  learning stack.

:func:`solve_trajectory` warm-starts each step of a trajectory from the previous solution. The
float64 NumPy twin for one pose at a time is :class:`gspfk.fk_numpy.SinglePoseSolver`. On float64
CPU tensors the Newton iterations run in the compiled kernel of :mod:`gspfk.newton_kernel`.
"""

from __future__ import annotations

import functools
import math
import os
from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np
import torch

from . import newton_kernel
from .assembly import nearby_modes
from .fk_numpy import SinglePoseSolver
from .geometry import GSPGeometry
from .ik import Pose, as_rotation_matrix, check_leg_lengths, check_position, jacobian_from_vectors, leg_vectors
from .newton import METHODS, newton_solve
from .rotations import euler_to_matrix, geodesic_angle, matrix_to_quaternion, orthonormalize, so3_exp
from .settings import intra_op_threads
from .workspace import TABLE1_BOX, WorkspaceBox

__all__ = ["FKSolution", "SuccessMasks", "forward_kinematics", "initial_pose", "solve_trajectory", "success_mask"]


@dataclass
class FKSolution:
    """Result of :func:`forward_kinematics`, batched like the leg lengths ``(...)``.

    Attributes:
        position_mm: ``(..., 3)``.
        rotation: ``(..., 3, 3)``.
        converged: ``(...)`` bool: the max leg residual of the solve fell below ``tol_mm``. A pose
            with ``converged = False`` is the last iterate, *not* a solution.
        iterations: ``(...)`` int: Newton steps taken for that pose.
        residual_mm: ``(...)`` ``max_i abs(l_i(pose) - l_i)`` over the six legs of the pose *as returned*
            (in the dtype of the leg lengths), mm.
        ambiguous: ``(...)`` bool: the leg lengths do not determine the pose here. Either another
            solution with the same legs lies inside the workspace box (a few mm away, across the
            singular surface det J = 0), or the pose sits on that surface (J numerically singular).
            About 5 poses in 100,000 of the Table 1 box are ambiguous; ``gspfk.assembly_modes``
            lists every solution.
    """

    position_mm: torch.Tensor
    rotation: torch.Tensor
    converged: torch.Tensor
    iterations: torch.Tensor
    residual_mm: torch.Tensor
    ambiguous: torch.Tensor | None = None

    def __post_init__(self) -> None:
        if self.ambiguous is None:
            self.ambiguous = torch.zeros_like(self.converged)

    @property
    def quaternion(self) -> torch.Tensor:
        """``(..., 4)`` wxyz."""
        return matrix_to_quaternion(self.rotation)

    @property
    def pose(self) -> Pose:
        """``(position_mm, rotation)``."""
        return Pose(self.position_mm, self.rotation)

    def __len__(self) -> int:
        return self.converged.numel()

    def __repr__(self) -> str:
        n = self.converged.numel()
        k = int(self.converged.sum())
        a = int(self.ambiguous.sum())
        it = self.iterations.double().mean().item() if n else float("nan")
        return (
            f"FKSolution(batch={tuple(self.converged.shape)}, converged={k}/{n}, ambiguous={a}, "
            f"mean_iterations={it:.2f})"
        )


# ---------------------------------------------------------------------------- initial values
def initial_pose(init, geom: GSPGeometry, leg_lengths_mm: torch.Tensor, *, generator=None) -> Pose:
    """Initial values for :func:`forward_kinematics`, by the contract of the module docstring.

    Args:
        init: ``"home"``, ``"randn"``, a ``(position_mm, rotation)`` pair or an object with ``predict``.
        geom: the platform.
        leg_lengths_mm: ``(..., 6)`` target leg lengths, mm.
        generator: the ``torch.Generator`` of ``"randn"``.

    Returns:
        :class:`~gspfk.ik.Pose` ``(position_mm (..., 3), rotation (..., 3, 3) or (..., 4))``.

    Raises:
        TypeError: an ``init`` that is none of these (a path names ``gspfk.load_model``).
    """
    check_leg_lengths(leg_lengths_mm)
    batch = leg_lengths_mm.shape[:-1]
    dt, dev = leg_lengths_mm.dtype, leg_lengths_mm.device
    if isinstance(init, str) and init == "home":
        eye = torch.eye(3, dtype=dt, device=dev).expand(batch + (3, 3))
        return Pose(torch.zeros(batch + (3,), dtype=dt, device=dev), eye)
    if isinstance(init, str) and init == "randn":
        pos = torch.randn(batch + (3,), generator=generator, dtype=torch.float64)
        eul = torch.randn(batch + (3,), generator=generator, dtype=torch.float64)
        return Pose(pos.to(dtype=dt, device=dev), euler_to_matrix(eul).to(dtype=dt, device=dev))
    if isinstance(init, (tuple, list)) and len(init) == 2:
        return Pose(init[0], init[1])
    if hasattr(init, "predict"):
        position_mm, rotation = init.predict(leg_lengths_mm)
        # A float32 network's rotations are ~1e-6 off orthonormal, and Newton's left-multiplied
        # updates would keep that error: project them onto SO(3) in the caller's dtype, unless the
        # model promises that its predict already did (gspfk's models: ``rotations_orthonormal``).
        done = getattr(init, "rotations_orthonormal", False) is True and rotation.dtype == dt
        rotation = rotation.to(dtype=dt, device=dev).reshape(batch + (3, 3))
        if not done:
            rotation = orthonormalize(rotation)
        return Pose(position_mm.to(dtype=dt, device=dev), rotation)
    if isinstance(init, (str, os.PathLike)):
        raise TypeError(
            f"init={init!r}: initial values are 'home', 'randn', a (position_mm, rotation) pair or an object "
            "with predict(leg_lengths_mm); turn weights on disk into a model with gspfk.load_model(path)"
        )
    raise TypeError(f"unsupported init of type {type(init).__name__}; see gspfk.fk.initial_pose")


def _one_thread_for_small_batches(fn):
    """Run ``fn`` on one intra-op thread up to :data:`SMALL_SOLVE_POSES` poses: small tensors gain
    nothing from a second thread, and lose up to 20x beside a busy process. The whole call (checks,
    solve, box and ambiguity tests) runs inside."""

    @functools.wraps(fn)
    def wrapper(geom, leg_lengths_mm, *args, **kwargs):
        n = leg_lengths_mm.numel() // 6 if isinstance(leg_lengths_mm, torch.Tensor) else 0
        with intra_op_threads(1 if n <= SMALL_SOLVE_POSES else torch.get_num_threads()):
            return fn(geom, leg_lengths_mm, *args, **kwargs)

    return wrapper


@_one_thread_for_small_batches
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
) -> FKSolution:
    """Solve the FKP: the pose whose six leg lengths are ``leg_lengths_mm``.

    Every pose of the batch stops as soon as its max leg residual is below ``tol_mm`` (it then no
    longer moves), when ``max_iter`` steps are spent, or when a step is not finite or runs off.

    Args:
        geom: the platform.
        leg_lengths_mm: ``(..., 6)`` target leg lengths of eq. (3), mm (add the home lengths to
            displacements first, :func:`gspfk.ik.leg_lengths_from_displacements`).
        init: initial values, see the module docstring (``"home"`` by default).
        tol_mm: precision level on the max leg residual, mm (the paper's 1e-1 ... 1e-4).
        max_iter: iteration cap (the paper's 50), >= 0.
        method: ``"newton"``: the plain Newton step, replaced by a Levenberg-Marquardt step
            ``(J^T J + damping diag(J^T J)) d = -J^T r`` only where ``abs(det)`` of the column-scaled
            Jacobian (rows O(1)) is below ``det_min``; ``"lm"``: adaptive Levenberg-Marquardt (a step
            is taken only if it lowers the residual), more robust from poor initial values.
        generator: random generator for ``init="randn"``.
        dtype: computation dtype (float64 by default; ``None`` keeps the input's). Results are cast
            back to the dtype of ``leg_lengths_mm``.
        box: the workspace the platform works in (Table 1 by default). A pose that did not
            converge, or converged outside the box, is solved again from starts inside it, and
            ``ambiguous`` says where another solution lies inside it. ``None``: plain Newton,
            no second tries, ``ambiguous`` all False.
        det_min: singularity threshold of ``method="newton"`` (see above).
        damping: Levenberg-Marquardt damping where a step is damped.

    Returns:
        :class:`FKSolution`. Unreachable leg lengths (no pose produces them) give
        ``converged = False`` with finite values, never an exception or NaN.

    Gradients: the solve runs without autograd; the returned pose carries the implicit-function
    derivatives (``d pose / d l* = J^{-1}``, and exact second derivatives under
    ``create_graph=True``; two differentiable Newton steps at the solution), so a loss on the pose
    back-propagates into ``leg_lengths_mm`` and the geometry's hinge points (and into the initial
    pose not at all, as it should for a converged solve).
    """
    if not (isinstance(leg_lengths_mm, torch.Tensor) and leg_lengths_mm.dim() == 1 and leg_lengths_mm.shape[0] == 6):
        check_leg_lengths(leg_lengths_mm)  # (one pose: SinglePoseSolver checks finiteness, cheaper)
    elif not leg_lengths_mm.is_floating_point():
        raise TypeError(f"leg_lengths_mm must have a floating dtype, got {leg_lengths_mm.dtype}")
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if not tol_mm > 0:
        raise ValueError(f"tol_mm must be positive, got {tol_mm}")
    if not (isinstance(max_iter, int) and max_iter >= 0):
        raise ValueError(f"max_iter must be an integer >= 0, got {max_iter!r}")
    needs_grad = torch.is_grad_enabled() and (
        leg_lengths_mm.requires_grad
        or any(t.requires_grad for t in (geom.base_points_mm, geom.top_points_mm, geom.pivot_mm))
    )
    if (
        leg_lengths_mm.dim() == 1
        and not needs_grad
        and method == "newton"
        and leg_lengths_mm.device.type == "cpu"
        and (dtype is None or dtype == torch.float64)
        and max_iter >= 1
        and (isinstance(init, str) and init == "home" or _single_pair(init))
    ):
        # One pose, no gradient: the compiled kernel (70 us in all) or the NumPy twin (~200 us) is
        # 7-20x faster than torch's dispatch
        x0, R0 = (None, None) if isinstance(init, str) else (init[0], as_rotation_matrix(init[1]))
        fast = _single_pose_numpy(geom, leg_lengths_mm, x0, R0, tol_mm=tol_mm, max_iter=max_iter, box=box)
        if fast is not None:
            return fast
    check_leg_lengths(leg_lengths_mm)
    x0, R0 = initial_pose(init, geom, leg_lengths_mm, generator=generator)
    out_dtype = leg_lengths_mm.dtype
    cdtype = dtype or out_dtype
    dev = leg_lengths_mm.device
    # a learned start was just projected onto SO(3) by initial_pose: no need to check it again
    R0 = (R0 if hasattr(init, "predict") else as_rotation_matrix(R0)).to(dtype=cdtype, device=dev)
    x0 = check_position(x0).to(dtype=cdtype, device=dev)
    batch = torch.broadcast_shapes(leg_lengths_mm.shape[:-1], x0.shape[:-1], R0.shape[:-2])
    g = geom.to(dtype=cdtype, device=dev)
    target = leg_lengths_mm.detach().to(cdtype).expand(batch + (6,)).reshape(-1, 6)
    x = x0.detach().expand(batch + (3,)).reshape(-1, 3).clone()
    R = R0.detach().expand(batch + (3, 3)).reshape(-1, 3, 3).clone()
    with torch.no_grad():
        x, R, err, iters, det = newton_solve(
            g, target, x, R, tol_mm=tol_mm, max_iter=max_iter, method=method, det_min=det_min, damping=damping,
            return_det=True,
        )  # fmt: skip
        ambiguous = torch.zeros_like(err, dtype=torch.bool)
        if box is not None and target.shape[0] and max_iter > 0:
            x, R, err, iters, rescued = _rescue(g, target, x, R, err, iters, box, tol_mm=tol_mm, max_iter=max_iter)
            det[rescued] = float("nan")
            ambiguous = _ambiguous(g, target, x, R, err < tol_mm, box, det)
    converged = err < tol_mm

    x_out, R_out = x, R
    if needs_grad:
        # Implicit-function derivatives, to second order. Step 1 is a Newton step with J held
        # constant: its value is the solution and its derivative d pose / d l* = J^{-1} is exact.
        # Step 2 is a full Newton step (J with its graph) from that: Newton's map has zero
        # derivative at a root, so step 2 keeps the first derivative and makes the second exact
        # too (``create_graph=True`` gives true Hessians, not the zeros a constant J would).
        tgt = leg_lengths_mm.to(cdtype).expand(batch + (6,)).reshape(-1, 6)
        r = leg_vectors(g, x, R).lengths_mm - tgt  # g came from geom.to(): it carries geom's graph
        with torch.no_grad():
            J = jacobian_from_vectors(leg_vectors(g, x, R))
        step = torch.linalg.solve_ex(J, -r.unsqueeze(-1))[0].squeeze(-1)
        x1, R1 = x + step[:, :3], so3_exp(step[:, 3:]) @ R
        v1 = leg_vectors(g, x1, R1)
        step = torch.linalg.solve_ex(jacobian_from_vectors(v1), -(v1.lengths_mm - tgt).unsqueeze(-1))[0].squeeze(-1)
        x_out, R_out = x1 + step[:, :3], so3_exp(step[:, 3:]) @ R1

    x_out, R_out = x_out.to(out_dtype), R_out.to(out_dtype)
    if out_dtype != cdtype:
        # The residual of the pose handed back, not of the float64 iterate it was rounded from.
        with torch.no_grad():
            err = leg_vectors(g, x_out.detach().to(cdtype), R_out.detach().to(cdtype)).lengths_mm - target
            err = err.abs().amax(-1)
    return FKSolution(
        position_mm=x_out.reshape(batch + (3,)),
        rotation=R_out.reshape(batch + (3, 3)),
        converged=converged.reshape(batch),
        iterations=iters.reshape(batch),
        residual_mm=err.reshape(batch).to(out_dtype),
        ambiguous=ambiguous.reshape(batch),
    )


#: ``|det|`` of the column-scaled Jacobian (rows O(1), ``|det| <= 8``) below which a converged pose
#: is searched for a second solution nearby. Measured on 10^6 Table 1 poses: every pose with a
#: second in-box solution had ``|det| <= 0.082`` at the solution found; 0.25 leaves a margin of 3
#: and sends about 0.1% of the poses to the search.
AMBIGUITY_DET = 0.25
#: Below this ``|det|`` the pose is on the singular surface: the legs do not fix it locally.
SINGULAR_DET = 1e-6


#: Batches up to this many poses are solved with one intra-op thread. Measured beside a busy process
#: on 2 cores (``python -m benchmarks.bench_fk``): 4000 poses took 29 ms with 1 thread and 47-124 ms
#: with 2 (runs differ with the load); on a quiet machine 2 threads gain only 25% (23 ms).
SMALL_SOLVE_POSES = 16384


def _per_geometry(geom: GSPGeometry, name: str, make):
    """``make()`` once per geometry, cached on it and keyed on its tensors' storage and version
    (an in-place edit of the geometry is seen)."""
    key = tuple((t.data_ptr(), t._version) for t in (geom.base_points_mm, geom.top_points_mm, geom.pivot_mm))
    cached = getattr(geom, name, None)
    if cached is None or cached[0] != key:
        cached = (key, make())
        setattr(geom, name, cached)
    return cached[1]


def _numpy_solver(geom: GSPGeometry, tol_mm: float, max_iter: int) -> SinglePoseSolver:
    # one NumPy copy of the hinge points per geometry
    return _per_geometry(
        geom, "_numpy_solver_cache", lambda: SinglePoseSolver(geom, tol_mm=tol_mm, max_iter=max(max_iter, 1))
    )


try:  # NumPy's gufunc behind np.linalg.det, without the wrapper's checks (1.3 us instead of 4)
    from numpy.linalg._umath_linalg import det as _det
except ImportError:  # pragma: no cover
    _det = np.linalg.det


def _kernel_geometry(geom: GSPGeometry) -> newton_kernel.KernelGeometry:
    return _per_geometry(geom, "_kernel_geometry_cache", lambda: newton_kernel.KernelGeometry(geom))


def _single_pose_numpy(geom, leg_lengths_mm, x0, R0, *, tol_mm, max_iter, box):
    """One pose without autograd through the compiled kernel (or the NumPy twin without numba);
    ``None`` when the torch path must decide (not converged, outside the box, or close enough to
    the singular surface to need the ambiguity search)."""
    legs = leg_lengths_mm.detach().double().numpy()
    x_np = x0.detach().double().numpy() if x0 is not None else None
    R_np = R0.detach().double().numpy() if R0 is not None else None
    if newton_kernel.enabled():
        if not np.isfinite(legs).all():
            raise ValueError("leg_lengths_mm must be finite (no NaN or inf)")
        x_np, R_np = SinglePoseSolver._check_start(x_np, R_np)  # (copies: the kernel writes into them)
        err, iterations, det = newton_kernel.solve_one(
            _kernel_geometry(geom), legs, x_np, R_np, tol_mm=tol_mm, max_iter=max_iter
        )
        if not err < tol_mm:
            return None
        position_mm, rotation = x_np, R_np
        if iterations == 0:
            det = _numpy_solver(geom, tol_mm, max_iter).scaled_abs_det(x_np, R_np)  # (no step, no det)
    else:
        solver = _numpy_solver(geom, tol_mm, max_iter)
        s = solver.solve(legs, x_np, R_np, tol_mm=tol_mm, max_iter=max_iter)
        if not s.converged:
            return None
        position_mm, rotation, err, iterations = s.position_mm, s.rotation, s.residual_mm, s.iterations
        J = solver.last_jacobian
        det = (
            solver.scaled_abs_det(s.position_mm, s.rotation) if J is None else abs(float(_det(J))) / solver.radius_mm**3
        )
    if box is not None:
        if not box.contains_one(position_mm, rotation):
            return None
        # |det| at the last Newton iterate (1e-4 mm from the solution at most): the threshold has
        # a margin of 3, and the torch path re-tests any pose that comes near it
        if det < AMBIGUITY_DET:
            return None
    dt = leg_lengths_mm.dtype
    # scalar_tensor / from_numpy: ~1.5 us each where torch.tensor costs ~4 (this path is all overhead)
    return FKSolution(
        position_mm=torch.from_numpy(position_mm).to(dt),
        rotation=torch.from_numpy(rotation).to(dt),
        converged=torch.scalar_tensor(True, dtype=torch.bool),
        iterations=torch.scalar_tensor(iterations, dtype=torch.long),
        residual_mm=torch.scalar_tensor(err, dtype=dt),
        ambiguous=torch.scalar_tensor(False, dtype=torch.bool),
    )


def _scaled_det(g, x, R) -> torch.Tensor:
    radius = g.platform_radius_mm
    scale = torch.ones(6, dtype=x.dtype, device=x.device)
    scale[3:] = radius
    return torch.linalg.det(jacobian_from_vectors(leg_vectors(g, x, R)) / scale).abs()


def _ambiguous(g, target, x, R, converged, box, det=None) -> torch.Tensor:
    # |det| from the solver's last step where it took one (1e-4 mm from the solution at most; the
    # threshold's margin of 3 covers that), computed afresh elsewhere
    if det is None:
        det = _scaled_det(g, x, R)
    else:
        fresh = torch.isnan(det)
        if bool(fresh.any()):
            det = det.clone()
            det[fresh] = _scaled_det(g, x[fresh], R[fresh])
    ambiguous = converged & (det < SINGULAR_DET)
    suspect = (converged & (det < AMBIGUITY_DET) & ~ambiguous).nonzero().squeeze(-1)
    if suspect.numel():
        found, _, _ = nearby_modes(g, target[suspect], x[suspect], R[suspect], box=box)
        ambiguous[suspect] = found.to(ambiguous.device)
    return ambiguous


def _rescue(g, target, x, R, err, iters, box, *, tol_mm, max_iter):
    """Second tries for poses that did not converge or converged outside the box (Newton from
    home can run off, or jump to a far assembly mode, for about 6 poses in 10^6): Levenberg-
    Marquardt from home, then Newton from starts spread through the box. A converged in-box
    solution replaces what the first solve found."""
    bad = ((err >= tol_mm) | ~box.contains(x, R)).nonzero().squeeze(-1)
    if bad.numel() == 0:
        return x, R, err, iters, bad
    n, dt, dev = bad.numel(), x.dtype, x.device
    gen = torch.Generator().manual_seed(0)
    k = 32
    u = 2 * torch.rand(k, 6, generator=gen, dtype=torch.float64) - 1
    sx = torch.cat([torch.zeros(1, 3, dtype=torch.float64), u[:, :3] * box.position_range_mm])
    sR = torch.cat(
        [torch.eye(3, dtype=torch.float64)[None], euler_to_matrix(u[:, 3:] * math.radians(box.angle_range_deg))]
    )
    sx, sR = sx.to(dtype=dt, device=dev), sR.to(dtype=dt, device=dev)
    m = sx.shape[0]
    tgt = target[bad].repeat_interleave(m, 0)
    xs, Rs = sx.repeat(n, 1), sR.repeat(n, 1, 1)
    xs, Rs, es, its = newton_solve(g, tgt, xs, Rs, tol_mm=tol_mm, max_iter=max_iter, method="lm")
    good = ((es < tol_mm) & box.contains(xs, Rs)).reshape(n, m)
    has = good.any(-1)
    first = good.to(torch.uint8).argmax(-1)  # home first, then the spread starts
    pick = torch.arange(n, device=dev) * m + first
    sel = bad[has]
    x[sel], R[sel], err[sel] = xs[pick[has]], Rs[pick[has]], es[pick[has]]
    iters[sel] += its.reshape(n, m).sum(-1)[has]
    return x, R, err, iters, sel


def _single_pair(init) -> bool:
    """A ``(position (3,), rotation (3, 3) | (4,))`` pair of CPU tensors for one pose."""
    return (
        isinstance(init, (tuple, list))
        and len(init) == 2
        and all(isinstance(t, torch.Tensor) and t.device.type == "cpu" and not t.requires_grad for t in init)
        and tuple(init[0].shape) == (3,)
        and tuple(init[1].shape) in ((3, 3), (4,))
    )


def solve_trajectory(geom: GSPGeometry, leg_lengths_mm: torch.Tensor, init="home", **kwargs) -> FKSolution:
    """Warm-started FK along a trajectory.

    Args:
        geom: the platform.
        leg_lengths_mm: ``(T, ..., 6)`` leg lengths, one set per time step, mm.
        init: initial values of step 0 (as :func:`forward_kinematics`); step t starts from the
            solution of step t - 1.
        kwargs: passed to :func:`forward_kinematics` (``tol_mm``, ``max_iter``, ``method``, ...).

    Returns:
        :class:`FKSolution` of shape ``(T, ...)``.
    """
    check_leg_lengths(leg_lengths_mm)
    if leg_lengths_mm.dim() < 2:
        raise ValueError(f"leg_lengths_mm must have shape (T, ..., 6), got {tuple(leg_lengths_mm.shape)}")
    sols = []
    prev = init
    for t in range(leg_lengths_mm.shape[0]):
        sol = forward_kinematics(geom, leg_lengths_mm[t], prev, **kwargs)
        sols.append(sol)
        prev = (sol.position_mm, sol.rotation)
    return FKSolution(*(torch.stack([getattr(s, f.name) for s in sols]) for f in fields(FKSolution)))


class SuccessMasks(NamedTuple):
    """What :func:`success_mask` returns, both ``(...)`` bool."""

    success: torch.Tensor
    other_mode: torch.Tensor


def success_mask(
    sol: FKSolution,
    gt_position_mm: torch.Tensor,
    gt_rotation: torch.Tensor,
    *,
    tol_mm: float = 1.0,
    tol_deg: float = 1.0,
) -> SuccessMasks:
    """Which solves found the ground truth.

    Args:
        sol: a solution batched like the ground truth.
        gt_position_mm: ``(..., 3)``; gt_rotation: ``(..., 3, 3)``.
        tol_mm, tol_deg: Table 5's "<1 mm and <1 deg" by default.

    Returns:
        :class:`SuccessMasks` ``(success, other_mode)``: converged *and* within the tolerances of
        the ground truth; converged to another pose with the same legs (another assembly mode).
    """
    near = (torch.linalg.norm(sol.position_mm.double() - gt_position_mm.double(), dim=-1) < tol_mm) & (
        geodesic_angle(sol.rotation.double(), gt_rotation.double()) < math.radians(tol_deg)
    )
    return SuccessMasks(sol.converged & near, sol.converged & ~near)
