"""Lesson 02's checkers accept the reference solutions and reject the typical wrong answers."""

import pytest
import torch

import gspfk
from gspfk.course import lesson02
from gspfk.course.solutions import lesson02 as sol


# ---------------------------------------------------------------------------- the leg Jacobian
def _leg_jacobian_with(rot_part, normalise=True):
    def answer(a, b, p, x, R):
        arm = (b - p) @ R.T
        leg = arm + p + x - a
        u = leg / leg.norm(dim=-1, keepdim=True) if normalise else leg
        return torch.cat([u, rot_part(arm, u, b - p, R)], dim=-1)

    return answer


def test_exercise_analytic_leg_jacobian_accepts_the_solution_and_matches_gspfk():
    assert lesson02.check_analytic_leg_jacobian(sol.analytic_leg_jacobian, seed=0, verbose=False)
    assert lesson02.check_analytic_leg_jacobian(sol.analytic_leg_jacobian, seed=99, verbose=False)
    for pivot in ("base", "platform"):
        geom = gspfk.GSPGeometry.paper(pivot=pivot)
        x, _, R = gspfk.sample_poses(1, generator=torch.Generator().manual_seed(1))
        got = sol.analytic_leg_jacobian(geom.base_points_mm, geom.top_points_mm, geom.pivot_mm, x[0], R[0])
        torch.testing.assert_close(got, gspfk.leg_jacobian(geom, x[0], R[0]))


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lambda *c: sol.analytic_leg_jacobian(*c).T, "transposed_jacobian"),
        (_leg_jacobian_with(lambda arm, u, bp, R: torch.linalg.cross(bp, u @ R, dim=-1)), "body_rotation_increment"),
        (_leg_jacobian_with(lambda arm, u, bp, R: torch.linalg.cross(bp, u, dim=-1)), "arm_not_rotated"),
        (_leg_jacobian_with(lambda arm, u, bp, R: torch.linalg.cross(u, arm, dim=-1)), "cross_product_sign"),
        (lambda a, b, p, x, R: sol.analytic_leg_jacobian(a, b, 0 * p, x, R), "pivot_ignored"),
        (
            _leg_jacobian_with(lambda arm, u, bp, R: torch.linalg.cross(arm, u, dim=-1), normalise=False),
            "not_normalised",
        ),
    ],
)
def test_exercise_analytic_leg_jacobian_names_the_mistake(wrong, mistake):
    r = lesson02.check_analytic_leg_jacobian(wrong, seed=0, verbose=False)
    assert not r and r.attempted and r.mistake == mistake


def test_exercise_analytic_leg_jacobian_body_increment_is_a_real_derivative():
    # the "body" mistake is the exact derivative for R <- R exp([dw]x): the checker's hint is right
    geom = gspfk.GSPGeometry.paper(pivot="platform")
    x, _, R = gspfk.sample_poses(1, generator=torch.Generator().manual_seed(2))
    x, R = x[0], R[0]

    def f(d):
        return gspfk.inverse_kinematics(geom, x + d[:3], R @ gspfk.rotations.so3_exp(d[3:]))

    J_body = torch.autograd.functional.jacobian(f, torch.zeros(6, dtype=torch.float64))
    body = _leg_jacobian_with(lambda arm, u, bp, R: torch.linalg.cross(bp, u @ R, dim=-1))
    torch.testing.assert_close(body(geom.base_points_mm, geom.top_points_mm, geom.pivot_mm, x, R), J_body)


