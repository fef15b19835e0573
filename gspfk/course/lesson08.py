"""Exercises of lesson 08: Newton-Raphson refinement of forward kinematics (one step on SO(3),
an Armijo line search, the order of convergence)."""

from __future__ import annotations

import math

import torch

from ..data import sample_poses
from ..geometry import GSPGeometry
from ..ik import inverse_kinematics, leg_jacobian
from ..rotations import skew, so3_exp
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson08 as solutions

__all__ = ["check_convergence_order", "check_line_search_step", "check_newton_step"]


def _random_rotation_vector(g: torch.Generator, lo_rad: float, hi_rad: float) -> torch.Tensor:
    w = torch.randn(3, generator=g, dtype=torch.float64)
    return w / w.norm() * (lo_rad + (hi_rad - lo_rad) * torch.rand((), generator=g, dtype=torch.float64))


def _pose_and_start(g: torch.Generator, geom: GSPGeometry, spread_mm: float, lo_rad: float, hi_rad: float):
    p = sample_poses(1, generator=g)
    x, R = p.position_mm[0], p.rotation[0]
    legs = inverse_kinematics(geom, x, R)
    x0 = x + spread_mm * torch.randn(3, generator=g, dtype=torch.float64)
    R0 = so3_exp(_random_rotation_vector(g, lo_rad, hi_rad)) @ R
    return legs, x0, R0


# ---------------------------------------------------------------------------- exercise 1
def _step_cases(g: torch.Generator) -> list[Case]:
    geom = GSPGeometry.paper()
    return [Case((geom, *_pose_and_start(g, geom, 10.0, 0.02, 0.15))) for _ in range(5)]


def _newton_direction(geom, legs, x, R, transpose=False, sign=-1.0):
    r = inverse_kinematics(geom, x, R) - legs
    J = leg_jacobian(geom, x, R)
    return torch.linalg.solve(J.T if transpose else J, sign * r)


def _transposed(geom, legs, x, R):
    d = _newton_direction(geom, legs, x, R, transpose=True)
    return x + d[:3], so3_exp(d[3:]) @ R


def _additive(geom, legs, x, R):
    d = _newton_direction(geom, legs, x, R)
    return x + d[:3], R + skew(d[3:])


def _residual_sign(geom, legs, x, R):
    d = _newton_direction(geom, legs, x, R, sign=1.0)
    return x + d[:3], so3_exp(d[3:]) @ R


def _right_multiplied(geom, legs, x, R):
    d = _newton_direction(geom, legs, x, R)
    return x + d[:3], R @ so3_exp(d[3:])


check_newton_step = register(
    Exercise(
        "newton_step",
        "one Newton step on the six leg residuals, with the SO(3) update",
        solutions.newton_step,
        _step_cases,
        compare=allclose(atol=1e-8, rtol=0.0),
        mistakes=[
            Mistake(
                "transposed_jacobian",
                "you solved with J^T: the linearisation is r(pose + d) = r + J d, rows of J are legs.",
                _transposed,
            ),
            Mistake(
                "additive_rotation",
                "R + [dw]x is not a rotation: update on SO(3), R <- exp([dw]x) R (gspfk.rotations.so3_exp).",
                _additive,
            ),
            Mistake(
                "residual_sign",
                "the step solves J d = -r with r = IK(pose) - l: you walked uphill (J d = +r).",
                _residual_sign,
            ),
            Mistake(
                "right_multiplied_update",
                "gspfk's Jacobian is for a spatial increment, R <- exp([dw]x) R (on the left), not R exp([dw]x).",
                _right_multiplied,
            ),
        ],
        hint="r = IK(x, R) - l, J = gspfk.leg_jacobian(geom, x, R), d = solve(J, -r), then "
        "x + d[:3] and so3_exp(d[3:]) @ R.",
    )
)


# ---------------------------------------------------------------------------- exercise 2
def _first_alpha(geom, legs, x, R, c, accept) -> float:
    r = inverse_kinematics(geom, x, R) - legs
    f0 = 0.5 * float(r @ r)
    d = torch.linalg.solve(leg_jacobian(geom, x, R), -r)
    alpha = 1.0
    for _ in range(21):
        rn = inverse_kinematics(geom, x + alpha * d[:3], so3_exp(alpha * d[3:]) @ R) - legs
        f = 0.5 * float(rn @ rn)
        if math.isfinite(f) and accept(f, f0, alpha, c):
            return alpha
        alpha *= 0.5
    return 0.0


def _armijo(f, f0, alpha, c):
    return f <= (1.0 - 2.0 * c * alpha) * f0


def _any_decrease(f, f0, alpha, c):
    return f < f0


