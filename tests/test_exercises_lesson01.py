"""Lesson 01's checkers accept the reference solution and reject the typical wrong answers."""

import pytest
import torch

import gspfk
from gspfk.course import lesson01
from gspfk.course.solutions import lesson01 as sol
from gspfk.rotations import euler_to_matrix, quaternion_to_matrix


def test_exercise_leg_lengths_accepts_the_solution():
    assert lesson01.check_leg_lengths(sol.leg_lengths, seed=0, verbose=False)
    assert lesson01.check_leg_lengths(sol.leg_lengths, seed=123, verbose=False)


def test_exercise_leg_lengths_rejects_a_sign_error_in_eq4():
    def wrong(a, b, x, q):
        return (b @ quaternion_to_matrix(q / q.norm()).T - x - a).norm(dim=-1)

    r = lesson01.check_leg_lengths(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "sign_error_eq4"


def test_exercise_leg_lengths_rejects_an_unnormalised_quaternion():
    def wrong(a, b, x, q):
        w, qx, qy, qz = q  # the textbook entries without dividing by |q|^2
        R = torch.stack(
            [
                torch.stack([w * w + qx * qx - qy * qy - qz * qz, 2 * (qx * qy - w * qz), 2 * (qx * qz + w * qy)]),
                torch.stack([2 * (qx * qy + w * qz), w * w - qx * qx + qy * qy - qz * qz, 2 * (qy * qz - w * qx)]),
                torch.stack([2 * (qx * qz - w * qy), 2 * (qy * qz + w * qx), w * w - qx * qx - qy * qy + qz * qz]),
            ]
        )
        return (b @ R.T + x - a).norm(dim=-1)

    r = lesson01.check_leg_lengths(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "unnormalised_quaternion"


def test_exercise_leg_lengths_rejects_a_transposed_rotation():
    def wrong(a, b, x, q):
        return (b @ quaternion_to_matrix(q / q.norm()) + x - a).norm(dim=-1)

    r = lesson01.check_leg_lengths(wrong, seed=0, verbose=False)
    assert not r and r.mistake == "transposed_rotation"


def test_exercise_stub_is_not_attempted_and_fast_mode_grades_the_reference(monkeypatch, capsys):
    def stub(a, b, x, q):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", "0")
    r = lesson01.check_leg_lengths(stub, seed=0)
    assert not r and not r.attempted and "NOT ATTEMPTED" in capsys.readouterr().out
    monkeypatch.setenv("GSPFK_FAST", "1")
    r = lesson01.check_leg_lengths(stub, seed=0)
    assert r and r.used_reference


def test_exercise_checker_reports_a_crash_as_a_failure():
    r = lesson01.check_leg_lengths(lambda a, b, x, q: 1 / 0, seed=0, verbose=False)
    assert not r and r.attempted and "ZeroDivisionError" in r.message


# ---------------------------------------------------------------------------- R(q)
def test_exercise_wxyz_quaternion_to_matrix_accepts_the_solution_and_matches_gspfk():
    assert lesson01.check_wxyz_quaternion_to_matrix(sol.wxyz_quaternion_to_matrix, seed=0, verbose=False)
    q = torch.randn(16, 4, generator=torch.Generator().manual_seed(3), dtype=torch.float64)
    torch.testing.assert_close(sol.wxyz_quaternion_to_matrix(q), quaternion_to_matrix(q / q.norm(dim=-1, keepdim=True)))


def _r_of_q(w, x, y, z):
    rows = [
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ]
    return torch.stack([torch.stack(r, -1) for r in rows], -2)


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lambda q: _r_of_q(*q.unbind(-1)), "unnormalised_quaternion"),
        (
            lambda q: _r_of_q(*(q / q.norm(dim=-1, keepdim=True)).unbind(-1)).transpose(-1, -2),
            "conjugate_or_transposed",
        ),
        (lambda q: _r_of_q(*(q / q.norm(dim=-1, keepdim=True))[..., [3, 0, 1, 2]].unbind(-1)), "xyzw_order"),
        (
            lambda q: quaternion_to_matrix(q / q.norm(dim=-1, keepdim=True)) * q.norm(dim=-1)[..., None, None] ** 2,
            "homogeneous_form_unnormalised",
        ),
    ],
)
def test_exercise_wxyz_quaternion_to_matrix_names_the_mistake(wrong, mistake):
    r = lesson01.check_wxyz_quaternion_to_matrix(wrong, seed=1, verbose=False)
    assert not r and r.mistake == mistake


