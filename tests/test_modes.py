"""Certified all-solutions FK: parameter homotopy over the 40 complex solutions (gspfk.modes.homotopy)."""

import numpy as np
import pytest
import torch

import gspfk
from gspfk.modes import homotopy as modes_solve
from gspfk.modes import start as modes_start
from gspfk.modes.assembly import assembly_modes
from gspfk.platforms import dietmaier_1998, sample_platforms
from gspfk.rotations import geodesic_angle

PAPER = gspfk.GSPGeometry.paper()


_dietmaier = dietmaier_1998  # Dietmaier (1998), coordinates from the test data of Martyushev's fkSGP


def _random_platform(rng, planar=False):
    base = rng.uniform(-1, 1, (6, 3)) * 1000
    top = rng.uniform(-1, 1, (6, 3)) * 600
    top[:, 2] += 900
    if planar:
        base[:, 2], top[:, 2] = 0.0, 900.0
    return gspfk.GSPGeometry(torch.tensor(base), torch.tensor(top))


def _check_modes(geom, legs, modes, tol_mm=1e-9):
    m = len(modes)
    ik = gspfk.inverse_kinematics(geom, modes.position_mm, modes.rotation)
    assert (ik - legs).abs().max() < tol_mm and modes.residual_mm.max() < tol_mm
    if m > 1:
        d = torch.cdist(modes.position_mm, modes.position_mm) + torch.eye(m, dtype=torch.float64) * 1e9
        R = modes.rotation
        same_R = geodesic_angle(R[:, None].expand(m, m, 3, 3), R[None].expand(m, m, 3, 3)) < 1e-6
        assert not ((d < 1e-3) & same_R).any()


def _truth_index(modes, x, R):
    dist = torch.linalg.norm(modes.position_mm - x, dim=-1)
    j = int(dist.argmin())
    assert dist[j] < 1e-6 and geodesic_angle(modes.rotation[j], R) < 1e-8
    return j


def test_dietmaier_platform_has_40_real_modes_all_found_and_certified():
    geom, legs = _dietmaier()
    modes = assembly_modes(geom, legs)
    assert len(modes) == 40 and modes.complete and modes.n_complex == 40
    _check_modes(geom, legs, modes)
    assert set(modes.det_sign.tolist()) == {-1, 1}


def test_random_general_platforms_have_40_certified_complex_solutions_and_the_truth_among_the_real():
    rng = np.random.default_rng(7)
    for k in range(3):
        geom = _random_platform(rng)
        p = gspfk.sample_poses(4, generator=torch.Generator().manual_seed(k))
        legs = gspfk.inverse_kinematics(geom, p.position_mm, p.rotation)
        out = assembly_modes(geom, legs)
        for i, modes in enumerate(out):
            assert modes.complete and modes.n_complex == 40
            assert len(modes) % 2 == 0  # complex solutions come in conjugate pairs: 40 - (real) is even
            _check_modes(geom, legs[i], modes)
            _truth_index(modes, p.position_mm[i], p.rotation[i])


def _mirror(x, R, top_z_mm):
    """The platform reflected through the base plane z = 0 (top points in the plane z = top_z_mm at home)."""
    M = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=x.dtype))
    return M @ R @ torch.tensor([0.0, 0.0, 2 * top_z_mm], dtype=x.dtype) + M @ x, M @ R @ M


def test_paper_platform_even_real_modes_in_mirror_pairs_certified_with_28_complex_solutions():
    p = gspfk.sample_poses(100_000, generator=torch.Generator().manual_seed(0))
    idx = torch.tensor([0, 1, 2, 3, 15620, 40587])
    legs = gspfk.inverse_kinematics(PAPER, p.position_mm[idx], p.rotation[idx])
    out = assembly_modes(PAPER, legs)
    for i, modes in zip(idx.tolist(), out, strict=True):
        # the paper's mirror-symmetric hexagons: 28 finite complex solutions (12 of the generic 40 at infinity)
        assert modes.complete and modes.n_complex == 28
        assert len(modes) % 2 == 0 and len(modes) >= 2
        _check_modes(PAPER, legs[idx.tolist().index(i)], modes)
        j = _truth_index(modes, p.position_mm[i], p.rotation[i])
        assert modes.in_box[j]
        for k in range(len(modes)):
            xm, Rm = _mirror(modes.position_mm[k], modes.rotation[k], 800.0)
            d = torch.linalg.norm(modes.position_mm - xm, dim=-1)
            assert d.min() < 1e-6 and geodesic_angle(modes.rotation[int(d.argmin())], Rm) < 1e-8
    # the known ambiguous pose: 4 real modes, two of them in the box, the truth on the far side of det J = 0
    amb = out[4]
    assert len(amb) == 4 and int(amb.in_box.sum()) == 2
    assert int(amb.det_sign[_truth_index(amb, p.position_mm[15620], p.rotation[15620])]) == -1


