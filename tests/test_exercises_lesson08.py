"""Lesson 08's checkers accept the reference solutions and reject the typical wrong answers."""

import pytest
import torch

from gspfk.course import lesson08
from gspfk.course.solutions import lesson08 as sol
from gspfk.ik import inverse_kinematics, leg_jacobian
from gspfk.rotations import skew, so3_exp


@pytest.mark.parametrize("seed", [0, 123])
def test_exercise_newton_step_accepts_the_solution(seed):
    assert lesson08.check_newton_step(sol.newton_step, seed=seed, verbose=False)


def _direction(geom, legs, x, R, *, transpose=False, sign=-1.0):
    r = inverse_kinematics(geom, x, R) - legs
    J = leg_jacobian(geom, x, R)
    return torch.linalg.solve(J.T if transpose else J, sign * r)


def test_exercise_newton_step_rejects_a_transposed_jacobian():
    def wrong(geom, legs, x, R):
        d = _direction(geom, legs, x, R, transpose=True)
        return x + d[:3], so3_exp(d[3:]) @ R

    r = lesson08.check_newton_step(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "transposed_jacobian"


def test_exercise_newton_step_rejects_an_additive_rotation_update():
    def wrong(geom, legs, x, R):
        d = _direction(geom, legs, x, R)
        return x + d[:3], R + skew(d[3:])

    r = lesson08.check_newton_step(wrong, seed=1, verbose=False)
    assert not r and r.mistake == "additive_rotation"


def test_exercise_newton_step_rejects_the_wrong_residual_sign():
    def wrong(geom, legs, x, R):
        d = _direction(geom, legs, x, R, sign=1.0)
        return x + d[:3], so3_exp(d[3:]) @ R

    r = lesson08.check_newton_step(wrong, seed=2, verbose=False)
    assert not r and r.mistake == "residual_sign"


def test_exercise_newton_step_rejects_a_body_frame_update():
    def wrong(geom, legs, x, R):
        d = _direction(geom, legs, x, R)
        return x + d[:3], R @ so3_exp(d[3:])

    r = lesson08.check_newton_step(wrong, seed=3, verbose=False)
    assert not r and r.mistake == "right_multiplied_update"


@pytest.mark.parametrize("seed", [0, 7])
def test_exercise_line_search_accepts_the_solution(seed):
    assert lesson08.check_line_search_step(sol.line_search_step, seed=seed, verbose=False)


def test_exercise_line_search_cases_are_hard_starts():
    # at least one case where the full Newton step increases |r|: a checker that could not fail
    # the plain step would test nothing
    cases = lesson08.check_line_search_step.exercise._cases(0)
    worse = 0
    for case in cases:
        geom, legs, x, R = case.args
        x1, R1 = sol.newton_step(geom, legs, x, R)
        r0 = inverse_kinematics(geom, x, R) - legs
        r1 = inverse_kinematics(geom, x1, R1) - legs
        worse += int(r1.norm() > r0.norm())
        xs, Rs = sol.line_search_step(geom, legs, x, R, **case.kwargs)
        assert (inverse_kinematics(geom, xs, Rs) - legs).norm() < r0.norm()
    assert worse >= 2


def test_exercise_line_search_rejects_accepting_every_step():
    def wrong(geom, legs, x, R, c=1e-4):
        return sol.newton_step(geom, legs, x, R)

    r = lesson08.check_line_search_step(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "accepts_every_step"


def test_exercise_line_search_rejects_a_plain_decrease_test():
    def wrong(geom, legs, x, R, c=1e-4):
        r0 = inverse_kinematics(geom, x, R) - legs
        d = torch.linalg.solve(leg_jacobian(geom, x, R), -r0)
        alpha = 1.0
        for _ in range(21):
            xa, Ra = x + alpha * d[:3], so3_exp(alpha * d[3:]) @ R
            if (inverse_kinematics(geom, xa, Ra) - legs).norm() < r0.norm():
                return xa, Ra
            alpha /= 2
        return x, R

    r = lesson08.check_line_search_step(wrong, seed=4, verbose=False)
    assert not r and r.mistake == "no_sufficient_decrease"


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


def test_exercise_lesson08_stubs_are_not_attempted(monkeypatch):
    def stub(*args, **kwargs):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", "0")
    for check in (lesson08.check_newton_step, lesson08.check_line_search_step, lesson08.check_convergence_order):
        r = check(stub, seed=0, verbose=False)
        assert not r and not r.attempted
    monkeypatch.setenv("GSPFK_FAST", "1")
    assert lesson08.check_convergence_order(stub, seed=0, verbose=False).used_reference
