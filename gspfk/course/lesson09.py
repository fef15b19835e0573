"""Exercises of lesson 09: beyond the paper (which poses are ambiguous, keeping the branch along a
trajectory, the tail of the per-axis error)."""

from __future__ import annotations

import math

import torch

from ..data import sample_poses
from ..geometry import GSPGeometry
from ..ik import leg_jacobian
from ..rotations import geodesic_angle, so3_exp
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson09 as solutions

__all__ = ["AMBIGUITY_CANDIDATES", "check_ambiguous_poses", "check_axis_error_quantile", "check_pick_branch"]

AMBIGUITY_CANDIDATES = solutions.AMBIGUITY_CANDIDATES


# ---------------------------------------------------------------------------- exercise 1
def _largest_condition() -> set[int]:
    """The two candidates with the largest condition number of the leg Jacobian."""
    poses = sample_poses(100_000, generator=torch.Generator().manual_seed(0))
    idx = torch.tensor(AMBIGUITY_CANDIDATES)
    cond = torch.linalg.cond(leg_jacobian(GSPGeometry.paper(), poses.position_mm[idx], poses.rotation[idx]))
    return {int(i) for i in idx[cond.argsort(descending=True)[:2]]}


check_ambiguous_poses = register(
    Exercise(
        "ambiguous_poses",
        "which candidate poses have a second solution in the box",
        solutions.ambiguous_poses,
        kind="value",
        mistakes=[
            Mistake(
                "all_candidates",
                "a large condition number is not yet ambiguity: ask whether a second pose with the same "
                "legs lies inside the Table 1 box.",
                lambda: set(AMBIGUITY_CANDIDATES),
            ),
            Mistake(
                "largest_condition",
                "the largest condition numbers are not the answer: solve each pose's legs and look for a "
                "second in-box solution (FKSolution.ambiguous, or gspfk.assembly_modes and in_box).",
                _largest_condition,
            ),
        ],
        hint="solve FK for the candidates' legs and read FKSolution.ambiguous, or count the in-box "
        "assembly modes of each; answer a set of sample indices.",
    )
)


# ---------------------------------------------------------------------------- exercise 2
def _branch_cases(g: torch.Generator) -> list[Case]:
    """A previous pose, the true next pose (1 mm and 0.2 deg away) and decoys: one nearer in position
    but turned 3 deg, one not turned but 200 mm away, one turned 0.05 deg but 5 mm away, one far (a
    mirror-like mode)."""

    def rand(*shape):
        return torch.randn(*shape, generator=g, dtype=torch.float64)

    def unit(v):
        return v / v.norm()

    cases = []
    radius_mm = 650.0
    for _ in range(6):
        x_prev = 40.0 * (2 * torch.rand(3, generator=g, dtype=torch.float64) - 1)
        R_prev = so3_exp(0.4 * rand(3))
        xs = [
            x_prev + 1.0 * unit(rand(3)),  # the true next pose
            x_prev + 0.3 * unit(rand(3)),  # closest in position, but turned
            x_prev + 200.0 * unit(rand(3)),  # not turned at all, but 200 mm away
            x_prev + 5.0 * unit(rand(3)),  # turned 0.05 deg, 5 mm away
            x_prev + torch.tensor([30.0, -500.0, -1200.0], dtype=torch.float64),  # far away
        ]
        angles = [math.radians(0.2), math.radians(3.0), 0.0, math.radians(0.05), math.radians(60.0)]
        Rs = [so3_exp(a * unit(rand(3))) @ R_prev for a in angles]
        perm = torch.randperm(5, generator=g)
        X, R = torch.stack(xs)[perm], torch.stack(Rs)[perm]
        cases.append(Case((X, R, x_prev, R_prev, radius_mm)))
    return cases


def _position_only(X, R, x_prev, R_prev, radius_mm):
    return int(torch.argmin(torch.linalg.norm(X - x_prev, dim=-1)))


def _rotation_only(X, R, x_prev, R_prev, radius_mm):
    return int(torch.argmin(geodesic_angle(R, R_prev.expand_as(R))))


