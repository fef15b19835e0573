"""Exercises of lesson 02: differentiable kinematics.

Exercise 1 is a warm-up (a pose gradient back through FK by the implicit-function theorem);
exercises 2 and 3 are problems: the leg Jacobian in the rates of the XYZ angles, and FK by
Gauss-Newton from more than six measured lengths; exercise 4 applies the sign of det J.
"""

from __future__ import annotations

import math

import torch

from ..data import sample_poses
from ..geometry import GSPGeometry
from ..ik import leg_jacobian
from ..rotations import euler_to_matrix
from ..solver.fk import forward_kinematics
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson02 as solutions

__all__ = [
    "FAR_SIDE_CANDIDATES",
    "check_euler_rate_jacobian",
    "check_far_side_poses",
    "check_fk_leg_gradient",
    "check_gauss_newton_fk",
]


#: The poses of exercise 4, indices into ``gspfk.sample_poses(100_000, generator=...manual_seed(0))``.
FAR_SIDE_CANDIDATES = solutions.FAR_SIDE_CANDIDATES


def _rand(g: torch.Generator, *shape: int, half_width: float = 1.0) -> torch.Tensor:
    return (2 * torch.rand(*shape, generator=g, dtype=torch.float64) - 1) * half_width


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
        "warm-up: back-propagating a pose gradient through FK (implicit-function theorem)",
        solutions.fk_leg_gradient,
        _gradient_cases,
        compare=allclose(atol=1e-9, rtol=1e-7),
        mistakes=[
            Mistake(
                "inverse_not_transposed",
                "you applied d pose / d l itself; a gradient travels through the transpose of a Jacobian "
                "(the vector-Jacobian product of the IFT section).",
                lambda J, v: _apply(torch.linalg.inv(J), v),
                recipe="dL/dl = (d pose / d l)^T dL/dpose = J^{-T} dL/dpose.",
            ),
            Mistake(
                "transpose_instead_of_inverse",
                "J^T maps leg forces to wrenches (statics); FK is the inverse map of IK: reread the IFT section.",
                lambda J, v: _apply(J.transpose(-1, -2), v),
                recipe="solve J^T y = dL/dpose for y.",
            ),
            Mistake(
                "missing_inverse",
                "J is the derivative of IK, d l / d pose; FK's derivative is that of the inverse map.",
                lambda J, v: _apply(J, v),
            ),
            Mistake(
                "ift_sign",
                "one sign is off: redo the chain rule on F(p(l), l) = IK(p(l)) - l = 0 in the IFT section.",
                lambda J, v: -solutions.fk_leg_gradient(J, v),
                recipe="dF/dp = J, dF/dl = -I, so dp/dl = +J^{-1} and dL/dl = +J^{-T} dL/dpose.",
            ),
        ],
        idea="reread the IFT section: FK's derivative comes from IK's, and a gradient is a vector-Jacobian product.",
        recipe="solve J^T y = dL/dpose for y (torch.linalg.solve on J.transpose(-1, -2)), batched.",
    )
)


# ---------------------------------------------------------------------------- 2. Euler-rate Jacobian
def _geometry_cases(g: torch.Generator, n: int):
    for k in range(n):
        geom = GSPGeometry.paper(pivot=("base", "platform")[k % 2])
        # hinge points a few cm off the drawing: an answer tuned to Table 2 does not pass by luck
        base = geom.base_points_mm + 30.0 * torch.randn(6, 3, generator=g, dtype=torch.float64)
        top = geom.top_points_mm + 30.0 * torch.randn(6, 3, generator=g, dtype=torch.float64)
        pivot = geom.pivot_mm.clone() if k < 2 else top.mean(0) + _rand(g, 3, half_width=300.0)
        yield base, top, pivot


def _euler_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for base, top, pivot in _geometry_cases(g, 4):
        x, e = _rand(g, 3, half_width=50.0), _rand(g, 3, half_width=math.radians(30.0))
        cases.append(Case((base, top, pivot, x, e)))
    return cases