def _line_search_cases(g: torch.Generator) -> list[Case]:
    """Hard starts (40-80 deg and ~150 mm off, where a full Newton step overshoots), one start
    where the strict constant c = 0.4 rejects a step that merely decreases f, and one easy start."""
    geom = GSPGeometry.paper()
    wanted = [("overshoot", 1e-4), ("strict", 0.4), ("overshoot", 0.25), ("easy", 1e-4), ("overshoot", 1e-4)]
    cases = []
    for kind, c in wanted:
        for _ in range(200):
            if kind == "easy":
                legs, x0, R0 = _pose_and_start(g, geom, 5.0, 0.02, 0.1)
            else:
                legs, x0, R0 = _pose_and_start(g, geom, 150.0, 0.7, 1.4)
            a = _first_alpha(geom, legs, x0, R0, c, _armijo)
            if kind == "easy" and a == 1.0:
                break
            if kind == "overshoot" and 0.0 < a < 1.0:
                break
            if kind == "strict" and 0.0 < a < _first_alpha(geom, legs, x0, R0, c, _any_decrease) < 1.0:
                break
        cases.append(Case((geom, legs, x0, R0), {"c": c}))
    return cases


def _every_step(geom, legs, x, R, c=1e-4):
    return solutions.newton_step(geom, legs, x, R)


def _simple_decrease(geom, legs, x, R, c=1e-4):
    a = _first_alpha(geom, legs, x, R, c, _any_decrease)
    if a == 0.0:
        return x, R
    d = _newton_direction(geom, legs, x, R)
    return x + a * d[:3], so3_exp(a * d[3:]) @ R


check_line_search_step = register(
    Exercise(
        "line_search_step",
        "a Newton step with Armijo backtracking (sufficient decrease of the squared residual)",
        solutions.line_search_step,
        _line_search_cases,
        compare=allclose(atol=1e-8, rtol=0.0),
        mistakes=[
            Mistake(
                "no_sufficient_decrease",
                "any decrease is not enough: accept alpha only if f(alpha) <= (1 - 2 c alpha) f(0), and use c.",
                _simple_decrease,
            ),
            Mistake(
                "accepts_every_step",
                "you always took the full step: from a start far off, check f(alpha) and halve alpha until "
                "the sufficient-decrease test holds.",
                _every_step,
            ),
        ],
        hint="f = |r|^2 / 2; the Newton direction d solves J d = -r; try alpha = 1, 1/2, ... (at most "
        "21 tries) with x + alpha d[:3], so3_exp(alpha d[3:]) @ R; return the start if none passes.",
    )
)


# ---------------------------------------------------------------------------- exercise 3
def _order_cases(g: torch.Generator) -> list[Case]:
    """Error sequences ``e_{k+1} = C e_k^p`` (p in 1..3; linear ones with a rate), whose first
    errors follow another law (pre-asymptotic), so the last three are what decides."""
    cases = []
    for p in (2.0, 1.0, 1.5, 3.0, 2.0):
        e = [float(10 ** (1 + torch.rand((), generator=g)))]
        for _ in range(2):  # the pre-asymptotic phase: slow, linear
            e.append(e[-1] * 0.6)
        C = 0.3 if p == 1.0 else float(0.05 + 0.2 * torch.rand((), generator=g)) / e[-1] ** (p - 1) * 0.5
        for _ in range(3):
            e.append(C * e[-1] ** p)
        cases.append(Case((torch.tensor(e, dtype=torch.float64),)))
    return cases


def _rate(errors_mm):
    e = torch.as_tensor(errors_mm, dtype=torch.float64)
    return float(e[-1] / e[-2])


def _inverted(errors_mm):
    return 1.0 / solutions.convergence_order(errors_mm)


def _first_three(errors_mm):
    return solutions.convergence_order(torch.as_tensor(errors_mm)[:3])


check_convergence_order = register(
    Exercise(
        "convergence_order",
        "the order of convergence from the last three errors",
        solutions.convergence_order,
        _order_cases,
        compare=allclose(atol=1e-6, rtol=1e-6),
        mistakes=[
            Mistake(
                "inverted_ratio",
                "upside down: p = log(e_K / e_(K-1)) / log(e_(K-1) / e_(K-2)), newest ratio on top.",
                _inverted,
            ),
            Mistake(
                "rate_not_order",
                "e_K / e_(K-1) is the rate of a linear method, not the order p of e_(k+1) = C e_k^p.",
                _rate,
            ),
            Mistake(
                "first_three_errors",
                "use the LAST three errors: the first ones are far from the root, before the asymptotic law.",
                _first_three,
            ),
        ],
        hint="take logs of e_(k+1) = C e_k^p for two consecutive k and subtract to remove C.",
    )
)
