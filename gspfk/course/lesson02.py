"""Exercises of lesson 02: differentiable kinematics (the leg Jacobian, FK gradients by the
implicit-function theorem, singularities)."""

from __future__ import annotations

import math

import torch

from ..data import sample_poses
from ..geometry import GSPGeometry
from ..ik import leg_jacobian
from ..rotations import euler_to_matrix
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson02 as solutions

__all__ = [
    "FAR_SIDE_CANDIDATES",
    "check_analytic_leg_jacobian",
    "check_far_side_poses",
    "check_fk_leg_gradient",
    "check_scaled_condition_number",
]


#: The poses of exercise 4, indices into ``gspfk.sample_poses(100_000, generator=...manual_seed(0))``.
FAR_SIDE_CANDIDATES = solutions.FAR_SIDE_CANDIDATES


# ---------------------------------------------------------------------------- the leg Jacobian
def _jacobian_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for pivot in ("base", "platform", "base", "platform"):
        geom = GSPGeometry.paper(pivot=pivot)
        # hinge points a few cm off the drawing: an answer tuned to Table 2 does not pass by luck
        base = geom.base_points_mm + 30.0 * torch.randn(6, 3, generator=g, dtype=torch.float64)
        top = geom.top_points_mm + 30.0 * torch.randn(6, 3, generator=g, dtype=torch.float64)
        x = (2 * torch.rand(3, generator=g, dtype=torch.float64) - 1) * 50.0
        e = (2 * torch.rand(3, generator=g, dtype=torch.float64) - 1) * math.radians(30.0)
        cases.append(Case((base, top, geom.pivot_mm.clone(), x, euler_to_matrix(e))))
    return cases


def _vectors(a, b, p, x, R):
    arm = (b - p) @ R.T
    leg = arm + p + x - a
    return arm, leg / leg.norm(dim=-1, keepdim=True)


def _rows(a, b, p, x, R, rot_part):
    arm, u = _vectors(a, b, p, x, R)
    return torch.cat([u, rot_part(arm, u, b - p, R)], dim=-1)


check_analytic_leg_jacobian = register(
    Exercise(
        "analytic_leg_jacobian",
        "the analytic leg Jacobian d l / d(dx, dw)",
        solutions.analytic_leg_jacobian,
        _jacobian_cases,
        compare=allclose(atol=1e-8),
        mistakes=[
            Mistake(
                "transposed_jacobian",
                "row i must be the gradient of leg i (rows: legs, columns: dx then dw); you returned J^T.",
                lambda *c: solutions.analytic_leg_jacobian(*c).T,
            ),
            Mistake(
                "body_rotation_increment",
                "that is the body increment R <- R exp([dw]x); gspfk's is spatial, R <- exp([dw]x) R, "
                "so the arm is r_i = R (b_i - p), rotated, not b_i - p with u_i turned back.",
                lambda *c: _rows(*c, lambda arm, u, bp, R: torch.linalg.cross(bp, u @ R, dim=-1)),
            ),
            Mistake(
                "arm_not_rotated",
                "the arm of the rotation column is r_i = R (b_i - p): you left out R.",
                lambda *c: _rows(*c, lambda arm, u, bp, R: torch.linalg.cross(bp, u, dim=-1)),
            ),
            Mistake(
                "cross_product_sign",
                "d l_i = u_i . (dw x r_i) = (r_i x u_i) . dw: the cross product is r_i x u_i, not u_i x r_i.",
                lambda *c: _rows(*c, lambda arm, u, bp, R: torch.linalg.cross(u, arm, dim=-1)),
            ),
            Mistake(
                "pivot_ignored",
                "the platform turns about the pivot p: the arm is R (b_i - p), not R b_i (the cases "
                "include the platform pivot).",
                lambda a, b, p, x, R: solutions.analytic_leg_jacobian(a, b, torch.zeros_like(p), x, R),
            ),
            Mistake(
                "not_normalised",
                "u_i is the unit leg vector: divide c_i - a_i by the leg length.",
                lambda a, b, p, x, R: (lambda arm, leg: torch.cat([leg, torch.linalg.cross(arm, leg, dim=-1)], -1))(
                    (b - p) @ R.T, (b - p) @ R.T + p + x - a
                ),
            ),
        ],
        hint="differentiate l_i = |c_i - a_i| with dc_i = dx + dw x r_i; row i is [u_i^T, (r_i x u_i)^T].",
    )
)


# ---------------------------------------------------------------------------- FK gradient by the IFT
def _gradient_cases(g: torch.Generator) -> list[Case]:
    geom = GSPGeometry.paper()
    poses = sample_poses(9, generator=g)
    J = leg_jacobian(geom, poses.position_mm, poses.rotation)
    grad = torch.randn(9, 6, generator=g, dtype=torch.float64)
    return [Case((J[:8], grad[:8])), Case((J[8], grad[8]))]


def _apply(M, v):
    return (M @ v.unsqueeze(-1)).squeeze(-1)