def leg_jacobian_call(base_points_mm, top_points_mm, pivot_mm, position_mm, euler_rad):
    """The one-line package call: the spatial Jacobian of the same pose."""
    return leg_jacobian(GSPGeometry(base_points_mm, top_points_mm, pivot_mm), position_mm, euler_to_matrix(euler_rad))


def _with_rate_map(a, b, p, x, e, columns):
    J = leg_jacobian_call(a, b, p, x, e)
    Rx, Ry, Rz = (euler_to_matrix(e * torch.eye(3, dtype=e.dtype)[k]) for k in range(3))
    E = torch.stack(columns(Rx, Ry, Rz), dim=-1)
    return torch.cat([J[:, :3], J[:, 3:] @ E], dim=-1)


_EX = torch.eye(3, dtype=torch.float64)

check_euler_rate_jacobian = register(
    Exercise(
        "euler_rate_jacobian",
        "the leg Jacobian in the rates of the XYZ angles",
        solutions.euler_rate_jacobian,
        _euler_cases,
        compare=allclose(atol=1e-8),
        mistakes=[
            Mistake(
                "spatial_jacobian",
                "that is the Jacobian for the spatial increment dw of the lesson (what gspfk.leg_jacobian "
                "returns): an angle rate is not an angular velocity. Reread the section on increments.",
                leg_jacobian_call,
                recipe="find E(r) with w = E(r) r' (the angular velocity of R(t) = Rx Ry Rz), then J_e = J diag(I, E).",
            ),
            Mistake(
                "body_rate_map",
                "your rate map gives the angular velocity in the platform's frame (body), but J's rotation "
                "columns are spatial: reread the two increments at the start of the lesson.",
                lambda *c: _with_rate_map(*c, lambda Rx, Ry, Rz: [(Ry @ Rz).T @ _EX[0], Rz.T @ _EX[1], _EX[2]]),
                recipe="spatial: w = r_x' e_x + r_y' Rx e_y + r_z' Rx Ry e_z; the body version is R^T times that.",
            ),
            Mistake(
                "reversed_order",
                "your rate map belongs to R = Rz Ry Rx, the product in the other order: Table 1's angles compose "
                "as R = Rx Ry Rz (reread the Euler convention of lesson 01), and each axis is moved only by the "
                "rotations to its left.",
                lambda *c: _with_rate_map(*c, lambda Rx, Ry, Rz: [Rz @ Ry @ _EX[0], Rz @ _EX[1], _EX[2]]),
                recipe="differentiate R(t) = Rx(t) Ry(t) Rz(t) by the product rule: E = [e_x, Rx e_y, Rx Ry e_z].",
            ),
            Mistake(
                "transposed_rate_map",
                "your rate map is transposed: w = E r' needs E's columns to be the turning axes.",
                lambda *c: _with_rate_map(
                    *c, lambda Rx, Ry, Rz: list(torch.stack([_EX[0], Rx @ _EX[1], Rx @ Ry @ _EX[2]]).unbind(-1))
                ),
            ),
        ],
        forbidden=(leg_jacobian_call,),
        idea="the chain rule: d l / d r = (d l / d(x, w)) (d(x, w) / d r). The first factor is the lesson's J; "
        "the second asks how fast R = Rx Ry Rz turns when one angle changes.",
        recipe="w = r_x' e_x + r_y' Rx e_y + r_z' Rx Ry e_z, so E = [e_x, Rx e_y, Rx Ry e_z] (columns) and "
        "J_e = [J[:, :3], J[:, 3:] @ E].",
    )
)


# ---------------------------------------------------------------------------- 3. Gauss-Newton FK, m legs
def _gn_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for k, (base6, top6, pivot) in enumerate(_geometry_cases(g, 4)):
        m = 7 + k % 4  # 7..10 measured lengths
        angle = 2 * math.pi * torch.rand(m - 6, generator=g, dtype=torch.float64)
        ring = torch.stack([angle.cos(), angle.sin(), torch.zeros_like(angle)], -1)
        base = torch.cat([base6, ring * (900 + 400 * torch.rand(m - 6, 1, generator=g, dtype=torch.float64))])
        top = torch.cat([top6, ring.roll(1, -1) * 500 + torch.tensor([0.0, 0.0, 800.0], dtype=torch.float64)])
        x, R = _rand(g, 3, half_width=40.0), euler_to_matrix(_rand(g, 3, half_width=math.radians(20.0)))
        legs = ((top - pivot) @ R.T + pivot + x - base).norm(dim=-1)
        noisy = legs + 0.05 * torch.randn(m, generator=g, dtype=torch.float64)  # encoder noise, mm
        cases.append(Case((base, top, pivot, noisy)))
    return cases


