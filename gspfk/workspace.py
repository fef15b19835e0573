"""The workspace box of Table 1 and membership tests: the one home of Table 1 in the package.

A pose is inside the box when ``|x|, |y|, |z| <= position_range_mm`` and its XYZ Euler angles
(``R = Rx Ry Rz``, see :mod:`gspfk.rotations`) satisfy ``|rx|, |ry|, |rz| <= angle_range_deg``.
:data:`TABLE1_BOX` is the paper's (+-50 mm, +-30 deg); :func:`gspfk.data.sample_poses` draws from
such a box and :func:`gspfk.modes.assembly.assembly_modes` and ``FKSolution.ambiguous`` ask whether
another solution lies in one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

__all__ = ["TABLE1_ANGLE_RANGE_DEG", "TABLE1_BOX", "TABLE1_POSITION_RANGE_MM", "WorkspaceBox"]

#: Half-width of the Table 1 box in x, y and z, mm (each uniform in +-50 mm in the paper).
TABLE1_POSITION_RANGE_MM = 50.0
#: Half-width of the Table 1 box in rx, ry and rz (Euler XYZ), deg (+-30 deg in the paper).
TABLE1_ANGLE_RANGE_DEG = 30.0


@dataclass(frozen=True)
class WorkspaceBox:
    """An axis-aligned box in (x, y, z, rx, ry, rz) about the home pose.

    Attributes:
        position_range_mm: half-width of the box in x, y and z, mm.
        angle_range_deg: half-width in each XYZ Euler angle, deg.
    """

    position_range_mm: float = TABLE1_POSITION_RANGE_MM
    angle_range_deg: float = TABLE1_ANGLE_RANGE_DEG

    def __post_init__(self) -> None:
        if not (0 < self.position_range_mm < math.inf and 0 < self.angle_range_deg < 90):
            raise ValueError(
                "a workspace box needs position_range_mm > 0 and 0 < angle_range_deg < 90 (Euler XYZ is "
                f"unique there), got {self.position_range_mm}, {self.angle_range_deg}"
            )

    def contains(self, position_mm: torch.Tensor, rotation: torch.Tensor, *, slack: float = 1e-9) -> torch.Tensor:
        """Which poses lie inside the box.

        Args:
            position_mm: ``(..., 3)``.
            rotation: ``(..., 3, 3)``.
            slack: relative tolerance on the box edges (a pose sampled on the edge counts as inside).

        Returns:
            ``(...)`` bool.
        """
        R = rotation.double()
        # R = Rx Ry Rz: R[0, 2] = sin ry, and rx, rz from the last column and the first row (as
        # gspfk.rotations.matrix_to_euler, written out: this runs on every FK result)
        lim = math.radians(self.angle_range_deg) * (1 + slack)
        ry = torch.asin(R[..., 0, 2].clamp(-1.0, 1.0))
        rx = torch.atan2(-R[..., 1, 2], R[..., 2, 2])
        rz = torch.atan2(-R[..., 0, 1], R[..., 0, 0])
        ok_rot = (ry.abs() <= lim) & (rx.abs() <= lim) & (rz.abs() <= lim)
        ok_pos = (position_mm.double().abs() <= self.position_range_mm * (1 + slack)).all(-1)
        return ok_pos & ok_rot

    def contains_one(self, position_mm, rotation, *, slack: float = 1e-9) -> bool:
        """:meth:`contains` for one pose given as NumPy arrays or sequences (``(3,)``, ``(3, 3)``),
        in plain Python: the single-pose FK path cannot afford tensor dispatch."""
        R = rotation
        lim = math.radians(self.angle_range_deg) * (1 + slack)
        angles = (math.atan2(-R[1][2], R[2][2]), math.asin(max(-1.0, min(1.0, R[0][2]))), math.atan2(-R[0][1], R[0][0]))
        inside = max(abs(float(v)) for v in position_mm) <= self.position_range_mm * (1 + slack)
        return inside and max(map(abs, angles)) <= lim


#: The box of the paper's Table 1 (:data:`TABLE1_POSITION_RANGE_MM`, :data:`TABLE1_ANGLE_RANGE_DEG`).
TABLE1_BOX = WorkspaceBox(TABLE1_POSITION_RANGE_MM, TABLE1_ANGLE_RANGE_DEG)
