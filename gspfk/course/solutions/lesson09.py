"""Reference solutions for lesson 09 (beyond the paper: the strong model, the hybrid solver, the
ambiguous corners)."""

from __future__ import annotations

import torch

from ...data import sample_poses
from ...geometry import GSPGeometry
from ...ik import inverse_kinematics
from ...rotations import geodesic_angle
from ...solver.fk import forward_kinematics

#: The 8 poses of ``sample_poses(100_000, seed 0)`` whose leg Jacobian has the largest condition
#: number (``tests/test_exercises_lesson09.py`` recomputes the list).
AMBIGUITY_CANDIDATES = (10261, 13131, 15620, 40587, 46402, 69512, 86444, 95901)


def ambiguous_poses() -> set[int]:
    """The indices among :data:`AMBIGUITY_CANDIDATES` whose six legs have a second solution inside
    the Table 1 box (``FKSolution.ambiguous``)."""
    geom = GSPGeometry.paper()
    poses = sample_poses(100_000, generator=torch.Generator().manual_seed(0))
    idx = torch.tensor(AMBIGUITY_CANDIDATES)
    legs = inverse_kinematics(geom, poses.position_mm[idx], poses.rotation[idx])
    sol = forward_kinematics(geom, legs)
    return {int(i) for i, a in zip(idx, sol.ambiguous, strict=True) if bool(a)}


def pick_branch(
    candidates_position_mm: torch.Tensor,
    candidates_rotation: torch.Tensor,
    previous_position_mm: torch.Tensor,
    previous_rotation: torch.Tensor,
    radius_mm: float,
) -> int:
    """The index of the candidate pose ``(M, 3), (M, 3, 3)`` nearest the previous pose in the
    distance ``|x - x_prev| + radius_mm * angle(R, R_prev)`` (angle in radians)."""
    moved_mm = torch.linalg.norm(candidates_position_mm - previous_position_mm, dim=-1)
    turned_rad = geodesic_angle(candidates_rotation, previous_rotation.expand_as(candidates_rotation))
    return int(torch.argmin(moved_mm + radius_mm * turned_rad))


def axis_error_quantile(predicted_position_mm: torch.Tensor, true_position_mm: torch.Tensor, q: float) -> float:
    """The ``q``-quantile (``0 <= q <= 1``) of the per-axis absolute position errors, all ``3 N``
    of them together (Table 3's convention), mm: ``(N, 3), (N, 3) -> float``."""
    err = (predicted_position_mm - true_position_mm).abs().flatten().double()
    return float(torch.quantile(err, q))
