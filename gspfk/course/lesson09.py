"""Exercises of lesson 09: beyond the paper (how many Newton steps a start needs, where a path
crosses the singular surface, keeping the branch along a trajectory, and the chance that a learned
start lands on the true branch)."""

from __future__ import annotations

import math

import torch

from ..calibration import perturbed_geometry
from ..data import sample_poses
from ..geometry import GSPGeometry
from ..ik import leg_jacobian
from ..rotations import geodesic_angle, so3_exp, so3_log
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson09 as solutions

__all__ = [
    "AMBIGUITY_CANDIDATES",
    "check_branch_probability",
    "check_newton_iterations",
    "check_pick_branch",
    "check_singular_crossing",
]

AMBIGUITY_CANDIDATES = solutions.AMBIGUITY_CANDIDATES


# ---------------------------------------------------------------------------- exercise 1
def _newton_cases(g: torch.Generator) -> list[Case]:
    """Start errors from 1e-3 mm to just under 1/c, some already within tol, for a few constants
    and tolerances; the first case keeps every start below 1 mm. Starts whose count sits within
    1e-6 of a step boundary are redrawn (rounding would decide them)."""
    cases = []
    for c, tol, top in [(2e-3, 1e-9, 1.0), (1e-3, 1e-6, 900.0), (0.05, 1e-9, 19.0), (0.01, 1e-3, 90.0)]:
        e0 = torch.empty(0, dtype=torch.float64)
        while len(e0) < 40:
            u = torch.rand(80, generator=g, dtype=torch.float64)
            e = torch.exp(math.log(tol / 30) + u * (math.log(top) - math.log(tol / 30)))
            ratio = math.log(c * tol) / torch.log(c * e)
            frac = torch.log2(ratio.clamp_min(1e-300))
            ok = (frac - frac.round()).abs() > 1e-6
            e0 = torch.cat([e0, e[ok & ((e - tol).abs() > 1e-9 * tol)]])
        cases.append(Case((e0[:40], tol, c)))
    return cases


def _count(e0, tol, c, *, ratio=None, rounding=torch.ceil, shift=0):
    e0 = e0.double()
    ratio = math.log(c * tol) / torch.log(c * e0) if ratio is None else ratio
    k = rounding(torch.log2(ratio)) + shift
    k = torch.where(e0 <= tol, torch.zeros_like(k), k.clamp_min(0))
    return k.to(torch.int64)


check_newton_iterations = register(
    Exercise(
        "newton_iterations",
        "how many Newton steps a start error needs, from quadratic convergence",
        solutions.newton_iterations,
        _newton_cases,
        compare=allclose(atol=0, rtol=0),
        mistakes=[
            Mistake(
                "no_constant",
                "that is the lesson's rule of thumb, which forgets the constant c (and is not even "
                "dimensionless: log of a length). Unroll e_(k+1) = c e_k^2 for c != 1.",
                lambda e0, tol, c: _count(e0, tol, c, ratio=math.log(tol) / torch.log(e0.double())),
                recipe="multiply the recurrence by c: (c e_(k+1)) = (c e_k)^2, so c e_k = (c e_0)^(2^k); "
                "then solve c e_k <= c tol for the least integer k.",
            ),
            Mistake(
                "one_too_few",
                "you rounded down: after floor(...) steps the error is still just above tol. The least "
                "integer k with 2^k >= ratio is a ceiling.",
                lambda e0, tol, c: _count(e0, tol, c, rounding=torch.floor),
            ),
            Mistake(
                "one_too_many",
                "one step too many: e_0 is the start, before any step; k counts the steps after it.",
                lambda e0, tol, c: _count(e0, tol, c, shift=1),
            ),
            Mistake(
                "linear_rate",
                "that is linear convergence (the error shrinks by a fixed factor). Newton's error is "
                "squared each step: the exponent doubles, so the count grows like log2 of a log.",
                lambda e0, tol, c: _count(e0, tol, c, ratio=2 ** (torch.log(tol / e0) / torch.log(c * e0))),
            ),
        ],
        idea="reread 'The exact hybrid solver' (the quadratic-convergence count): write e_k in terms "
        "of e_0 by unrolling e_(k+1) = c e_k^2, then ask for the least integer k with e_k <= tol.",
        recipe="c e_k = (c e_0)^(2^k); e_k <= tol  <=>  2^k >= log(c tol) / log(c e_0) (both logs are "
        "negative); k = ceil(log2 of that ratio), and 0 where e_0 <= tol already. Return int64.",
    )
)


