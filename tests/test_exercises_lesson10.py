"""Lesson 10's checkers accept the reference solutions, reject the typical wrong answers and the
package's one-line calls, and tell a stub from an attempt."""

import pytest
import torch

import gspfk
from gspfk.course import lesson10
from gspfk.course.solutions import lesson10 as sol


# ---------------------------------------------------------------------------- the weighted step
@pytest.mark.parametrize("seed", [0, 31])
def test_exercise_weighted_lm_step_accepts_the_solution(seed):
    assert lesson10.check_weighted_lm_step(sol.weighted_lm_step, seed=seed, verbose=False)


def test_exercise_weighted_lm_step_solution_minimises_the_weighted_model():
    # with lam = 0 the step is the weighted least-squares solution: sqrt(w) scales the rows
    g = torch.Generator().manual_seed(4)
    J = torch.randn(30, 5, generator=g, dtype=torch.float64)
    r = torch.randn(30, generator=g, dtype=torch.float64)
    w = torch.rand(30, generator=g, dtype=torch.float64) + 0.1
    s = w.sqrt()
    want = torch.linalg.lstsq(s[:, None] * J, -(s * r)[:, None]).solution[:, 0]
    torch.testing.assert_close(sol.weighted_lm_step(J, r, w, 0.0), want, atol=1e-10, rtol=1e-8)


def test_exercise_weighted_lm_step_rejects_the_weight_slips():
    def rows_scaled(J, r, w, lam, p):
        Js, rs = w[:, None] ** p * J, w**p * r
        A = Js.T @ Js
        return torch.linalg.solve(A + lam * torch.diag(A.diagonal()), -(Js.T @ rs))

    for p, name in [(0.0, "unweighted"), (1.0, "squared_weights"), (0.25, "root_weights")]:
        r = lesson10.check_weighted_lm_step(
            lambda J, r, w, lam, p=p: rows_scaled(J, r, w, lam, p), seed=0, verbose=False
        )
        assert not r and r.mistake == name, (name, r)
    r = lesson10.check_weighted_lm_step(lambda J, r, w, lam: rows_scaled(J, r, w, lam, 0.5), seed=0, verbose=False)
    assert r  # rows scaled by sqrt(w): the right step


def test_exercise_weighted_lm_step_rejects_levenberg_the_sign_and_no_damping():
    def levenberg(J, r, w, lam):
        A = J.T @ (w[:, None] * J)
        return torch.linalg.solve(A + lam * torch.eye(len(A), dtype=A.dtype), -(J.T @ (w * r)))

    def undamped(J, r, w, lam):
        A = J.T @ (w[:, None] * J)
        return torch.linalg.solve(A, -(J.T @ (w * r)))

    answers = {
        "identity_damping": levenberg,
        "wrong_sign": lambda J, r, w, lam: -sol.weighted_lm_step(J, r, w, lam),
        "undamped": undamped,
    }
    for name, answer in answers.items():
        r = lesson10.check_weighted_lm_step(answer, seed=1, verbose=False)
        assert not r and r.mistake == name, (name, r)


def test_exercise_weighted_lm_step_the_packages_step_does_not_pass():
    ex = lesson10.check_weighted_lm_step.exercise
    assert ex.audit_forbidden(seed=0) == []
    assert not lesson10.check_weighted_lm_step(lesson10._package_lm_step, seed=0, verbose=False)


# ---------------------------------------------------------------------------- the height gauge
def test_exercise_height_gauge_accepts_the_solution_and_any_basis_of_it():
    assert lesson10.check_height_gauge(sol.height_gauge, seed=0, verbose=False)

    def mixed(geom):  # another basis of the same subspace: scaled, mixed, reordered
        M = torch.randn(6, 6, generator=torch.Generator().manual_seed(1), dtype=torch.float64)
        return sol.height_gauge(geom) @ M

    assert lesson10.check_height_gauge(mixed, seed=2, verbose=False)

    def null_space(geom):  # the numerical route: the null space of the height Jacobian
        J = lesson10.height_jacobian(geom, 60, seed=9)
        return torch.linalg.svd(J).Vh[-6:].T

    assert lesson10.check_height_gauge(null_space, seed=3, verbose=False)


def test_exercise_height_gauge_is_the_null_space_of_the_height_jacobian():
    # on a built platform with a raised pivot: rank 36 of 42, and the six directions are null
    g = torch.Generator().manual_seed(3)
    built = gspfk.calibration.perturbed_geometry(gspfk.GSPGeometry.paper(), 2.0, generator=g)
    built = built.with_pivot(torch.tensor([10.0, -20.0, 790.0], dtype=torch.float64))
    J = lesson10.height_jacobian(built)
    s = torch.linalg.svdvals(J)
    assert int((s > 1e-8 * s[0]).sum()) == 36
    V = sol.height_gauge(built)
    assert torch.linalg.matrix_rank(V) == 6
    assert float((J @ V).abs().max()) < 1e-9 * float(J.abs().max()) * float(V.abs().max())


def test_exercise_height_gauge_rejects_the_typical_slips():
    for m in lesson10.check_height_gauge.exercise.mistakes:
        r = lesson10.check_height_gauge(m.output, seed=0, verbose=False)
        assert not r and r.mistake == m.name, (m.name, r)
    r = lesson10.check_height_gauge(lambda geom: sol.height_gauge(geom)[:, :5], seed=0, verbose=False)
    assert not r and "not all the invisible ones" in r.message
    r = lesson10.check_height_gauge(lambda geom: sol.height_gauge(geom)[:, [0, 1, 2, 3, 4, 4]], seed=0, verbose=False)
    assert not r and "not independent" in r.message
    r = lesson10.check_height_gauge(lambda geom: torch.zeros(36, 6), seed=0, verbose=False)
    assert not r and "(42, k)" in r.message


# ---------------------------------------------------------------------------- offsets from positions
def test_exercise_offsets_from_positions_accepts_the_solution():
    assert lesson10.check_offsets_from_positions(sol.offsets_from_positions, seed=0, verbose=False)


def test_exercise_offsets_from_positions_recovers_the_true_offsets():
    g = torch.Generator().manual_seed(8)
    geom = gspfk.calibration.perturbed_geometry(gspfk.GSPGeometry.paper(), 2.0, generator=g)
    offsets = torch.randn(6, generator=g, dtype=torch.float64)
    d = gspfk.make_dataset(geom, 3, seed=12)
    got = sol.offsets_from_positions(geom, d.leg_lengths_mm + offsets, d.position_mm)
    torch.testing.assert_close(got, offsets, atol=1e-8, rtol=0)


def test_exercise_offsets_from_positions_rejects_the_sign_the_drawing_and_a_full_calibration():
    for m in lesson10.check_offsets_from_positions.exercise.mistakes:
        r = lesson10.check_offsets_from_positions(m.output, seed=1, verbose=False)
        assert not r and r.mistake == m.name, (m.name, r)
    ex = lesson10.check_offsets_from_positions.exercise
    assert ex.audit_forbidden(seed=1) == []
    r = lesson10.check_offsets_from_positions(lesson10._full_calibration, seed=1, verbose=False)
    assert not r and r.mistake.startswith("forbidden:")


def test_exercise_lesson10_stubs_are_not_attempted(monkeypatch):
    def stub(*args, **kwargs):
        raise NotImplementedError

    monkeypatch.setenv("GSPFK_FAST", "0")
    checks = (lesson10.check_weighted_lm_step, lesson10.check_height_gauge, lesson10.check_offsets_from_positions)
    for check in checks:
        r = check(stub, seed=0, verbose=False)
        assert not r and not r.attempted
