"""The float64 NumPy twin of the batched solver of :mod:`gspfk.solver.fk`, for one pose at a time.

The batched torch solver pays a few microseconds of dispatch per tensor operation, which adds up
for a single pose; :class:`SinglePoseSolver` runs the same algorithm (analytic Jacobian, SO(3)
update ``R <- exp([dw]x) R``, the same damped step where the column-scaled ``|det J|`` is below
``det_min``, the same stopping test on the max leg residual) on 3- and 6-vectors, for control loops:
through the compiled kernel of :mod:`gspfk.newton.kernel` where numba is on, its NumPy loop elsewhere
(costs: ``python -m benchmarks.bench_fk``). With its default settings, float64 NumPy legs (and
start) and no stroke or joint limits, a solve is one compiled call (:mod:`gspfk.newton.lean`:
the checks, Newton, the box tests and ``|det J|``), the lean path for a controller loop. Its
result carries the ambiguity flag and the box test of :mod:`gspfk.solver.policy`, like
``FKSolution``; no autograd (the torch solver has gradients).

:mod:`gspfk.solver.one_pose` is ``forward_kinematics``' shortcut for one pose, on the same loops.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
import torch

from ..geometry import GSPGeometry
from ..newton import kernel as newton_kernel
from ..newton import lean
from ..newton.kernel import so3_exp_entries
from ..newton.loop import polish
from ..platform import as_geometry, limit_margins
from ..workspace import TABLE1_BOX, WorkspaceBox, pose_coordinates
from . import branch
from .nearby import cross3
from .policy import SINGULAR_DET

__all__ = ["SinglePoseSolution", "SinglePoseSolver", "so3_exp_entries"]


@dataclass
class SinglePoseSolution:
    """One solved pose, with the fields of :class:`gspfk.solver.solution.FKSolution` as NumPy values.

    Attributes:
        position_mm: ``(3,)`` float64.
        rotation: ``(3, 3)`` float64.
        converged: max leg residual below ``tol_mm``.
        iterations: Newton steps taken.
        residual_mm: ``max_i abs(l_i(pose) - l_i)`` over the six legs, mm.
        ambiguous: converged, and the legs do not determine the pose: another solution lies within
            reach of the solver's workspace, or the pose is on the singular surface (as
            ``FKSolution.ambiguous``).
        in_box: the pose lies inside the solver's box (``None`` for a solver without a box).
        in_workspace: the pose lies in the workspace: inside the box (where there is one) and
            within a Platform's limits (where it has them). "Exact or flagged" is promised for
            answers in the workspace, as ``FKSolution.in_workspace``.
        second_tries: the answer's branch was decided by the certified modes (its branch was not
            certain, :mod:`gspfk.solver.branch`); this twin never restarts a solve.
    """

    position_mm: np.ndarray
    rotation: np.ndarray
    converged: bool
    iterations: int
    residual_mm: float
    ambiguous: bool = False
    in_box: bool | None = None
    in_workspace: bool = True
    second_tries: bool = False


def _so3_exp(w: np.ndarray) -> np.ndarray:
    # written out on floats: NumPy's per-call overhead dominates 3x3 arithmetic
    return np.array(so3_exp_entries(float(w[0]), float(w[1]), float(w[2]))).reshape(3, 3)


def _jacobian(arm: np.ndarray, leg: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Rows ``[u_i^T, (r_i x u_i)^T]`` (:func:`gspfk.solver.nearby.cross3`: np.cross is slow on tiny arrays)."""
    u = leg / lengths[:, None]
    return np.concatenate((u, cross3(arm, u)), axis=1)


