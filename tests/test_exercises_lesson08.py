"""Lesson 08's checkers accept the reference solutions and reject the typical wrong answers and the
one-line package calls."""

import math

import pytest
import torch

import gspfk
from gspfk.course import lesson08, reset_attempts
from gspfk.course.solutions import lesson08 as sol
from gspfk.rotations import so3_exp


@pytest.fixture(autouse=True)
def _fresh_attempts():
    reset_attempts()


# ---------------------------------------------------------------------------- exercise 1
@pytest.mark.parametrize("seed", [0, 123])
def test_exercise_body_leg_jacobian_accepts_the_solution(seed):
    assert lesson08.check_body_leg_jacobian(sol.body_leg_jacobian, seed=seed, verbose=False)


def test_exercise_body_leg_jacobian_solution_passes_the_taylor_test():
    # the body-frame linearisation error shrinks like t^2 with this Jacobian, like t with the spatial one
    g = torch.Generator().manual_seed(5)
    geom = gspfk.platforms.perturb_platform(gspfk.GSPGeometry.paper(), "design", g)
    geom = gspfk.GSPGeometry(geom.base_points_mm, geom.top_points_mm, pivot_mm=[10.0, -20.0, 650.0])
    s = gspfk.sample_poses(1, generator=g)
    x, R = s.position_mm[0], s.rotation[0]
    d = torch.randn(6, generator=g, dtype=torch.float64)
    d[3:] /= 1000.0
    l0 = gspfk.inverse_kinematics(geom, x, R)
    ts = (1e-1, 1e-2)
    for J, lo, hi in ((sol.body_leg_jacobian(geom, x, R), 1.8, 2.2), (gspfk.leg_jacobian(geom, x, R), 0.8, 1.2)):
        moved = [gspfk.inverse_kinematics(geom, x + t * d[:3], R @ so3_exp(t * d[3:])) for t in ts]
        errs = [float((m - l0 - t * J @ d).norm()) for m, t in zip(moved, ts, strict=True)]
        slope = math.log(errs[0] / errs[1]) / math.log(ts[0] / ts[1])
        assert lo < slope < hi, slope
    # float32 inputs give the float64 answer to float32 precision
    J32 = sol.body_leg_jacobian(geom.to(torch.float32), x.float(), R.float())
    assert J32.dtype == torch.float32
    torch.testing.assert_close(J32.double(), sol.body_leg_jacobian(geom, x, R), rtol=1e-4, atol=1e-3)


def test_exercise_body_leg_jacobian_rejects_the_package_spatial_jacobian():
    ex = lesson08.check_body_leg_jacobian.exercise
    assert ex.audit_forbidden(seed=0) == []
    r = lesson08.check_body_leg_jacobian(gspfk.leg_jacobian, seed=0, verbose=False)
    assert not r and r.mistake == "forbidden:leg_jacobian"


def test_exercise_body_leg_jacobian_rejects_the_typical_mistakes():
    def transposed(geom, x, R):
        J = gspfk.leg_jacobian(geom, x, R)
        return torch.cat([J[..., :3], J[..., 3:] @ R.mT], dim=-1)

    def unrotated(geom, x, R):
        J = gspfk.leg_jacobian(geom, x, R)
        arm = (geom.top_points_mm - geom.pivot_mm).expand(len(x), 6, 3)
        return torch.cat([J[..., :3], torch.linalg.cross(arm, J[..., :3], dim=-1)], dim=-1)

    for answer, name in ((transposed, "transposed_rotation"), (unrotated, "unrotated_leg")):
        r = lesson08.check_body_leg_jacobian(answer, seed=1, verbose=False)
        assert not r and r.mistake == name, (name, r)
    # a second failure shows the recipe, not the idea again
    r = lesson08.check_body_leg_jacobian(transposed, seed=1, verbose=False)
    assert r.stage >= 2 and "R dtheta" in r.hint


# ---------------------------------------------------------------------------- exercise 2
@pytest.mark.parametrize("seed", [0, 99])
def test_exercise_convergence_order_accepts_the_solution(seed):
    assert lesson08.check_convergence_order(sol.convergence_order, seed=seed, verbose=False)


def test_exercise_convergence_order_rejects_the_rate_and_the_inverse():
    r = lesson08.check_convergence_order(lambda e: float(e[-1] / e[-2]), seed=0, verbose=False)
    assert not r and r.mistake == "rate_not_order"
    r = lesson08.check_convergence_order(lambda e: 1 / sol.convergence_order(e), seed=0, verbose=False)
    assert not r and r.mistake == "inverted_ratio"


