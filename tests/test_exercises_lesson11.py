"""Lesson 11's checkers accept the reference solutions, reject the typical wrong answers and the
package's one-line calls, and tell a stub from an attempt."""

import pytest
import torch

import gspfk
from gspfk.course import lesson11
from gspfk.course.solutions import lesson11 as sol
from gspfk.nn.conditioned import AnyPlatformResMLP, OffFamilyWarning
from gspfk.platforms import perturb_platform
from gspfk.rotations import so3_exp


@pytest.mark.parametrize("seed", [0, 5])
def test_exercise_fk_hinge_sensitivity_accepts_the_solution(seed):
    assert lesson11.check_fk_hinge_sensitivity(sol.fk_hinge_sensitivity, seed=seed, verbose=False)


def test_exercise_fk_hinge_sensitivity_solution_is_the_fk_gradient():
    # the position rows equal autograd through gspfk.forward_kinematics (its implicit-function
    # gradient reaches the hinge points), and the sensitivity predicts the blind error to 2nd order
    nominal = gspfk.GSPGeometry.paper()
    s = gspfk.sample_poses(3, generator=torch.Generator().manual_seed(4))
    legs = gspfk.inverse_kinematics(nominal, s.position_mm, s.rotation)
    theta0 = nominal.points_mm.flatten()

    def fk_position(theta):
        g = gspfk.GSPGeometry(theta[:18].view(6, 3), theta[18:].view(6, 3))
        return gspfk.forward_kinematics(g, legs, box=None, tol_mm=1e-11).position_mm

    dx_dP = torch.autograd.functional.jacobian(fk_position, theta0)  # (3 poses, 3, 36)
    S = sol.fk_hinge_sensitivity(nominal, s.position_mm, s.rotation)
    torch.testing.assert_close(S[:, :3], dx_dP, atol=1e-9, rtol=1e-6)

    true = perturb_platform(nominal, "calibration", torch.Generator().manual_seed(2), hinge_sigma_mm=0.5)
    dP = (true.points_mm - nominal.points_mm).flatten()
    blind = gspfk.forward_kinematics(nominal, gspfk.inverse_kinematics(true, s.position_mm, s.rotation), tol_mm=1e-11)
    predicted = -(S[:, :3] @ dP)
    err = (blind.position_mm - s.position_mm - predicted).norm(dim=-1)
    assert float(err.max()) < 0.02 * float(predicted.norm(dim=-1).min())


def test_exercise_fk_hinge_sensitivity_rejects_the_sign_the_transposes_and_degrees():
    def by(geom, x, R, *, sign=-1.0, Rb=None, base=True, jac_t=False, top_first=False):
        c = x[:, None] + torch.einsum("nij,kj->nki", R, geom.top_points_mm)
        u = torch.nn.functional.normalize(c - geom.base_points_mm, dim=-1)
        dl = torch.zeros(len(x), 6, 12, 3, dtype=torch.float64)
        for i in range(6):
            if base:
                dl[:, i, i + 6 * top_first] = -u[:, i]
            dl[:, i, i + 6 * (not top_first)] = torch.einsum("ni,nij->nj", u[:, i], R if Rb is None else Rb)
        J = gspfk.leg_jacobian(geom, x, R)
        return sign * torch.linalg.solve(J.mT if jac_t else J, dl.reshape(len(x), 6, 36))

    def degrees(geom, x, R):
        d = by(geom, x, R)
        return torch.cat([d[:, :3], torch.rad2deg(d[:, 3:])], dim=1)

    assert lesson11.check_fk_hinge_sensitivity(by, seed=3, verbose=False)
    cases = [
        (lambda g, x, R: by(g, x, R, sign=1.0), "bias_sign"),
        (lambda g, x, R: by(g, x, R, Rb=R.mT), "transposed_rotation"),
        (lambda g, x, R: by(g, x, R, base=False), "no_base_term"),
        (lambda g, x, R: by(g, x, R, jac_t=True), "transposed_jacobian"),
        (lambda g, x, R: by(g, x, R, top_first=True), "top_first"),
        (degrees, "degrees"),
    ]
    for answer, name in cases:
        r = lesson11.check_fk_hinge_sensitivity(answer, seed=3, verbose=False)
        assert not r and r.mistake == name, (name, r)
    r = lesson11.check_fk_hinge_sensitivity(lambda g, x, R: by(g, x, R)[:, :3], seed=3, verbose=False)
    assert not r and r.mistake is None  # the position rows alone: a shape message, no named mistake


@pytest.mark.parametrize("seed", [0, 9])
def test_exercise_predict_on_platforms_accepts_the_solution(seed):
    assert lesson11.check_predict_on_platforms(sol.predict_on_platforms, seed=seed, verbose=False)


