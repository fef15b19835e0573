"""Reference solutions for lesson 01 (geometry, poses and quaternion inverse kinematics)."""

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


def _frame(points: torch.Tensor) -> torch.Tensor:
    """An orthonormal frame (columns) built from the first three rows of ``points``."""
    e1 = points[1] - points[0]
    e1 = e1 / e1.norm()
    v = points[2] - points[0]
    e2 = v - (v @ e1) * e1  # Gram-Schmidt
    e2 = e2 / e2.norm()
    return torch.stack([e1, e2, torch.linalg.cross(e1, e2)], dim=-1)


def pose_from_hinge_points(
    top_points_mm: torch.Tensor, current_points_mm: torch.Tensor, pivot_mm: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """The pose ``(x, R)`` that moved the home top hinge points ``b_i`` to the measured ``c_i``
    for a platform turning about the pivot ``p``: ``c_i = R (b_i - p) + p + x``. Differences of
    points do not see ``x``, so two of them fix ``R`` (a frame built from the same three points
    before and after); then the centroids fix ``x``. Shapes ``(6, 3), (6, 3), (3,) -> ((3,), (3, 3))``."""
    R = _frame(current_points_mm) @ _frame(top_points_mm).T
    x = current_points_mm.mean(0) - pivot_mm - R @ (top_points_mm.mean(0) - pivot_mm)
    return x, R


def _elementary(axis: str, a: torch.Tensor) -> torch.Tensor:
    c, s, one, zero = a.cos(), a.sin(), torch.ones_like(a), torch.zeros_like(a)
    rows = {
        "x": [[one, zero, zero], [zero, c, -s], [zero, s, c]],
        "y": [[c, zero, s], [zero, one, zero], [-s, zero, c]],
        "z": [[c, -s, zero], [s, c, zero], [zero, zero, one]],
    }[axis]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


def ypr_deg_to_xyz_deg(ypr_deg: torch.Tensor) -> torch.Tensor:
    """Yaw-pitch-roll angles ``(yaw, pitch, roll)`` in degrees, ``R = Rz(yaw) Ry(pitch) Rx(roll)``,
    to gspfk's XYZ angles ``(r_x, r_y, r_z)`` in degrees of the same rotation, ``R = Rx Ry Rz``
    (read back from ``R[0, 2] = sin r_y``, ``R[1, 2] / R[2, 2]`` and ``R[0, 1] / R[0, 0]``).
    Shapes ``(..., 3) -> (..., 3)``."""
    yaw, pitch, roll = (ypr_deg * (math.pi / 180)).unbind(-1)
    R = _elementary("z", yaw) @ _elementary("y", pitch) @ _elementary("x", roll)
    rx = torch.atan2(-R[..., 1, 2], R[..., 2, 2])
    ry = torch.asin(R[..., 0, 2].clamp(-1.0, 1.0))
    rz = torch.atan2(-R[..., 0, 1], R[..., 0, 0])
    return torch.stack([rx, ry, rz], -1) * (180 / math.pi)
