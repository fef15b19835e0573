"""Reference solutions for lesson 01 (geometry and quaternion inverse kinematics)."""

from __future__ import annotations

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
