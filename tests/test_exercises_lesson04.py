"""Lesson 04's checkers accept the reference solutions, reject the typical wrong answers with the
hint that fits, and reject a one-line call of the package function where one exists."""

import math

import pytest
import torch

from gspfk import rotations
from gspfk.course import lesson04, reset_attempts
from gspfk.course.solutions import lesson04 as sol

F64 = torch.float64


def _unit(v):
    return v / v.norm(dim=-1, keepdim=True)


# ---------------------------------------------------------------- Exercise 1: ZYX angles
@pytest.mark.parametrize("seed", [0, 7])
def test_zyx_accepts_the_solution_and_its_angles_rebuild_the_matrix(seed):
    assert lesson04.check_zyx_from_matrix(sol.zyx_from_matrix, seed=seed, verbose=False)
    R = rotations.so3_exp(torch.randn(50, 3, generator=torch.Generator().manual_seed(seed), dtype=F64) * 2)
    a = sol.zyx_from_matrix(R)
    torch.testing.assert_close(lesson04.zyx_to_matrix(a), R)
    assert (a[:, 1].abs() <= math.pi / 2).all()


def test_zyx_accepts_another_valid_triple_at_the_lock():
    # at theta = +90 deg only phi - psi is defined: put all of it in psi... or split it differently
    def split(R):
        a = sol.zyx_from_matrix(R)
        lock = torch.hypot(R[..., 0, 0], R[..., 1, 0]) < 1e-9
        shift = torch.where(lock, 0.3 * torch.sign(a[..., 1]), torch.zeros_like(a[..., 0]))
        return torch.stack([a[..., 0] + shift, a[..., 1], a[..., 2] + shift.abs()], -1)

    assert lesson04.check_zyx_from_matrix(split, seed=1, verbose=False)


def test_zyx_rejects_the_package_call_of_the_lessons_convention():
    ex = lesson04.check_zyx_from_matrix.exercise
    assert ex.audit_forbidden(seed=0) == []
    r = lesson04.check_zyx_from_matrix(rotations.matrix_to_euler, seed=0, verbose=False)
    assert not r and r.attempted and r.mistake == "xyz_convention"


def _naive(R):
    return torch.stack(
        [
            torch.atan2(R[..., 1, 0], R[..., 0, 0]),
            torch.atan2(-R[..., 2, 0], torch.hypot(R[..., 0, 0], R[..., 1, 0])),
            torch.atan2(R[..., 2, 1], R[..., 2, 2]),
        ],
        -1,
    )


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lambda R: sol.zyx_from_matrix(R).flip(-1), "reversed_order"),
        (lambda R: sol.zyx_from_matrix(R.transpose(-1, -2)), "transposed"),
        (lambda R: torch.rad2deg(sol.zyx_from_matrix(R)), "degrees"),
        (_naive, "no_lock_branch"),
    ],
)
def test_zyx_names_the_mistake(wrong, mistake):
    r = lesson04.check_zyx_from_matrix(wrong, seed=2, verbose=False)
    assert not r and r.attempted and r.mistake == mistake


def test_zyx_asin_route_fails_where_rounding_pushes_past_one():
    def asin_route(R):
        a = sol.zyx_from_matrix(R)
        return torch.stack([a[..., 0], torch.asin(-R[..., 2, 0]), a[..., 2]], -1)

    r = lesson04.check_zyx_from_matrix(asin_route, seed=3, verbose=False)
    assert not r and "NaN" in r.message


def test_zyx_hints_are_staged():
    reset_attempts("zyx_from_matrix")
    first = lesson04.check_zyx_from_matrix(_naive, seed=4, verbose=False)
    second = lesson04.check_zyx_from_matrix(_naive, seed=5, verbose=False)
    assert first.stage == 1 and "gimbal-lock" in first.hint and "atan2(-R[0, 1]" not in first.hint
    assert second.stage == 2 and "atan2(-R[0, 1]" in second.hint
    reset_attempts("zyx_from_matrix")


# ---------------------------------------------------------------- Exercise 2: 6D, columns (warm-up)
@pytest.mark.parametrize("seed", [0, 11])
def test_six_d_columns_accepts_the_solution_and_matches_the_rows_map_transposed(seed):
    assert lesson04.check_six_d_columns_to_matrix(sol.six_d_columns_to_matrix, seed=seed, verbose=False)
    a = torch.randn(10, 3, 2, generator=torch.Generator().manual_seed(seed), dtype=F64)
    rows = rotations.rotation_6d_to_matrix(a.transpose(-1, -2).reshape(10, 6))
    torch.testing.assert_close(sol.six_d_columns_to_matrix(a), rows.transpose(-1, -2))


def test_six_d_columns_rejects_the_package_call():
    ex = lesson04.check_six_d_columns_to_matrix.exercise
    assert ex.audit_forbidden(seed=0) == []
    r = lesson04.check_six_d_columns_to_matrix(rotations.rotation_6d_to_matrix, seed=0, verbose=False)
    assert not r and r.attempted