@pytest.mark.filterwarnings("ignore::gspfk.nn.conditioned.OffFamilyWarning")
def test_exercise_predict_on_platforms_rejects_the_wrong_platforms():
    wrong = {
        "top_first": lambda m, legs, a, b, i: m.predict(legs, torch.cat([b, a], dim=1)[i]),
        "first_platform": lambda m, legs, a, b, i: m.predict(legs, torch.cat([a[0], b[0]])),
        "nominal_platform": lambda m, legs, a, b, i: m.predict(legs, gspfk.GSPGeometry.paper()),
    }
    for name, answer in wrong.items():
        r = lesson11.check_predict_on_platforms(answer, seed=2, verbose=False)
        assert not r and r.mistake == name, (name, r)
    r = lesson11.check_predict_on_platforms(lambda m, legs, a, b, i: m.predict(legs), seed=2, verbose=False)
    assert not r and r.attempted  # no geometry: the model refuses, and the learner sees why


# ---------------------------------------------------------------------------- the first-order correction
@pytest.mark.parametrize("seed", [0, 13])
def test_exercise_first_order_correction_accepts_the_solution(seed):
    assert lesson11.check_first_order_correction(sol.first_order_correction, seed=seed, verbose=False)


def test_exercise_first_order_correction_leaves_a_second_order_error():
    # against exact FK on the true platform, the corrected pose is off by O(|dP|^2): 4x per doubling,
    # far below the blind prediction's O(|dP|) error
    nominal = gspfk.GSPGeometry.paper()
    g = torch.Generator().manual_seed(6)
    dP = perturb_platform(nominal, "calibration", g, hinge_sigma_mm=1.0).points_mm - nominal.points_mm
    s = gspfk.sample_poses(20, generator=g)
    left, blind = [], []
    for k in (0.25, 0.5, 1.0, 2.0):
        true = gspfk.GSPGeometry(nominal.base_points_mm + k * dP[:6], nominal.top_points_mm + k * dP[6:])
        x_true, R_true = lesson11.exact_on_true(nominal, true, s.position_mm, s.rotation)
        x, R = sol.first_order_correction(nominal, true, s.position_mm, s.rotation)
        torch.testing.assert_close(R @ R.mT, torch.eye(3, dtype=torch.float64).expand(20, 3, 3))
        assert float(gspfk.rotations.geodesic_angle(R, R_true).max()) < 1e-3 * k**2
        left.append(float((x - x_true).norm(dim=-1).median()))
        blind.append(float((s.position_mm - x_true).norm(dim=-1).median()))
    for i in range(3):
        assert 3.5 < left[i + 1] / left[i] < 4.5
        assert 1.8 < blind[i + 1] / blind[i] < 2.2
    assert left[-1] < 0.02 * blind[-1]


def test_exercise_first_order_correction_rejects_the_slips_and_exact_fk():
    def by(nominal, true, x, R, *, sign=1.0, base=True, body=False, linear=False, on=None):
        dP = (true.points_mm - nominal.points_mm).clone()
        if not base:
            dP[:6] = 0.0
        dq = sign * sol.fk_hinge_sensitivity(on or nominal, x, R) @ dP.flatten()
        w = dq[:, 3:]
        if linear:
            K = torch.zeros(len(x), 3, 3, dtype=torch.float64)
            K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -w[:, 2], w[:, 1], -w[:, 0]
            return x + dq[:, :3], R + (K - K.mT) @ R
        return x + dq[:, :3], R @ so3_exp(w) if body else so3_exp(w) @ R

    assert lesson11.check_first_order_correction(by, seed=2, verbose=False)
    answers = {
        "bias_sign": lambda n, t, x, R: by(n, t, x, R, sign=-1.0),
        "no_base_term": lambda n, t, x, R: by(n, t, x, R, base=False),
        "body_frame": lambda n, t, x, R: by(n, t, x, R, body=True),
        "not_a_rotation": lambda n, t, x, R: by(n, t, x, R, linear=True),
        "true_platform": lambda n, t, x, R: by(n, t, x, R, on=t),
    }
    for name, answer in answers.items():
        r = lesson11.check_first_order_correction(answer, seed=2, verbose=False)
        assert not r and r.attempted and r.mistake == name, (name, r)

    def exact(nominal, true, x, R):  # the package's exact FK on the true platform, in one line
        sol_ = gspfk.forward_kinematics(true, gspfk.inverse_kinematics(nominal, x, R), init=(x, R), box=None)
        return sol_.position_mm, sol_.rotation

    r = lesson11.check_first_order_correction(exact, seed=2, verbose=False)
    assert not r and r.attempted and r.mistake == "exact_fk"
    assert lesson11.check_first_order_correction.exercise.audit_forbidden(seed=0) == []
    r = lesson11.check_first_order_correction(lambda n, t, x, R: (x[:2], R), seed=2, verbose=False)
    assert not r and r.attempted and "shape" in r.message  # a shape message, not an error of the checker
    r = lesson11.check_first_order_correction(lambda n, t, x, R: (x, R), seed=2, verbose=False)
    assert not r and r.mistake is None and "the blind one by" in r.message  # the uncorrected prediction