def test_generic_planar_platforms_keep_40_solutions_in_20_mirror_pairs():
    geom = _random_platform(np.random.default_rng(3), planar=True)
    base = geom.base_points_mm.numpy()
    top = (geom.top_points_mm - geom.pivot_mm).numpy()
    ps = modes_solve.platform_start(base, top)
    assert ps.n_generic == 40 and ps.tracked.size == 20 and ps.mirror is not None
    p = gspfk.sample_poses(3, generator=torch.Generator().manual_seed(4))
    legs = gspfk.inverse_kinematics(geom, p.position_mm, p.rotation)
    res = modes_solve.solve_all(base, top, geom.pivot_mm.numpy(), legs.numpy())
    assert res.complete.all() and (res.real.sum(-1) % 2 == 0).all()


def test_a_solution_near_the_null_cone_is_not_counted_at_infinity():
    # the shipped small hexapod: one of its 40 generic solutions ends a failing path close to the
    # null cone, which looked like a path to infinity (n_generic was 39, no mirror pairing); its
    # mirror partner gives it back, and the count is 40 in 20 pairs
    geom = gspfk.load_platform("small-hexapod").geometry
    base = geom.base_points_mm.double().numpy()
    top = (geom.top_points_mm - geom.pivot_mm).double().numpy()
    modes_solve._PLATFORMS.clear()
    ps = modes_solve.platform_start(base, top)
    assert ps.n_generic == 40 and ps.tracked.size == 20 and ps.partner.size == 20
    home = gspfk.inverse_kinematics(
        geom, torch.zeros(1, 3, dtype=torch.float64), torch.eye(3, dtype=torch.float64)[None]
    )
    m = assembly_modes(geom, home[0])
    assert bool(m.complete) and int(m.n_complex) == 40


@pytest.mark.parametrize("regime, seed, index", [("design", 6, 2), ("calibration", 3, 1)])
def test_the_generic_count_of_a_near_special_platform_does_not_depend_on_the_start_legs(regime, seed, index):
    # close to the paper's 28-solution architecture, these platforms have generic solutions near the
    # null cone, nearly double: one run of step 2 counted 32 (a certificate with 2 solutions missing)
    # where 34 exist; pooled runs, with what ends within NULL_CONE of the cone counted at infinity,
    # give one count whatever the start legs, and the solutions of the planar one pair up
    g = sample_platforms(12, regime, generator=torch.Generator().manual_seed(seed)).platforms[index]
    g = g.to(dtype=torch.float64)
    base, top = g.base_points_mm.numpy(), (g.top_points_mm - g.pivot_mm).numpy()
    scale = float(max(np.linalg.norm(base, axis=1).max(), np.linalg.norm(top, axis=1).max()))
    S, counts = modes_start.start_system(), []
    for k in range(3):
        rng = np.random.default_rng(10 + k)
        b, t = base / scale, top / scale
        P = modes_start.leg_params(b, t, ((t - b) ** 2).sum(-1).mean() * (1 + 0.5 * modes_start._crand(rng, 6)))
        sols, n_inf, ended = modes_solve._generic_count(S, P, rng)
        assert ended and len(sols) + n_inf == modes_solve.N_SOLUTIONS
        counts.append(len(sols))
    assert len(set(counts)) == 1 and 28 < counts[0] <= 40
    modes_solve._PLATFORMS.clear()
    ps = modes_solve.platform_start(base, top)
    assert ps.n_generic == counts[0]
    assert 2 * ps.tracked.size == ps.n_generic if ps.mirror is not None else ps.tracked.size == ps.n_generic
    p = gspfk.sample_poses(4, generator=torch.Generator().manual_seed(0))
    legs = gspfk.inverse_kinematics(g, p.position_mm, p.rotation)
    res = modes_solve.solve_all(base, top, g.pivot_mm.numpy(), legs.numpy())
    assert res.complete.all() and (res.n_complex == ps.n_generic).all()


