"""Exercises of lesson 01: geometry and quaternion inverse kinematics (eqs. (1)-(4))."""

from __future__ import annotations

import torch

from ..geometry import GSPGeometry
from ..rotations import quaternion_to_matrix
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson01 as solutions

__all__ = ["check_leg_lengths"]


def _ik_cases(g: torch.Generator) -> list[Case]:
    geom = GSPGeometry.paper()
    cases = []
    for _ in range(5):
        x = (torch.rand(3, generator=g, dtype=torch.float64) - 0.5) * 100.0
        q = torch.randn(4, generator=g, dtype=torch.float64) * torch.tensor([0.1, 0.25, 0.25, 0.25]).double()
        q[0] += 1.0
        q = q * (0.5 + torch.rand((), generator=g, dtype=torch.float64))  # not unit: eq. (1) says S^3
        cases.append(Case((geom.base_points_mm.clone(), geom.top_points_mm.clone(), x, q)))
    return cases


def _unnormalised(a, b, x, q):
    R = quaternion_to_matrix(q / q.norm()) * q.norm() ** 2  # the textbook formula without 1/|q|^2
    return (b @ R.T + x - a).norm(dim=-1)


check_leg_lengths = register(
    Exercise(
        "leg_lengths",
        "leg lengths from a pose, eqs. (3)-(4)",
        solutions.leg_lengths,
        _ik_cases,
        compare=allclose(atol=1e-6),
        mistakes=[
            Mistake(
                "sign_error_eq4",
                "c_i = R b_i + x: the translation is added, not subtracted (eq. (4)).",
                lambda a, b, x, q: (b @ quaternion_to_matrix(q / q.norm()).T - x - a).norm(dim=-1),
            ),
            Mistake(
                "transposed_rotation",
                "you rotated by R^T: with column vectors c_i = R b_i, so rows of points multiply R^T.",
                lambda a, b, x, q: (b @ quaternion_to_matrix(q / q.norm()) + x - a).norm(dim=-1),
            ),
            Mistake(
                "unnormalised_quaternion",
                "normalise q first: eq. (1) puts q on the unit sphere, and the cases here are not unit.",
                _unnormalised,
            ),
            Mistake(
                "displacement_not_length",
                "eq. (3) asks for the length l_i; you returned the displacement l_i - l_i(home) of eq. (2).",
                lambda a, b, x, q: solutions.leg_lengths(a, b, x, q) - (b - a).norm(dim=-1),
            ),
        ],
        hint="build R(q) from the unit quaternion, place c_i = R b_i + x, then take ||c_i - a_i||.",
    )
)
