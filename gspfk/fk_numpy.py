"""The float64 NumPy twin of the batched solver of :mod:`gspfk.fk`, for one pose at a time.

The batched torch solver pays a few microseconds of dispatch per tensor operation, which for a
single pose adds up to about 1.5 ms; :class:`SinglePoseSolver` runs the same algorithm (analytic
Jacobian, SO(3) update ``R <- exp([dw]x) R``, the same stopping test on the max leg residual) on 3-
and 6-vectors, where NumPy costs about 1 us an operation: 0.1-0.2 ms a pose, for control loops.
The tests check it against :func:`gspfk.fk.forward_kinematics`. No autograd: use the torch solver
when gradients are needed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .geometry import GSPGeometry

__all__ = ["SinglePoseSolution", "SinglePoseSolver"]


@dataclass
class SinglePoseSolution:
    """One solved pose, with the fields of :class:`gspfk.fk.FKSolution` as NumPy values.

    Attributes:
        position_mm: ``(3,)`` float64.
        rotation: ``(3, 3)`` float64.
        converged: max leg residual below ``tol_mm``.
        iterations: Newton steps taken.
        residual_mm: ``max_i abs(l_i(pose) - l_i)`` over the six legs, mm.
    """

    position_mm: np.ndarray
    rotation: np.ndarray
    converged: bool
    iterations: int
    residual_mm: float


def so3_exp_entries(wx: float, wy: float, wz: float) -> tuple:
    """The nine entries (row-major) of ``exp([w]x) = I + a [w]x + b (w w^T - |w|^2 I)`` for one
    rotation vector, as plain floats: this twin and the compiled kernel of
    :mod:`gspfk.newton_kernel` (which compiles this very function) share it."""
    th2 = wx * wx + wy * wy + wz * wz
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


def _so3_exp(w: np.ndarray) -> np.ndarray:
    # written out on floats: NumPy's per-call overhead (~1 us) dominates 3x3 arithmetic
    return np.array(so3_exp_entries(float(w[0]), float(w[1]), float(w[2]))).reshape(3, 3)


def _jacobian(arm: np.ndarray, leg: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Rows ``[u_i^T, (r_i x u_i)^T]``, the cross product by columns (np.cross costs ~10 us a call)."""
    u = leg / lengths[:, None]
    cross = arm[:, _I1] * u[:, _I2] - arm[:, _I2] * u[:, _I1]
    return np.concatenate((u, cross), axis=1)


_I1, _I2 = np.array([1, 2, 0]), np.array([2, 0, 1])

try:  # NumPy's own gufunc behind np.linalg.solve: 1.5 us a call instead of 6 (no wrapper checks)
    from numpy.linalg import _umath_linalg

    def _solve6(J: np.ndarray, b: np.ndarray) -> np.ndarray:
        return _umath_linalg.solve1(J, b)
except (ImportError, AttributeError):  # pragma: no cover - a NumPy without it

    def _solve6(J: np.ndarray, b: np.ndarray) -> np.ndarray:
        try:
            return np.linalg.solve(J, b)
        except np.linalg.LinAlgError:
            return np.full(6, np.nan)


