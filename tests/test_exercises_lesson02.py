"""Lesson 02's checkers accept the reference solutions and reject the typical wrong answers."""

import pytest
import torch

import gspfk
from gspfk.course import lesson02
from gspfk.course.solutions import lesson02 as sol


# ---------------------------------------------------------------------------- 2. the Euler-rate Jacobian
def _autograd_euler_jacobian(a, b, p, x, e):
    geom = gspfk.GSPGeometry(a, b, p)

    def legs(v):
        return gspfk.inverse_kinematics(geom, v[:3], gspfk.rotations.euler_to_matrix(v[3:]))

    return torch.autograd.functional.jacobian(legs, torch.cat([x, e]))


def test_exercise_euler_rate_jacobian_accepts_the_solution_and_it_is_autograds_derivative():
    assert lesson02.check_euler_rate_jacobian(sol.euler_rate_jacobian, seed=0, verbose=False)
    assert lesson02.check_euler_rate_jacobian(sol.euler_rate_jacobian, seed=99, verbose=False)
    for case in lesson02._euler_cases(torch.Generator().manual_seed(5)):
        torch.testing.assert_close(sol.euler_rate_jacobian(*case.args), _autograd_euler_jacobian(*case.args))
    # autograd itself is a right answer (another way, not the package's one-line call)
    assert lesson02.check_euler_rate_jacobian(_autograd_euler_jacobian, seed=3, verbose=False)


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lesson02.leg_jacobian_call, "spatial_jacobian"),
        (
            lambda *c: lesson02._with_rate_map(*c, lambda Rx, Ry, Rz: [(Ry @ Rz).T @ _EX[0], Rz.T @ _EX[1], _EX[2]]),
            "body_rate_map",
        ),
        (
            lambda *c: lesson02._with_rate_map(*c, lambda Rx, Ry, Rz: [Rz @ Ry @ _EX[0], Rz @ _EX[1], _EX[2]]),
            "reversed_order",
        ),
        (
            lambda *c: lesson02._with_rate_map(
                *c, lambda Rx, Ry, Rz: list(torch.stack([_EX[0], Rx @ _EX[1], Rx @ Ry @ _EX[2]]).unbind(-1))
            ),
            "transposed_rate_map",
        ),
    ],
)
def test_exercise_euler_rate_jacobian_names_the_mistake(wrong, mistake):
    r = lesson02.check_euler_rate_jacobian(wrong, seed=0, verbose=False)
    assert not r and r.attempted and r.mistake == mistake


def test_exercise_euler_rate_jacobian_rejects_the_package_call_and_ignores_nothing():
    assert lesson02.check_euler_rate_jacobian.exercise.audit_forbidden(seed=1) == []
    # an answer tuned to Table 2 (it ignores the perturbed hinge points) fails
    paper = gspfk.GSPGeometry.paper()
    r = lesson02.check_euler_rate_jacobian(
        lambda a, b, p, x, e: sol.euler_rate_jacobian(paper.base_points_mm, paper.top_points_mm, p, x, e),
        seed=0,
        verbose=False,
    )
    assert not r and r.attempted


_EX = torch.eye(3, dtype=torch.float64)


# ---------------------------------------------------------------------------- 3. Gauss-Newton FK, m legs
def test_exercise_gauss_newton_fk_accepts_the_solution_and_agrees_with_fk_on_six_exact_legs():
    assert lesson02.check_gauss_newton_fk(sol.gauss_newton_fk, seed=0, verbose=False)
    assert lesson02.check_gauss_newton_fk(sol.gauss_newton_fk, seed=7, verbose=False)
    geom = gspfk.GSPGeometry.paper(pivot="platform")
    x, _, R = gspfk.sample_poses(1, generator=torch.Generator().manual_seed(6))
    legs = gspfk.inverse_kinematics(geom, x[0], R[0])
    got_x, got_R = sol.gauss_newton_fk(geom.base_points_mm, geom.top_points_mm, geom.pivot_mm, legs)
    torch.testing.assert_close(got_x, x[0], atol=1e-8, rtol=0)
    torch.testing.assert_close(got_R, R[0], atol=1e-10, rtol=0)


def test_exercise_gauss_newton_fk_is_a_least_squares_minimum():
    # at the answer the gradient of the squared residuals, J^T r, vanishes although r does not
    for case in lesson02._gn_cases(torch.Generator().manual_seed(8)):
        a, b, p, lengths = case.args
        x, R = sol.gauss_newton_fk(*case.args)
        arm = (b - p) @ R.T
        leg = arm + p + x - a
        r = leg.norm(dim=-1) - lengths
        u = leg / leg.norm(dim=-1, keepdim=True)
        J = torch.cat([u, torch.linalg.cross(arm, u, dim=-1)], dim=-1)
        assert float(r.abs().max()) > 1e-3  # noisy lengths: no pose fits them all
        assert float((J.T @ r).abs().max()) < 1e-8 * float(J.abs().max())


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lesson02._first_six, "first_six_only"),
        (
            lambda a, b, p, lengths: sol.gauss_newton_fk(a, b, torch.zeros_like(p), lengths),
            "pivot_ignored",
        ),
        (lambda *c: (lambda x, R: (x, R.T))(*sol.gauss_newton_fk(*c)), "transposed_rotation"),
    ],
)
def test_exercise_gauss_newton_fk_names_the_mistake(wrong, mistake):
    r = lesson02.check_gauss_newton_fk(wrong, seed=0, verbose=False)
    assert not r and r.attempted and r.mistake == mistake


def test_exercise_gauss_newton_fk_rejects_the_package_call_and_bad_shapes():
    assert lesson02.check_gauss_newton_fk.exercise.audit_forbidden(seed=0) == []
    r = lesson02.check_gauss_newton_fk(lambda a, b, p, lengths: torch.zeros(3), seed=0, verbose=False)
    assert not r and r.attempted and "\n" not in r.message.split("\n")[0]
    r = lesson02.check_gauss_newton_fk(
        lambda a, b, p, lengths: (torch.full((3,), torch.nan), torch.eye(3)), seed=0, verbose=False
    )
    assert not r and r.attempted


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
