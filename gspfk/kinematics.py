"""Inverse kinematics, the leg Jacobian and a batched Newton-Raphson forward-kinematics solve.

All functions are batched over any leading shape and differentiable. Poses are ``(x, R)`` with
``x`` the platform translation in mm, ``(..., 3)``, and ``R`` either a rotation matrix
``(..., 3, 3)`` or a wxyz unit quaternion ``(..., 4)`` (see :mod:`gspfk.rotations`).

Inverse kinematics follows eqs. (1)-(4) of the paper: the top hinge points are
``c_i = R (b_i - p) + p + x`` (eq. (4); ``p`` is the geometry's pivot, 0 for the literal eq. (4)),
the current leg lengths are ``l_i = ||c_i - a_i||`` (eq. (3), the paper's l-bar_j), and the actuator
displacements are ``l_oi = l_i - l_i^home`` (eq. (2)).

The Jacobian is taken with respect to ``(dx, dw)``, a translation in mm and a *spatial*
(left) rotation increment in rad, ``R <- exp([dw]x) R``; with ``u_i`` the unit leg vector and
``r_i = R (b_i - p)``, row i is ``[u_i^T, (r_i x u_i)^T]``.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch

from .geometry import GSPGeometry
from .rotations import matrix_to_quaternion, quaternion_to_matrix, so3_exp

__all__ = [
    "FKSolution",
    "SinglePoseSolver",
    "inverse_kinematics",
    "leg_displacements",
    "leg_jacobian",
    "leg_lengths_from_displacements",
    "pose_to_matrix",
    "solve_forward_kinematics",
    "top_hinge_points",
]

QUATERNION_NORM_TOL = 1e-3
ORTHONORMAL_TOL = 1e-3


# ---------------------------------------------------------------------------- input checks
def _check_finite(t: torch.Tensor, name: str) -> None:
    if not torch.isfinite(t).all():
        raise ValueError(f"{name} contains NaN or inf values")


def pose_to_matrix(rotation: torch.Tensor, *, check: bool = True) -> torch.Tensor:
    """Accept a rotation as ``(..., 3, 3)`` or a wxyz quaternion ``(..., 4)``; return ``(..., 3, 3)``.

    Raises:
        ValueError: a shape that is neither, NaN/inf, a quaternion whose norm is off 1 by more than
            1e-3, or a matrix that is not orthonormal with det +1 to 1e-3.
    """
    if not isinstance(rotation, torch.Tensor):
        raise TypeError(f"rotation must be a torch.Tensor, got {type(rotation).__name__}")
    if check:
        _check_finite(rotation, "rotation")
    if rotation.dim() >= 1 and rotation.shape[-1] == 4:
        if check:
            n = rotation.norm(dim=-1)
            bad = (n - 1).abs() > QUATERNION_NORM_TOL
            if bad.any():
                raise ValueError(
                    f"rotation quaternions must have unit norm (within {QUATERNION_NORM_TOL}); "
                    f"found norm {float(n[bad].flatten()[0]):.6g}"
                )
        return quaternion_to_matrix(rotation / rotation.norm(dim=-1, keepdim=True))
    if rotation.dim() >= 2 and rotation.shape[-2:] == (3, 3):
        if check:
            eye = torch.eye(3, dtype=rotation.dtype, device=rotation.device)
            err = (rotation.transpose(-1, -2) @ rotation - eye).abs().amax(dim=(-1, -2))
            if (err > ORTHONORMAL_TOL).any() or (torch.det(rotation) <= 0).any():
                raise ValueError("rotation matrices must be orthonormal with det +1 (within 1e-3)")
        return rotation
    raise ValueError(
        f"rotation must have shape (..., 3, 3) (matrix) or (..., 4) (wxyz quaternion), got {tuple(rotation.shape)}"
    )


def _check_position(position_mm: torch.Tensor) -> torch.Tensor:
    if not isinstance(position_mm, torch.Tensor):
        raise TypeError(f"position_mm must be a torch.Tensor, got {type(position_mm).__name__}")
    if position_mm.dim() < 1 or position_mm.shape[-1] != 3:
        raise ValueError(f"position_mm must have shape (..., 3), got {tuple(position_mm.shape)}")
    _check_finite(position_mm, "position_mm")
    return position_mm


def _check_legs(leg_lengths_mm: torch.Tensor, name: str = "leg_lengths_mm") -> torch.Tensor:
    if not isinstance(leg_lengths_mm, torch.Tensor):
        raise TypeError(f"{name} must be a torch.Tensor, got {type(leg_lengths_mm).__name__}")
    if leg_lengths_mm.dim() < 1 or leg_lengths_mm.shape[-1] != 6:
        raise ValueError(f"{name} must have shape (..., 6), got {tuple(leg_lengths_mm.shape)}")
    _check_finite(leg_lengths_mm, name)
    return leg_lengths_mm


# ---------------------------------------------------------------------------- IK, eqs. (1)-(4)
def _top_hinges(geom: GSPGeometry, position_mm: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    rel = geom.top_points_mm - geom.pivot_mm  # (6, 3)
    return torch.einsum("...ij,kj->...ki", R, rel) + (geom.pivot_mm + position_mm.unsqueeze(-2))


def top_hinge_points(geom: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """``c_i`` of eq. (4): ``(..., 3)``, ``(..., 3, 3) | (..., 4)`` -> ``(..., 6, 3)`` mm."""
    R = pose_to_matrix(rotation)
    return _top_hinges(geom, _check_position(position_mm), R)


def _ik(geom: GSPGeometry, position_mm: torch.Tensor, R: torch.Tensor) -> torch.Tensor:
    return torch.linalg.norm(_top_hinges(geom, position_mm, R) - geom.base_points_mm, dim=-1)


def inverse_kinematics(geom: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """Leg lengths ``||c_i - a_i||`` of eq. (3) for a pose, in mm.

    Args:
        geom: the platform.
        position_mm: ``(..., 3)`` translation x of eq. (4).
        rotation: ``(..., 3, 3)`` rotation matrix or ``(..., 4)`` wxyz unit quaternion.

    Returns:
        ``(..., 6)`` current leg lengths (broadcast over the leading shapes of both inputs).
        Use :func:`leg_displacements` for the actuator displacements l_oi of eq. (2).
    """
    R = pose_to_matrix(rotation)
    position_mm = _check_position(position_mm)
    return _ik(geom.to(dtype=R.dtype, device=R.device), position_mm.to(R.dtype), R)


def leg_displacements(geom: GSPGeometry, leg_lengths_mm: torch.Tensor) -> torch.Tensor:
    """Actuator displacements ``l_oi = l_i - l_i^home`` of eq. (2), ``(..., 6)`` mm."""
    _check_legs(leg_lengths_mm)
    return leg_lengths_mm - geom.home_leg_lengths_mm.to(leg_lengths_mm)


def leg_lengths_from_displacements(geom: GSPGeometry, displacements_mm: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`leg_displacements`."""
    _check_legs(displacements_mm, "displacements_mm")
    return displacements_mm + geom.home_leg_lengths_mm.to(displacements_mm)