class SinglePoseSolver:
    """Newton-Raphson for **one** pose in float64 NumPy.

    Args:
        geom: the platform (its hinge points are copied to NumPy once).
        tol_mm: precision on the max leg residual, mm (> 0).
        max_iter: iteration cap (>= 1).

    Example::

        solver = SinglePoseSolver(geom)
        sol = solver.solve(leg_lengths_mm)                       # from home
        sol = solver.solve(leg_lengths_mm, sol.position_mm, sol.rotation)  # warm start
    """

    def __init__(self, geom: GSPGeometry, tol_mm: float = 1e-4, max_iter: int = 50):
        if not tol_mm > 0:
            raise ValueError(f"tol_mm must be positive, got {tol_mm}")
        if not (isinstance(max_iter, int) and max_iter >= 1):
            raise ValueError(f"max_iter must be an integer >= 1, got {max_iter!r}")
        self.base_mm = geom.base_points_mm.detach().double().cpu().numpy()
        self.pivot_mm = geom.pivot_mm.detach().double().cpu().numpy()
        self.arm_home_mm = (geom.top_points_mm - geom.pivot_mm).detach().double().cpu().numpy()
        self.tol_mm, self.max_iter = float(tol_mm), max_iter
        self.radius_mm = float(geom.platform_radius_mm)
        leg0 = self.arm_home_mm + self.pivot_mm - self.base_mm
        self.home_jacobian = _jacobian(self.arm_home_mm, leg0, np.sqrt((leg0 * leg0).sum(1)))
        self.home_jacobian_inv = np.linalg.inv(self.home_jacobian)
        self.last_jacobian: np.ndarray | None = None

    @staticmethod
    def _check_start(position_mm, rotation) -> tuple[np.ndarray, np.ndarray]:
        x = np.zeros(3) if position_mm is None else np.array(position_mm, dtype=np.float64)
        if x.shape != (3,) or not np.isfinite(x).all():
            raise ValueError(f"position_mm must be 3 finite values, got shape {x.shape}")
        if rotation is None:
            return x, np.eye(3)
        R = np.array(rotation, dtype=np.float64)
        if R.shape != (3, 3) or not np.isfinite(R).all():
            raise ValueError(f"rotation must be a finite (3, 3) matrix, got shape {R.shape}")
        err = np.abs(R.T @ R - np.eye(3)).max()
        if err > 1e-6:
            raise ValueError(f"rotation must be orthonormal (max |R^T R - I| <= 1e-6), found {err:.3g}")
        if np.linalg.det(R) <= 0:
            raise ValueError("rotation must have det +1; a reflection would give a mirrored pose")
        return x, R

    def scaled_abs_det(self, position_mm: np.ndarray, rotation: np.ndarray) -> float:
        """``|det|`` of the column-scaled Jacobian (as ``gspfk.fk`` uses for its ambiguity test)."""
        arm = self.arm_home_mm @ rotation.T
        leg = arm + (self.pivot_mm + position_mm) - self.base_mm
        J = _jacobian(arm, leg, np.sqrt((leg * leg).sum(1)))
        J[:, 3:] /= self.radius_mm
        return abs(float(np.linalg.det(J)))

    def solve(
        self,
        leg_lengths_mm,
        position_mm=None,
        rotation=None,
        *,
        tol_mm: float | None = None,
        max_iter: int | None = None,
    ) -> SinglePoseSolution:
        """Solve for the pose with these six leg lengths.

        Args:
            leg_lengths_mm: ``(6,)`` target leg lengths, mm (any array-like).
            position_mm: ``(3,)`` initial position; home (0) if omitted.
            rotation: ``(3, 3)`` initial rotation; I if omitted.
            tol_mm, max_iter: override the solver's for this call.

        Returns:
            :class:`SinglePoseSolution`.

        Raises:
            ValueError: a wrong shape, a non-finite value, or a start rotation that is not a rotation.
        """
        L = np.asarray(leg_lengths_mm, dtype=np.float64)
        if L.shape != (6,) or not np.isfinite(L).all():
            raise ValueError(f"leg_lengths_mm must be 6 finite values (no NaN or inf), got shape {L.shape}")
        x, R = self._check_start(position_mm, rotation)
        tol = self.tol_mm if tol_mm is None else float(tol_mm)
        cap = self.max_iter if max_iter is None else int(max_iter)
        limit = 1e3 * max(float(np.abs(L).max()), 1.0)
        err = float("inf")
        home = position_mm is None and rotation is None
        self.last_jacobian = None
        with np.errstate(invalid="ignore", divide="ignore", over="ignore"):
            for it in range(cap + 1):
                arm = self.arm_home_mm @ R.T  # rows R (b_i - p)
                leg = arm + (self.pivot_mm + x) - self.base_mm
                lengths = np.sqrt((leg * leg).sum(1))
                res = lengths - L
                err = float(np.abs(res).max())
                if err < tol:
                    return SinglePoseSolution(x, R, True, it, err)
                if it == cap or not err < limit:
                    return SinglePoseSolution(x, R, False, it, err)
                if it == 0 and home:
                    # the first step from home uses J(home), factored once in the constructor:
                    # the same iterate, without building and solving J
                    J, step = self.home_jacobian, self.home_jacobian_inv @ -res
                else:
                    J = _jacobian(arm, leg, lengths)
                    step = _solve6(J, -res)
                if not np.isfinite(step).all():  # singular: damped least squares instead
                    JtJ = J.T @ J
                    step = np.linalg.solve(JtJ + 1e-3 * np.diag(np.diag(JtJ)) + 1e-12 * np.eye(6), -J.T @ res)
                self.last_jacobian = J
                x = x + step[:3]
                R = _so3_exp(step[3:]) @ R
        return SinglePoseSolution(x, R, False, cap, err)
