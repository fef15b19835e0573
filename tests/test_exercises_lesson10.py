"""Lesson 10's checkers accept the reference solutions and reject the typical wrong answers."""

import pytest
import torch

import gspfk
from gspfk.course import lesson10
from gspfk.course.solutions import lesson10 as sol


@pytest.mark.parametrize("seed", [0, 31])
def test_exercise_lm_step_accepts_the_solution(seed):
    assert lesson10.check_lm_step(sol.lm_step, seed=seed, verbose=False)


def test_exercise_lm_step_rejects_j_jt():
    def wrong(J, r, lam):
        A = J @ J.T
        return torch.linalg.solve(A + lam * torch.diag(A.diagonal()), -(J.T @ r))

    r = lesson10.check_lm_step(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "jjt_normal_equations"


def test_exercise_lm_step_rejects_identity_damping_and_the_wrong_sign():
    def levenberg(J, r, lam):
        A = J.T @ J
        return torch.linalg.solve(A + lam * torch.eye(A.shape[0], dtype=A.dtype), -(J.T @ r))

    r = lesson10.check_lm_step(levenberg, seed=1, verbose=False)
    assert not r and r.mistake == "identity_damping"

    r = lesson10.check_lm_step(lambda J, r, lam: -sol.lm_step(J, r, lam), seed=1, verbose=False)
    assert not r and r.mistake == "wrong_sign"


def test_exercise_lm_step_rejects_an_undamped_step():
    def gauss_newton(J, r, lam):
        return torch.linalg.solve(J.T @ J, -(J.T @ r))

    r = lesson10.check_lm_step(gauss_newton, seed=2, verbose=False)
    assert not r and r.mistake == "undamped"


def test_exercise_identifiable_from_heights_accepts_the_rank_and_rejects_the_gauge_slips():
    answer = sol.identifiable_from_heights()
    assert answer == 36  # 42 unknowns less 3 platform-frame turns, 2 horizontal shifts, 1 vertical turn
    assert lesson10.check_identifiable_from_heights(answer, verbose=False)
    for wrong, name in [(42, "no_gauge"), (39, "platform_turn_only"), (33, "without_offsets")]:
        r = lesson10.check_identifiable_from_heights(wrong, verbose=False)
        assert not r and r.mistake == name
    assert not lesson10.check_identifiable_from_heights("36", verbose=False)


def test_exercise_identifiable_from_heights_gauge_directions_are_null():
    # the six invisible motions, built by hand, are null directions of the height Jacobian
    nominal = gspfk.GSPGeometry.paper()
    legs = gspfk.make_dataset(nominal, 12, seed=5).leg_lengths_mm
    theta0 = torch.cat([nominal.base_points_mm.flatten(), nominal.top_points_mm.flatten(), torch.zeros(6).double()])

    def heights(theta):
        g = gspfk.GSPGeometry(theta[:18].view(6, 3), theta[18:36].view(6, 3), nominal.pivot_mm)
        return gspfk.forward_kinematics(g, legs - theta[36:], box=None, tol_mm=1e-11).position_mm[:, 2]

    J = torch.autograd.functional.jacobian(heights, theta0)
    A, B = nominal.base_points_mm, nominal.top_points_mm - nominal.pivot_mm
    e = torch.eye(3, dtype=torch.float64)
    gauges = []
    for k in range(3):  # turn the top points about the pivot
        gauges.append(torch.cat([torch.zeros(18).double(), torch.linalg.cross(e[k].expand(6, 3), B).flatten()]))
    for k in range(2):  # shift the base horizontally
        gauges.append(torch.cat([e[k].expand(6, 3).flatten(), torch.zeros(18).double()]))
    gauges.append(torch.cat([torch.linalg.cross(e[2].expand(6, 3), A).flatten(), torch.zeros(18).double()]))
    for v in gauges:
        v = torch.cat([v, torch.zeros(6).double()])
        assert (J @ v).abs().max() < 1e-8 * J.abs().max() * v.abs().max()


def test_exercise_fit_from_positions_accepts_the_solution():
    assert lesson10.check_fit_from_positions(sol.fit_from_positions, seed=0, verbose=False)


def test_exercise_fit_from_positions_rejects_the_drawing_and_a_fit_without_offsets():
    r = lesson10.check_fit_from_positions(lambda nom, legs, x: (nom, torch.zeros(6)), seed=0, verbose=False)
    assert not r and r.mistake == "nominal"

    def no_offsets(nominal, legs, x):
        return gspfk.calibrate_from_fk(nominal, legs, x, None).geometry, torch.zeros(6)

    r = lesson10.check_fit_from_positions(no_offsets, seed=0, verbose=False)
    assert not r and r.mistake == "no_offsets"
    r = lesson10.check_fit_from_positions(lambda nom, legs, x: "geometry", seed=0, verbose=False)
    assert not r and r.attempted


def test_exercise_lesson10_stubs_are_not_attempted(monkeypatch):
    def stub(*args, **kwargs):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", "0")
    assert not lesson10.check_identifiable_from_heights(..., verbose=False).attempted
    for check in (lesson10.check_lm_step, lesson10.check_fit_from_positions):
        r = check(stub, seed=0, verbose=False)
        assert not r and not r.attempted