# ---------------------------------------------------------------------------- the FK gradient
def test_exercise_fk_leg_gradient_accepts_the_solution_and_matches_autograd_through_fk():
    assert lesson02.check_fk_leg_gradient(sol.fk_leg_gradient, seed=0, verbose=False)
    geom = gspfk.GSPGeometry.paper()
    x, _, R = gspfk.sample_poses(1, generator=torch.Generator().manual_seed(3))
    legs = gspfk.inverse_kinematics(geom, x[0], R[0]).requires_grad_()
    s = gspfk.forward_kinematics(geom, legs, tol_mm=1e-10)
    w = torch.tensor([1.0, -2.0, 0.5], dtype=torch.float64)
    loss = (s.position_mm * w).sum()  # dL/dx = w, dL/dw = 0
    loss.backward()
    grad_pose = torch.cat([w, torch.zeros(3, dtype=torch.float64)])
    J = gspfk.leg_jacobian(geom, s.position_mm.detach(), s.rotation.detach())
    torch.testing.assert_close(sol.fk_leg_gradient(J, grad_pose), legs.grad)


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lambda J, v: (torch.linalg.inv(J) @ v.unsqueeze(-1)).squeeze(-1), "inverse_not_transposed"),
        (lambda J, v: (J.transpose(-1, -2) @ v.unsqueeze(-1)).squeeze(-1), "transpose_instead_of_inverse"),
        (lambda J, v: (J @ v.unsqueeze(-1)).squeeze(-1), "missing_inverse"),
        (lambda J, v: -torch.linalg.solve(J.transpose(-1, -2), v.unsqueeze(-1)).squeeze(-1), "ift_sign"),
    ],
)
def test_exercise_fk_leg_gradient_names_the_mistake(wrong, mistake):
    r = lesson02.check_fk_leg_gradient(wrong, seed=1, verbose=False)
    assert not r and r.mistake == mistake


def test_exercise_fk_leg_gradient_rejects_an_unbatched_answer():
    r = lesson02.check_fk_leg_gradient(
        lambda J, v: sol.fk_leg_gradient(J.reshape(-1, 6, 6)[0], v.reshape(-1, 6)[0]), seed=0, verbose=False
    )
    assert not r and r.attempted


# ---------------------------------------------------------------------------- the condition number
def test_exercise_scaled_condition_number_accepts_the_solution_and_matches_the_singular_values():
    assert lesson02.check_scaled_condition_number(sol.scaled_condition_number, seed=0, verbose=False)
    geom = gspfk.GSPGeometry.paper()
    p = gspfk.sample_poses(4, generator=torch.Generator().manual_seed(4))
    J = gspfk.leg_jacobian(geom, p.position_mm, p.rotation)
    r = float(geom.platform_radius_mm)
    sv = torch.linalg.svdvals(J @ torch.diag(torch.tensor([1.0, 1, 1, 1 / r, 1 / r, 1 / r], dtype=torch.float64)))
    torch.testing.assert_close(sol.scaled_condition_number(J, r), sv[:, 0] / sv[:, -1])


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lambda J, r: torch.linalg.cond(J), "unscaled"),
        (lambda J, r: sol.scaled_condition_number(J, 1 / r), "scaled_the_wrong_way"),
        (lambda J, r: sol.scaled_condition_number(J, r) ** 2, "squared"),
        (
            lambda J, r: torch.linalg.cond(J / torch.tensor([1.0, 1, 1, r, r, r], dtype=J.dtype), "fro"),
            "frobenius_norm",
        ),
    ],
)
def test_exercise_scaled_condition_number_names_the_mistake(wrong, mistake):
    r = lesson02.check_scaled_condition_number(wrong, seed=2, verbose=False)
    assert not r and r.mistake == mistake


# ---------------------------------------------------------------------------- across det J = 0
def test_exercise_far_side_poses_accepts_the_answer_and_it_holds_the_known_ambiguous_poses():
    answer = sol.far_side_poses()
    assert lesson02.check_far_side_poses(answer, verbose=False)
    known = {sol.FAR_SIDE_CANDIDATES.index(i) for i in (15620, 40587)}  # tests/test_assembly.py's two
    assert answer == known
    assert lesson02.check_far_side_poses(list(answer), verbose=False)  # any collection of positions


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [({1, 5}, "smallest_abs_det"), ({5}, "only_the_most_singular"), ({0, 1, 3, 4, 6, 7}, "home_side")],
)
def test_exercise_far_side_poses_names_the_mistake(wrong, mistake):
    r = lesson02.check_far_side_poses(wrong, verbose=False)
    assert not r and r.mistake == mistake


def test_exercise_far_side_poses_stub_is_not_attempted(monkeypatch):
    monkeypatch.setenv("GSPFK_FAST", "0")
    r = lesson02.check_far_side_poses(..., verbose=False)
    assert not r and not r.attempted
    monkeypatch.setenv("GSPFK_FAST", "1")
    assert lesson02.check_far_side_poses(..., verbose=False).used_reference