def forward_kinematics_call(base_points_mm, top_points_mm, pivot_mm, lengths_mm):
    """The one-line package call (six legs only)."""
    sol = forward_kinematics(GSPGeometry(base_points_mm, top_points_mm, pivot_mm), lengths_mm)
    return sol.position_mm, sol.rotation


def _first_six(a, b, p, lengths):
    return solutions.gauss_newton_fk(a[:6], b[:6], p, lengths[:6])


def _pose_close(got, want) -> str | None:
    why = allclose(atol=1e-6)(got[0] if isinstance(got, (tuple, list)) and len(got) == 2 else got, want[0])
    if why is None:
        why = allclose(atol=1e-9)(got[1], want[1])
        return None if why is None else f"rotation: {why}"
    return (
        f"position: {why}" if isinstance(got, (tuple, list)) and len(got) == 2 else "expected (position_mm, rotation)"
    )


check_gauss_newton_fk = register(
    Exercise(
        "gauss_newton_fk",
        "forward kinematics by Gauss-Newton from 7-10 measured lengths",
        solutions.gauss_newton_fk,
        _gn_cases,
        compare=_pose_close,
        mistakes=[
            Mistake(
                "first_six_only",
                "your pose fits the first six lengths exactly and ignores the others: with more equations than "
                "unknowns, no pose fits all of noisy lengths; ask for the least-squares fit.",
                _first_six,
                recipe="each step minimises ||r + J d||^2 over all m rows: solve J^T J d = -J^T r (or lstsq).",
            ),
            Mistake(
                "pivot_ignored",
                "your pose is right for a platform turning about the base origin: the cases use other pivots "
                "(reread the pivot in the Jacobian section).",
                lambda a, b, p, lengths: solutions.gauss_newton_fk(a, b, torch.zeros_like(p), lengths),
                recipe="use r_i = R (b_i - p) in the Jacobian and c_i = R (b_i - p) + p + x in the residual.",
            ),
            Mistake(
                "transposed_rotation",
                "your rotation is the transpose of the pose's: check how you update R and how you return it.",
                lambda *c: (lambda x, R: (x, R.T))(*solutions.gauss_newton_fk(*c)),
            ),
        ],
        forbidden=(forward_kinematics_call,),
        idea="Newton's method of this lesson with more rows than unknowns: linearise, and let each step fit the "
        "m linearised equations as well as possible.",
        recipe="from x = 0, R = I: r = lengths(x, R) - measured (m,); J (m, 6) with rows [u_i, r_i x u_i]; "
        "d = solve(J^T J, -J^T r); x += d[:3]; R = so3_exp(d[3:]) @ R; repeat until |d| < 1e-12.",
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
                "a small |det J| says a pose is near the singular surface, not on which side of it.",
                _far_side_by(lambda J: torch.linalg.det(J).abs()),
            ),
            Mistake(
                "only_the_most_singular",
                "more than one candidate lies across the surface: test every pose.",
                _far_side_by(lambda J: torch.linalg.det(J).abs(), k=1),
            ),
            Mistake(
                "home_side",
                "you listed the poses on home's side; the question asks for the others (the sign of det J "
                "opposite to its sign at home).",
                lambda: set(range(len(solutions.FAR_SIDE_CANDIDATES))) - solutions.far_side_poses(),
            ),
        ],
        idea="reread the section on singularities: which quantity tells the two sides of det J = 0 apart?",
        recipe="compute det J at home and at each candidate (gspfk.leg_jacobian); answer the positions 0..7 whose "
        "sign differs from home's.",
    )
)
