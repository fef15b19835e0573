"""Exercises of lesson 11: one network, any platform (the derivative of FK in the hinge points, the
first-order correction of a blind prediction, the same machine in a moved base frame, a conditioned
prediction with a platform per pose)."""

from __future__ import annotations

import warnings

import torch

from ..data import sample_poses
from ..geometry import GSPGeometry
from ..ik import inverse_kinematics, leg_jacobian
from ..nn.conditioned import AnyPlatformResMLP, OffFamilyWarning
from ..platforms.family import perturb_platform
from ..rotations import so3_exp
from ..solver.fk import forward_kinematics
from .checking import Case, Exercise, Mistake, allclose, register
from .solutions import lesson11 as solutions

__all__ = [
    "check_first_order_correction",
    "check_fk_hinge_sensitivity",
    "check_moved_description",
    "check_predict_on_platforms",
]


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
                "at fixed legs l(F(l; P); P) = l, so J dF/dP + dl/dP = 0: solve that for dF/dP and keep its "
                "sign. Your sign is that of the blind model's error, which moves the other way.",
                lambda geom, x, R: _sensitivity_with(geom, x, R, sign=1.0),
            ),
            Mistake(
                "transposed_rotation",
                "a top hinge point sits at x + R b_i: differentiate the leg length |x + R b_i - a_i| in b_i once "
                "more and check which of R and its transpose appears.",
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
        idea="reread 'Why the error is a bias': differentiate l(F(l; P); P) = l in P at fixed legs, "
        "and write dl/dP leg by leg from c_i = x + R b_i and the leg c_i - a_i.",
        recipe="u_i = unit vector from a_i to x + R b_i; dl/dP is (6, 36) with -u_i in a_i's columns and "
        "u_i^T R in b_i's; return -torch.linalg.solve(gspfk.leg_jacobian(geom, x, R), dl_dP).",
    )
)


# ---------------------------------------------------------------------------- exercise 2
def _correction_cases(g: torch.Generator) -> list[Case]:
    """Blind predictions (Table 1 poses of the drawing) and built copies of it whose hinge errors
    are one direction dP scaled by 0.5, 1 and 2 (sigma 1 mm): the first-order remainder grows like
    the square of the scale."""
    nominal = GSPGeometry.paper()
    dP = perturb_platform(nominal, "calibration", g, hinge_sigma_mm=1.0).points_mm - nominal.points_mm
    cases = []
    for k, n_poses in ((0.5, 5), (1.0, 8), (2.0, 8)):
        true = GSPGeometry(nominal.base_points_mm + k * dP[:6], nominal.top_points_mm + k * dP[6:])
        s = sample_poses(n_poses, generator=g)
        cases.append(Case((nominal, true, s.position_mm, s.rotation)))
    return cases


def exact_on_true(nominal, true, position_mm, rotation):
    """The pose the legs of the blind prediction give on the true platform, by exact FK from the
    prediction (what the first-order correction approximates; not its answer)."""
    legs = inverse_kinematics(nominal, position_mm, rotation)
    sol = forward_kinematics(true, legs, init=(position_mm, rotation), box=None, tol_mm=1e-12)
    return sol.position_mm, sol.rotation


def _correction_compare(got, want, case: Case) -> str | None:
    """Equal to ``want`` to a hundredth of the case's first-order remainder (the reference against
    exact FK on the true platform), so that exact FK at any tolerance is told from the correction;
    a failure says how far the answer and the blind prediction lie from exact FK."""
    if not isinstance(got, (tuple, list)) or len(got) != 2:
        return f"expected (position_mm, rotation), got {type(got).__name__}"
    ref, exact = solutions.first_order_correction(*case.args), exact_on_true(*case.args)
    for i, what in enumerate(("position", "rotation")):
        tol = (1e-9, 1e-12)[i] + 1e-2 * float((ref[i] - exact[i]).abs().max())
        why = allclose(atol=tol, rtol=0.0)(got[i], want[i])
        if why:
            return f"{what}: {why}" + _distances(got[0], case.args[2], exact[0])
    return None


def _distances(x, x_hat, x_exact) -> str:
    """What an answer's position and the blind prediction's miss exact FK on the true platform by."""
    try:
        yours = float((torch.as_tensor(x, dtype=torch.float64) - x_exact).norm(dim=-1).max())
    except (TypeError, ValueError, RuntimeError):
        return ""
    blind = float((x_hat - x_exact).norm(dim=-1).max())
    return (
        f"; against exact FK on the true platform your position is off by up to {yours:.3g} mm, "
        f"the blind one by {blind:.3g} mm"
    )


