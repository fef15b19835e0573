"""The vectorized Newton kernel (gspfk.newton.lanes) against the scalar kernel it runs ahead of."""

import math

import numpy as np
import pytest
import torch
from _compare import assert_same_converged, assert_same_stops

import gspfk
from gspfk.newton import kernel as newton_kernel
from gspfk.newton import lanes
from gspfk.platforms.family import dietmaier_1998
from gspfk.rotations import euler_to_matrix
from gspfk.solver.branch import kernel_edges

pytestmark = pytest.mark.skipif(not newton_kernel.AVAILABLE, reason="numba is not installed")

PAPER = gspfk.GSPGeometry.paper().to(dtype=torch.float64)
# fewer poses than two blocks of lanes: the scalar kernel alone
SCALAR_CHUNK = 2 * lanes.LANES - 1


def _poses(geom, n, seed, start, box=gspfk.TABLE1_BOX):
    gen = torch.Generator().manual_seed(seed)
    x_t, eul = box.map_unit(torch.rand(n, 6, generator=gen, dtype=torch.float64))
    legs = gspfk.inverse_kinematics(geom, x_t, euler_to_matrix(eul))
    if start == "home":
        x, R = torch.zeros(n, 3, dtype=torch.float64), torch.eye(3, dtype=torch.float64).expand(n, 3, 3)
    elif start == "near":  # a learned start: ~1 mm and ~0.5 deg off
        x = x_t + torch.randn(n, 3, generator=gen, dtype=torch.float64)
        R = euler_to_matrix(0.01 * torch.randn(n, 3, generator=gen, dtype=torch.float64)) @ euler_to_matrix(eul)
    else:  # anywhere: steps beyond 2 rad, runs off, other modes, near-singular Jacobians
        u = 2 * torch.rand(n, 6, generator=gen, dtype=torch.float64) - 1
        x, R = 300 * u[:, :3], euler_to_matrix(u[:, 3:] * math.radians(120))
    return legs, x, R


def _solve(geom, legs, x, R, chunk=None, **kw):
    kw = dict(tol_mm=1e-9, max_iter=50, edges=kernel_edges(gspfk.TABLE1_BOX)) | kw
    if chunk is None:
        return newton_kernel.newton_solve_kernel(geom, legs, x, R, **kw)
    parts = [newton_kernel.newton_solve_kernel(geom, legs[i : i + chunk], x[i : i + chunk], R[i : i + chunk], **kw)
             for i in range(0, legs.shape[0], chunk)]  # fmt: skip
    return tuple(torch.cat(p) for p in zip(*parts, strict=True))


def _assert_same(a, b, tol_mm=1e-9, atol_mm=1e-8):
    (xa, Ra, ea, ia, da, fa), (xb, Rb, eb, ib, db, fb) = a, b
    assert_same_converged(ea, eb, tol_mm)
    assert_same_stops(ia, ib, ea, eb, tol_mm)
    ok = (ea < tol_mm) & (eb < tol_mm)
    torch.testing.assert_close(xa[ok], xb[ok], rtol=0, atol=atol_mm)
    torch.testing.assert_close(Ra[ok], Rb[ok], rtol=0, atol=1e-11)
    # (|det J| of the last step, taken at iterates that differ by rounding: relatively more where it is small)
    torch.testing.assert_close(da[ok], db[ok], rtol=1e-6, atol=0, equal_nan=True)
    assert torch.equal(fa[ok], fb[ok])


@pytest.mark.parametrize("start", ["home", "near"])
def test_lanes_give_the_scalar_kernels_answers(start):
    legs, x, R = _poses(PAPER, 2000, 3, start)
    _assert_same(_solve(PAPER, legs, x, R), _solve(PAPER, legs, x, R, chunk=SCALAR_CHUNK))
    lp = lanes.plan(newton_kernel.KernelGeometry(PAPER))
    _, _, left = lanes.solve_lanes(lp, legs.numpy().copy(), x.numpy().copy(), R.numpy().copy(), tol_mm=1e-9,
                                   max_iter=50, det_min=1e-8, diverged=1e7)  # fmt: skip
    # the common path: every block is solved by the lanes (the last 2000 % 32 poses by the scalar kernel)
    assert int(left.sum()) == 2000 % lanes.LANES and bool(left[-(2000 % lanes.LANES) :].all())


def test_lanes_leave_what_they_cannot_take_to_the_scalar_kernel():
    # starts anywhere: a share of the lanes leave (large rotation steps, runs off, near-singular),
    # and every pose still gets the scalar kernel's answer
    legs, x, R = _poses(PAPER, 1500, 4, "anywhere")
    lp = lanes.plan(newton_kernel.KernelGeometry(PAPER))
    _, _, left = lanes.solve_lanes(lp, legs.numpy().copy(), x.numpy().copy(), R.numpy().copy(), tol_mm=1e-9,
                                   max_iter=50, det_min=1e-8, diverged=1e7)  # fmt: skip
    assert 0.02 < float(left.mean()) < 0.98
    a, b = _solve(PAPER, legs, x, R), _solve(PAPER, legs, x, R, chunk=SCALAR_CHUNK)
    # (chaotic runs: rounding can send a far start to another mode; compare where both took the same one)
    same = (a[0] - b[0]).norm(dim=-1) < 1e-6
    assert float(same.double().mean()) > 0.95
    _assert_same(tuple(t[same] for t in a), tuple(t[same] for t in b))


