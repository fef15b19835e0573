"""Lesson 01's checkers accept the reference solutions, reject the typical wrong answers (written
here as a learner would write them) and reject a one-line call of the package."""

import math

import pytest
import torch

import gspfk
from gspfk.course import lesson01
from gspfk.course.solutions import lesson01 as sol
from gspfk.rotations import euler_to_matrix, matrix_to_euler, quaternion_to_matrix

SEEDS = (0, 1, 123)


def _stub(*args):
    raise NotImplementedError


# ---------------------------------------------------------------------------- 1. leg lengths (warm-up)
@pytest.mark.parametrize("seed", SEEDS)
def test_leg_lengths_accepts_the_solution(seed):
    assert lesson01.check_leg_lengths(sol.leg_lengths, seed=seed, verbose=False)


def test_leg_lengths_solution_matches_gspfk():
    geom = gspfk.GSPGeometry.paper()
    q = torch.tensor([0.9, 0.1, -0.2, 0.15], dtype=torch.float64)
    x = torch.tensor([10.0, -5.0, 20.0], dtype=torch.float64)
    want = gspfk.inverse_kinematics(geom, x, q / q.norm())
    torch.testing.assert_close(sol.leg_lengths(geom.base_points_mm, geom.top_points_mm, x, 2.0 * q), want)


def _r_textbook(q):  # the homogeneous form, right only for |q| = 1
    w, x, y, z = q
    return torch.stack(
        [
            torch.stack([w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)]),
            torch.stack([2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)]),
            torch.stack([2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z]),
        ]
    )


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (lambda a, b, x, q: (b @ quaternion_to_matrix(q / q.norm()).T - x - a).norm(dim=-1), "sign_error_eq4"),
        (lambda a, b, x, q: (b @ quaternion_to_matrix(q / q.norm()) + x - a).norm(dim=-1), "transposed_rotation"),
        (lambda a, b, x, q: (b @ _r_textbook(q).T + x - a).norm(dim=-1), "unnormalised_quaternion"),
    ],
)
def test_leg_lengths_names_the_mistake_idea_first_then_recipe(wrong, mistake):
    ex = lesson01.check_leg_lengths.exercise
    first, second = ex.grade(wrong, seed=0, stage=1), ex.grade(wrong, seed=0, stage=2)
    assert not first and first.mistake == mistake == second.mistake
    m = next(m for m in ex.mistakes if m.name == mistake)
    assert m.hint in first.message and (m.recipe is None or m.recipe in second.message)


def test_leg_lengths_rejects_the_one_line_package_call_and_crashes():
    assert lesson01.check_leg_lengths.exercise.audit_forbidden(seed=0) == []
    r = lesson01.check_leg_lengths(
        lambda a, b, x, q: gspfk.inverse_kinematics(gspfk.GSPGeometry(a, b), x, q), seed=0, verbose=False
    )
    assert not r and r.attempted
    r = lesson01.check_leg_lengths(lambda a, b, x, q: 1 / 0, seed=0, verbose=False)
    assert not r and r.attempted and "ZeroDivisionError" in r.message


# ---------------------------------------------------------------------------- 2. pose from hinge points
@pytest.mark.parametrize("seed", SEEDS)
def test_pose_from_hinge_points_accepts_the_solution(seed):
    assert lesson01.check_pose_from_hinge_points(sol.pose_from_hinge_points, seed=seed, verbose=False)


def test_pose_from_hinge_points_solution_inverts_gspfk_with_both_pivots():
    for pivot in ("base", "platform"):
        geom = gspfk.GSPGeometry.paper(pivot=pivot)
        poses = gspfk.sample_poses(3, generator=torch.Generator().manual_seed(5))
        for k in range(3):
            c = gspfk.top_hinge_points(geom, poses.position_mm[k], poses.rotation[k])
            x, R = sol.pose_from_hinge_points(geom.top_points_mm, c, geom.pivot_mm)
            torch.testing.assert_close(x, poses.position_mm[k])
            torch.testing.assert_close(R, poses.rotation[k])


def _frames_transposed(b, c, p):  # the learner's R^T: F_b F_c^T
    x, R = sol.pose_from_hinge_points(b, c, p)
    return c.mean(0) - p - R.T @ (b.mean(0) - p), R.T