def test_exercise_convergence_order_rejects_the_first_errors():
    def wrong(e):
        return float(torch.log(e[2] / e[1]) / torch.log(e[1] / e[0]))

    r = lesson08.check_convergence_order(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "first_three_errors"


# ---------------------------------------------------------------------------- exercise 3
@pytest.mark.parametrize("seed", [0, 7])
def test_exercise_redundant_fk_accepts_the_solution(seed):
    assert lesson08.check_redundant_fk(sol.redundant_fk, seed=seed, verbose=False)


def test_exercise_redundant_fk_solution_is_a_least_squares_minimum():
    # first-order optimality J^T r = 0 at the answer, and the answer is near the true pose
    cases = lesson08.check_redundant_fk.exercise._cases(3)
    assert sorted(len(c.args[0]) for c in cases) == [7, 8, 9, 10]
    for case in cases:
        a, b, legs, x0, R0 = case.args
        x, R = sol.redundant_fk(a, b, legs, x0, R0)
        arm = b @ R.T
        leg = arm + x - a
        u = leg / leg.norm(dim=-1, keepdim=True)
        J = torch.cat([u, torch.linalg.cross(arm, u, dim=-1)], dim=1)
        r = leg.norm(dim=-1) - legs
        assert float((J.T @ r).abs().max()) < 1e-8 * float(J.abs().max())
        assert float(r.abs().max()) < 0.5  # the noise is 0.05 mm: the fit explains all but the noise


def test_exercise_redundant_fk_rejects_the_first_six_legs_and_the_package_call():
    ex = lesson08.check_redundant_fk.exercise
    assert ex.audit_forbidden(seed=0) == []

    def six_six(a, b, legs, x, R):  # a learner's one-liner through gspfk on six of the legs
        s = gspfk.forward_kinematics(gspfk.GSPGeometry(a[:6], b[:6]), legs[:6], (x, R), box=None, tol_mm=1e-12)
        return s.position_mm, s.rotation

    r = lesson08.check_redundant_fk(six_six, seed=0, verbose=False)
    assert not r and r.mistake == "first_six_legs"
    # gspfk's 6-6 geometry cannot even take the n legs
    r = lesson08.check_redundant_fk(lambda a, b, legs, x, R: gspfk.GSPGeometry(a, b), seed=0, verbose=False)
    assert not r and r.attempted


def test_exercise_redundant_fk_rejects_one_step_and_squared_lengths():
    def one_step(a, b, legs, x, R):
        return sol.redundant_fk(a, b, legs, x, R, max_iter=1)

    r = lesson08.check_redundant_fk(one_step, seed=2, verbose=False)
    assert not r and r.mistake == "one_step"

    def squared(a, b, legs, x, R):
        for _ in range(40):
            arm = b @ R.T
            leg = arm + x - a
            J = torch.cat([leg, torch.linalg.cross(arm, leg, dim=-1)], dim=1)
            d = torch.linalg.lstsq(J, -((leg * leg).sum(-1) - legs**2)[:, None] / 2).solution[:, 0]
            x, R = x + d[:3], so3_exp(d[3:]) @ R
        return x, R

    r = lesson08.check_redundant_fk(squared, seed=2, verbose=False)
    assert not r and r.mistake == "squared_lengths"

    def additive(a, b, legs, x, R):
        xs, Rs = sol.redundant_fk(a, b, legs, x, R)
        return xs, Rs + 1e-3 * torch.eye(3, dtype=Rs.dtype)

    r = lesson08.check_redundant_fk(additive, seed=2, verbose=False)
    assert not r and "not a rotation" in r.message


# ---------------------------------------------------------------------------- all
def test_exercise_lesson08_stubs_are_not_attempted(monkeypatch):
    def stub(*args, **kwargs):
        raise NotImplementedError

    checks = (lesson08.check_body_leg_jacobian, lesson08.check_convergence_order, lesson08.check_redundant_fk)
    monkeypatch.setenv("GSPFK_FAST", "0")
    for check in checks:
        r = check(stub, seed=0, verbose=False)
        assert not r and not r.attempted
    monkeypatch.setenv("GSPFK_FAST", "1")
    for check in checks:
        r = check(stub, seed=0, verbose=False)
        assert not r and r.used_reference and r.reference_passed