def _correct_with(nominal, true, x, R, *, on=None, sign=1.0, base=True, body=False, linear=False):
    dP = true.points_mm - nominal.points_mm
    if not base:
        dP = torch.cat([torch.zeros_like(dP[:6]), dP[6:]])
    dq = sign * solutions.fk_hinge_sensitivity(on or nominal, x, R) @ dP.reshape(36)
    if linear:
        w = dq[:, 3:]
        zero = torch.zeros_like(w[:, 0])
        W = torch.stack([zero, -w[:, 2], w[:, 1], w[:, 2], zero, -w[:, 0], -w[:, 1], w[:, 0], zero], -1)
        return x + dq[:, :3], R + W.reshape(-1, 3, 3) @ R
    E = so3_exp(dq[:, 3:])
    return x + dq[:, :3], R @ E if body else E @ R


check_first_order_correction = register(
    Exercise(
        "first_order_correction",
        "a blind prediction corrected to first order in the hinge errors",
        solutions.first_order_correction,
        _correction_cases,
        compare=_correction_compare,
        compare_case=True,
        mistakes=[
            Mistake(
                "bias_sign",
                "you moved the prediction by the blind error itself, away from the truth: the blind model "
                "makes q_hat - q = -(dF/dP) dP ('Why the error is a bias'), so the correction is its opposite.",
                lambda n, t, x, R: _correct_with(n, t, x, R, sign=-1.0),
                recipe="dq = (dF/dP)(q_hat; P) dP with dF/dP = -J^{-1} dl/dP of exercise 1; q = q_hat + dq.",
            ),
            Mistake(
                "no_base_term",
                "the base hinge points are off too: dP holds all 36 coordinates, a_1..a_6 first.",
                lambda n, t, x, R: _correct_with(n, t, x, R, base=False),
            ),
            Mistake(
                "body_frame",
                "the rotation rows of dF/dP are a spatial increment (leg_jacobian's convention): it acts on "
                "the left of R_hat, not on the right.",
                lambda n, t, x, R: _correct_with(n, t, x, R, body=True),
            ),
            Mistake(
                "not_a_rotation",
                "R_hat + [dw]x R_hat is right to first order but not a rotation matrix: apply the increment "
                "with gspfk.rotations.so3_exp.",
                lambda n, t, x, R: _correct_with(n, t, x, R, linear=True),
            ),
            Mistake(
                "true_platform",
                "evaluating J and dl/dP on the true platform is right to first order as well, but the "
                "exercise expands about (q_hat, P), where l(q_hat; P) = l' holds exactly: use the drawing.",
                lambda n, t, x, R: _correct_with(n, t, x, R, on=t),
            ),
            Mistake(
                "exact_fk",
                "that is exact FK on the true platform, not a first-order correction: the exercise asks for "
                "the linear term of the expansion only (the cell after the checker measures what it leaves).",
                exact_on_true,
            ),
        ],
        idea="reread 'Why the error is a bias', this time from the other side: you know q_hat, not q. "
        "Write the true pose as q_hat + dq and expand l(q_hat + dq; P + dP) = l(q_hat; P) to first order.",
        recipe="dP = (true.points_mm - nominal.points_mm).reshape(36); dq = (dF/dP)(q_hat; nominal) @ dP "
        "(exercise 1's matrix at the prediction); return (x_hat + dq[:, :3], so3_exp(dq[:, 3:]) @ R_hat).",
        forbidden=(exact_on_true,),
    )
)


# ---------------------------------------------------------------------------- exercise 3
def _moved_cases(g: torch.Generator) -> list[Case]:
    """Poses on platforms of both regimes (one a pose), their 48 features, and a random rigid
    motion of the frame: a turn of any angle and a shift of about 200 mm."""
    cases = []
    for n_poses in (1, 4, 9):
        platforms = _platforms(g, n_poses)
        s = sample_poses(n_poses, generator=g)
        legs = torch.stack([inverse_kinematics(p, s.position_mm[n], s.rotation[n]) for n, p in enumerate(platforms)])
        features = _features(legs, _hinges(platforms))
        Q = so3_exp(2.0 * torch.randn(3, generator=g, dtype=torch.float64))
        t = 200.0 * torch.randn(3, generator=g, dtype=torch.float64)
        cases.append(Case((features, s.position_mm, s.rotation, Q, t)))
    return cases


