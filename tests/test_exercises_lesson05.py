"""Lesson 05's checkers accept the reference solutions and other right answers, reject the typical
wrong answers and the package's one-line call, and tell a stub from an attempt."""

import math

import pytest
import torch

from gspfk.course import lesson05
from gspfk.course.solutions import lesson05 as sol
from gspfk.nn.losses import rotation_loss

CHECKERS = [lesson05.check_huber_pose_loss_grad, lesson05.check_isotropic_ratios, lesson05.check_worst_axis_accuracy]


# ---------------------------------------------------------------- the gradient of the Huber loss
def _huber_loss(p, R, gt, R_gt, beta, delta):
    r = torch.linalg.norm(p - gt, dim=-1)
    h = torch.where(r <= delta, r**2 / 2, delta * (r - delta / 2))
    return (h + beta * rotation_loss(R, R_gt)).mean()


def _autograd_answer(p, R, gt, R_gt, beta, delta):
    p, R = p.clone().requires_grad_(True), R.clone().requires_grad_(True)
    return tuple(torch.autograd.grad(_huber_loss(p, R, gt, R_gt, beta, delta), (p, R)))


@pytest.mark.parametrize("seed", [0, 5])
def test_exercise_huber_grad_accepts_the_solution_and_autograd_of_the_loss(seed):
    assert lesson05.check_huber_pose_loss_grad(sol.huber_pose_loss_grad, seed=seed, verbose=False)
    assert lesson05.check_huber_pose_loss_grad(_autograd_answer, seed=seed, verbose=False)


def test_exercise_huber_grad_solution_is_continuous_at_delta():
    e = torch.tensor([[3.0, 4.0, 0.0]], dtype=torch.float64)  # r = 5
    R = torch.eye(3, dtype=torch.float64)[None]
    R2 = R.clone()
    R2[0, 0, 1] = 0.1
    for delta in (5.0 - 1e-12, 5.0):
        g_x, _ = sol.huber_pose_loss_grad(e, R2, torch.zeros_like(e), R, 1.0, delta)
        torch.testing.assert_close(g_x, e, atol=1e-9, rtol=1e-9)


def test_exercise_huber_grad_rejects_each_mistake_by_name():
    ex = lesson05.check_huber_pose_loss_grad.exercise
    for m in ex.mistakes:
        r = lesson05.check_huber_pose_loss_grad(m.output, seed=0, verbose=False)
        assert not r and r.attempted and r.mistake == m.name, (m.name, r)


def test_exercise_huber_grad_rejects_the_gradient_of_the_packages_loss():
    ex = lesson05.check_huber_pose_loss_grad.exercise
    assert ex.audit_forbidden(seed=0) == []
    r = lesson05.check_huber_pose_loss_grad(lesson05._autograd_of_package_loss, seed=0, verbose=False)
    assert not r and r.attempted


# ---------------------------------------------------------------- E-trans against Table 3 in d dimensions
def test_exercise_isotropic_ratios_solution_gives_2_in_3d_and_matches_a_simulation():
    assert sol.isotropic_ratios(3)[0] == pytest.approx(2.0, rel=1e-12)
    g = torch.Generator().manual_seed(0)
    for d in (1, 2, 6):
        e = 1.7 * torch.randn(400_000, d, generator=g, dtype=torch.float64)
        norm = e.norm(dim=1).mean()
        sim = (float(norm / e.abs().mean()), float(norm / e.abs().flatten().median()))
        assert sim == pytest.approx(sol.isotropic_ratios(d), rel=5e-3)


@pytest.mark.parametrize("seed", [0, 3])
def test_exercise_isotropic_ratios_accepts_the_solution_and_a_gamma_form(seed):
    assert lesson05.check_isotropic_ratios(sol.isotropic_ratios, seed=seed, verbose=False)

    def via_torch(d, dtype=torch.float64):
        lg = torch.lgamma(torch.tensor([(d + 1) / 2.0, d / 2.0], dtype=dtype))
        chi = math.sqrt(2) * torch.exp(lg[0] - lg[1])
        m = torch.special.ndtri(torch.tensor(0.75, dtype=dtype))
        return chi / math.sqrt(2 / math.pi), chi / m

    assert lesson05.check_isotropic_ratios(via_torch, seed=seed, verbose=False)
    # the same formula in float32 is told apart as a precision failure, not a wrong idea
    r = lesson05.check_isotropic_ratios(lambda d: via_torch(d, torch.float32), seed=seed, verbose=False)
    assert not r and r.mistake == "precision"


def test_exercise_isotropic_ratios_rejects_each_mistake_by_name():
    for m in lesson05.check_isotropic_ratios.exercise.mistakes:
        r = lesson05.check_isotropic_ratios(m.output, seed=0, verbose=False)
        assert not r and r.attempted and r.mistake == m.name, (m.name, r)


# ---------------------------------------------------------------- worst-axis accuracy and its bound
@pytest.mark.parametrize("seed", [0, 2])
def test_exercise_worst_axis_accuracy_accepts_the_solution(seed):
    assert lesson05.check_worst_axis_accuracy(sol.worst_axis_accuracy, seed=seed, verbose=False)


def test_exercise_worst_axis_accuracy_bound_holds_and_is_attained():
    g = torch.Generator().manual_seed(1)
    for dim in (2, 3, 6):
        e = torch.randn(500, dim, generator=g, dtype=torch.float64) * torch.rand(dim, generator=g, dtype=torch.float64)
        t = torch.linspace(0.05, 3.0, 12, dtype=torch.float64)
        pose, bound = sol.worst_axis_accuracy(e, torch.zeros_like(e), t)
        axis = 100 * (e.abs().flatten()[None] < t[:, None]).double().mean(-1)
        assert torch.all(bound <= pose + 1e-12) and torch.all(pose <= axis + 1e-12)
    # errors that fail on one axis at a time attain the bound: 10 poses, 3 axes, 2 failing entries
    e = torch.zeros(10, 3, dtype=torch.float64)
    e[0, 0] = e[1, 2] = 5.0
    pose, bound = sol.worst_axis_accuracy(e, torch.zeros_like(e), torch.tensor([1.0], dtype=torch.float64))
    assert float(pose) == pytest.approx(80.0) and float(bound) == pytest.approx(80.0)


def test_exercise_worst_axis_accuracy_rejects_each_mistake_by_name():
    for m in lesson05.check_worst_axis_accuracy.exercise.mistakes:
        r = lesson05.check_worst_axis_accuracy(m.output, seed=0, verbose=False)
        assert not r and r.attempted and r.mistake == m.name, (m.name, r)


# ---------------------------------------------------------------- stubs
@pytest.mark.parametrize("check", CHECKERS)
def test_exercise_lesson05_stubs_are_not_attempted_and_fast_mode_grades_the_reference(check, monkeypatch):
    def stub(*args):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", "0")
    r = check(stub, seed=0, verbose=False)
    assert not r and not r.attempted and not r.used_reference
    monkeypatch.setenv("GSPFK_FAST", "1")
    r = check(stub, seed=0, verbose=False)
    assert not r and not r.attempted and r.used_reference and r.reference_passed
