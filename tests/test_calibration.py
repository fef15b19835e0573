import pytest
import torch

import gspfk
from gspfk.calibration import (
    align_top_points,
    calibrate,
    calibrate_from_fk,
    hinge_error_mm,
    perturbed_geometry,
)
from gspfk.calibration.fit import _fk_problem

NOMINAL = gspfk.GSPGeometry.paper()


def _platform(seed=1, sigma_mm=2.0):
    g = torch.Generator().manual_seed(seed)
    true = perturbed_geometry(NOMINAL, sigma_mm, generator=g)
    offsets = torch.randn(6, generator=g, dtype=torch.float64)
    return true, offsets


def _measure(true, offsets, n, seed=5):
    d = gspfk.make_dataset(NOMINAL, n, seed=seed)
    return d.position_mm, d.rotation, gspfk.inverse_kinematics(true, d.position_mm, d.rotation) + offsets


def test_perturbed_geometry_is_off_by_sigma():
    true, _ = _platform(sigma_mm=2.0)
    err = true.points_mm - NOMINAL.points_mm
    assert 1.0 < float(err.std()) < 3.0


@pytest.mark.parametrize("offsets_too", [False, True])
def test_calibrate_recovers_exact_hinge_points_and_offsets(offsets_too):
    true, offsets = _platform()
    offsets = offsets if offsets_too else torch.zeros(6, dtype=torch.float64)
    x, R, legs = _measure(true, offsets, 20)
    cal = calibrate(NOMINAL, x, R, legs, leg_offsets=offsets_too)
    assert cal.converged and cal.rms < 1e-9
    assert float(hinge_error_mm(cal.geometry, true).max()) < 1e-7
    torch.testing.assert_close(cal.leg_offsets_mm, offsets, atol=1e-7, rtol=0)
    assert cal.history[0] > 0.5 and cal.history[-1] == cal.rms  # it started mm off
    # the nominal platform does not explain the measurements
    assert float(hinge_error_mm(NOMINAL, true).max()) > 1.0


def test_calibrate_with_noise_beats_manufacturing_error():
    true, offsets = _platform(sigma_mm=3.0)
    x, R, legs = _measure(true, offsets, 200)
    g = torch.Generator().manual_seed(9)
    legs = legs + 0.01 * torch.randn(legs.shape, generator=g, dtype=torch.float64)
    x = x + 0.02 * torch.randn(x.shape, generator=g, dtype=torch.float64)
    cal = calibrate(NOMINAL, x, R, legs, leg_offsets=True)
    before = hinge_error_mm(NOMINAL, true).max()
    after = hinge_error_mm(cal.geometry, true).max()
    assert float(after) < 0.05 * float(before), (float(before), float(after))


def test_fk_calibration_with_rotations_recovers_exact_hinge_points():
    true, offsets = _platform(seed=3)
    x, R, legs = _measure(true, offsets, 10)
    cal = calibrate_from_fk(NOMINAL, legs, x, R, leg_offsets=True)
    assert cal.converged and float(hinge_error_mm(cal.geometry, true).max()) < 1e-7
    torch.testing.assert_close(cal.leg_offsets_mm, offsets, atol=1e-7, rtol=0)


def test_fk_calibration_from_positions_only_up_to_the_frame_rotation():
    true, offsets = _platform(seed=4)
    x, _, legs = _measure(true, offsets, 40)
    cal = calibrate_from_fk(NOMINAL, legs, x, None, leg_offsets=True)
    assert float(hinge_error_mm(cal.geometry, true, align_top=True).max()) < 1e-6
    # the positions the calibrated platform predicts are the true ones
    xt, Rt, legs_t = _measure(true, offsets, 50, seed=11)
    sol = gspfk.forward_kinematics(cal.geometry, cal.corrected_leg_lengths_mm(legs_t), tol_mm=1e-10)
    assert float((sol.position_mm - xt).abs().max()) < 1e-6
    # align_top_points keeps the platform: same legs, same positions
    turned = align_top_points(cal.geometry, true)
    sol2 = gspfk.forward_kinematics(turned, cal.corrected_leg_lengths_mm(legs_t), tol_mm=1e-10)
    assert float((sol2.position_mm - xt).abs().max()) < 1e-6


def test_fk_residual_jacobian_is_autograd_through_forward_kinematics():
    true, offsets = _platform(seed=6)
    x, R, legs = _measure(true, offsets, 3)
    for R_meas in (R, None):
        theta0, residual_and_jacobian, residual = _fk_problem(NOMINAL, legs, x, R_meas, 6, 1000.0)
        r, J = residual_and_jacobian(theta0)
        theta = theta0.clone().requires_grad_(True)
        r_ad = residual(theta)
        (J_ad,) = torch.autograd.grad(r_ad, theta, torch.eye(r_ad.numel(), dtype=r_ad.dtype), is_grads_batched=True)
        torch.testing.assert_close(r, r_ad.detach())
        torch.testing.assert_close(J, J_ad, atol=1e-8, rtol=1e-6)


