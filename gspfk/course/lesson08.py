"""Exercises of lesson 08: Newton-Raphson refinement of forward kinematics (the Jacobian of a
body-frame increment, the order of convergence, Gauss-Newton with more legs than unknowns)."""

from __future__ import annotations

import math

import torch

from ..data import sample_poses
from ..geometry import GSPGeometry
from ..ik import leg_jacobian
from ..platforms.family import perturb_platform
from ..rotations import geodesic_angle, so3_exp
from ..solver.fk import forward_kinematics
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson08 as solutions

__all__ = ["check_body_leg_jacobian", "check_convergence_order", "check_redundant_fk"]


def _unit(g: torch.Generator, *shape) -> torch.Tensor:
    v = torch.randn(*shape, 3, generator=g, dtype=torch.float64)
    return v / v.norm(dim=-1, keepdim=True)


# ---------------------------------------------------------------------------- exercise 1
def _body_cases(g: torch.Generator) -> list[Case]:
    """Turned Table 1 poses of the paper's platform, and of a new design whose pivot is not the
    base origin (where the arm is ``R (b_i - p)``, not ``R b_i``)."""
    paper = GSPGeometry.paper()
    other = perturb_platform(paper, "design", g)
    pivot = torch.tensor([0.0, 0.0, 700.0], dtype=torch.float64) + 50.0 * _unit(g)
    other = GSPGeometry(other.base_points_mm, other.top_points_mm, pivot_mm=pivot)
    cases = []
    for geom, n in ((paper, 4), (other, 5)):
        s = sample_poses(n, generator=g)
        cases.append(Case((geom, s.position_mm, s.rotation)))
    return cases


def _rotation_columns(geom, x, R, rot):
    J = leg_jacobian(geom, x, R)
    return torch.cat([J[..., :3], rot(J[..., 3:], R)], dim=-1)


def _unrotated_leg(geom, x, R):
    # (b_i - p) x u_i with u_i still in the base frame
    J = leg_jacobian(geom, x, R)
    arm = (geom.top_points_mm - geom.pivot_mm).expand(J.shape[:-2] + (6, 3))
    return torch.cat([J[..., :3], torch.linalg.cross(arm, J[..., :3], dim=-1)], dim=-1)


check_body_leg_jacobian = register(
    Exercise(
        "body_leg_jacobian",
        "the leg Jacobian for a body-frame rotation increment R exp([dtheta]x)",
        solutions.body_leg_jacobian,
        _body_cases,
        compare=allclose(atol=1e-9, rtol=1e-9),
        mistakes=[
            Mistake(
                "transposed_rotation",
                "close: the rotation columns do change by a rotation, but not that one. Write the body "
                "increment as a spatial one: R exp([dtheta]x) = exp([w]x) R for which w?",
                lambda geom, x, R: _rotation_columns(geom, x, R, lambda Jw, R: Jw @ R.transpose(-1, -2)),
                recipe="R exp([dtheta]x) R^T = exp([R dtheta]x), so the spatial increment is w = R dtheta and "
                "dl = (s_i x u_i) . (R dtheta): multiply the spatial rotation columns by R on the right.",
            ),
            Mistake(
                "unrotated_leg",
                "(b_i - p) x u_i mixes frames: b_i - p is in the platform frame, u_i in the base frame. "
                "Reread the derivation of the rows in 'Linearising on SO(3)' and redo it for the body increment.",
                _unrotated_leg,
                recipe="the body increment moves the top hinge point by R (dtheta x (b_i - p)); its component "
                "along u_i is ((b_i - p) x R^T u_i) . dtheta: bring u_i into the platform frame first.",
            ),
            Mistake(
                "sign",
                "the rotation columns have the wrong sign: mind the order in the scalar triple product "
                "u . (w x s) = (s x u) . w.",
                lambda geom, x, R: _rotation_columns(geom, x, R, lambda Jw, R: -(Jw @ R)),
            ),
        ],
        idea="reread 'Linearising on SO(3)' (cell 5): the rows came from how far a top hinge point moves "
        "under the increment. Redo that for R <- R exp([dtheta]x); the Taylor test of cell 6 is a way to "
        "check your answer before you submit it.",
        recipe="the body increment moves the arm s_i = R (b_i - p) by R (dtheta x (b_i - p)) = (R dtheta) x s_i; "
        "project on u_i and use the triple product: row i is [u_i^T, (R^T (s_i x u_i))^T], i.e. the spatial "
        "Jacobian with its rotation columns multiplied by R on the right.",
        forbidden=(leg_jacobian,),
    )
)


