"""Reference solutions for lesson 02 (differentiable kinematics: Jacobian, IFT, singularities)."""

from __future__ import annotations

import torch

#: The poses of the value exercise, indices into ``gspfk.sample_poses(100_000, generator=seed 0)``.
FAR_SIDE_CANDIDATES = (0, 95901, 15620, 86444, 2, 40587, 10261, 46402)


def _spatial_jacobian(a, b, p, x, R):
    arm = (b - p) @ R.transpose(-1, -2)  # r_i = R (b_i - p), rows
    leg = arm + p + x.unsqueeze(-2) - a  # c_i - a_i
    u = leg / leg.norm(dim=-1, keepdim=True)
    return torch.cat([u, torch.linalg.cross(arm, u, dim=-1)], dim=-1)


def _elementary(axis: int, angle: torch.Tensor) -> torch.Tensor:
    c, s = angle.cos(), angle.sin()
    M = torch.eye(3, dtype=angle.dtype).expand(angle.shape + (3, 3)).clone()
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    M[..., i, i], M[..., i, j], M[..., j, i], M[..., j, j] = c, -s, s, c
    return M


def euler_rate_jacobian(
    base_points_mm: torch.Tensor,
    top_points_mm: torch.Tensor,
    pivot_mm: torch.Tensor,
    position_mm: torch.Tensor,
    euler_rad: torch.Tensor,
) -> torch.Tensor:
    """``d l / d(x, r_x, r_y, r_z)`` for the XYZ angles of ``R = Rx(r_x) Ry(r_y) Rz(r_z)``.

    The spatial angular velocity of ``R(t)`` is ``w = r_x' e_x + r_y' Rx e_y + r_z' Rx Ry e_z``
    (each rate turns about its axis as the rotations to its left have moved it), so the rotation
    columns are the spatial Jacobian's times ``E = [e_x, Rx e_y, Rx Ry e_z]``.
    Shapes ``(6, 3), (6, 3), (3,), (3,), (3,) -> (6, 6)``; columns mm per mm, then mm per rad."""
    rx, ry, rz = euler_rad.unbind(-1)
    Rx, Ry, Rz = _elementary(0, rx), _elementary(1, ry), _elementary(2, rz)
    J = _spatial_jacobian(base_points_mm, top_points_mm, pivot_mm, position_mm, Rx @ Ry @ Rz)
    E = torch.stack([torch.eye(3, dtype=euler_rad.dtype)[0], Rx[..., :, 1], (Rx @ Ry)[..., :, 2]], dim=-1)
    return torch.cat([J[..., :3], J[..., 3:] @ E], dim=-1)


def fk_leg_gradient(jacobian: torch.Tensor, grad_pose: torch.Tensor) -> torch.Tensor:
    """Back-propagation through FK by the implicit-function theorem: d pose / d l = J^{-1}, so
    ``dL/dl = J^{-T} dL/dpose``. Shapes ``(..., 6, 6), (..., 6) -> (..., 6)``."""
    return torch.linalg.solve(jacobian.transpose(-1, -2), grad_pose.unsqueeze(-1)).squeeze(-1)


def gauss_newton_fk(
    base_points_mm: torch.Tensor, top_points_mm: torch.Tensor, pivot_mm: torch.Tensor, lengths_mm: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """FK from ``m >= 6`` measured lengths: the pose ``(x, R)`` that minimises the sum of squared
    length residuals, by Gauss-Newton from home with the spatial increment. The ``m x 6`` Jacobian
    has the rows of lesson 02; each step solves the normal equations ``J^T J d = -J^T r``.
    Shapes ``(m, 3), (m, 3), (3,), (m,) -> ((3,), (3, 3))``."""
    x = torch.zeros(3, dtype=lengths_mm.dtype)
    R = torch.eye(3, dtype=lengths_mm.dtype)
    for _ in range(100):
        J = _spatial_jacobian(base_points_mm, top_points_mm, pivot_mm, x, R)
        arm = (top_points_mm - pivot_mm) @ R.T
        r = (arm + pivot_mm + x - base_points_mm).norm(dim=-1) - lengths_mm
        step = torch.linalg.solve(J.T @ J, -J.T @ r)
        x, R = x + step[:3], _so3_exp(step[3:]) @ R
        if step.abs().max() < 1e-13:
            break
    return x, R


def _so3_exp(w: torch.Tensor) -> torch.Tensor:
    """Rodrigues' formula (small-angle safe enough for Newton steps)."""
    theta = w.norm()
    K = torch.zeros(3, 3, dtype=w.dtype)
    K[0, 1], K[0, 2], K[1, 2] = -w[2], w[1], -w[0]
    K = K - K.T
    if theta < 1e-12:
        return torch.eye(3, dtype=w.dtype) + K
    return torch.eye(3, dtype=w.dtype) + torch.sin(theta) / theta * K + (1 - torch.cos(theta)) / theta**2 * K @ K


def far_side_poses() -> set[int]:
    """Which of the :data:`FAR_SIDE_CANDIDATES` (positions 0..7 in that tuple) lie on the other
    side of the singular surface det J = 0 from home (det J < 0; home has det J > 0)."""
    import gspfk

    geom = gspfk.GSPGeometry.paper()
    poses = gspfk.sample_poses(100_000, generator=torch.Generator().manual_seed(0))
    idx = torch.tensor(FAR_SIDE_CANDIDATES)
    J = gspfk.leg_jacobian(geom, poses.position_mm[idx], poses.rotation[idx])
    home = gspfk.leg_jacobian(geom, torch.zeros(3, dtype=torch.float64), torch.eye(3, dtype=torch.float64))
    sign = torch.linalg.det(J).sign() * torch.linalg.det(home).sign()
    return {k for k in range(len(idx)) if sign[k] < 0}