def _columns_with(build):
    def answer(a):
        b1, b2 = build(a[..., :, 0], a[..., :, 1])
        return torch.stack([b1, b2, torch.linalg.cross(b1, b2, dim=-1)], dim=-1)

    return answer


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lambda a: sol.six_d_columns_to_matrix(a).transpose(-1, -2), "rows_not_columns"),
        (
            _columns_with(lambda a1, a2: (a1, _unit(a2 - (a1 * a2).sum(-1, keepdim=True) * a1))),
            "first_vector_not_normalised",
        ),
        (_columns_with(lambda a1, a2: (_unit(a1), _unit(a2))), "no_projection"),
        (
            lambda a: sol.six_d_columns_to_matrix(a) * torch.tensor([1.0, 1.0, -1.0], dtype=F64),
            "left_handed",
        ),
        (
            lambda a: rotations.rotation_6d_to_matrix(a.reshape(a.shape[:-2] + (6,))).transpose(-1, -2),
            "read_in_memory_order",
        ),
    ],
)
def test_six_d_columns_names_the_mistake(wrong, mistake):
    r = lesson04.check_six_d_columns_to_matrix(wrong, seed=1, verbose=False)
    assert not r and r.attempted and r.mistake == mistake


# ---------------------------------------------------------------- Exercise 3: chordal mean
@pytest.mark.parametrize("seed", [0, 5])
def test_chordal_mean_accepts_the_solution_and_it_beats_random_rotations(seed):
    assert lesson04.check_chordal_mean(sol.chordal_mean, seed=seed, verbose=False)
    g = torch.Generator().manual_seed(seed)
    R = rotations.so3_exp(torch.randn(8, 5, 3, generator=g, dtype=F64) * 2)
    w = 0.1 + torch.rand(8, 5, generator=g, dtype=F64)
    mean = sol.chordal_mean(R, w)
    torch.testing.assert_close(torch.linalg.det(mean), torch.ones(8, dtype=F64))

    def cost(Q):
        return (w * ((Q.unsqueeze(1) - R) ** 2).sum((-2, -1))).sum(-1)

    others = rotations.so3_exp(torch.randn(200, 8, 3, generator=g, dtype=F64) * 2)
    assert (cost(mean) <= torch.stack([cost(Q) for Q in others]).amin(0) + 1e-12).all()


def test_chordal_mean_cases_include_sums_with_a_negative_determinant():
    cases = lesson04._mean_cases(torch.Generator().manual_seed(0))
    dets = [torch.linalg.det(lesson04._weighted_sum(*c.args)) for c in cases]
    assert (dets[1] < 0).all() and (dets[2] > 0).all()


def test_chordal_mean_accepts_the_package_projection_applied_to_the_weighted_sum():
    # the lesson says any function of gspfk.rotations may be used: the idea is the weighted sum
    def via_package(R, w):
        M = (w[..., None, None] * R).sum(-3)
        return rotations.rotation_9d_to_matrix(M.reshape(-1, 9)).reshape(M.shape)

    assert lesson04.check_chordal_mean(via_package, seed=2, verbose=False)


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lambda R, w: lesson04._polar(lesson04._weighted_sum(R, w)), "no_det_correction"),
        (lambda R, w: sol.chordal_mean(R, torch.ones_like(w)), "unweighted"),
        (lambda R, w: lesson04._weighted_sum(R, w) / w.sum(-1)[..., None, None], "no_projection"),
        (lesson04._quaternion_mean, "quaternion_average"),
        (lesson04._euler_mean, "euler_average"),
    ],
)
def test_chordal_mean_names_the_mistake(wrong, mistake):
    r = lesson04.check_chordal_mean(wrong, seed=3, verbose=False)
    assert not r and r.attempted and r.mistake == mistake


def test_chordal_mean_gram_schmidt_is_named():
    def gram_schmidt(R, w):
        M = lesson04._weighted_sum(R, w)
        return rotations.rotation_6d_to_matrix(M[..., :2, :].reshape(M.shape[:-2] + (6,)))

    r = lesson04.check_chordal_mean(gram_schmidt, seed=3, verbose=False)
    assert not r and r.mistake == "gram_schmidt"


# ---------------------------------------------------------------- stubs
def test_lesson04_stubs_are_not_attempted_and_fast_mode_grades_the_reference(monkeypatch, capsys):
    def stub(*args):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", "0")
    for checker in (
        lesson04.check_zyx_from_matrix,
        lesson04.check_six_d_columns_to_matrix,
        lesson04.check_chordal_mean,
    ):
        r = checker(stub, seed=0, verbose=False)
        assert not r and not r.attempted and not r.used_reference
    monkeypatch.setenv("GSPFK_FAST", "1")
    r = lesson04.check_chordal_mean(stub, seed=0)
    assert not r and r.used_reference and r.reference_passed
    assert capsys.readouterr().out.startswith("NOT ATTEMPTED (reference graded: PASS)")
