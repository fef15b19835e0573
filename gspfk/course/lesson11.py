"""Exercises of lesson 11: one network, any platform (the derivative of FK in the hinge points, the
48 conditioning features, a conditioned prediction with a platform per pose)."""

from __future__ import annotations

import torch

from ..data import sample_poses
from ..geometry import GSPGeometry
from ..ik import inverse_kinematics, leg_jacobian
from ..nn.conditioned import AnyPlatformResMLP
from ..platforms.family import perturb_platform
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson11 as solutions

__all__ = ["check_fk_hinge_sensitivity", "check_platform_features", "check_predict_on_platforms"]


def _platforms(g: torch.Generator, n: int) -> list[GSPGeometry]:
    """``n`` platforms of both regimes around the paper's (no reachability check: IK needs none)."""
    nominal = GSPGeometry.paper()
    return [perturb_platform(nominal, ("calibration", "design")[k % 2], g) for k in range(n)]


def _legs_on(platforms: list[GSPGeometry], index: torch.Tensor, g: torch.Generator) -> torch.Tensor:
    """Leg lengths ``(N, 6)`` of random Table 1 poses, pose ``n`` on ``platforms[index[n]]``."""
    s = sample_poses(len(index), generator=g)
    return torch.stack(
        [inverse_kinematics(platforms[int(k)], s.position_mm[n], s.rotation[n]) for n, k in enumerate(index)]
    )


def _hinges(platforms: list[GSPGeometry]) -> torch.Tensor:
    return torch.stack([torch.cat([p.base_points_mm, p.top_points_mm]) for p in platforms])  # (P, 12, 3)


# ---------------------------------------------------------------------------- exercise 1
def _sensitivity_cases(g: torch.Generator) -> list[Case]:
    """The paper's platform and a built copy of it (2 mm hinge errors), at Table 1 poses."""
    nominal = GSPGeometry.paper()
    cases = []
    for geom, n_poses in ((nominal, 4), (perturb_platform(nominal, "calibration", g), 7)):
        s = sample_poses(n_poses, generator=g)
        cases.append(Case((geom, s.position_mm, s.rotation)))
    return cases


def _sensitivity_with(geom, x, R, *, sign=-1.0, rotate=None, base=True, jac_t=False, top_first=False):
    leg = x[:, None, :] + torch.einsum("nij,kj->nki", R, geom.top_points_mm) - geom.base_points_mm
    u = leg / torch.linalg.norm(leg, dim=-1, keepdim=True)
    n, legs = len(x), torch.arange(6)
    dl = u.new_zeros(n, 6, 12, 3)
    if base:
        dl[:, legs, legs + (6 if top_first else 0)] = -u
    dl[:, legs, legs + (0 if top_first else 6)] = torch.einsum("nki,nij->nkj", u, R if rotate is None else rotate)
    J = leg_jacobian(geom, x, R)
    return sign * torch.linalg.solve(J.transpose(-1, -2) if jac_t else J, dl.reshape(n, 6, 36))


def _degrees(geom, x, R):
    S = solutions.fk_hinge_sensitivity(geom, x, R)
    return torch.cat([S[:, :3], torch.rad2deg(S[:, 3:])], dim=1)


check_fk_hinge_sensitivity = register(
    Exercise(
        "fk_hinge_sensitivity",
        "the derivative of the FK solution in the 36 hinge coordinates",
        solutions.fk_hinge_sensitivity,
        _sensitivity_cases,
        compare=allclose(atol=1e-10, rtol=1e-6),
        mistakes=[
            Mistake(
                "bias_sign",
                "at fixed legs l(F(l; P); P) = l, so J dF/dP + dl/dP = 0: dF/dP = -J^{-1} dl/dP. The plus "
                "sign is the blind model's error, which moves the other way.",
                lambda geom, x, R: _sensitivity_with(geom, x, R, sign=1.0),
            ),
            Mistake(
                "transposed_rotation",
                "a top hinge point sits at x + R b_i, so dl_i/db_i = u_i^T R (R^T u_i as a column), not u_i^T R^T.",
                lambda geom, x, R: _sensitivity_with(geom, x, R, rotate=R.transpose(-1, -2)),
            ),
            Mistake(
                "no_base_term",
                "the base hinge points count too: moving a_i by da shortens leg i by u_i . da.",
                lambda geom, x, R: _sensitivity_with(geom, x, R, base=False),
            ),
            Mistake(
                "transposed_jacobian",
                "solve with J = gspfk.leg_jacobian (rows legs, columns pose), not its transpose.",
                lambda geom, x, R: _sensitivity_with(geom, x, R, jac_t=True),
            ),
            Mistake(
                "top_first",
                "the columns follow the hinge tensor: the 18 base coordinates A_1..A_6 first, then B_1..B_6.",
                lambda geom, x, R: _sensitivity_with(geom, x, R, top_first=True),
            ),
            Mistake("degrees", "return the rotation rows in radians, like leg_jacobian's columns.", _degrees),
        ],
        hint="u_i = unit vector from a_i to x + R b_i; dl/dP is (6, 36) with -u_i in a_i's columns and "
        "u_i^T R in b_i's; return -torch.linalg.solve(gspfk.leg_jacobian(geom, x, R), dl_dP).",
    )
)