check_fk_leg_gradient = register(
    Exercise(
        "fk_leg_gradient",
        "back-propagating a pose gradient through FK (implicit-function theorem)",
        solutions.fk_leg_gradient,
        _gradient_cases,
        compare=allclose(atol=1e-9, rtol=1e-7),
        mistakes=[
            Mistake(
                "inverse_not_transposed",
                "d pose / d l = J^{-1}, and a gradient goes through the transpose: dL/dl = J^{-T} dL/dpose, "
                "not J^{-1} dL/dpose.",
                lambda J, v: _apply(torch.linalg.inv(J), v),
            ),
            Mistake(
                "transpose_instead_of_inverse",
                "J^T maps leg forces to platform wrenches; FK differentiates the inverse map: J^{-T}, not J^T.",
                lambda J, v: _apply(J.transpose(-1, -2), v),
            ),
            Mistake(
                "missing_inverse",
                "J is d l / d pose (the IK derivative); FK's derivative is its inverse.",
                lambda J, v: _apply(J, v),
            ),
            Mistake(
                "ift_sign",
                "F(pose, l) = IK(pose) - l: dF/dpose = J and dF/dl = -I, so d pose / d l = -J^{-1}(-I) = "
                "+J^{-1}; you kept one minus sign.",
                lambda J, v: -solutions.fk_leg_gradient(J, v),
            ),
        ],
        hint="solve J^T y = dL/dpose for y (torch.linalg.solve), batched over the leading shape.",
    )
)


# ---------------------------------------------------------------------------- the condition number
def _condition_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for pivot in ("base", "platform"):
        geom = GSPGeometry.paper(pivot=pivot)
        poses = sample_poses(6, generator=g)
        J = leg_jacobian(geom, poses.position_mm, poses.rotation)
        cases.append(Case((J, float(geom.platform_radius_mm))))
    return cases


def _scaled(J, radius_mm):
    s = torch.ones(6, dtype=J.dtype)
    s[3:] = radius_mm
    return J / s


check_scaled_condition_number = register(
    Exercise(
        "scaled_condition_number",
        "the scaled condition number of the leg Jacobian",
        solutions.scaled_condition_number,
        _condition_cases,
        compare=allclose(atol=1e-8, rtol=1e-7),
        mistakes=[
            Mistake(
                "unscaled",
                "the rotation columns are in mm per rad, the translation columns in mm per mm: divide the "
                "rotation columns by the radius before taking the condition number.",
                lambda J, r: torch.linalg.cond(J),
            ),
            Mistake(
                "scaled_the_wrong_way",
                "a rotation dw moves a point at radius r by r dw mm: the scaled variable is r dw, so the "
                "rotation columns are divided by r, not multiplied.",
                lambda J, r: torch.linalg.cond(_scaled(J, 1.0 / r)),
            ),
            Mistake(
                "squared",
                "cond(J^T J) = cond(J)^2: take the condition number of the scaled J itself.",
                lambda J, r: torch.linalg.cond(_scaled(J, r)) ** 2,
            ),
            Mistake(
                "frobenius_norm",
                "use the 2-norm condition number sigma_max / sigma_min (torch.linalg.cond's default), "
                "not the Frobenius one.",
                lambda J, r: torch.linalg.cond(_scaled(J, r), "fro"),
            ),
        ],
        hint="cond = sigma_max / sigma_min of J diag(1, 1, 1, 1/r, 1/r, 1/r).",
    )
)


# ---------------------------------------------------------------------------- across det J = 0
def _far_side_by(key, k=None):
    """A wrong answer: the ``k`` candidates that rank first by ``key`` (|det| or condition)."""

    def wrong():
        geom = GSPGeometry.paper()
        poses = sample_poses(100_000, generator=torch.Generator().manual_seed(0))
        idx = torch.tensor(solutions.FAR_SIDE_CANDIDATES)
        J = leg_jacobian(geom, poses.position_mm[idx], poses.rotation[idx])
        n = len(solutions.far_side_poses()) if k is None else k
        return set(torch.argsort(key(J))[:n].tolist())

    return wrong


check_far_side_poses = register(
    Exercise(
        "far_side_poses",
        "which poses lie across the singular surface det J = 0 from home",
        solutions.far_side_poses,
        kind="value",
        compare=allclose(),
        mistakes=[
            Mistake(
                "smallest_abs_det",
                "a small |det J| says a pose is near the singular surface, not on which side: compare the "
                "sign of det J with its sign at home.",
                _far_side_by(lambda J: torch.linalg.det(J).abs()),
            ),
            Mistake(
                "only_the_most_singular",
                "more than one candidate lies across the surface: test the sign of det J for every pose.",
                _far_side_by(lambda J: torch.linalg.det(J).abs(), k=1),
            ),
            Mistake(
                "home_side",
                "you listed the poses on home's side; the question asks for the others (the sign of det J "
                "opposite to its sign at home).",
                lambda: set(range(len(solutions.FAR_SIDE_CANDIDATES))) - solutions.far_side_poses(),
            ),
        ],
        hint="a set of positions 0..7 in FAR_SIDE_CANDIDATES: those whose det J has the opposite sign from home.",
    )
)