def _pivot_ignored(b, c, p):  # x from the literal eq. (4), p = 0
    R = sol.pose_from_hinge_points(b, c, p)[1]
    return c.mean(0) - R @ b.mean(0), R


def _kabsch_without_det(b, c, p):
    U, _, Vh = torch.linalg.svd((b - b.mean(0)).T @ (c - c.mean(0)))
    R = Vh.T @ U.T
    return c.mean(0) - p - R @ (b.mean(0) - p), R


@pytest.mark.parametrize(
    ("wrong", "mistake"),
    [
        (_pivot_ignored, "pivot_ignored"),
        (lambda b, c, p: (c.mean(0) - b.mean(0), sol.pose_from_hinge_points(b, c, p)[1]), "centroid_shift"),
        (_frames_transposed, "inverse_rotation"),
        (lambda b, c, p: (c.mean(0), sol.pose_from_hinge_points(b, c, p)[1]), "absolute_position"),
    ],
)
def test_pose_from_hinge_points_names_the_mistake(wrong, mistake):
    r = lesson01.check_pose_from_hinge_points(wrong, seed=0, verbose=False)
    assert not r and r.mistake == mistake


def test_pose_from_hinge_points_catches_a_reflection_on_a_flat_plate():
    results = [lesson01.check_pose_from_hinge_points(_kabsch_without_det, seed=s, verbose=False) for s in range(6)]
    assert all(not r for r in results) or sum(not r for r in results) >= 4
    assert any(r.mistake == "reflection" for r in results)


# ---------------------------------------------------------------------------- 3. yaw-pitch-roll
@pytest.mark.parametrize("seed", SEEDS)
def test_ypr_accepts_the_solution(seed):
    assert lesson01.check_ypr_deg_to_xyz_deg(sol.ypr_deg_to_xyz_deg, seed=seed, verbose=False)


def test_ypr_solution_gives_the_same_rotation():
    e = torch.rand(32, 3, generator=torch.Generator().manual_seed(4), dtype=torch.float64) * 90 - 45
    yaw, pitch, roll = torch.deg2rad(e).unbind(-1)
    z = torch.zeros_like(yaw)
    R = (
        euler_to_matrix(torch.stack([z, z, yaw], -1))
        @ euler_to_matrix(torch.stack([z, pitch, z], -1))
        @ euler_to_matrix(torch.stack([roll, z, z], -1))
    )
    torch.testing.assert_close(euler_to_matrix(torch.deg2rad(sol.ypr_deg_to_xyz_deg(e))), R)


def test_ypr_names_the_mistakes_and_rejects_the_package_call():
    r = lesson01.check_ypr_deg_to_xyz_deg(lambda e: e.flip(-1), seed=0, verbose=False)
    assert not r and r.mistake == "reversed_order"
    r = lesson01.check_ypr_deg_to_xyz_deg(lambda e: sol.ypr_deg_to_xyz_deg(e).deg2rad(), seed=0, verbose=False)
    assert not r and r.mistake == "radians"
    one_line = lesson01.check_ypr_deg_to_xyz_deg(
        lambda e: matrix_to_euler(euler_to_matrix(e * math.pi / 180)) * 180 / math.pi, seed=0, verbose=False
    )
    assert not one_line
    assert lesson01.check_ypr_deg_to_xyz_deg.exercise.audit_forbidden(seed=0) == []
    r = lesson01.check_ypr_deg_to_xyz_deg(lambda e: e, seed=0, verbose=False)
    assert not r and r.mistake.startswith("forbidden:")


# ---------------------------------------------------------------------------- stubs
def test_lesson01_stubs_are_not_attempted_and_fast_mode_grades_the_reference(monkeypatch, capsys):
    for name in ("leg_lengths", "pose_from_hinge_points", "ypr_deg_to_xyz_deg"):
        checker = getattr(lesson01, f"check_{name}")
        monkeypatch.setenv("GSPFK_FAST", "0")
        r = checker(_stub, seed=0)
        assert not r and not r.attempted and not r.used_reference
        assert capsys.readouterr().out.startswith("NOT ATTEMPTED ·")
        monkeypatch.setenv("GSPFK_FAST", "1")
        r = checker(_stub, seed=0)
        assert not r and r.used_reference and r.reference_passed
        assert capsys.readouterr().out.startswith("NOT ATTEMPTED (reference graded: PASS)")
