"""Reference solutions for lesson 08 (Newton-Raphson refinement of forward kinematics)."""

from __future__ import annotations

import torch

from ...geometry import GSPGeometry
from ...ik import leg_jacobian
from ...rotations import so3_exp


def body_leg_jacobian(geom: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """The leg Jacobian for a *body-frame* rotation increment ``R <- R exp([dtheta]x)``: poses
    ``(N, 3), (N, 3, 3) -> (N, 6, 6)``, columns dx (mm per mm) then dtheta (mm per rad).

    The body increment turns the arm ``s_i = R (b_i - p)`` by ``R (dtheta x (b_i - p)) =
    (R dtheta) x s_i``: the spatial increment ``dw = R dtheta``. So the rotation columns are the
    spatial ones times ``R`` on the right, row ``i`` being ``(R^T (s_i x u_i))^T``."""
    J = leg_jacobian(geom, position_mm, rotation)  # spatial: rows [u_i^T, (s_i x u_i)^T]
    return torch.cat([J[..., :3], J[..., 3:] @ rotation], dim=-1)


def convergence_order(errors_mm: torch.Tensor) -> float:
    """The order ``p`` of ``e_{k+1} = C e_k^p`` from the last three errors of a sequence ``(K,)``,
    ``K >= 3``: ``p = log(e_K / e_{K-1}) / log(e_{K-1} / e_{K-2})``."""
    e = torch.as_tensor(errors_mm, dtype=torch.float64)
    return float(torch.log(e[-1] / e[-2]) / torch.log(e[-2] / e[-3]))


def redundant_fk(
    base_points_mm: torch.Tensor,
    top_points_mm: torch.Tensor,
    leg_lengths_mm: torch.Tensor,
    position_mm: torch.Tensor,
    rotation: torch.Tensor,
    max_iter: int = 100,
) -> tuple[torch.Tensor, torch.Tensor]:
    """Gauss-Newton FK of a platform with ``n >= 6`` legs (hinge points ``(n, 3)``, pivot at the base
    origin: ``c_i = R b_i + x``) from measured lengths ``(n,)`` and a start ``(3,), (3, 3)``: the
    pose minimising ``sum_i (||c_i - a_i|| - l_i)^2`` near the start, ``(position_mm, rotation)``.

    With more legs than unknowns the measured lengths are inconsistent (noise): no pose has zero
    residual, so Newton's ``J d = -r`` has no solution; Gauss-Newton solves the least-squares
    problem ``min |r + J d|`` (the normal equations ``J^T J d = -J^T r``) instead."""
    a, b, legs = base_points_mm, top_points_mm, leg_lengths_mm
    x, R = position_mm.clone(), rotation.clone()
    for _ in range(max_iter):
        arm = b @ R.T  # (n, 3): R b_i
        leg = arm + x - a
        length = torch.linalg.norm(leg, dim=-1)
        u = leg / length[:, None]
        J = torch.cat([u, torch.linalg.cross(arm, u, dim=-1)], dim=1)  # (n, 6), spatial increment
        step = torch.linalg.lstsq(J, -(length - legs)[:, None]).solution[:, 0]
        x, R = x + step[:3], so3_exp(step[3:]) @ R
        if float(step.abs().max()) < 1e-13 * (1.0 + float(x.abs().max())):
            break
    return x, R
