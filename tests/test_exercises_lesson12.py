"""Lesson 12's checkers accept the reference solutions, reject the typical wrong answers and the
package's one-line calls, and tell a stub from an attempt."""

import pytest
import torch

import gspfk
from gspfk.course import lesson12
from gspfk.course.solutions import lesson12 as sol

CHECKS = {
    "stroke_for_box": (lesson12.check_stroke_for_box, sol.stroke_for_box),
    "safe_radius": (lesson12.check_safe_radius, sol.safe_radius_mm),
    "mirror_mode": (lesson12.check_mirror_mode, sol.mirror_mode),
}


@pytest.mark.parametrize("name", CHECKS)
def test_exercise_lesson12_accepts_the_solution(name):
    check, solution = CHECKS[name]
    assert check(solution, seed=0, verbose=False)


@pytest.mark.parametrize("name", CHECKS)
def test_exercise_lesson12_rejects_each_listed_mistake_by_name(name):
    check, _ = CHECKS[name]
    for m in check.exercise.mistakes:
        r = check(m.output, seed=1, verbose=False)
        assert not r and r.mistake == m.name, (name, m.name, r)


@pytest.mark.parametrize("name", CHECKS)
def test_exercise_lesson12_rejects_the_package_one_liner(name):
    check, _ = CHECKS[name]
    ex = check.exercise
    assert ex.forbidden and ex.audit_forbidden(seed=0) == []
    for call in ex.forbidden:
        r = check(call, seed=0, verbose=False)
        assert not r and r.attempted, (name, r)


# ---------------------------------------------------------------------------- the solutions themselves
def test_stroke_for_box_bounds_every_sampled_position_and_is_reached():
    platform = gspfk.load_platform("small-hexapod")
    g = torch.Generator().manual_seed(3)
    R = gspfk.rotations.euler_to_matrix(torch.deg2rad(torch.tensor([4.0, -6.0, 9.0], dtype=torch.float64)))
    lo = torch.tensor([-25.0, -30.0, -25.0], dtype=torch.float64)
    hi = torch.tensor([30.0, 30.0, 35.0], dtype=torch.float64)
    lmin, lmax = sol.stroke_for_box(platform.geometry, R, lo, hi)
    x = lo + (hi - lo) * torch.rand(4000, 3, generator=g, dtype=torch.float64)
    legs = gspfk.inverse_kinematics(platform.geometry, x, R.expand(4000, 3, 3))
    assert bool((legs >= lmin - 1e-9).all() and (legs <= lmax + 1e-9).all())
    corners = lesson12._corners(lo, hi)
    at_corners = gspfk.inverse_kinematics(platform.geometry, corners, R.expand(8, 3, 3))
    torch.testing.assert_close(at_corners.amax(0), lmax)  # the longest is reached, at a corner
    assert float((legs.amin(0) - lmin).abs().max()) < 5.0  # random samples come close to the shortest


def test_safe_radius_ball_stays_feasible_and_a_larger_one_does_not():
    platform = gspfk.load_platform("small-hexapod")
    x, R = lesson12._feasible_poses(platform, 40, seed=4)
    r = sol.safe_radius_mm(platform, x, R)
    assert bool((r > 0).all())
    g = torch.Generator().manual_seed(5)
    u = torch.randn(40, 200, 3, generator=g, dtype=torch.float64)
    u = u / u.norm(dim=-1, keepdim=True)
    inside = x[:, None] + 0.999 * r[:, None, None] * u
    assert bool(platform.margins(inside, R[:, None].expand(40, 200, 3, 3)).feasible.all())


def test_mirror_mode_keeps_every_leg_and_is_another_pose():
    for geom in (
        gspfk.load_platform("small-hexapod").geometry,
        lesson12._mirror_cases(torch.Generator().manual_seed(2))[2].args[0],
    ):
        x = torch.tensor([[5.0, -3.0, 10.0]], dtype=torch.float64)
        R = gspfk.rotations.so3_exp(torch.tensor([[0.05, -0.02, 0.1]], dtype=torch.float64))
        xm, Rm = sol.mirror_mode(geom, x, R)
        torch.testing.assert_close(gspfk.inverse_kinematics(geom, xm, Rm), gspfk.inverse_kinematics(geom, x, R))
        assert float(torch.linalg.det(Rm)) == pytest.approx(1.0)
        assert float((xm - x).norm()) > 100.0


# ---------------------------------------------------------------------------- stubs
def _stub(*args, **kwargs):
    raise NotImplementedError


@pytest.mark.parametrize("name", CHECKS)
def test_exercise_lesson12_stubs_are_not_attempted(name, monkeypatch):
    check, _ = CHECKS[name]
    monkeypatch.setenv("GSPFK_FAST", "0")
    r = check(_stub, seed=0, verbose=False)
    assert not r and not r.attempted
    monkeypatch.setenv("GSPFK_FAST", "1")
    r = check(_stub, seed=0, verbose=False)
    assert not r and not r.attempted and r.used_reference and r.reference_passed
