"""Lesson 04's checkers accept the reference solutions and reject the typical wrong answers."""

import math

import pytest
import torch

from gspfk import rotations
from gspfk.course import lesson04
from gspfk.course.solutions import lesson04 as sol


def _unit(v):
    return v / v.norm(dim=-1, keepdim=True)


# ---------------------------------------------------------------- 6D
@pytest.mark.parametrize("seed", [0, 11])
def test_exercise_six_d_accepts_the_solution_and_gspfk(seed):
    assert lesson04.check_six_d_to_matrix(sol.six_d_to_matrix, seed=seed, verbose=False)
    assert lesson04.check_six_d_to_matrix(rotations.rotation_6d_to_matrix, seed=seed, verbose=False)


def test_exercise_six_d_rejects_columns_for_rows():
    def columns(d6):
        b1 = _unit(d6[..., :3])
        b2 = _unit(d6[..., 3:] - (b1 * d6[..., 3:]).sum(-1, keepdim=True) * b1)
        return torch.stack([b1, b2, torch.linalg.cross(b1, b2, dim=-1)], dim=-1)

    r = lesson04.check_six_d_to_matrix(columns, seed=0, verbose=False)
    assert not r and r.mistake == "columns_not_rows"


def test_exercise_six_d_rejects_an_unnormalised_first_vector_and_a_missing_projection():
    def unnormalised(d6):
        a1, a2 = d6[..., :3], d6[..., 3:]
        b2 = _unit(a2 - (a1 * a2).sum(-1, keepdim=True) * a1)
        return torch.stack([a1, b2, torch.linalg.cross(a1, b2, dim=-1)], dim=-2)

    r = lesson04.check_six_d_to_matrix(unnormalised, seed=0, verbose=False)
    assert not r and r.mistake == "first_vector_not_normalised"

    def no_projection(d6):
        b1, b2 = _unit(d6[..., :3]), _unit(d6[..., 3:])
        return torch.stack([b1, b2, torch.linalg.cross(b1, b2, dim=-1)], dim=-2)

    r = lesson04.check_six_d_to_matrix(no_projection, seed=0, verbose=False)
    assert not r and r.mistake == "no_projection"


def test_exercise_six_d_rejects_a_left_handed_frame():
    def left(d6):
        R = sol.six_d_to_matrix(d6)
        return torch.stack([R[..., 0, :], R[..., 1, :], torch.linalg.cross(R[..., 1, :], R[..., 0, :])], -2)

    r = lesson04.check_six_d_to_matrix(left, seed=0, verbose=False)
    assert not r and r.mistake == "left_handed"


# ---------------------------------------------------------------- eq. (16)
@pytest.mark.parametrize("seed", [0, 5])
def test_exercise_svd_projection_accepts_the_solution_and_gspfk(seed):
    assert lesson04.check_svd_projection(sol.svd_projection, seed=seed, verbose=False)
    assert lesson04.check_svd_projection(rotations.rotation_9d_to_matrix, seed=seed, verbose=False)


def test_exercise_svd_projection_rejects_a_missing_det_correction():
    def reflection(m):
        U, _, Vh = torch.linalg.svd(m.reshape(-1, 3, 3))
        return U @ Vh

    r = lesson04.check_svd_projection(reflection, seed=0, verbose=False)
    assert not r and r.mistake == "no_det_correction"
    assert (torch.linalg.det(reflection(torch.randn(64, 9, dtype=torch.float64))) < 0).any()


def test_exercise_svd_projection_rejects_a_column_major_reshape_and_gram_schmidt():
    r = lesson04.check_svd_projection(
        lambda m: rotations.rotation_9d_to_matrix(m.reshape(-1, 3, 3).transpose(-1, -2).reshape(-1, 9)),
        seed=0,
        verbose=False,
    )
    assert not r and r.mistake == "transposed"
    r = lesson04.check_svd_projection(lambda m: rotations.rotation_6d_to_matrix(m[..., :6]), seed=0, verbose=False)
    assert not r and r.mistake == "gram_schmidt"


# ---------------------------------------------------------------- eq. (21)
@pytest.mark.parametrize("seed", [0, 3])
def test_exercise_geodesic_angle_accepts_the_solution_and_gspfk(seed):
    assert lesson04.check_geodesic_angle(sol.geodesic_angle, seed=seed, verbose=False)
    assert lesson04.check_geodesic_angle(rotations.geodesic_angle, seed=seed, verbose=False)


def test_exercise_geodesic_angle_rejects_degrees_and_the_frobenius_norm():
    r = lesson04.check_geodesic_angle(lambda a, b: torch.rad2deg(rotations.geodesic_angle(a, b)), seed=0, verbose=False)
    assert not r and r.mistake == "degrees"
    r = lesson04.check_geodesic_angle(lambda a, b: (a - b).flatten(-2).norm(dim=-1), seed=0, verbose=False)
    assert not r and r.mistake == "frobenius_norm"
    r = lesson04.check_geodesic_angle(
        lambda a, b: torch.linalg.norm(rotations.skew(rotations.so3_log(a.transpose(-1, -2) @ b)), dim=(-2, -1)),
        seed=0,
        verbose=False,
    )
    assert not r and r.mistake == "log_frobenius_norm"


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_exercise_geodesic_angle_rejects_an_acos_that_loses_precision_near_zero(seed):
    def acos_angle(a, b):
        c = ((a @ b.transpose(-1, -2)).diagonal(dim1=-2, dim2=-1).sum(-1) - 1) / 2
        return torch.acos(c.clamp(-1, 1))

    r = lesson04.check_geodesic_angle(acos_angle, seed=seed, verbose=False)
    assert not r and r.mistake == "acos_loses_precision"


def test_exercise_geodesic_angle_rejects_the_log_route_near_pi():
    r = lesson04.check_geodesic_angle(
        lambda a, b: rotations.so3_log(a.transpose(-1, -2) @ b).norm(dim=-1), seed=0, verbose=False
    )
    assert not r and r.mistake == "imprecise_near_pi"


def test_exercise_geodesic_angle_reference_is_exact_at_tiny_angles():
    R = rotations.so3_exp(torch.tensor([0.3, -1.0, 2.0], dtype=torch.float64))
    for theta in (1e-9, 1e-6, math.pi - 1e-7):
        dR = rotations.so3_exp(torch.tensor([0.0, 0.0, theta], dtype=torch.float64))
        assert abs(float(sol.geodesic_angle(R, R @ dR)) - theta) < 1e-13


def test_exercise_lesson04_stubs_are_not_attempted_and_fast_mode_grades_the_reference(monkeypatch):
    def stub(*args):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", "0")
    assert not lesson04.check_geodesic_angle(stub, seed=0, verbose=False).attempted
    monkeypatch.setenv("GSPFK_FAST", "1")
    assert lesson04.check_svd_projection(stub, seed=0, verbose=False).used_reference
