"""Reference solutions for lesson 11 (one network, any platform: the derivative of FK in the hinge
points, the first-order correction of a blind prediction, the same machine in a moved frame,
prediction on a platform per pose)."""

from __future__ import annotations

import torch

from ...geometry import GSPGeometry
from ...ik import leg_jacobian, top_hinge_points
from ...rotations import so3_exp


def fk_hinge_sensitivity(geom: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor) -> torch.Tensor:
    """The derivative of the FK solution in the 36 hinge coordinates at fixed legs, at poses
    ``(N, 3)``, ``(N, 3, 3)`` of ``geom`` (pivot at the base origin): ``(N, 6, 36)``, rows the
    position (mm) then the spatial rotation (rad, ``R <- exp([dw]x) R``), columns A_1x, A_1y, A_1z,
    ..., A_6z, B_1x, ..., B_6z (mm). By the implicit-function theorem, ``dF/dP = -J^{-1} dl/dP`` with
    ``dl_i/da_i = -u_i`` and ``dl_i/db_i = R^T u_i`` (``u_i`` the unit vector of leg ``i``)."""
    c = top_hinge_points(geom, position_mm, rotation)  # (N, 6, 3)
    leg = c - geom.base_points_mm
    u = leg / torch.linalg.norm(leg, dim=-1, keepdim=True)
    n = len(position_mm)
    dl_dP = u.new_zeros(n, 6, 12, 3)
    legs = torch.arange(6)
    dl_dP[:, legs, legs] = -u  # base point a_i moves leg i only
    dl_dP[:, legs, legs + 6] = torch.einsum("nki,nij->nkj", u, rotation)  # u_i^T R, for b_i
    J = leg_jacobian(geom, position_mm, rotation)  # (N, 6, 6)
    return -torch.linalg.solve(J, dl_dP.reshape(n, 6, 36))


def first_order_correction(
    nominal: GSPGeometry, true: GSPGeometry, position_mm: torch.Tensor, rotation: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """A blind prediction ``(position_mm (N, 3), rotation (N, 3, 3))``, the pose on ``nominal``
    whose legs were measured on ``true``, corrected to first order in ``dP = true - nominal``: the
    legs ``l' = l(q_hat; P)`` are those of the true pose ``q`` on ``P + dP``; expanding
    ``l(q_hat + dq; P + dP) = l(q_hat; P)`` about ``(q_hat, P)`` gives ``J dq = -(dl/dP) dP``, that
    is ``dq = (dF/dP)(q_hat; P) dP``, applied as ``x_hat + dx`` and ``exp([dw]x) R_hat``."""
    dP = (true.points_mm - nominal.points_mm).reshape(36).to(position_mm.dtype)
    dq = fk_hinge_sensitivity(nominal, position_mm, rotation) @ dP  # (N, 6)
    return position_mm + dq[:, :3], so3_exp(dq[:, 3:]) @ rotation


def moved_description(
    features: torch.Tensor, position_mm: torch.Tensor, rotation: torch.Tensor, Q: torch.Tensor, t: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The same machine described in a base frame moved rigidly, ``p -> Q p + t`` for every hinge
    point (base and top): its 48 features ``(B, 48)`` and the pose ``(B, 3), (B, 3, 3)`` that puts
    its top where ``(position_mm, rotation)`` put the old one. The legs and the home legs are
    lengths, unchanged; the 36 coordinates move; ``R' = Q R Q^T`` and ``x' = Q x + t - R' t``."""
    coords = features[:, 12:].reshape(-1, 12, 3) @ Q.T + t
    moved = torch.cat([features[:, :12], coords.reshape(-1, 36)], dim=1)
    R2 = Q @ rotation @ Q.T
    x2 = position_mm @ Q.T + t - R2 @ t
    return moved, x2, R2


def predict_on_platforms(
    model,
    leg_lengths_mm: torch.Tensor,
    base_points_mm: torch.Tensor,
    top_points_mm: torch.Tensor,
    platform_index: torch.Tensor,
) -> tuple[torch.Tensor, torch.Tensor]:
    """A conditioned model's poses for legs ``(N, 6)`` measured on platforms ``(P, 6, 3)`` (base and
    top hinge points), pose ``n`` on platform ``platform_index[n]``: ``(position_mm (N, 3), rotation
    (N, 3, 3))``."""
    hinges = torch.cat([base_points_mm, top_points_mm], dim=1)[platform_index]  # (N, 12, 3)
    position_mm, rotation = model.predict(leg_lengths_mm, hinges)
    return position_mm, rotation
