"""Lesson 09's checkers accept the reference solutions and reject the typical wrong answers."""

import pytest
import torch

import gspfk
from gspfk.course import lesson09
from gspfk.course.solutions import lesson09 as sol
from gspfk.rotations import geodesic_angle


def test_exercise_ambiguous_candidates_are_the_worst_conditioned_poses():
    geom = gspfk.GSPGeometry.paper()
    poses = gspfk.sample_poses(100_000, generator=torch.Generator().manual_seed(0))
    cond = torch.linalg.cond(gspfk.leg_jacobian(geom, poses.position_mm, poses.rotation))
    top = cond.argsort(descending=True)[:8]
    assert set(top.tolist()) == set(sol.AMBIGUITY_CANDIDATES)
    assert set(top[:2].tolist()) == lesson09._largest_condition()


def test_exercise_ambiguous_poses_accepts_the_solution_and_it_is_a_real_choice():
    answer = sol.ambiguous_poses()
    assert lesson09.check_ambiguous_poses(answer, verbose=False)
    # some, not all, candidates are ambiguous: the answer is neither empty nor everything
    assert 0 < len(answer) < len(sol.AMBIGUITY_CANDIDATES)


def test_exercise_ambiguous_poses_rejects_all_and_the_largest_condition_numbers():
    r = lesson09.check_ambiguous_poses(set(sol.AMBIGUITY_CANDIDATES), verbose=False)
    assert not r and r.mistake == "all_candidates"
    r = lesson09.check_ambiguous_poses({40587, 95901}, verbose=False)
    assert not r and r.mistake == "largest_condition"
    r = lesson09.check_ambiguous_poses({15620}, verbose=False)
    assert not r and r.attempted


@pytest.mark.parametrize("seed", [0, 11])
def test_exercise_pick_branch_accepts_the_solution(seed):
    assert lesson09.check_pick_branch(sol.pick_branch, seed=seed, verbose=False)


def _dist(X, R, x_prev, R_prev):
    return torch.linalg.norm(X - x_prev, dim=-1), geodesic_angle(R, R_prev.expand_as(R))


def test_exercise_pick_branch_rejects_position_only():
    def wrong(X, R, x_prev, R_prev, radius_mm):
        return int(torch.argmin(_dist(X, R, x_prev, R_prev)[0]))

    r = lesson09.check_pick_branch(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "position_only"


def test_exercise_pick_branch_rejects_degrees_for_radians():
    def wrong(X, R, x_prev, R_prev, radius_mm):
        moved, turned = _dist(X, R, x_prev, R_prev)
        return int(torch.argmin(moved + radius_mm * torch.rad2deg(turned)))

    r = lesson09.check_pick_branch(wrong, seed=1, verbose=False)
    assert not r and r.mistake == "angle_in_degrees"


def test_exercise_pick_branch_rejects_the_farthest_and_rotation_only():
    def farthest(X, R, x_prev, R_prev, radius_mm):
        moved, turned = _dist(X, R, x_prev, R_prev)
        return int(torch.argmax(moved + radius_mm * turned))

    r = lesson09.check_pick_branch(farthest, seed=2, verbose=False)
    assert not r and r.mistake == "farthest"

    def rotation_only(X, R, x_prev, R_prev, radius_mm):
        return int(torch.argmin(_dist(X, R, x_prev, R_prev)[1]))

    r = lesson09.check_pick_branch(rotation_only, seed=2, verbose=False)
    assert not r and r.mistake == "rotation_only"


@pytest.mark.parametrize("seed", [0, 5])
def test_exercise_axis_error_quantile_accepts_the_solution(seed):
    assert lesson09.check_axis_error_quantile(sol.axis_error_quantile, seed=seed, verbose=False)


def test_exercise_axis_error_quantile_rejects_the_euclidean_norm():
    def wrong(pred, truth, q):
        return float(torch.quantile(torch.linalg.norm(pred - truth, dim=-1), q))

    r = lesson09.check_axis_error_quantile(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "euclidean_error"


def test_exercise_axis_error_quantile_rejects_the_worst_axis_and_signed_errors():
    def worst_axis(pred, truth, q):
        return float(torch.quantile((pred - truth).abs().amax(-1), q))

    r = lesson09.check_axis_error_quantile(worst_axis, seed=0, verbose=False)
    assert not r and r.mistake == "worst_axis_per_pose"

    def signed(pred, truth, q):
        return float(torch.quantile((pred - truth).flatten(), q))

    r = lesson09.check_axis_error_quantile(signed, seed=0, verbose=False)
    assert not r and r.mistake == "signed_error"


def test_exercise_lesson09_stubs_are_not_attempted(monkeypatch):
    def stub(*args, **kwargs):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", "0")
    assert not lesson09.check_ambiguous_poses(..., verbose=False).attempted
    for check in (lesson09.check_pick_branch, lesson09.check_axis_error_quantile):
        r = check(stub, seed=0, verbose=False)
        assert not r and not r.attempted
