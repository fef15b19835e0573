"""Lesson 09's checkers accept the reference solutions, reject the typical wrong answers, and tell a
stub from an attempt."""

import math

import pytest
import torch

import gspfk
from gspfk.course import lesson09
from gspfk.course.solutions import lesson09 as sol
from gspfk.rotations import geodesic_angle, so3_exp, so3_log

CHECKS = (
    lesson09.check_newton_iterations,
    lesson09.check_singular_crossing,
    lesson09.check_pick_branch,
    lesson09.check_branch_probability,
)


def test_exercise_ambiguous_candidates_are_the_worst_conditioned_poses():
    geom = gspfk.GSPGeometry.paper()
    poses = gspfk.sample_poses(100_000, generator=torch.Generator().manual_seed(0))
    cond = torch.linalg.cond(gspfk.leg_jacobian(geom, poses.position_mm, poses.rotation))
    top = cond.argsort(descending=True)[:8]
    assert set(top.tolist()) == set(sol.AMBIGUITY_CANDIDATES)


@pytest.mark.parametrize("check", CHECKS, ids=lambda c: c.__name__)
@pytest.mark.parametrize("seed", [0, 13])
def test_exercise_lesson09_accepts_the_solution(check, seed):
    assert check(check.exercise.reference, seed=seed, verbose=False)


@pytest.mark.parametrize("check", CHECKS, ids=lambda c: c.__name__)
def test_exercise_lesson09_recognises_each_listed_mistake(check):
    for m in check.exercise.mistakes:
        r = check(m.output, seed=0, verbose=False)
        assert not r and r.attempted and r.mistake == m.name, (m.name, r)


# ---------------------------------------------------------------------------- Newton's count
def test_exercise_newton_iterations_matches_the_recurrence_it_models():
    # the closed form is the count of an actual run of e <- c e^2
    e0 = torch.logspace(-4, 2.9, 300, dtype=torch.float64)
    for tol, c in [(1e-9, 1e-3), (1e-6, 0.02)]:
        want = []
        for e in (e0[e0 * c < 1]).tolist():
            k = 0
            while e > tol:
                e, k = c * e * e, k + 1
            want.append(k)
        got = sol.newton_iterations(e0[e0 * c < 1], tol, c)
        assert got.dtype == torch.int64 and got.tolist() == want


def test_exercise_newton_iterations_rejects_the_rule_of_thumb_and_a_simulation_passes():
    def rule_of_thumb(e0, tol, c):  # the lesson's log2(log tol / log e0), no constant
        return torch.ceil(torch.log2(math.log(tol) / torch.log(e0))).clamp_min(0).long()

    r = lesson09.check_newton_iterations(rule_of_thumb, seed=0, verbose=False)
    assert not r and r.mistake == "no_constant"

    def simulate(e0, tol, c):  # running the recurrence is a right answer too
        out = []
        for e in e0.tolist():
            k = 0
            while e > tol:
                e, k = c * e * e, k + 1
            out.append(k)
        return torch.tensor(out)

    assert lesson09.check_newton_iterations(simulate, seed=3, verbose=False)


# ---------------------------------------------------------------------------- the singular crossing
def test_exercise_singular_crossing_is_a_zero_of_det_j_with_a_sign_change():
    case = lesson09.check_singular_crossing.exercise._cases(0)[0]
    geom, x0, R0, x1, R1 = case.args
    s = sol.singular_crossing(*case.args)
    x, R = sol.path_pose(x0, R0, x1, R1, [s - 1e-6, s + 1e-6])
    det = torch.linalg.det(gspfk.leg_jacobian(geom, x, R))
    assert 0 < s < 1 and float(det[0] * det[1]) < 0


