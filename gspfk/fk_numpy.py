"""The float64 NumPy twin of the batched solver of :mod:`gspfk.fk`, for one pose at a time.

The batched torch solver pays a few microseconds of dispatch per tensor operation, which for a
single pose adds up to about 1.5 ms; :class:`SinglePoseSolver` runs the same algorithm (analytic
Jacobian, SO(3) update ``R <- exp([dw]x) R``, the same stopping test on the max leg residual) on 3-
and 6-vectors, where NumPy costs about 1 us an operation: 0.1-0.2 ms a pose, for control loops.
The tests check it against :func:`gspfk.fk.forward_kinematics`. No autograd: use the torch solver
when gradients are needed.
"""

from __future__ import annotations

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


def _so3_exp(w: np.ndarray) -> np.ndarray:
    th2 = float(w @ w)
    K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
    if th2 < 1e-8:
        a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
    else:
        th = th2**0.5
        a, b = np.sin(th) / th, (1.0 - np.cos(th)) / th2
    return np.eye(3) + a * K + b * (K @ K)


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

    @staticmethod
    def _check_start(position_mm, rotation) -> tuple[np.ndarray, np.ndarray]:
        x = np.zeros(3) if position_mm is None else np.array(position_mm, dtype=np.float64)
        R = np.eye(3) if rotation is None else np.array(rotation, dtype=np.float64)
        if x.shape != (3,) or not np.isfinite(x).all():
            raise ValueError(f"position_mm must be 3 finite values, got shape {x.shape}")
        if R.shape != (3, 3) or not np.isfinite(R).all():
            raise ValueError(f"rotation must be a finite (3, 3) matrix, got shape {R.shape}")
        err = np.abs(R.T @ R - np.eye(3)).max()
        if err > 1e-6:
            raise ValueError(f"rotation must be orthonormal (max |R^T R - I| <= 1e-6), found {err:.3g}")
        if np.linalg.det(R) <= 0:
            raise ValueError("rotation must have det +1; a reflection would give a mirrored pose")
        return x, R

    def solve(self, leg_lengths_mm, position_mm=None, rotation=None) -> SinglePoseSolution:
        """Solve for the pose with these six leg lengths.

        Args:
            leg_lengths_mm: ``(6,)`` target leg lengths, mm (any array-like).
            position_mm: ``(3,)`` initial position; home (0) if omitted.
            rotation: ``(3, 3)`` initial rotation; I if omitted.

        Returns:
            :class:`SinglePoseSolution`.

        Raises:
            ValueError: a wrong shape, a non-finite value, or a start rotation that is not a rotation.
        """
        L = np.asarray(leg_lengths_mm, dtype=np.float64)
        if L.shape != (6,) or not np.isfinite(L).all():
            raise ValueError(f"leg_lengths_mm must be 6 finite values, got shape {L.shape}")
        x, R = self._check_start(position_mm, rotation)
        limit = 1e3 * max(float(np.abs(L).max()), 1.0)
        err = float("inf")
        for it in range(self.max_iter + 1):
            arm = self.arm_home_mm @ R.T  # rows R (b_i - p)
            leg = arm + (self.pivot_mm + x) - self.base_mm
            lengths = np.sqrt((leg * leg).sum(1))
            res = lengths - L
            err = float(np.abs(res).max())
            if err < self.tol_mm:
                return SinglePoseSolution(x, R, True, it, err)
            if it == self.max_iter or not err < limit:
                return SinglePoseSolution(x, R, False, it, err)
            u = leg / lengths[:, None]
            J = np.hstack([u, np.cross(arm, u)])
            try:
                step = np.linalg.solve(J, -res)
            except np.linalg.LinAlgError:  # singular: damped least squares instead
                JtJ = J.T @ J
                step = np.linalg.solve(JtJ + 1e-3 * np.diag(np.diag(JtJ)) + 1e-12 * np.eye(6), -J.T @ res)
            x = x + step[:3]
            R = _so3_exp(step[3:]) @ R
        return SinglePoseSolution(x, R, False, self.max_iter, err)