@pytest.mark.parametrize("kind", ["paper", "dietmaier", "random general", "random planar"])
def test_the_real_modes_rotations_are_orthonormal_without_a_projection(kind):
    # real_modes takes the real part of the homotopy's complex rotations as they are: R(e) is
    # complex-orthogonal, so an imaginary part below the real test's 1e-8 leaves Re R orthonormal to 1e-16
    from gspfk.modes.real import real_modes

    rng = np.random.default_rng(3)
    g = {"paper": lambda: PAPER, "dietmaier": lambda: _dietmaier()[0], "random general": lambda: _random_platform(rng),
         "random planar": lambda: _random_platform(rng, planar=True)}[kind]().to(dtype=torch.float64)  # fmt: skip
    p = gspfk.sample_poses(40, generator=torch.Generator().manual_seed(8))
    m = real_modes(g, gspfk.inverse_kinematics(g, p.position_mm, p.rotation), 1e-9)
    R = m.rotation
    assert len(R) >= 40 and bool(m.ok.all())
    gram = R.transpose(-1, -2) @ R - torch.eye(3, dtype=torch.float64)
    assert float(gram.abs().max()) < 1e-13 and float(torch.linalg.det(R).min()) > 1 - 1e-13


def test_mirror_map_sends_solutions_to_solutions():
    rng = np.random.default_rng(0)
    base, top = rng.normal(size=(6, 3)), rng.normal(size=(6, 3))
    base[:, 2], top[:, 2] = 0.3, -0.6
    ps = modes_solve.platform_start(base * 1000, top * 1000)
    base, top = ps.base, ps.top  # the mirror acts in the system's scaled units
    patch = modes_start._crand(rng, 4)
    z = modes_start.random_pose_point(rng, patch)
    legs_sq = modes_start.legs_sq_of(z, base, top)
    zm = modes_solve._mirror(z, ps.mirror, patch)
    np.testing.assert_allclose(modes_start.legs_sq_of(zm, base, top), legs_sq, rtol=0, atol=1e-12)
    assert abs(zm[:4] @ zm[4:]) < 1e-14 and abs(zm[:4] @ patch - 1) < 1e-14  # Study quadric, chart
    assert np.abs(zm - z).max() > 1e-3  # another solution
    np.testing.assert_allclose(modes_solve._mirror(zm, ps.mirror, patch), z, rtol=0, atol=1e-12)  # an involution


def test_stored_start_system_has_40_distinct_solutions():
    S = modes_start.start_system()
    P, Z = S["params"], S["solutions"]
    d, m = P[:, :3], P[:, 3:6]
    base, top = (m - d) / 2, (m + d) / 2
    assert Z.shape == (40, 8) and len(modes_start._distinct(Z)) == 40
    np.testing.assert_allclose(modes_start.legs_sq_of(Z, base, top), np.broadcast_to(P[:, 6], (40, 6)), atol=1e-9)
    np.testing.assert_allclose((Z[:, :4] * Z[:, 4:]).sum(-1), 0, atol=1e-12)


def test_uncertified_sets_fall_back_to_the_search(monkeypatch):
    real_solve = modes_solve.solve_all

    def broken(*args, **kw):
        r = real_solve(*args, **kw)
        r.complete[:] = False
        r.real[:] = False  # as if every real path had failed
        return r

    monkeypatch.setattr(modes_solve, "solve_all", broken)
    p = gspfk.sample_poses(1, generator=torch.Generator().manual_seed(0))
    legs = gspfk.inverse_kinematics(PAPER, p.position_mm, p.rotation)[0]
    modes = assembly_modes(PAPER, legs, n_starts=300)
    assert not modes.complete and modes.n_complex == 28 and len(modes) >= 2
    _truth_index(modes, p.position_mm[0], p.rotation[0])


def test_real_mode_count_map_over_a_slice_of_the_table1_box():
    from gspfk.modes.map import real_mode_count_map

    m = real_mode_count_map(PAPER, ("x", "rz"), (5, 3))
    assert m.n_real.shape == (5, 3) and m.values_a.shape == (5,) and float(m.values_b[-1]) == 30.0
    assert m.complete.all() and (m.n_real % 2 == 0).all() and (m.n_in_box >= 1).all()
    assert (m.n_in_box <= m.n_real).all() and (m.n_real <= 28).all()
    # the centre of the grid is home: the direct call agrees
    eye = torch.eye(3, dtype=torch.float64)[None]
    home = assembly_modes(PAPER, gspfk.inverse_kinematics(PAPER, torch.zeros(1, 3, dtype=torch.float64), eye)[0])
    assert float(m.values_a[2]) == 0.0 and float(m.values_b[1]) == 0.0 and int(m.n_real[2, 1]) == len(home)
    with pytest.raises(ValueError, match="axes"):
        real_mode_count_map(PAPER, ("x", "x"))
    with pytest.raises(ValueError, match="n must"):
        real_mode_count_map(PAPER, ("x", "y"), (1, 5))


