"""Lesson 01's checkers accept the reference solution and reject the typical wrong answers."""

import torch

from gspfk.course import lesson01
from gspfk.course.solutions import lesson01 as sol
from gspfk.rotations import quaternion_to_matrix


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