# ---------------------------------------------------------------------------- exercise 2
def _crossing_cases(g: torch.Generator) -> list[Case]:
    """The paper's platform and built copies (5 mm hinge errors); a start in the Table 1 box and an
    end turned 60-85 deg, 100 mm out, beyond the singular surface; det J changes sign once."""
    nominal, cases = GSPGeometry.paper(), []
    grid = torch.linspace(0.0, 1.0, 401, dtype=torch.float64)
    for c in range(4):
        geom = nominal if c == 0 else perturbed_geometry(nominal, 5.0, generator=g)
        while True:
            p0 = sample_poses(1, generator=g)
            w = torch.randn(3, generator=g, dtype=torch.float64)
            w = w / w.norm() * math.radians(60.0 + 25.0 * float(torch.rand(1, generator=g)))
            x1 = 100.0 * (2 * torch.rand(3, generator=g, dtype=torch.float64) - 1)
            args = (p0.position_mm[0], p0.rotation[0], x1, so3_exp(w))
            d = torch.linalg.det(leg_jacobian(geom, *solutions.path_pose(*args, grid)))
            if int((d[1:].sign() != d[:-1].sign()).sum()) == 1:
                break
        cases.append(Case((geom, *args)))
    return cases


def _bisect(det, s_lo: float, s_hi: float) -> float:
    sign_lo = float(det(s_lo).sign())
    while s_hi - s_lo > 1e-13:
        mid = 0.5 * (s_lo + s_hi)
        s_lo, s_hi = (mid, s_hi) if float(det(mid).sign()) == sign_lo else (s_lo, mid)
    return 0.5 * (s_lo + s_hi)


def _rotvec_lerp(geom, x0, R0, x1, R1):
    def det(s):
        R = so3_exp((1 - s) * so3_log(R0) + s * so3_log(R1))
        return torch.linalg.det(leg_jacobian(geom, x0 + s * (x1 - x0), R))

    grid = torch.linspace(0.0, 1.0, 401, dtype=torch.float64).tolist()
    signs = [float(det(s).sign()) for s in grid]
    k = next(i for i, v in enumerate(signs) if v != signs[0])
    return _bisect(det, grid[k - 1], grid[k])


def _first_tick(geom, x0, R0, x1, R1, ticks=40):
    s = torch.linspace(0.0, 1.0, ticks, dtype=torch.float64)
    d = torch.linalg.det(leg_jacobian(geom, *solutions.path_pose(x0, R0, x1, R1, s)))
    return float(s[int((d.sign() != d[0].sign()).nonzero()[0])])


check_singular_crossing = register(
    Exercise(
        "singular_crossing",
        "where a path between two poses crosses the singular surface det J = 0",
        solutions.singular_crossing,
        _crossing_cases,
        compare=allclose(atol=1e-8, rtol=0),
        mistakes=[
            Mistake(
                "rotation_vector_lerp",
                "that path interpolates the rotation vectors Log(R_0) and Log(R_1), which is not the "
                "geodesic from R_0 to R_1 unless R_0 = I: reread the path's definition in the exercise.",
                _rotvec_lerp,
                recipe="R(s) = R_0 Exp(s Log(R_0^T R_1)): the relative rotation, scaled by s, applied after R_0.",
            ),
            Mistake(
                "first_tick",
                "a tick of the trajectory cell only brackets the crossing: det J is continuous in s, so "
                "shrink the bracket until it is far below the tolerance.",
                _first_tick,
                recipe="keep [s_lo, s_hi] with opposite signs of det J at its ends and halve it (bisection) "
                "about 40 times.",
            ),
        ],
        idea="reread 'Keeping the branch along a trajectory': det J is a continuous function of s "
        "along the path, with opposite signs at its two ends; the crossing is its zero.",
        recipe="write the pose at s (x_0 + s (x_1 - x_0), R_0 so3_exp(s so3_log(R_0^T R_1))), det of "
        "gspfk.leg_jacobian there; sample s on a grid to find the sign change, then bisect that "
        "bracket to 1e-12.",
    )
)