# ---------------------------------------------------------------------------- the moved description
@pytest.mark.parametrize("seed", [0, 21])
def test_exercise_moved_description_accepts_the_solution(seed):
    assert lesson11.check_moved_description(sol.moved_description, seed=seed, verbose=False)


def test_exercise_moved_description_keeps_the_legs_and_the_lengths():
    # the moved platform with the moved pose has the same legs; the 12 length features do not move
    g = torch.Generator().manual_seed(8)
    geom = perturb_platform(gspfk.GSPGeometry.paper(), "design", g)
    s = gspfk.sample_poses(6, generator=g)
    legs = gspfk.inverse_kinematics(geom, s.position_mm, s.rotation)
    hinges = torch.cat([geom.base_points_mm, geom.top_points_mm]).expand(6, 12, 3)
    f = AnyPlatformResMLP.features(legs, hinges)
    Q = so3_exp(torch.tensor([0.4, 2.0, -0.9], dtype=torch.float64))
    t = torch.tensor([50.0, -300.0, 120.0], dtype=torch.float64)
    f2, x2, R2 = sol.moved_description(f, s.position_mm, s.rotation, Q, t)
    moved = gspfk.GSPGeometry(geom.base_points_mm @ Q.T + t, geom.top_points_mm @ Q.T + t)
    torch.testing.assert_close(f2, AnyPlatformResMLP.features(legs, moved.points_mm.expand(6, 12, 3)))
    torch.testing.assert_close(gspfk.inverse_kinematics(moved, x2, R2), legs)
    torch.testing.assert_close(f2[:, :12], f[:, :12])


def test_exercise_moved_description_rejects_the_slips():
    def by(f, x, R, Q, t, *, rows=False, conj=True, pivot=True, inverse=False):
        if inverse:
            Q, t = Q.mT, -(Q.mT @ t)
        pts = torch.einsum("ij,bkj->bki", Q.mT if rows else Q, f[:, 12:].view(-1, 12, 3)) + t
        R2 = Q @ R @ Q.mT if conj else Q @ R
        x2 = torch.einsum("ij,bj->bi", Q, x) + t - (torch.einsum("bij,j->bi", R2, t) if pivot else 0.0)
        return torch.cat([f[:, :12], pts.flatten(1)], 1), x2, R2

    assert lesson11.check_moved_description(by, seed=4, verbose=False)
    answers = {
        "row_vectors": lambda *a: by(*a, rows=True),
        "inverse_motion": lambda *a: by(*a, inverse=True),
        "no_conjugation": lambda *a: by(*a, conj=False),
        "no_pivot_term": lambda *a: by(*a, pivot=False),
    }
    for name, answer in answers.items():
        r = lesson11.check_moved_description(answer, seed=4, verbose=False)
        assert not r and r.attempted and r.mistake == name, (name, r)
    r = lesson11.check_moved_description(lambda f, x, R, Q, t: (f, x, R), seed=4, verbose=False)
    assert not r and r.attempted  # nothing moved


# ---------------------------------------------------------------------------- stubs
def _stub(*args, **kwargs):
    raise NotImplementedError


CHECKS = (
    lesson11.check_fk_hinge_sensitivity,
    lesson11.check_first_order_correction,
    lesson11.check_moved_description,
    lesson11.check_predict_on_platforms,
)


def test_exercise_lesson11_stubs_are_not_attempted(monkeypatch):
    monkeypatch.setenv("GSPFK_FAST", "0")
    for check in CHECKS:
        r = check(_stub, seed=0, verbose=False)
        assert not r and not r.attempted and not r.used_reference


def test_exercise_lesson11_stubs_grade_the_reference_in_fast_mode(monkeypatch):
    monkeypatch.setenv("GSPFK_FAST", "1")
    for check in CHECKS:
        r = check(_stub, seed=0, verbose=False)
        assert not r and not r.attempted and r.used_reference and r.reference_passed, check.__name__


def test_exercise_predict_on_platforms_mistakes_do_not_warn(recwarn):
    # a failing answer runs every mistake, some on platforms far off the model's family: quietly
    def shifted(m, legs, a, b, i):
        return m.predict(legs, torch.cat([a, b], dim=1)[i] + 1.0)

    r = lesson11.check_predict_on_platforms(shifted, seed=1, verbose=False)
    assert not r and r.attempted and r.mistake is None
    assert not [w for w in recwarn if issubclass(w.category, OffFamilyWarning)]