def test_exercise_wxyz_quaternion_to_matrix_rejects_an_unbatched_answer():
    r = lesson01.check_wxyz_quaternion_to_matrix(
        lambda q: sol.wxyz_quaternion_to_matrix(q.reshape(-1, 4)[0]), seed=0, verbose=False
    )
    assert not r and r.attempted and r.mistake is None


# ---------------------------------------------------------------------------- Euler XYZ
def test_exercise_euler_xyz_deg_to_matrix_accepts_the_solution_and_matches_gspfk():
    assert lesson01.check_euler_xyz_deg_to_matrix(sol.euler_xyz_deg_to_matrix, seed=0, verbose=False)
    e = torch.rand(16, 3, generator=torch.Generator().manual_seed(4), dtype=torch.float64) * 60 - 30
    torch.testing.assert_close(sol.euler_xyz_deg_to_matrix(e), euler_to_matrix(torch.deg2rad(e)))


def _rx(a):
    c, s, o, z = a.cos(), a.sin(), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([torch.stack(r, -1) for r in [[o, z, z], [z, c, -s], [z, s, c]]], -2)


def _ry(a):
    c, s, o, z = a.cos(), a.sin(), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([torch.stack(r, -1) for r in [[c, z, s], [z, o, z], [-s, z, c]]], -2)


def _rz(a):
    c, s, o, z = a.cos(), a.sin(), torch.ones_like(a), torch.zeros_like(a)
    return torch.stack([torch.stack(r, -1) for r in [[c, -s, z], [s, c, z], [z, z, o]]], -2)


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lambda e: _rx(e[..., 0]) @ _ry(e[..., 1]) @ _rz(e[..., 2]), "degrees_as_radians"),
        (lambda e: (lambda r: _rz(r[..., 2]) @ _ry(r[..., 1]) @ _rx(r[..., 0]))(torch.deg2rad(e)), "zyx_order"),
        (lambda e: sol.euler_xyz_deg_to_matrix(e).transpose(-1, -2), "transposed"),
    ],
)
def test_exercise_euler_xyz_deg_to_matrix_names_the_mistake(wrong, mistake):
    r = lesson01.check_euler_xyz_deg_to_matrix(wrong, seed=2, verbose=False)
    assert not r and r.mistake == mistake


# ---------------------------------------------------------------------------- the pivot
def test_exercise_hinge_points_about_pivot_accepts_the_solution_and_matches_gspfk():
    assert lesson01.check_hinge_points_about_pivot(sol.hinge_points_about_pivot, seed=0, verbose=False)
    geom = gspfk.GSPGeometry.paper(pivot="platform")
    x, _, R = gspfk.sample_poses(1, generator=torch.Generator().manual_seed(5))
    got = sol.hinge_points_about_pivot(geom.top_points_mm, geom.pivot_mm, x[0], R[0])
    torch.testing.assert_close(got, gspfk.top_hinge_points(geom, x[0], R[0]))


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lambda b, p, x, R: b @ R.T + x, "pivot_ignored"),
        (lambda b, p, x, R: (b - p) @ R.T + x, "pivot_not_added_back"),
        (lambda b, p, x, R: (b - p) @ R + p + x, "transposed_rotation"),
    ],
)
def test_exercise_hinge_points_about_pivot_names_the_mistake(wrong, mistake):
    r = lesson01.check_hinge_points_about_pivot(wrong, seed=3, verbose=False)
    assert not r and r.mistake == mistake


def test_exercise_hinge_points_about_pivot_rejects_an_unknown_error_with_the_general_hint():
    r = lesson01.check_hinge_points_about_pivot(lambda b, p, x, R: (b - p) @ R.T + p - x, seed=0, verbose=False)
    assert not r and r.mistake is None and "hint" in r.message