# ---------------------------------------------------------------------------- exercise 2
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
        "the order of convergence from the last three errors (warm-up)",
        solutions.convergence_order,
        _order_cases,
        compare=allclose(atol=1e-6, rtol=1e-6),
        mistakes=[
            Mistake(
                "inverted_ratio",
                "upside down: which ratio holds the newest error?",
                _inverted,
                recipe="p = log(e_K / e_(K-1)) / log(e_(K-1) / e_(K-2)): the newest ratio on top.",
            ),
            Mistake(
                "rate_not_order",
                "e_K / e_(K-1) is the rate of a linear method, not the order p of e_(k+1) = C e_k^p.",
                _rate,
                recipe="take logs of e_(k+1) = C e_k^p at k = K-1 and k = K-2 and subtract: C drops out.",
            ),
            Mistake(
                "first_three_errors",
                "the first errors come from far from the root, before the asymptotic law holds: which "
                "three errors does the exercise ask for?",
                _first_three,
                recipe="use e[-3], e[-2], e[-1].",
            ),
        ],
        idea="reread 'Quadratic convergence': take logs of e_(k+1) = C e_k^p for two consecutive k.",
        recipe="log e_(k+1) - log e_k = p (log e_k - log e_(k-1)) once C cancels: divide the two log-ratios "
        "of the last three errors.",
    )
)


# ---------------------------------------------------------------------------- exercise 3
def _redundant_platform(g: torch.Generator, n: int) -> tuple[torch.Tensor, torch.Tensor]:
    """``n`` base hinge points near a 1 m ring in z = 0 and ``n`` top points near a 0.6 m ring at
    800 mm, each a little off its plane (a generic platform, not a hexagon)."""

    def ring(radius_mm, height_mm, spread_mm):
        phase = 2 * math.pi * torch.rand((), generator=g, dtype=torch.float64)
        angle = phase + 2 * math.pi * (torch.arange(n, dtype=torch.float64) + 0.3 * torch.rand(n, generator=g)) / n
        r = radius_mm * (1 + 0.1 * torch.rand(n, generator=g, dtype=torch.float64))
        z = height_mm + spread_mm * torch.randn(n, generator=g, dtype=torch.float64)
        return torch.stack([r * angle.cos(), r * angle.sin(), z], dim=-1)

    return ring(1000.0, 0.0, 10.0), ring(600.0, 800.0, 10.0)


def _redundant_cases(g: torch.Generator) -> list[Case]:
    """Platforms with 7 to 10 legs, lengths measured with 0.05 mm noise (one case exact), starts a
    few mm and degrees off the true pose."""
    cases = []
    for n, noise_mm in ((7, 0.05), (8, 0.05), (10, 0.05), (9, 0.0)):
        a, b = _redundant_platform(g, n)
        s = sample_poses(1, generator=g)
        x, R = s.position_mm[0], s.rotation[0]
        legs = torch.linalg.norm(b @ R.T + x - a, dim=-1)
        legs = legs + noise_mm * torch.randn(n, generator=g, dtype=torch.float64)
        x0 = x + 5.0 * _unit(g)
        R0 = so3_exp(math.radians(3.0) * _unit(g)) @ R
        cases.append(Case((a, b, legs, x0, R0)))
    return cases