try:  # NumPy's own gufuncs behind np.linalg.solve / det: no wrapper checks, a few us saved a call
    from numpy.linalg import _umath_linalg

    def _solve6(J: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _umath_linalg.solve1(J, b)

    _det = _umath_linalg.det
except (ImportError, AttributeError):  # pragma: no cover - a NumPy without it

    def _solve6(J: np.ndarray, b: np.ndarray) -> np.ndarray:
        try:
            return np.linalg.solve(J, b)
        except np.linalg.LinAlgError:
            return np.full(6, np.nan)

    _det = np.linalg.det


def scalar_tol(tol_mm):
    """``tol_mm`` as a float where it is a 0-d floating tensor (``torch.tensor(1e-4)``); else as given."""
    if isinstance(tol_mm, torch.Tensor) and tol_mm.dim() == 0 and tol_mm.is_floating_point():
        return float(tol_mm.detach())
    return tol_mm


def _check_settings(tol_mm, max_iter, minimum: int = 0) -> None:
    tol_mm = scalar_tol(tol_mm)
    if isinstance(tol_mm, bool) or not (isinstance(tol_mm, numbers.Real) and 0 < tol_mm < math.inf):
        raise ValueError(f"tol_mm must be a finite number > 0, got {tol_mm!r}")
    if isinstance(max_iter, bool) or not (isinstance(max_iter, numbers.Integral) and max_iter >= minimum):
        raise ValueError(f"max_iter must be an integer >= {minimum}, got {max_iter!r}")


def _legs_array(leg_lengths_mm) -> np.ndarray:
    if isinstance(leg_lengths_mm, torch.Tensor):
        if leg_lengths_mm.dtype not in (torch.float32, torch.float64):
            raise ValueError(f"leg_lengths_mm must be float32 or float64, got {leg_lengths_mm.dtype}")
        leg_lengths_mm = leg_lengths_mm.detach().cpu().numpy()
    elif isinstance(leg_lengths_mm, np.ndarray) and leg_lengths_mm.dtype not in (np.float32, np.float64):
        raise ValueError(f"leg_lengths_mm must be float32 or float64, got {leg_lengths_mm.dtype}")
    L = np.asarray(leg_lengths_mm, dtype=np.float64)
    if L.shape != (6,):
        raise ValueError(
            f"leg_lengths_mm must be 6 finite values, one length per leg (shape (6,)); got shape {L.shape}"
        )
    if not np.isfinite(L).all():
        raise ValueError("leg_lengths_mm must be 6 finite values (no NaN or inf)")
    if not (L > 0).all():
        raise ValueError(f"leg lengths must be positive (they are distances, mm), got {L.tolist()}")
    return L


class SinglePoseSolver:
    """Newton-Raphson for **one** pose in float64 NumPy.

    Args:
        geom: the platform (its hinge points are copied to NumPy once), a ``GSPGeometry`` or a
            :class:`~gspfk.platform.Platform` (whose workspace is then the default ``box``).
        tol_mm: precision on the max leg residual, mm (> 0).
        max_iter: iteration cap (>= 1).
        box: the workspace box of ``in_box`` and ``ambiguous`` (Table 1 by default; ``None``: no
            box, ``in_box`` None and ``ambiguous`` False, as ``forward_kinematics(box=None)``).
        det_min, damping: as :func:`gspfk.solver.fk.forward_kinematics`.
        across_boundary: the branch threshold covers mode pairs across the box's boundary too (the
            default, as ``forward_kinematics``: exact or flagged for poses just outside the box).
            ``False``: pairs inside the box only (:attr:`gspfk.solver.branch.BranchSurvey.det_threshold_box`),
            for a controller loop on a platform with such pairs (``gspfk platform check --survey``
            reports ``n_across``), where most answers would pay a certified call (~2 ms); an answer
            in the box may then be the wrong one of such a pair for a pose just outside it.

    Example::

        solver = SinglePoseSolver(geom)
        sol = solver.solve(leg_lengths_mm)                       # from home
        sol = solver.solve(leg_lengths_mm, sol.position_mm, sol.rotation)  # warm start
    """

    def __init__(self, geom: GSPGeometry, tol_mm: float = 1e-4, max_iter: int = 50, *,
                 box: WorkspaceBox | None = TABLE1_BOX, det_min: float = 1e-8, damping: float = 1e-3,
                 across_boundary: bool = True):  # fmt: skip
        geom, box, _limits = as_geometry(geom, box)  # a Platform: its workspace is the box
        _check_settings(tol_mm, max_iter, minimum=1)
        # a detached float64 copy for the (rare) torch ambiguity search; no reference to ``geom``
        # itself, so that the per-geometry cache below cannot keep it alive
        self._geometry = GSPGeometry._unchecked(
            *(
                t.detach().to(dtype=torch.float64, device="cpu")
                for t in (geom.base_points_mm, geom.top_points_mm, geom.pivot_mm)
            )
        )
        self.base_mm = geom.base_points_mm.detach().double().cpu().numpy()
        self.pivot_mm = geom.pivot_mm.detach().double().cpu().numpy()
        self.arm_home_mm = (geom.top_points_mm - geom.pivot_mm).detach().double().cpu().numpy()
        self.tol_mm, self.max_iter = float(tol_mm), int(max_iter)
        self.box, self.det_min, self.damping = box, float(det_min), float(damping)
        self.limits, self.across_boundary = _limits, bool(across_boundary)
        self.radius_mm = float(np.linalg.norm(self.arm_home_mm, axis=1).mean())
        leg0 = self.arm_home_mm + self.pivot_mm - self.base_mm
        self.home_jacobian = _jacobian(self.arm_home_mm, leg0, np.sqrt((leg0 * leg0).sum(1)))
        self.home_det = abs(float(_det(self.home_jacobian))) / self.radius_mm**3
        # a geometry singular at home has no inverse there: its first step is the damped one
        self.home_jacobian_inv = np.linalg.inv(self.home_jacobian) if self.home_det > self.det_min else None
        self.last_jacobian: np.ndarray | None = None  # (the NumPy loop's last J; None after a kernel solve)
        # on first use: the kernel's geometry, (box, grown box, det threshold), the lean path's settings
        self._kernel_geometry = self._branch = self._settings = self._lean_key = None

    @staticmethod
    def _check_start(position_mm, rotation, rot_tol: float = 1e-6) -> tuple[np.ndarray, np.ndarray]:
        x = np.zeros(3) if position_mm is None else np.array(position_mm, dtype=np.float64)
        if x.shape != (3,) or not np.isfinite(x).all():
            raise ValueError(f"position_mm must be 3 finite values, got shape {x.shape}")
        if rotation is None:
            return x, np.eye(3)
        R = np.array(rotation, dtype=np.float64)
        if R.shape != (3, 3) or not np.isfinite(R).all():
            raise ValueError(f"rotation must be a finite (3, 3) matrix, got shape {R.shape}")
        err = np.abs(R.T @ R - np.eye(3)).max()
        if err > rot_tol:
            raise ValueError(f"rotation must be orthonormal (max |R^T R - I| <= {rot_tol:.1e}), found {err:.3g}")
        if _det(R) <= 0:
            raise ValueError("rotation must have det +1; a reflection would give a mirrored pose")
        return x, R

    def scaled_abs_det(self, position_mm: np.ndarray, rotation: np.ndarray) -> float:
        """``|det|`` of the column-scaled Jacobian (as ``gspfk.solver.fk`` uses for its ambiguity test)."""
        arm = self.arm_home_mm @ rotation.T
        leg = arm + (self.pivot_mm + position_mm) - self.base_mm
        J = _jacobian(arm, leg, np.sqrt((leg * leg).sum(1)))
        return abs(float(_det(J))) / self.radius_mm**3

    def solve(self, leg_lengths_mm, position_mm=None, rotation=None, *, tol_mm: float | None = None,
              max_iter: int | None = None) -> SinglePoseSolution:  # fmt: skip
        """Solve for the pose with these six leg lengths.

        Args:
            leg_lengths_mm: ``(6,)`` target leg lengths, mm, positive (any array-like; a tensor or
                array must be float32 or float64).
            position_mm: ``(3,)`` initial position; home (0) if omitted.
            rotation: ``(3, 3)`` initial rotation; I if omitted.
            tol_mm, max_iter: override the solver's for this call (``max_iter >= 1``, as the
                constructor; ``tol_mm`` a number or a 0-d tensor).

        Returns:
            :class:`SinglePoseSolution`, with ``ambiguous`` and ``in_box`` for the solver's box.

        Raises:
            ValueError: a wrong shape or dtype, a non-finite or non-positive leg length, bad
                settings, a start rotation that is not a rotation, or legs that require grad (no
                gradient flows through NumPy: use :func:`~gspfk.solver.fk.forward_kinematics`).
        """
        if isinstance(leg_lengths_mm, torch.Tensor) and leg_lengths_mm.requires_grad and torch.is_grad_enabled():
            raise ValueError(
                "leg_lengths_mm requires grad, but SinglePoseSolver solves in float64 NumPy and carries no "
                "gradient: use gspfk.forward_kinematics for derivatives, or pass leg_lengths_mm.detach()"
            )
        if tol_mm is None and max_iter is None and self.limits is None and newton_kernel.enabled():
            sol = self._solve_lean(leg_lengths_mm, position_mm, rotation)
            if sol is not None:
                return sol
        L = _legs_array(leg_lengths_mm)
        x, R = self._check_start(position_mm, rotation)
        tol = self.tol_mm if tol_mm is None else scalar_tol(tol_mm)
        cap = self.max_iter if max_iter is None else max_iter
        _check_settings(tol, cap, minimum=1)  # (as the constructor: a solve takes at least one step)
        home = position_mm is None and rotation is None
        if newton_kernel.enabled():  # the compiled loop: the same iterates, without NumPy's per-call cost
            kw = dict(tol_mm=float(tol), max_iter=int(cap), det_min=self.det_min, damping=self.damping)
            err, iterations, det = lean.solve_one(self._kernel(), L, x, R, **kw)
            sol = SinglePoseSolution(x, R, err < tol, iterations, err)
        else:
            sol, det = self._iterate(L, x, R, float(tol), int(cap), home, self.det_min, self.damping)
        sol.in_workspace = _feasible(self._geometry, self.limits, sol.position_mm, sol.rotation)
        if self.box is None:
            return sol
        coordinates = pose_coordinates(sol.position_mm, sol.rotation)
        sol.in_box = self.box.contains_coordinates(coordinates)
        sol.in_workspace = sol.in_box and sol.in_workspace
        if not sol.converged:
            return sol
        if math.isnan(det):  # no step taken
            det = self.scaled_abs_det(sol.position_mm, sol.rotation)
        self._settle(L, sol, self._survey()[0].contains_coordinates(coordinates), det)
        return sol

    def _kernel(self) -> newton_kernel.KernelGeometry:
        if self._kernel_geometry is None:
            self._kernel_geometry = newton_kernel.KernelGeometry(self._geometry)
        return self._kernel_geometry

    def _survey(self) -> tuple:
        """``(grown box, det threshold, search_outside)`` of the solver's box, on first use (the
        geometry is this solver's own copy: its survey never changes)."""
        if self._branch is None or self._branch[0] != self.box:
            s = branch.branch_survey(self._geometry, self.box)  # (cached per geometry and box)
            self._branch = (self.box, branch.grown_box(self.box), s.threshold(self.across_boundary), s.search_outside)
        return self._branch[1:]

    def _solve_lean(self, legs, position_mm, rotation) -> SinglePoseSolution | None:
        """The whole solve in one compiled call (:mod:`gspfk.newton.lean`) for float64 NumPy input;
        ``None`` where the full path must run: other input types, or input the kernel refuses (the
        full path's checks then raise the error that names it)."""
        if not (type(legs) is np.ndarray and legs.dtype == np.float64 and legs.shape == (6,)):
            return None
        if not (legs.flags.c_contiguous and legs.flags.writeable):  # (one compiled form of the kernel)
            legs = legs.copy()
        home = position_mm is None and rotation is None
        if home:
            x, R = np.zeros(3), np.eye(3)
        elif type(position_mm) is np.ndarray and type(rotation) is np.ndarray:
            # (copies, C-ordered float64: the kernel writes the answer into them)
            x, R = np.array(position_mm, dtype=np.float64), np.array(rotation, dtype=np.float64, order="C")
            if x.shape != (3,) or R.shape != (3, 3):
                return None
        else:
            return None
        key = (self.tol_mm, self.max_iter, self.det_min, self.damping)
        if self._lean_key != key:  # (made again where a caller changed the solver's settings)
            self._settings, self._lean_key = np.array(key, dtype=np.float64), key
        code, err, iterations, det = lean.solve_lean(self._kernel(), legs, x, R, self._settings,
                                                     branch.kernel_edges(self.box), check_start=not home)  # fmt: skip
        if code == lean.BAD_INPUT:
            return None
        sol = SinglePoseSolution(x, R, bool(code & lean.CONVERGED), iterations, err)
        if self.box is None:
            return sol
        sol.in_box = sol.in_workspace = bool(code & lean.IN_BOX)
        if sol.converged:
            self._settle(legs, sol, bool(code & lean.NEAR), det)
        return sol

    def _settle(self, L, sol: SinglePoseSolution, near: bool, det: float) -> None:
        """The batched policy's branch decision for a converged answer (in place): the certified modes
        where its branch is not certain (below the threshold, in the box or just outside it; in the box
        and the band above it, or just outside where the survey says ``search_outside``, only where
        :func:`gspfk.solver.branch.local_suspects` finds another mode) or where it lies far outside;
        otherwise it keeps its branch, marked outside the workspace where it lies outside."""
        _, threshold, search_outside = self._survey()
        low, by_search = det < threshold, search_outside and not sol.in_box
        search = (sol.in_box and bool(branch.in_search_band(det, threshold))) or (low and by_search)
        if not near or (low and not by_search) or (search and bool(branch.local_suspects(
                self._geometry, *_batch_of_one(L, sol), self.box, inside=sol.in_box)[0])):  # fmt: skip
            self._decide(L, sol)
        else:
            sol.ambiguous = det < SINGULAR_DET

    def _decide(self, L, sol: SinglePoseSolution) -> None:
        """The certified modes decide a branch that is not certain (in place; as the batched policy)."""
        g, t = self._geometry, _batch_of_one(L, sol)
        r = branch.certified_check(g, *t, self.box, self.limits)
        sol.second_tries = True
        if bool(r.replaced[0]):
            sol.position_mm, sol.rotation = r.position_mm[0].numpy(), r.rotation[0].numpy()
            sol.residual_mm = float(np.abs(self._lengths(sol.position_mm, sol.rotation) - L).max())
            sol.in_box = self.box.contains_one(sol.position_mm, sol.rotation)
            sol.in_workspace = sol.in_box and _feasible(g, self.limits, sol.position_mm, sol.rotation)
        # (as the batched policy: steps past tol_mm where the pose may be ill-conditioned; converged, as _settle asks)
        x, R = torch.from_numpy(np.array(sol.position_mm))[None], torch.from_numpy(np.array(sol.rotation))[None]
        err = torch.tensor([sol.residual_mm], dtype=torch.float64)
        polish(g, t[0], x, R, err, torch.ones(1, dtype=torch.bool))
        sol.position_mm, sol.rotation, sol.residual_mm = x[0].numpy(), R[0].numpy(), float(err[0])
        sol.ambiguous = bool(r.ambiguous[0]) or self.scaled_abs_det(sol.position_mm, sol.rotation) < SINGULAR_DET

    def _lengths(self, x, R) -> np.ndarray:
        leg = self.arm_home_mm @ R.T + (self.pivot_mm + x) - self.base_mm
        return np.sqrt((leg * leg).sum(1))

    def _iterate(self, L, x, R, tol, cap, home, det_min, damping) -> tuple[SinglePoseSolution, float]:
        """The Newton loop on checked inputs; also returns the scaled ``|det J|`` of the last step
        (NaN where none was taken)."""
        limit = 1e3 * max(float(np.abs(L).max()), 1.0)
        err, det, r3 = float("inf"), float("nan"), self.radius_mm**3
        x_prev, R_prev = x, R
        self.last_jacobian = None
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            for it in range(cap + 1):
                arm = self.arm_home_mm @ R.T  # rows R (b_i - p)
                leg = arm + (self.pivot_mm + x) - self.base_mm
                lengths = np.sqrt((leg * leg).sum(1))
                res = lengths - L
                e = float(np.abs(res).max())
                if not math.isfinite(e):  # the step overflowed: the last finite iterate, as the torch loop
                    return SinglePoseSolution(x_prev, R_prev, False, it, err), det
                err = e
                if err < tol:
                    return SinglePoseSolution(x, R, True, it, err), det
                if it == cap or not err < limit:  # (ran off: it will not come back)
                    return SinglePoseSolution(x, R, False, it, err), det
                if it == 0 and home and self.home_jacobian_inv is not None:
                    # the first step from home uses J(home), factored once in the constructor:
                    # the same iterate, without building and solving J
                    J, det, step = self.home_jacobian, self.home_det, self.home_jacobian_inv @ -res
                else:
                    J = _jacobian(arm, leg, lengths)
                    det = abs(float(_det(J))) / r3
                    step = _solve6(J, -res) if det > det_min else np.full(6, np.nan)
                if not np.isfinite(step).all():  # singular: damped least squares instead
                    JtJ = J.T @ J
                    step = np.linalg.solve(JtJ + damping * np.diag(np.diag(JtJ)) + 1e-12 * np.eye(6), -J.T @ res)
                self.last_jacobian = J
                x_prev, R_prev = x, R
                x = x + step[:3]
                R = _so3_exp(step[3:]) @ R
        return SinglePoseSolution(x, R, False, cap, err), det  # pragma: no cover - the loop returns


def _feasible(geom, limits, position_mm, rotation) -> bool:
    """Within ``limits`` (True where ``None``), for one pose as NumPy arrays."""
    if limits is None:
        return True
    x, R = (torch.from_numpy(np.asarray(a, dtype=np.float64)) for a in (position_mm, rotation))
    return bool(limit_margins(limits, geom.to(dtype=torch.float64, device="cpu"), x, R).feasible)


def _batch_of_one(L, sol: SinglePoseSolution) -> list:
    """``[legs (1, 6), position (1, 3), rotation (1, 3, 3)]`` float64 tensors of one answer."""
    return [torch.from_numpy(np.asarray(a, dtype=np.float64))[None] for a in (L, sol.position_mm, sol.rotation)]