def _jacobian(geom: GSPGeometry, position_mm: torch.Tensor, R: torch.Tensor):
    r = torch.einsum("...ij,kj->...ki", R, geom.top_points_mm - geom.pivot_mm)  # R (b - p)
    d = r + (geom.pivot_mm + position_mm.unsqueeze(-2)) - geom.base_points_mm  # c - a
    lengths = torch.linalg.norm(d, dim=-1)
    u = d / lengths.unsqueeze(-1)
    return torch.cat([u, torch.linalg.cross(r, u, dim=-1)], dim=-1), lengths


def leg_jacobian(geom: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """Analytic ``d(leg lengths) / d(dx, dw)``, shape ``(..., 6, 6)``.

    Columns 0-2: mm per mm of translation; columns 3-5: mm per rad of a spatial rotation increment
    ``R <- exp([dw]x) R``. Row i is ``[u_i^T, (R (b_i - p) x u_i)^T]``.
    """
    R = pose_to_matrix(rotation)
    position_mm = _check_position(position_mm).to(R.dtype)
    J, _ = _jacobian(geom.to(dtype=R.dtype, device=R.device), position_mm, R)
    return J


# ---------------------------------------------------------------------------- Newton-Raphson FK
def _lm_step(Js: torch.Tensor, r: torch.Tensor, lam: torch.Tensor) -> torch.Tensor:
    """Levenberg-Marquardt step ``-(J^T J + lam diag(J^T J) + eps I)^-1 J^T r`` (Marquardt scaling)."""
    Jt = Js.transpose(-1, -2)
    JtJ = Jt @ Js
    d = JtJ.diagonal(dim1=-2, dim2=-1)
    A = JtJ + torch.diag_embed(lam[:, None] * d + 1e-12 * lam[:, None])
    return torch.linalg.solve_ex(A, -(Jt @ r.unsqueeze(-1)))[0].squeeze(-1)


@dataclass
class FKSolution:
    """Result of a forward-kinematics solve, batched like the leg lengths ``(...)``.

    Attributes:
        position_mm: ``(..., 3)``.
        rotation: ``(..., 3, 3)``.
        converged: ``(...)`` bool: max leg residual below ``tol`` mm. A pose with
            ``converged = False`` is the last iterate, *not* a solution.
        iterations: ``(...)`` int: Newton steps taken for that pose.
        residual_mm: ``(...)`` max |l_i(pose) - l_i| over the six legs, mm.
    """

    position_mm: torch.Tensor
    rotation: torch.Tensor
    converged: torch.Tensor
    iterations: torch.Tensor
    residual_mm: torch.Tensor

    @property
    def quaternion(self) -> torch.Tensor:
        """``(..., 4)`` wxyz."""
        return matrix_to_quaternion(self.rotation)

    def __len__(self) -> int:
        return self.converged.numel()

    def __repr__(self) -> str:
        n = self.converged.numel()
        k = int(self.converged.sum())
        it = self.iterations.double().mean().item() if n else float("nan")
        return f"FKSolution(batch={tuple(self.converged.shape)}, converged={k}/{n}, mean_iterations={it:.2f})"


def solve_forward_kinematics(
    geom: GSPGeometry,
    leg_lengths_mm: torch.Tensor,
    init_position_mm: torch.Tensor,
    init_rotation: torch.Tensor,
    *,
    tol: float = 1e-4,
    max_iter: int = 50,
    method: str = "newton",
    dtype: torch.dtype | None = torch.float64,
    det_min: float = 1e-8,
    damping: float = 1e-3,
) -> FKSolution:
    """Batched Newton-Raphson on the six leg-length residuals, from given initial poses.

    Each step solves ``J [dx; dw] = -(l(x, R) - l*)`` with the analytic Jacobian and updates the
    pose on SO(3), ``R <- exp([dw]x) R``, never on Euler angles. Every pose of the batch stops as
    soon as its max residual is below ``tol`` (it then no longer moves), or when ``max_iter`` steps
    are spent, or when a step is not finite.

    Args:
        geom: the platform.
        leg_lengths_mm: ``(..., 6)`` target leg lengths (eq. (3); add the home lengths to
            displacements first, :func:`leg_lengths_from_displacements`).
        init_position_mm, init_rotation: initial poses, broadcastable to the batch: ``(..., 3)`` and
            ``(..., 3, 3)`` or wxyz ``(..., 4)``.
        tol: precision level in mm on the max leg residual (the paper's 1e-1 ... 1e-4).
        max_iter: iteration cap (the paper's 50).
        method: ``"newton"``: the plain Newton step, replaced by a Levenberg-Marquardt step
            ``(J^T J + damping diag(J^T J)) d = -J^T r`` only where the column-scaled Jacobian is near
            singular (|det| of the column-scaled Jacobian, whose rows are O(1), below ``det_min``). ``"lm"``: adaptive
            Levenberg-Marquardt (a step is taken only if it lowers the residual), more robust from
            poor initial values, equal to Newton near a solution.
        dtype: computation dtype (float64 by default; ``None`` keeps the input's). Results are cast
            back to the dtype of ``leg_lengths_mm``.

    Returns:
        :class:`FKSolution`. Unreachable leg lengths (no pose produces them) give
        ``converged = False`` with finite values, never an exception or NaN.

    Gradients: the solve itself runs without autograd; the returned pose carries the implicit-
    function gradient ``d pose / d l* = J^{-1}`` (one differentiable Newton step at the solution),
    so losses on a refined pose back-propagate into ``leg_lengths_mm`` (and into the initial pose
    not at all, as it should be for a converged solve).
    """
    _check_legs(leg_lengths_mm)
    if method not in ("newton", "lm"):
        raise ValueError(f"method must be 'newton' or 'lm', got {method!r}")
    if not tol > 0:
        raise ValueError(f"tol must be positive, got {tol}")
    if max_iter < 0:
        raise ValueError(f"max_iter must be >= 0, got {max_iter}")
    out_dtype = leg_lengths_mm.dtype
    cdtype = dtype or out_dtype
    dev = leg_lengths_mm.device
    R0 = pose_to_matrix(init_rotation).to(dtype=cdtype, device=dev)
    x0 = _check_position(init_position_mm).to(dtype=cdtype, device=dev)
    batch = torch.broadcast_shapes(leg_lengths_mm.shape[:-1], x0.shape[:-1], R0.shape[:-2])
    g = geom.to(dtype=cdtype, device=dev)
    target = leg_lengths_mm.detach().to(cdtype).expand(batch + (6,)).reshape(-1, 6)
    x = x0.detach().expand(batch + (3,)).reshape(-1, 3).clone()
    R = R0.detach().expand(batch + (3, 3)).reshape(-1, 3, 3).clone()
    n = target.shape[0]
    # Scale rotation columns by a platform radius so that the singularity test compares like with
    # like: rows of the scaled Jacobian are O(1), so |det| <= 8 (Hadamard) and a tiny |det| means
    # a near-singular configuration in any units.
    scale = torch.ones(6, dtype=cdtype, device=dev)
    scale[3:] = torch.linalg.norm(g.top_points_mm - g.pivot_mm, dim=-1).mean()

    diverged_mm = 1e3 * float(target.abs().max().clamp_min(1.0)) if n else 1.0
    with torch.no_grad():
        res = _ik(g, x, R) - target
        err = res.abs().amax(-1)
        iters = torch.zeros(n, dtype=torch.long, device=dev)
        active = err >= tol
        lam = torch.full((n,), damping, dtype=cdtype, device=dev)
        for _ in range(max_iter):
            n_active = int(active.sum())
            if n_active == 0:
                break
            # Gather the still-active poses only once they are a minority; for small batches and
            # early iterations masking the whole batch is cheaper than indexing.
            gather = n_active < n // 2
            idx = active.nonzero().squeeze(-1) if gather else None
            xa, Ra, ra = (x[idx], R[idx], res[idx]) if gather else (x, R, res)
            tgt = target[idx] if gather else target
            J, _ = _jacobian(g, xa, Ra)
            Js = J / scale
            if method == "newton":
                LU, piv, info = torch.linalg.lu_factor_ex(Js)
                det = LU.diagonal(dim1=-2, dim2=-1).prod(-1).abs()
                near_sing = (info != 0) | ~(det > det_min)
                step = torch.linalg.lu_solve(LU, piv, -ra.unsqueeze(-1)).squeeze(-1)
                if bool(near_sing.any()):
                    lam_a = torch.where(near_sing, torch.full_like(det, damping), torch.zeros_like(det))
                    step = torch.where(near_sing[:, None], _lm_step(Js, ra, lam_a), step)
            else:
                lam_a = lam[idx] if gather else lam
                step = _lm_step(Js, ra, lam_a)
            step = step / scale
            ok = torch.isfinite(step).all(-1)
            step = torch.where(ok[:, None], step, torch.zeros_like(step))
            x_new = xa + step[:, :3]
            R_new = so3_exp(step[:, 3:]) @ Ra
            r_new = _ik(g, x_new, R_new) - tgt
            e_new = r_new.abs().amax(-1)
            if method == "lm":
                accept = ok & ((r_new * r_new).sum(-1) < (ra * ra).sum(-1))
                lam_new = torch.where(accept, (lam_a / 10).clamp_min(1e-12), lam_a * 10)
                stalled = lam_new > 1e12
            else:
                accept = ok & torch.isfinite(e_new)
                # A plain Newton iterate that has run off (legs a thousand times longer than asked
                # for) will not come back; stop it rather than let it overflow.
                stalled = ~accept | (e_new > diverged_mm)
            act = active[idx] if gather else active
            accept = accept & act
            x_n = torch.where(accept[:, None], x_new, xa)
            R_n = torch.where(accept[:, None, None], R_new, Ra)
            r_n = torch.where(accept[:, None], r_new, ra)
            e_n = torch.where(accept, e_new, err[idx] if gather else err)
            still = act & (e_n >= tol) & ~stalled
            if gather:
                x[idx], R[idx], res[idx], err[idx] = x_n, R_n, r_n, e_n
                iters[idx] += 1
                active[idx] = still
                if method == "lm":
                    lam[idx] = lam_new
            else:
                iters += act.long()
                x, R, res, err, active = x_n, R_n, r_n, e_n, still
                if method == "lm":
                    lam = torch.where(act, lam_new, lam)
        converged = err < tol

    x_out, R_out = x, R
    needs_grad = torch.is_grad_enabled() and (
        leg_lengths_mm.requires_grad
        or any(t.requires_grad for t in (geom.base_points_mm, geom.top_points_mm, geom.pivot_mm))
    )
    if needs_grad:
        # Implicit-function gradient: one Newton step with autograd at the (fixed) solution.
        tgt = leg_lengths_mm.to(cdtype).expand(batch + (6,)).reshape(-1, 6)
        r = _ik(g, x, R) - tgt  # g came from geom.to(), so it carries geom's autograd graph
        with torch.no_grad():  # d pose / d l* = J^-1 at the solution: J itself needs no graph
            J, _ = _jacobian(g, x, R)
        step = torch.linalg.solve_ex(J, -r.unsqueeze(-1))[0].squeeze(-1)
        x_out = x + step[:, :3]
        R_out = so3_exp(step[:, 3:]) @ R

    return FKSolution(
        position_mm=x_out.reshape(batch + (3,)).to(out_dtype),
        rotation=R_out.reshape(batch + (3, 3)).to(out_dtype),
        converged=converged.reshape(batch),
        iterations=iters.reshape(batch),
        residual_mm=err.reshape(batch).to(out_dtype),
    )


class SinglePoseSolver:
    """Newton-Raphson for **one** pose at a time in float64 NumPy, for real-time loops.

    The batched torch solver pays a few microseconds of dispatch per tensor operation, which for a
    single pose adds up to about 1.5 ms; this class keeps the same algorithm (analytic Jacobian,
    SO(3) update, the same convergence test on the max leg residual) on 3- and 6-vectors, where NumPy
    costs about 1 us an operation. It is checked against :func:`solve_forward_kinematics` in the
    tests. No autograd: use the torch solver when gradients are needed.

    Example::

        solver = SinglePoseSolver(geom)
        x, R, converged, iterations, residual_mm = solver.solve(leg_lengths_mm, x_prev, R_prev)
    """

    def __init__(self, geom: GSPGeometry, tol: float = 1e-4, max_iter: int = 50):
        import numpy as np

        self._np = np
        self.a = geom.base_points_mm.detach().double().cpu().numpy()
        self.p = geom.pivot_mm.detach().double().cpu().numpy()
        self.rel = (geom.top_points_mm - geom.pivot_mm).detach().double().cpu().numpy()
        self.tol, self.max_iter = tol, max_iter

    def _exp(self, w):
        np = self._np
        th2 = float(w @ w)
        K = np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])
        if th2 < 1e-8:
            a, b = 1.0 - th2 / 6.0, 0.5 - th2 / 24.0
        else:
            th = th2**0.5
            a, b = np.sin(th) / th, (1.0 - np.cos(th)) / th2
        return np.eye(3) + a * K + b * (K @ K)

    def solve(self, leg_lengths_mm, position_mm=None, rotation=None):
        """Returns ``(position_mm (3,), R (3, 3), converged, iterations, residual_mm)``; the
        initial pose defaults to home. Raises ValueError for a wrong shape or non-finite input."""
        np = self._np
        L = np.asarray(leg_lengths_mm, dtype=np.float64)
        if L.shape != (6,) or not np.isfinite(L).all():
            raise ValueError(f"leg_lengths_mm must be 6 finite values, got shape {L.shape}")
        x = np.zeros(3) if position_mm is None else np.array(position_mm, dtype=np.float64)
        R = np.eye(3) if rotation is None else np.array(rotation, dtype=np.float64)
        limit = 1e3 * max(float(np.abs(L).max()), 1.0)
        for it in range(self.max_iter + 1):
            r = self.rel @ R.T  # rows R (b_i - p)
            d = r + (self.p + x) - self.a
            lengths = np.sqrt((d * d).sum(1))
            res = lengths - L
            err = float(np.abs(res).max())
            if err < self.tol:
                return x, R, True, it, err
            if it == self.max_iter or not err < limit:
                return x, R, False, it, err
            u = d / lengths[:, None]
            J = np.hstack([u, np.cross(r, u)])
            try:
                step = np.linalg.solve(J, -res)
            except np.linalg.LinAlgError:  # singular: damped least squares instead
                JtJ = J.T @ J
                step = np.linalg.solve(JtJ + 1e-3 * np.diag(np.diag(JtJ)) + 1e-12 * np.eye(6), -J.T @ res)
            x = x + step[:3]
            R = self._exp(step[3:]) @ R
        return x, R, False, self.max_iter, err