def _features(legs: torch.Tensor, hinges: torch.Tensor) -> torch.Tensor:
    """The 48 features of the conditioned MLPs: displacements, home legs, coordinates."""
    return AnyPlatformResMLP.features(legs, hinges)


def _moved_with(f, x, R, Q, t, *, rows=False, conjugate=True, pivot=True):
    coords = f[:, 12:].reshape(-1, 12, 3) @ (Q if rows else Q.T) + t
    R2 = Q @ R @ Q.T if conjugate else Q @ R
    x2 = x @ Q.T + t - (R2 @ t if pivot else 0.0)
    return torch.cat([f[:, :12], coords.reshape(-1, 36)], dim=1), x2, R2


check_moved_description = register(
    Exercise(
        "moved_description",
        "the features and the pose of the same machine in a moved base frame",
        solutions.moved_description,
        _moved_cases,
        compare=allclose(atol=1e-9, rtol=1e-9),
        mistakes=[
            Mistake(
                "row_vectors",
                "the points are rows of the feature vector: write p -> Q p + t for a row vector p and check "
                "whether Q or its transpose multiplies it on the right.",
                lambda f, x, R, Q, t: _moved_with(f, x, R, Q, t, rows=True),
            ),
            Mistake(
                "inverse_motion",
                "that is the features in the old frame of a machine described in the new one: the motion "
                "p -> Q p + t takes the old coordinates to the new.",
                lambda f, x, R, Q, t: solutions.moved_description(f, x, R, Q.T, -(Q.T @ t)),
            ),
            Mistake(
                "no_conjugation",
                "the top points b_i move too: R must map the new b_i' = Q b_i + t as the old R mapped b_i; "
                "write x' + R' b_i' - a_i' = Q (x + R b_i - a_i) and read off R'.",
                lambda f, x, R, Q, t: _moved_with(f, x, R, Q, t, conjugate=False),
                recipe="R' = Q R Q^T; then x' = Q x + t - R' t.",
            ),
            Mistake(
                "no_pivot_term",
                "the top frame's origin moved by t as well, so R' turns t too: collect the terms of "
                "x' + R' b_i' - a_i' = Q (x + R b_i - a_i) that hold no b_i.",
                lambda f, x, R, Q, t: _moved_with(f, x, R, Q, t, pivot=False),
                recipe="x' = Q x + t - R' t with R' = Q R Q^T.",
            ),
        ],
        idea="a rigid motion of the description changes no length: decide which of the 48 features are lengths "
        "('What the network must be told'), move the rest, and find the pose (x', R') for which every leg "
        "vector is Q times the old one.",
        recipe="features: the first 12 unchanged, the 36 coordinates as 12 rows p -> p @ Q.T + t; pose: "
        "R' = Q R Q^T, x' = Q x + t - R' t.",
    )
)


# ---------------------------------------------------------------------------- exercise 4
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


def _quiet_predict(model, legs, hinges) -> tuple:
    """``model.predict`` without its off-family warning (a wrong platform is off the family)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", OffFamilyWarning)
        return tuple(model.predict(legs, hinges))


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
                "the hinge tensor (N, 12, 3) holds the base points A_1..A_6 first, then the top points B_1..B_6.",
                lambda m, legs, a, b, i: _quiet_predict(m, legs, torch.cat([b, a], dim=1)[i]),
            ),
            Mistake(
                "first_platform",
                "each pose needs its own platform: pose n was measured on platform platform_index[n], not on "
                "the first one.",
                lambda m, legs, a, b, i: _quiet_predict(m, legs, torch.cat([a[0], b[0]])),
            ),
            Mistake(
                "nominal_platform",
                "model.geometry is the paper's platform, recorded with the weights; pass the platforms "
                "the legs were measured on.",
                lambda m, legs, a, b, i: _quiet_predict(m, legs, m.geometry),
            ),
        ],
        idea="reread the exercise's statement and 'A toy conditioned network': predict takes one platform per "
        "pose as hinge points (N, 12, 3), base points first.",
        recipe="hinges = torch.cat([base_points_mm, top_points_mm], dim=1)[platform_index] (N, 12, 3); "
        "return model.predict(leg_lengths_mm, hinges).",
    )
)