def test_exercise_singular_crossing_rejects_a_coarse_grid_and_the_rotation_vector_path():
    def coarse(geom, x0, R0, x1, R1):
        s = torch.linspace(0, 1, 40, dtype=torch.float64)
        x, R = sol.path_pose(x0, R0, x1, R1, s)
        d = torch.linalg.det(gspfk.leg_jacobian(geom, x, R))
        return float(s[int((d.sign() != d[0].sign()).nonzero()[0])])

    r = lesson09.check_singular_crossing(coarse, seed=0, verbose=False)
    assert not r and r.mistake == "first_tick"

    def rotvec(geom, x0, R0, x1, R1):
        def det(s):
            R = so3_exp((1 - s) * so3_log(R0) + s * so3_log(R1))
            return float(torch.linalg.det(gspfk.leg_jacobian(geom, x0 + s * (x1 - x0), R)))

        lo, hi = 0.0, 1.0
        grid = [k / 400 for k in range(401)]
        k = next(i for i, s in enumerate(grid) if det(s) * det(0.0) < 0)
        lo, hi = grid[k - 1], grid[k]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            lo, hi = (mid, hi) if det(mid) * det(lo) > 0 else (lo, mid)
        return 0.5 * (lo + hi)

    r = lesson09.check_singular_crossing(rotvec, seed=0, verbose=False)
    assert not r and r.mistake == "rotation_vector_lerp"


# ---------------------------------------------------------------------------- pick the branch
def _dist(X, R, x_prev, R_prev):
    return torch.linalg.norm(X - x_prev, dim=-1), geodesic_angle(R, R_prev.expand_as(R))


def test_exercise_pick_branch_rejects_position_only_and_degrees():
    def wrong(X, R, x_prev, R_prev, radius_mm):
        return int(torch.argmin(_dist(X, R, x_prev, R_prev)[0]))

    r = lesson09.check_pick_branch(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "position_only"

    def degrees(X, R, x_prev, R_prev, radius_mm):
        moved, turned = _dist(X, R, x_prev, R_prev)
        return int(torch.argmin(moved + radius_mm * torch.rad2deg(turned)))

    r = lesson09.check_pick_branch(degrees, seed=1, verbose=False)
    assert not r and r.mistake == "angle_in_degrees"


# ---------------------------------------------------------------------------- the branch probability
def test_exercise_branch_probability_agrees_with_a_simulation():
    g = torch.Generator().manual_seed(3)
    x_true = torch.tensor([[0.0, 0.0, 0.0]], dtype=torch.float64)
    x_other = torch.tensor([[6.0, -3.0, 2.0]], dtype=torch.float64)
    A = torch.randn(3, 3, generator=g, dtype=torch.float64) * 3.0
    cov = (A @ A.T)[None]
    starts = x_true + torch.randn(200_000, 3, generator=g, dtype=torch.float64) @ torch.linalg.cholesky(cov[0]).T
    nearer = (starts - x_true).norm(dim=-1) < (starts - x_other).norm(dim=-1)
    p = float(sol.branch_probability(x_true, x_other, cov)[0])
    assert 0.55 < p < 0.99 and abs(float(nearer.double().mean()) - p) < 0.005


def test_exercise_branch_probability_works_in_float32():
    case = lesson09.check_branch_probability.exercise._cases(0)[0]
    want = sol.branch_probability(*case.args)

    def float32(xt, xo, cov):
        return sol.branch_probability(xt.float(), xo.float(), cov.float()).double()

    assert torch.allclose(float32(*case.args), want, atol=1e-5)
    r = lesson09.check_branch_probability(float32, seed=0, verbose=False)
    assert not r and r.attempted  # float32 misses the 1e-7 tolerance: a precision failure, named so
    assert r.mistake == "precision"


# ---------------------------------------------------------------------------- stubs
@pytest.mark.parametrize("fast", ["0", "1"])
def test_exercise_lesson09_stubs_are_not_attempted(monkeypatch, fast):
    def stub(*args, **kwargs):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", fast)
    for check in CHECKS:
        r = check(stub, seed=0, verbose=False)
        assert not r and not r.attempted
        if fast == "1":
            assert r.used_reference and r.reference_passed
        else:
            assert not r.used_reference
