"""How many assembly modes a pose's legs admit, across a slice of the workspace (no plotting here).

:func:`real_mode_count_map` puts the platform at every pose of a 2-D grid through a workspace box
(two of ``x, y, z, rx, ry, rz`` varied, the others held at ``base_pose``), computes the legs by IK
and counts, for each, the real FK solutions (certified by the homotopy of
:mod:`gspfk.modes.homotopy`) and those inside the box. Where the count in the box exceeds 1, the legs
do not determine the pose: the map shows where ambiguity lives (near the singular surface
``det J = 0``). Draw it with ``matplotlib.pyplot.pcolormesh(m.values_b, m.values_a, m.n_real)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch

from ..geometry import GSPGeometry
from ..ik import inverse_kinematics
from ..rotations import euler_to_matrix
from ..workspace import TABLE1_BOX, WorkspaceBox
from .assembly import assembly_modes

__all__ = ["AXES", "ModeCountMap", "real_mode_count_map"]

#: the six pose coordinates a map can vary (positions in mm, XYZ Euler angles in deg)
AXES = ("x", "y", "z", "rx", "ry", "rz")


@dataclass
class ModeCountMap:
    """The counts on a ``(n_a, n_b)`` grid.

    Attributes:
        axes: the two coordinates varied, e.g. ``("x", "rz")``.
        values_a: ``(n_a,)`` grid values of the first axis (mm for positions, deg for angles).
        values_b: ``(n_b,)`` grid values of the second axis.
        n_real: ``(n_a, n_b)`` int, real FK solutions of each grid pose's legs.
        n_in_box: ``(n_a, n_b)`` int, those inside the box (>= 1: the pose itself).
        complete: ``(n_a, n_b)`` bool, certified (every complex solution found).
    """

    axes: tuple[str, str]
    values_a: torch.Tensor
    values_b: torch.Tensor
    n_real: torch.Tensor
    n_in_box: torch.Tensor
    complete: torch.Tensor


def real_mode_count_map(
    geom: GSPGeometry,
    axes: tuple[str, str] = ("x", "rz"),
    n: tuple[int, int] = (21, 21),
    *,
    box: WorkspaceBox = TABLE1_BOX,
    base_pose: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
) -> ModeCountMap:
    """Real-mode counts over a 2-D slice of ``box``.

    Args:
        geom: the platform.
        axes: two distinct names from :data:`AXES`; each runs over the box's full range.
        n: grid points along each axis (each >= 2).
        box: the workspace box (ranges of the grid, and what ``n_in_box`` counts).
        base_pose: ``(x, y, z, rx, ry, rz)`` (mm, deg) of the coordinates not varied.

    Returns:
        :class:`ModeCountMap`.
    """
    if len(axes) != 2 or axes[0] == axes[1] or any(a not in AXES for a in axes):
        raise ValueError(f"axes must be two distinct names from {AXES}, got {axes!r}")
    if len(n) != 2 or not all(isinstance(k, int) and k >= 2 for k in n):
        raise ValueError(f"n must be two integers >= 2, got {n!r}")
    if len(base_pose) != 6 or not all(math.isfinite(float(v)) for v in base_pose):
        raise ValueError(f"base_pose must be 6 finite numbers (x, y, z mm; rx, ry, rz deg), got {base_pose!r}")
    ia, ib = AXES.index(axes[0]), AXES.index(axes[1])

    def grid(i, k):
        r = box.position_range_mm if i < 3 else box.angle_range_deg
        return torch.linspace(-r, r, k, dtype=torch.float64)

    va, vb = grid(ia, n[0]), grid(ib, n[1])
    pose = torch.tensor([float(v) for v in base_pose], dtype=torch.float64).repeat(n[0] * n[1], 1)
    A, Bv = torch.meshgrid(va, vb, indexing="ij")
    pose[:, ia], pose[:, ib] = A.reshape(-1), Bv.reshape(-1)
    x, R = pose[:, :3], euler_to_matrix(torch.deg2rad(pose[:, 3:]))
    g = geom.to(dtype=torch.float64, device="cpu")
    modes = assembly_modes(g, inverse_kinematics(g, x, R), box=box)
    shape = (n[0], n[1])
    n_real = torch.tensor([len(m) for m in modes]).reshape(shape)
    n_in = torch.tensor([int(m.in_box.sum()) for m in modes]).reshape(shape)
    complete = torch.tensor([m.complete for m in modes]).reshape(shape)
    return ModeCountMap((axes[0], axes[1]), va, vb, n_real, n_in, complete)