def _same_pose(tol_mm: float = 1e-6, tol_rad: float = 1e-9):
    def compare(got, want) -> str | None:
        try:
            x, R = got
            x = torch.as_tensor(x, dtype=torch.float64)
            R = torch.as_tensor(R, dtype=torch.float64)
        except (TypeError, ValueError) as e:
            return f"expected (position_mm (3,), rotation (3, 3)), got {type(got).__name__}: {e}"
        if x.shape != (3,) or R.shape != (3, 3):
            return f"expected shapes (3,) and (3, 3), got {tuple(x.shape)} and {tuple(R.shape)}"
        dx = float((x - want[0]).norm())
        orthonormal = float((R.T @ R - torch.eye(3, dtype=torch.float64)).abs().max()) < 1e-9
        if not orthonormal or float(torch.linalg.det(R)) < 0:
            return "your rotation is not a rotation matrix (R^T R != I or det R < 0)"
        dw = float(geodesic_angle(R, want[1]))
        if dx > tol_mm or dw > tol_rad:
            return f"your pose is {dx:.3g} mm and {math.degrees(dw):.3g} deg from the least-squares pose"
        return None

    return compare


def _first_six_legs(a, b, legs, x, R):
    # the one-line package call: exact FK of a 6-6 platform made of the first six legs
    s = forward_kinematics(GSPGeometry(a[:6], b[:6]), legs[:6], (x, R), box=None, tol_mm=1e-12)
    return s.position_mm, s.rotation


def _one_step(a, b, legs, x, R):
    return solutions.redundant_fk(a, b, legs, x, R, max_iter=1)


def _squared_lengths(a, b, legs, x, R):
    # Gauss-Newton on r_i = |c_i - a_i|^2 - l_i^2: a different estimator with noisy legs
    for _ in range(60):
        arm = b @ R.T
        leg = arm + x - a
        J = 2 * torch.cat([leg, torch.linalg.cross(arm, leg, dim=-1)], dim=1)
        r = (leg * leg).sum(-1) - legs**2
        step = torch.linalg.lstsq(J, -r[:, None]).solution[:, 0]
        x, R = x + step[:3], so3_exp(step[3:]) @ R
    return x, R


check_redundant_fk = register(
    Exercise(
        "redundant_fk",
        "Gauss-Newton forward kinematics with 7 to 10 measured legs",
        solutions.redundant_fk,
        _redundant_cases,
        compare=_same_pose(),
        mistakes=[
            Mistake(
                "first_six_legs",
                "that pose fits six of the legs exactly and ignores the others. With more legs than "
                "unknowns, measured lengths do not agree with any pose: reread the Levenberg-Marquardt "
                "section, whose lambda -> 0 limit minimises |r|^2 over all the legs.",
                _first_six_legs,
                recipe="build the (n, 6) Jacobian with one row [u_i^T, (s_i x u_i)^T] per leg, solve the "
                "least-squares step J^T J d = -J^T r (torch.linalg.lstsq(J, -r)), update x and R as in "
                "Newton, and repeat until the step vanishes.",
            ),
            Mistake(
                "one_step",
                "one step is not the answer: iterate until the step is (numerically) zero.",
                _one_step,
                recipe="repeat the Gauss-Newton step, e.g. until max |d| < 1e-12, and return the last pose.",
            ),
            Mistake(
                "squared_lengths",
                "you minimised the squared-length residuals |c_i - a_i|^2 - l_i^2. With noisy, "
                "inconsistent legs the residual you square decides the answer: the exercise asks for "
                "r_i = |c_i - a_i| - l_i in mm.",
                _squared_lengths,
            ),
        ],
        idea="with n > 6 legs Newton's J d = -r has no solution: J is n x 6. Reread the Levenberg-Marquardt "
        "section: its lambda -> 0 limit is the Gauss-Newton step, which minimises |r + J d|.",
        recipe="each iteration: c_i = R b_i + x, r_i = |c_i - a_i| - l_i, rows [u_i^T, (s_i x u_i)^T] with "
        "s_i = R b_i; solve min |r + J d| (torch.linalg.lstsq or J^T J d = -J^T r); x += d[:3], "
        "R = so3_exp(d[3:]) @ R; stop when the step vanishes.",
        forbidden=(_first_six_legs,),
    )
)