# ---------------------------------------------------------------------------- exercise 3 (warm-up)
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


# ---------------------------------------------------------------------------- exercise 4
def _probability_cases(g: torch.Generator) -> list[Case]:
    """Pairs of modes 1-40 mm apart and start errors with anisotropic covariances (std 0.5-20 mm
    along random axes, one axis often much larger than the others)."""
    cases = []
    for n, spread in [(20, 1.0), (30, 3.0), (25, 10.0)]:
        x_true = 40.0 * (2 * torch.rand(n, 3, generator=g, dtype=torch.float64) - 1)
        step = torch.randn(n, 3, generator=g, dtype=torch.float64)
        d = 1.0 + 39.0 * torch.rand(n, 1, generator=g, dtype=torch.float64)
        x_other = x_true + d * step / step.norm(dim=-1, keepdim=True)
        Q = torch.linalg.qr(torch.randn(n, 3, 3, generator=g, dtype=torch.float64)).Q
        std = 0.5 * torch.exp(spread * torch.rand(n, 3, generator=g, dtype=torch.float64)).clamp(max=40.0)
        cases.append(Case((x_true, x_other, Q @ torch.diag_embed(std**2) @ Q.transpose(-1, -2))))
    return cases


def _phi(z):
    return 0.5 * torch.erfc(-z / math.sqrt(2.0))


def _along(x_true, x_other, cov, *, half=True, isotropic=False, inverse=False):
    diff = x_other - x_true
    d = diff.norm(dim=-1)
    u = diff / d[..., None]
    if isotropic:
        var = cov.diagonal(dim1=-2, dim2=-1).mean(-1)
    elif inverse:
        var = 1.0 / torch.einsum("ni,nij,nj->n", u, torch.linalg.inv(cov), u)
    else:
        var = torch.einsum("ni,nij,nj->n", u, cov, u)
    return (d / 2 if half else d) / var.sqrt()


check_branch_probability = register(
    Exercise(
        "branch_probability",
        "the chance that a learned start lands on the true branch, from the distance between two modes",
        solutions.branch_probability,
        _probability_cases,
        compare=allclose(atol=1e-9, rtol=1e-7),
        mistakes=[
            Mistake(
                "whole_distance",
                "the start is nearer the true mode until it has gone HALF the way to the other: the "
                "boundary is the plane midway between the two modes.",
                lambda xt, xo, cov: _phi(_along(xt, xo, cov, half=False)),
            ),
            Mistake(
                "two_sided",
                "an error away from the other mode never hurts: only the side towards it counts, so the "
                "event is one-sided (e . u < d/2), not |e . u| < d/2.",
                lambda xt, xo, cov: 2 * _phi(_along(xt, xo, cov)) - 1,
            ),
            Mistake(
                "isotropic",
                "the covariance is not round: only the spread of the error along the line joining the "
                "two modes matters, not the average spread over x, y and z.",
                lambda xt, xo, cov: _phi(_along(xt, xo, cov, isotropic=True)),
                recipe="the variance of e . u is u^T Sigma u, with u the unit vector from the true mode to the other.",
            ),
            Mistake(
                "inverse_covariance",
                "1 / (u^T Sigma^-1 u) is the variance along u with the other directions held fixed; the "
                "start's error varies in all three at once: project the covariance itself.",
                lambda xt, xo, cov: _phi(_along(xt, xo, cov, inverse=True)),
            ),
        ],
        idea="the start lands on the mode it is nearer to: write 'nearer the true mode' as a condition "
        "on the start error e, project e on the line joining the modes, and use the normal distribution "
        "of that projection.",
        recipe="u = (x_other - x_true) / d; nearer x_true  <=>  e . u < d / 2; e . u ~ N(0, u^T Sigma u); "
        "P = Phi(d / (2 sqrt(u^T Sigma u))) with Phi(z) = (1 + erf(z / sqrt 2)) / 2.",
    )
)