def test_a_damped_step_is_the_scalar_kernels_bit_for_bit():
    # det_min above Hadamard's bound of 8: every step would be damped, so every lane leaves at its first
    legs, x, R = _poses(PAPER, 300, 5, "home")
    a = _solve(PAPER, legs, x, R, det_min=10.0)
    b = _solve(PAPER, legs, x, R, chunk=SCALAR_CHUNK, det_min=10.0)
    for u, v in zip(a, b, strict=True):
        assert torch.equal(u, v)


def test_bad_legs_and_starts_leave_the_lanes():
    legs, x, R = _poses(PAPER, 4 * lanes.LANES, 6, "home")
    legs, x, R = legs.clone(), x.clone(), R.clone()
    legs[3, 2] = math.nan
    legs[40, 0] = 1e5  # unreachable: one leg 100 m long, the others ~1 m
    x[70, 0] = math.inf
    a, b = _solve(PAPER, legs, x, R), _solve(PAPER, legs, x, R, chunk=SCALAR_CHUNK)
    for i in (3, 40, 70):
        assert not bool(a[2][i] < 1e-9)
        for u, v in zip(a, b, strict=True):
            torch.testing.assert_close(u[i], v[i], rtol=0, atol=0, equal_nan=True)
    _assert_same(a, b)


@pytest.mark.parametrize("units", [1.0, 1e-3])  # mm, and the same platform in metres
@pytest.mark.parametrize("which", ["dietmaier", "low", "pivot-platform"])
def test_lanes_on_platforms_unlike_the_papers(which, units):
    if which == "dietmaier":
        geom = dietmaier_1998()[0]
    elif which == "low":  # 0.3x the height: a far more singular box
        g = PAPER
        geom = gspfk.GSPGeometry(g.base_points_mm, g.top_points_mm * torch.tensor([1.0, 1.0, 0.3], dtype=torch.float64))
    else:
        geom = gspfk.GSPGeometry.paper(pivot="platform")
    legs, x, R = _poses(geom, 1000, 7, "home", box=gspfk.WorkspaceBox.from_bounds(
        {"x_mm": (-20, 20), "y_mm": (-20, 20), "z_mm": (-20, 20), "rx_deg": (-10, 10), "ry_deg": (-10, 10),
         "rz_deg": (-10, 10)}))  # fmt: skip
    geom = gspfk.GSPGeometry(geom.base_points_mm * units, geom.top_points_mm * units, geom.pivot_mm * units)
    legs, x = legs * units, x * units
    kw = dict(tol_mm=1e-9 * units, edges=None)
    a, b = _solve(geom, legs, x, R, **kw), _solve(geom, legs, x, R, chunk=SCALAR_CHUNK, **kw)
    flags = torch.zeros(legs.shape[0], dtype=torch.long)
    _assert_same((*a, flags), (*b, flags), tol_mm=1e-9 * units, atol_mm=1e-7 * units)
    assert float((a[2] < 1e-9 * units).double().mean()) > 0.9


def test_row_order_is_partial_pivotings_at_home():
    kg = newton_kernel.KernelGeometry(PAPER)
    order = lanes.row_order(kg.arm0, kg.base, kg.pivot, kg.radius)
    assert sorted(order.tolist()) == list(range(6))
    leg = kg.arm0 + kg.pivot - kg.base
    u = leg / np.linalg.norm(leg, axis=1, keepdims=True)
    J = np.concatenate([u, np.cross(kg.arm0, u) / kg.radius], 1)
    assert int(order[0]) == int(np.argmax(np.abs(J[:, 0])))
    # a platform singular at home (both hexagons the same: every leg vertical) keeps the legs' order
    flat = gspfk.GSPGeometry(PAPER.base_points_mm, PAPER.base_points_mm + torch.tensor([0.0, 0.0, 500.0]))
    kf = newton_kernel.KernelGeometry(flat.to(dtype=torch.float64))
    assert lanes.row_order(kf.arm0, kf.base, kf.pivot, kf.radius).tolist() == list(range(6))


def test_the_series_of_the_rotation_update_is_exact_to_rounding_up_to_its_limit():
    t = np.linspace(0.0, lanes.MAX_STEP_RAD, 2001)
    t2 = t * t
    a, b = np.ones_like(t), np.ones_like(t)
    for ca, cb in zip(lanes._SIN_C, lanes._COS_C, strict=True):
        a, b = 1.0 - t2 * ca * a, 1.0 - t2 * cb * b
    with np.errstate(invalid="ignore", divide="ignore"):
        sinc = np.where(t > 0, np.sin(t) / t, 1.0)
        cosc = np.where(t > 0, 2 * (1 - np.cos(t)) / t2, 1.0)
    assert np.abs(a - sinc).max() < 4e-16
    # (1 - cos t) / t^2 from cos loses digits below ~1e-4: compare where it holds them
    assert np.abs(b - cosc)[t > 1e-2].max() < 1e-12 and abs(b[0] - 1.0) == 0.0