@pytest.mark.slow
def test_homotopy_agrees_with_the_search_on_100_leg_sets():
    p = gspfk.sample_poses(100, generator=torch.Generator().manual_seed(11))
    legs = gspfk.inverse_kinematics(PAPER, p.position_mm, p.rotation)
    hom = assembly_modes(PAPER, legs)
    search = assembly_modes(PAPER, legs, method="search", n_starts=1000, generator=torch.Generator().manual_seed(12))
    assert all(m.complete for m in hom) and not any(m.complete for m in search)
    same = 0
    for b in range(100):
        h, s = hom[b], search[b]
        _truth_index(h, p.position_mm[b], p.rotation[b])
        # the search never finds a mode the certified set lacks
        assert len(s) <= len(h) and torch.cdist(s.position_mm, h.position_mm).min(-1).values.max() < 1e-6
        same += len(s) == len(h)
    assert same >= 95  # and it mostly finds them all


@pytest.mark.parametrize("compiled", [False, True])
def test_the_trackers_factors_solve_a_second_right_hand_side(compiled):
    # the next step's velocity is one substitution with the corrector's last factors: they must
    # replay the pivoted elimination on any right-hand side (rows swapped on the way included)
    from gspfk.modes import track

    if compiled and not track.AVAILABLE:
        pytest.skip("numba is not installed")
    if compiled:
        track._compiled()  # (replaces the module's functions by their compiled dispatchers)
    solve8, lu_solve8 = track._solve8, track._lu_solve8
    if not compiled:  # the Python bodies, compiled or not so far
        solve8, lu_solve8 = getattr(solve8, "py_func", solve8), getattr(lu_solve8, "py_func", lu_solve8)
    rng = np.random.default_rng(0)
    for k in range(20):
        A = rng.normal(size=(8, 8)) + 1j * rng.normal(size=(8, 8))
        if k % 2:
            A[:4, :4] *= 1e-6  # small leading pivots: every step swaps rows
        b, c = rng.normal(size=8) + 1j * rng.normal(size=8), rng.normal(size=8) + 1j * rng.normal(size=8)
        F, piv, x, y = A.copy(), np.zeros(8, np.int64), np.zeros(8, complex), np.zeros(8, complex)
        ratio = solve8(F, b.copy(), x, piv)
        lu_solve8(F, piv, c.copy(), y)
        assert ratio > 0 and (piv != np.arange(8)).any()
        np.testing.assert_allclose(x, np.linalg.solve(A, b), rtol=1e-9, atol=1e-9 * np.abs(x).max())
        np.testing.assert_allclose(y, np.linalg.solve(A, c), rtol=1e-9, atol=1e-9 * np.abs(y).max())
    S = np.ones((8, 8), complex)  # singular: a zero pivot, reported as ratio 0
    assert solve8(S, np.ones(8, complex), np.zeros(8, complex), np.zeros(8, np.int64)) == 0.0


@pytest.mark.slow
def test_without_numba_the_same_modes(monkeypatch):
    p = gspfk.sample_poses(1, generator=torch.Generator().manual_seed(2))
    legs = gspfk.inverse_kinematics(PAPER, p.position_mm, p.rotation)[0]
    fast = assembly_modes(PAPER, legs)
    monkeypatch.setenv("GSPFK_NO_NUMBA", "1")
    slow = assembly_modes(PAPER, legs)
    assert slow.complete and len(slow) == len(fast)
    torch.testing.assert_close(slow.position_mm, fast.position_mm, rtol=0, atol=1e-8)


@pytest.mark.slow
def test_bench_modes_runs_on_tiny_sizes(tmp_path):
    import json
    import subprocess
    import sys
    from pathlib import Path

    out_json, out_txt = tmp_path / "modes.json", tmp_path / "modes.txt"
    cmd = [sys.executable, "-m", "benchmarks.bench_modes", "--n-batch", "8", "--n-single", "2", "--n-certify", "16",
           "--n-search", "1", "--repeats", "1", "--out-json", str(out_json), "--out-txt", str(out_txt)]  # fmt: skip
    subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=Path(__file__).resolve().parents[1])
    res = json.loads(out_json.read_text())
    assert res["certify_n"] == 16 and res["paper_platform_n_complex"] == 28 and res["dietmaier_real_modes"] == 40
    assert "certified complete" in out_txt.read_text()
