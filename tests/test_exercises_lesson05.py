"""Lesson 05's checkers accept the reference solutions and reject the typical wrong answers."""

import pytest
import torch

from gspfk.course import lesson05
from gspfk.course.solutions import lesson05 as sol
from gspfk.learning.metrics import pose_metrics
from gspfk.nn.losses import pose_loss, rotation_loss, translation_loss


# ---------------------------------------------------------------- eq. (20)
@pytest.mark.parametrize("seed", [0, 9])
def test_exercise_e_trans_accepts_the_solution_and_gspfk_metrics(seed):
    assert lesson05.check_e_trans(sol.e_trans, seed=seed, verbose=False)

    def via_metrics(p, gt):
        R = torch.eye(3, dtype=torch.float64).expand(len(p), 3, 3)
        return pose_metrics(p, R, gt, R)["e_trans_mm"]

    assert lesson05.check_e_trans(via_metrics, seed=seed, verbose=False)


def test_exercise_e_trans_rejects_the_per_axis_table3_metric():
    r = lesson05.check_e_trans(lambda p, gt: (p - gt).abs().mean(), seed=0, verbose=False)
    assert not r and r.mistake == "per_axis"


def test_exercise_e_trans_rejects_a_sum_a_square_an_rms_and_a_median():
    wrong = {
        "sum_not_mean": lambda p, gt: (p - gt).norm(dim=1).sum(),
        "squared_norm": lambda p, gt: ((p - gt) ** 2).sum(1).mean(),
        "rms": lambda p, gt: ((p - gt) ** 2).sum(1).mean() ** 0.5,
        "median": lambda p, gt: (p - gt).norm(dim=1).median(),
    }
    for name, f in wrong.items():
        r = lesson05.check_e_trans(f, seed=0, verbose=False)
        assert not r and r.mistake == name, name


# ---------------------------------------------------------------- eq. (19)
@pytest.mark.parametrize("seed", [0, 4])
def test_exercise_pose_loss_accepts_the_solution_and_gspfk_losses(seed):
    assert lesson05.check_pose_loss_eq19(sol.pose_loss_eq19, seed=seed, verbose=False)
    assert lesson05.check_pose_loss_eq19(pose_loss, seed=seed, verbose=False)


def test_exercise_pose_loss_rejects_squared_norms():
    def sq_trans(p, R, gt, Rg, beta):
        return (((p - gt) ** 2).sum(-1) + beta * rotation_loss(R, Rg)).mean()

    r = lesson05.check_pose_loss_eq19(sq_trans, seed=0, verbose=False)
    assert not r and r.mistake == "squared_translation"

    def sq_rot(p, R, gt, Rg, beta):
        return (translation_loss(p, gt) + beta * ((R - Rg) ** 2).sum((-2, -1))).mean()

    r = lesson05.check_pose_loss_eq19(sq_rot, seed=0, verbose=False)
    assert not r and r.mistake == "squared_frobenius"


def test_exercise_pose_loss_rejects_beta_on_the_wrong_term_and_a_sum():
    r = lesson05.check_pose_loss_eq19(
        lambda p, R, gt, Rg, beta: (beta * translation_loss(p, gt) + rotation_loss(R, Rg)).mean(), seed=0, verbose=False
    )
    assert not r and r.mistake == "beta_on_translation"
    r = lesson05.check_pose_loss_eq19(
        lambda p, R, gt, Rg, beta: (translation_loss(p, gt) + beta * rotation_loss(R, Rg)).sum(), seed=0, verbose=False
    )
    assert not r and r.mistake == "sum_not_mean"


# ---------------------------------------------------------------- Table 3 accuracy
@pytest.mark.parametrize("seed", [0, 2])
def test_exercise_table3_accuracy_accepts_the_solution_and_gspfk_metrics(seed):
    assert lesson05.check_table3_accuracy(sol.table3_accuracy, seed=seed, verbose=False)

    def via_metrics(p, gt, t):
        R = torch.eye(3, dtype=torch.float64).expand(len(p), 3, 3)
        key = {0.5: "trans_acc_0.5mm", 1.0: "trans_acc_1mm"}[t]
        return pose_metrics(p, R, gt, R)[key]

    assert lesson05.check_table3_accuracy(via_metrics, seed=seed, verbose=False)


def test_exercise_table3_accuracy_rejects_euclidean_and_all_axes_counts():
    r = lesson05.check_table3_accuracy(
        lambda p, gt, t: 100 * ((p - gt).norm(dim=1) < t).double().mean(), seed=0, verbose=False
    )
    assert not r and r.mistake == "euclidean"
    r = lesson05.check_table3_accuracy(
        lambda p, gt, t: 100 * ((p - gt).abs().amax(dim=1) < t).double().mean(), seed=0, verbose=False
    )
    assert not r and r.mistake == "all_axes"


def test_exercise_table3_accuracy_rejects_fractions_and_signed_errors():
    r = lesson05.check_table3_accuracy(lambda p, gt, t: ((p - gt).abs() < t).double().mean(), seed=0, verbose=False)
    assert not r and r.mistake == "fraction_not_percent"
    r = lesson05.check_table3_accuracy(lambda p, gt, t: 100 * ((p - gt) < t).double().mean(), seed=0, verbose=False)
    assert not r and r.mistake == "signed_error"


def test_exercise_lesson05_stubs_are_not_attempted_and_fast_mode_grades_the_reference(monkeypatch):
    def stub(*args):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", "0")
    assert not lesson05.check_e_trans(stub, seed=0, verbose=False).attempted
    monkeypatch.setenv("GSPFK_FAST", "1")
    assert lesson05.check_table3_accuracy(stub, seed=0, verbose=False).used_reference
