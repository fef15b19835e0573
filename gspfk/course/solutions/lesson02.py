"""Reference solutions for lesson 02 (differentiable kinematics: Jacobian, IFT, singularities)."""

from __future__ import annotations

import torch

#: The poses of the value exercise, indices into ``gspfk.sample_poses(100_000, generator=seed 0)``.
FAR_SIDE_CANDIDATES = (0, 95901, 15620, 86444, 2, 40587, 10261, 46402)


def analytic_leg_jacobian(
    base_points_mm: torch.Tensor,
    top_points_mm: torch.Tensor,
    pivot_mm: torch.Tensor,
    position_mm: torch.Tensor,
    rotation: torch.Tensor,
) -> torch.Tensor:
    """``d l / d(dx, dw)`` with a spatial rotation increment ``R <- exp([dw]x) R`` about the pivot:
    row i is ``[u_i^T, (r_i x u_i)^T]`` with ``r_i = R (b_i - p)`` and ``u_i`` the unit leg vector.
    Shapes ``(6, 3), (6, 3), (3,), (3,), (3, 3) -> (6, 6)``."""
    arm = (top_points_mm - pivot_mm) @ rotation.T  # r_i, rows
    leg = arm + pivot_mm + position_mm - base_points_mm  # c_i - a_i
    u = leg / leg.norm(dim=-1, keepdim=True)
    return torch.cat([u, torch.linalg.cross(arm, u, dim=-1)], dim=-1)


def fk_leg_gradient(jacobian: torch.Tensor, grad_pose: torch.Tensor) -> torch.Tensor:
    """Back-propagation through FK by the implicit-function theorem: d pose / d l = J^{-1}, so
    ``dL/dl = J^{-T} dL/dpose``. Shapes ``(..., 6, 6), (..., 6) -> (..., 6)``."""
    return torch.linalg.solve(jacobian.transpose(-1, -2), grad_pose.unsqueeze(-1)).squeeze(-1)


def scaled_condition_number(jacobian: torch.Tensor, radius_mm: float) -> torch.Tensor:
    """2-norm condition number of the Jacobian with its rotation columns divided by the platform
    radius (rotation measured as mm of arc at that radius). ``(..., 6, 6), float -> (...)``."""
    scale = torch.ones(6, dtype=jacobian.dtype, device=jacobian.device)
    scale[3:] = radius_mm
    return torch.linalg.cond(jacobian / scale)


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