# ---------------------------------------------------------------------------- exercise 2
def _feature_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for n_poses in (1, 5, 9):
        platforms = _platforms(g, n_poses)
        index = torch.arange(n_poses)
        cases.append(Case((_legs_on(platforms, index, g), _hinges(platforms))))
    return cases


def _nominal_home(legs, hinges):
    home = GSPGeometry.paper().home_leg_lengths_mm.expand(len(legs), 6)
    return torch.cat([legs - home, home, hinges.reshape(-1, 36)], dim=1)


def _raw_legs(legs, hinges):
    f = solutions.platform_features(legs, hinges)
    return torch.cat([legs, f[:, 6:]], dim=1)


def _top_first(legs, hinges):
    f = solutions.platform_features(legs, hinges)
    return torch.cat([f[:, :12], hinges[:, 6:].reshape(-1, 18), hinges[:, :6].reshape(-1, 18)], dim=1)


def _displacement_sign(legs, hinges):
    f = solutions.platform_features(legs, hinges)
    return torch.cat([-f[:, :6], f[:, 6:]], dim=1)


check_platform_features = register(
    Exercise(
        "platform_features",
        "the 48 inputs of a network conditioned on the platform",
        solutions.platform_features,
        _feature_cases,
        compare=allclose(atol=1e-9, rtol=1e-9),
        mistakes=[
            Mistake(
                "nominal_home",
                "the home legs are each platform's own, ||B_i - A_i|| from its hinge points, not the "
                "paper's: that is the point of conditioning.",
                _nominal_home,
            ),
            Mistake("raw_legs", "the first six features are displacements l_i - l_home,i, not the legs.", _raw_legs),
            Mistake(
                "top_first",
                "the 36 coordinates keep the order of the hinge tensor: A_1..A_6 first, then B_1..B_6.",
                _top_first,
            ),
            Mistake(
                "displacement_sign", "a displacement is l_i - l_home,i (positive when extended).", _displacement_sign
            ),
        ],
        hint="home = ||hinges[:, 6:] - hinges[:, :6]|| over the last axis; cat [legs - home, home, "
        "hinges.reshape(B, 36)] along dim 1.",
    )
)


# ---------------------------------------------------------------------------- exercise 3
def _toy_model(legs: torch.Tensor, hinges: torch.Tensor, seed: int) -> AnyPlatformResMLP:
    """A small untrained conditioned model (seeded), standardised on the case's own inputs so that
    every hinge coordinate moves its output."""
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        model = AnyPlatformResMLP(width=32, blocks=1)
    model.fit_platform_scaling(legs, hinges, torch.zeros(len(legs), 3, dtype=torch.float64))
    return model.eval()


def _predict_cases(g: torch.Generator) -> list[Case]:
    cases = []
    for n_platforms, n_poses in ((3, 12), (4, 20)):
        platforms = _platforms(g, n_platforms)
        index = torch.randint(0, n_platforms, (n_poses,), generator=g)
        index[:n_platforms] = torch.arange(n_platforms)  # every platform has a pose
        legs = _legs_on(platforms, index, g)
        base = torch.stack([p.base_points_mm for p in platforms])
        top = torch.stack([p.top_points_mm for p in platforms])
        model = _toy_model(legs, _hinges(platforms)[index], int(torch.randint(0, 2**30, (1,), generator=g)))
        cases.append(Case((model, legs, base, top, index)))
    return cases


def _predict_compare(got, want):
    try:
        position_mm, rotation = got
    except (TypeError, ValueError):
        return f"expected (position_mm, rotation), got {type(got).__name__}"
    return allclose(atol=1e-5, rtol=1e-5)((position_mm, rotation), tuple(want))


check_predict_on_platforms = register(
    Exercise(
        "predict_on_platforms",
        "a conditioned model's poses with a platform per pose",
        solutions.predict_on_platforms,
        _predict_cases,
        compare=_predict_compare,
        mistakes=[
            Mistake(
                "top_first",
                "the hinge tensor is A_1..A_6 then B_1..B_6: base first (torch.cat([base, top], dim=1)).",
                lambda m, legs, a, b, i: tuple(m.predict(legs, torch.cat([b, a], dim=1)[i])),
            ),
            Mistake(
                "first_platform",
                "each pose needs its own platform: index the (P, 12, 3) hinge tensor with platform_index.",
                lambda m, legs, a, b, i: tuple(m.predict(legs, torch.cat([a[0], b[0]]))),
            ),
            Mistake(
                "nominal_platform",
                "model.geometry is the paper's platform, recorded with the weights; pass the platforms "
                "the legs were measured on.",
                lambda m, legs, a, b, i: tuple(m.predict(legs, m.geometry)),
            ),
        ],
        hint="hinges = torch.cat([base_points_mm, top_points_mm], dim=1)[platform_index] (N, 12, 3); "
        "return model.predict(leg_lengths_mm, hinges).",
    )
)