def _degrees(X, R, x_prev, R_prev, radius_mm):
    d = torch.linalg.norm(X - x_prev, dim=-1) + radius_mm * torch.rad2deg(geodesic_angle(R, R_prev.expand_as(R)))
    return int(torch.argmin(d))


def _farthest(X, R, x_prev, R_prev, radius_mm):
    d = torch.linalg.norm(X - x_prev, dim=-1) + radius_mm * geodesic_angle(R, R_prev.expand_as(R))
    return int(torch.argmax(d))


def _same_index(got, want) -> str | None:
    try:
        same = int(got) == int(want)
    except (TypeError, ValueError):
        return f"expected an index (int), got {type(got).__name__}"
    return None if same else f"you picked candidate {int(got)}, the nearest is candidate {int(want)}"


check_pick_branch = register(
    Exercise(
        "pick_branch",
        "keep the branch: the candidate pose nearest the previous one",
        solutions.pick_branch,
        _branch_cases,
        compare=_same_index,
        mistakes=[
            Mistake(
                "position_only",
                "the rotation counts too: a candidate 0.3 mm away but turned 3 deg is farther than one "
                "1 mm away and turned 0.2 deg (radius_mm times the angle in radians).",
                _position_only,
            ),
            Mistake(
                "rotation_only",
                "the position counts too: add |x - x_prev| (mm) to radius_mm times the angle.",
                _rotation_only,
            ),
            Mistake(
                "angle_in_degrees",
                "radius_mm times an angle in RADIANS is the arc a hinge point moves; degrees weigh the "
                "rotation 57x too much.",
                _degrees,
            ),
            Mistake("farthest", "argmin, not argmax: the nearest candidate keeps the branch.", _farthest),
        ],
        hint="distance = |x - x_prev| + radius_mm * geodesic_angle(R, R_prev); return the argmin as an int.",
    )
)


# ---------------------------------------------------------------------------- exercise 3
def _quantile_cases(g: torch.Generator) -> list[Case]:
    """Predictions with heavy-tailed per-axis errors (Student-t, a few gross outliers)."""
    cases = []
    for n, q in [(500, 0.999), (2000, 0.99), (333, 0.5), (1000, 0.9)]:
        truth = 50.0 * (2 * torch.rand(n, 3, generator=g, dtype=torch.float64) - 1)
        normal = torch.randn(n, 3, generator=g, dtype=torch.float64)
        chi = torch.randn(n, 3, 3, generator=g, dtype=torch.float64).pow(2).mean(-1).sqrt()
        err = 0.03 * normal / chi  # Student-t with 3 degrees of freedom: a heavy tail
        err[: max(1, n // 200), 0] += 5.0  # gross errors on one axis only
        cases.append(Case((truth + err, truth, q)))
    return cases


def _euclidean(pred, truth, q):
    return float(torch.quantile(torch.linalg.norm(pred - truth, dim=-1).double(), q))


def _max_axis(pred, truth, q):
    return float(torch.quantile((pred - truth).abs().amax(-1).double(), q))


def _signed(pred, truth, q):
    return float(torch.quantile((pred - truth).flatten().double(), q))


check_axis_error_quantile = register(
    Exercise(
        "axis_error_quantile",
        "a tail of the per-axis translation error (Table 3's convention)",
        solutions.axis_error_quantile,
        _quantile_cases,
        compare=allclose(atol=1e-9, rtol=1e-9),
        mistakes=[
            Mistake(
                "euclidean_error",
                "Table 3 counts per-axis errors |dx|, |dy|, |dz| (3 N values); the Euclidean norm is "
                "eq. (20)'s E-trans.",
                _euclidean,
            ),
            Mistake(
                "worst_axis_per_pose",
                "take all 3 N per-axis errors together, not the worst axis of each pose.",
                _max_axis,
            ),
            Mistake("signed_error", "use absolute errors: a tail is about size, not direction.", _signed),
        ],
        hint="(pred - true).abs().flatten(), then torch.quantile(..., q) with q a fraction (0.999).",
    )
)