def test_bad_inputs():
    x, R, legs = _measure(*_platform(), 5)
    with pytest.raises(ValueError, match="same N poses"):
        calibrate(NOMINAL, x[:4], R, legs)
    with pytest.raises(ValueError, match="max_iter"):
        calibrate(NOMINAL, x, R, legs, max_iter=0)
    with pytest.raises(ValueError, match=r"\(N, 6\)"):
        calibrate(NOMINAL, x, R, legs[0])
    with pytest.raises(TypeError, match="GSPGeometry"):
        calibrate("paper", x, R, legs)
    with pytest.raises(ValueError, match="rotation_scale_mm"):
        calibrate_from_fk(NOMINAL, legs, x, R, rotation_scale_mm=0.0)


def _translations_only(true, offsets, n):
    x, _, _ = _measure(true, offsets, n)
    R = torch.eye(3, dtype=torch.float64).expand(n, 3, 3)
    return x, R, gspfk.inverse_kinematics(true, x, R) + offsets


@pytest.mark.parametrize("case", ["3 poses", "50 copies of one pose", "pure translations"])
def test_calibrate_refuses_to_converge_on_unidentifiable_measurements(case):
    # each has a zero residual at a platform mm away from the true one: rank, not rms, tells
    true, offsets = _platform()
    if case == "3 poses":
        x, R, legs = _measure(true, offsets, 3)
    elif case == "50 copies of one pose":
        x, R, legs = (t.expand((50,) + t.shape[1:]) for t in _measure(true, offsets, 1))
    else:
        x, R, legs = _translations_only(true, offsets, 30)
    with pytest.warns(RuntimeWarning, match="not identifiable"):
        cal = calibrate(NOMINAL, x, R, legs, leg_offsets=True)
    assert cal.rms < 1e-9 and float(hinge_error_mm(cal.geometry, true).max()) > 1.0  # it fits, and is wrong
    assert not cal.converged and cal.rank < cal.n_unknowns == 42 and cal.gauge == 0
    assert len(cal.unidentifiable) > 0 and set(cal.unidentifiable) <= set(gspfk.calibration.PARAMETER_NAMES)


def test_pure_translations_leave_exactly_the_leg_directions_undetermined():
    # R = I throughout: only b_i - a_i (and o_i) enter, so moving a_i and b_i together is invisible
    true, offsets = _platform()
    with pytest.warns(RuntimeWarning):
        cal = calibrate(NOMINAL, *_translations_only(true, offsets, 30))
    assert cal.rank == 18 and cal.n_unknowns == 36


def test_a_good_calibration_is_identifiable_also_from_positions_up_to_the_gauge():
    true, offsets = _platform(seed=4)
    x, R, legs = _measure(true, offsets, 20)
    cal = calibrate(NOMINAL, x, R, legs, leg_offsets=True)
    assert cal.converged and cal.rank == 42 and cal.unidentifiable == ()
    x, _, legs = _measure(true, offsets, 40)
    cal = calibrate_from_fk(NOMINAL, legs, x, None, leg_offsets=True)
    assert cal.converged and cal.gauge == 3 and cal.rank == 39 and cal.unidentifiable == ()


def test_fk_calibration_from_two_poses_is_not_converged():
    true, offsets = _platform(seed=4)
    x, _, legs = _measure(true, offsets, 2)
    with pytest.warns(RuntimeWarning, match="not identifiable"):
        cal = calibrate_from_fk(NOMINAL, legs, x, None)
    assert not cal.converged and cal.rank == 6 and cal.gauge == 3
    assert float(hinge_error_mm(cal.geometry, true, align_top=True).max()) > 1.0


def test_calibration_without_poses_or_with_an_unsolvable_pose_says_so():
    x, R, legs = _measure(*_platform(), 5)
    with pytest.raises(ValueError, match="needs measured poses"):
        calibrate(NOMINAL, x[:0], R[:0], legs[:0])
    with pytest.raises(ValueError, match="needs measured poses"):
        calibrate_from_fk(NOMINAL, legs[:0], x[:0])
    legs = legs.clone()
    legs[2] = torch.tensor([100.0, 5000.0] * 3, dtype=torch.float64)  # no pose has these legs
    with pytest.raises(ValueError, match=r"does not converge for 1 of 5 poses \(indices \[2\]\)"):
        calibrate_from_fk(NOMINAL, legs, x)
