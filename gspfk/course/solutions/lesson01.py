"""Reference solutions for lesson 01 (geometry and quaternion inverse kinematics)."""

from __future__ import annotations

import math

import torch


def leg_lengths(
    base_points_mm: torch.Tensor, top_points_mm: torch.Tensor, position_mm: torch.Tensor, quaternion: torch.Tensor
) -> torch.Tensor:
    """Eqs. (3)-(4): ``l_i = || R(q) b_i + x - a_i ||`` with ``q`` a wxyz quaternion (normalised
    here, since eq. (1) puts q on the unit sphere S^3). Shapes ``(6, 3), (6, 3), (3,), (4,) -> (6,)``."""
    w, x, y, z = quaternion / quaternion.norm()
    R = torch.stack(
        [
            torch.stack([1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)]),
            torch.stack([2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)]),
            torch.stack([2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]),
        ]
    )
    c = top_points_mm @ R.T + position_mm  # eq. (4), every c_i at once (rows are points)
    return (c - base_points_mm).norm(dim=-1)  # eq. (3)


def wxyz_quaternion_to_matrix(quaternion: torch.Tensor) -> torch.Tensor:
    """``R(q)`` of a wxyz quaternion of any nonzero norm, ``(..., 4) -> (..., 3, 3)``: normalise,
    then the matrix of ``v -> q v q*`` (column vectors)."""
    q = quaternion / quaternion.norm(dim=-1, keepdim=True)
    w, x, y, z = q.unbind(-1)
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


def euler_xyz_deg_to_matrix(euler_deg: torch.Tensor) -> torch.Tensor:
    """``R = Rx(rx) Ry(ry) Rz(rz)`` from XYZ Euler angles in **degrees**, ``(..., 3) -> (..., 3, 3)``."""
    rx, ry, rz = (euler_deg * (math.pi / 180)).unbind(-1)
    one, zero = torch.ones_like(rx), torch.zeros_like(rx)

    def mat(rows):
        return torch.stack([torch.stack(r, -1) for r in rows], -2)

    Rx = mat([[one, zero, zero], [zero, rx.cos(), -rx.sin()], [zero, rx.sin(), rx.cos()]])
    Ry = mat([[ry.cos(), zero, ry.sin()], [zero, one, zero], [-ry.sin(), zero, ry.cos()]])
    Rz = mat([[rz.cos(), -rz.sin(), zero], [rz.sin(), rz.cos(), zero], [zero, zero, one]])
    return Rx @ Ry @ Rz


def hinge_points_about_pivot(
    top_points_mm: torch.Tensor, pivot_mm: torch.Tensor, position_mm: torch.Tensor, rotation: torch.Tensor
) -> torch.Tensor:
    """Top hinge points of a pose that rotates about the pivot ``p``: ``c_i = R (b_i - p) + p + x``,
    i.e. ``T = Trans(p + x) Rot(R) Trans(-p)`` applied to ``b_i``. Shapes ``(6, 3), (3,), (3,),
    (3, 3) -> (6, 3)``."""
    return (top_points_mm - pivot_mm) @ rotation.T + pivot_mm + position_mm
