"""The platform families of gspfk.platforms: seeded, in their regime, and only reachable ones."""

import math

import pytest
import torch

import gspfk
from gspfk import platforms as P


def _gen(seed):
    return torch.Generator().manual_seed(seed)


@pytest.mark.parametrize("regime", ["calibration", "design"])
def test_same_seed_same_platforms_other_seed_other_platforms(regime):
    a = P.sample_platforms(4, regime, generator=_gen(3)).platforms
    b = P.sample_platforms(4, regime, generator=_gen(3)).platforms
    c = P.sample_platforms(4, regime, generator=_gen(4)).platforms
    assert all(x == y for x, y in zip(a, b, strict=True))
    assert not any(x == y for x, y in zip(a, c, strict=True))


def test_calibration_regime_moves_every_hinge_coordinate_by_about_two_mm():
    nominal = gspfk.GSPGeometry.paper()
    plats = P.sample_platforms(30, "calibration", generator=_gen(0)).platforms
    d = torch.stack([torch.cat([g.base_points_mm, g.top_points_mm]) - nominal.points_mm for g in plats])
    assert d.shape == (30, 12, 3)
    assert 1.8 < float(d.std()) < 2.2  # 1080 draws of N(0, 2 mm)
    assert (d.abs() > 0).all()


def test_design_regime_keeps_base_and_top_planar_and_scales_within_bounds():
    nominal = gspfk.GSPGeometry.paper()
    for g in P.sample_platforms(20, "design", generator=_gen(1)).platforms:
        assert torch.equal(g.base_points_mm[:, 2], nominal.base_points_mm[:, 2])
        z = g.top_points_mm[:, 2]
        assert torch.allclose(z, z[0].expand(6)) and 0.8 * 800 <= float(z[0]) <= 1.2 * 800
        ratio = g.platform_radius_mm / nominal.platform_radius_mm
        assert 0.7 < float(ratio) < 1.3  # 0.8-1.2 in scale, plus the 10 mm scatter


def test_the_paper_platform_is_reachable_and_a_flattened_one_is_not():
    geom = gspfk.GSPGeometry.paper()
    assert P.is_reachable(geom)
    flat = gspfk.GSPGeometry(geom.base_points_mm, geom.top_points_mm * torch.tensor([1.0, 1.0, 0.2]).double())
    r = P.reachability(flat, *P.check_pose_set(generator=_gen(0)))
    assert r["min_top_z_mm"] < 0 and not P.is_reachable(flat)  # a 30 deg tilt puts it through the base


def test_sampler_rejects_unreachable_draws_and_counts_them():
    # a wide design spread: many draws cannot reach the box; none that is returned fails the check
    s = P.sample_platforms(10, "design", generator=_gen(2), scale_range=(0.3, 1.7), scatter_mm=150.0, max_tries=2000)
    assert len(s.platforms) == 10 and s.n_rejected > 0
    assert all(P.is_reachable(g) for g in s.platforms)


def test_sampler_says_when_it_cannot_find_enough():
    with pytest.raises(RuntimeError, match="reachable"):
        P.sample_platforms(3, "design", generator=_gen(0), scale_range=(0.1, 0.15), max_tries=5)


@pytest.mark.parametrize(
    "kwargs",
    [
        {"regime": "nominal"},
        {"regime": "calibration", "hinge_sigma_mm": math.nan},
        {"regime": "calibration", "hinge_sigma_mm": -1.0},
        {"regime": "design", "scale_range": (1.2, 0.8)},
        {"regime": "design", "scatter_mm": -3.0},
        {"regime": "calibration", "scatter_mm": 3.0},
    ],
)
def test_bad_regime_arguments_are_refused(kwargs):
    with pytest.raises(ValueError):
        P.sample_platforms(1, generator=_gen(0), **kwargs)


def test_check_poses_cover_the_box_corners():
    pos, R, corner = P.check_pose_set(n_random=10, generator=_gen(0))
    assert pos.shape == (82, 3) and R.shape == (82, 3, 3) and int(corner.sum()) == 72
    assert float(pos.abs().max()) == 50.0
    assert gspfk.TABLE1_BOX.contains(pos, R).all()


def test_platform_dataset_pairs_each_pose_with_its_platforms_legs():
    plats = P.sample_platforms(3, "design", generator=_gen(5)).platforms
    ds = P.make_platform_dataset(plats, 7, seed=1)
    assert ds.leg_lengths_mm.shape == (21, 6) and ds.hinge_points_mm().shape == (21, 12, 3)
    assert ds.platform_index.tolist() == [0] * 7 + [1] * 7 + [2] * 7
    for k in (0, 9, 20):
        geom = ds.geometry(int(ds.platform_index[k]))
        legs = gspfk.inverse_kinematics(geom, ds.position_mm[k], ds.rotation[k])
        assert torch.allclose(legs, ds.leg_lengths_mm[k], atol=1e-9)
    again = P.make_platform_dataset(plats, 7, seed=1)
    assert torch.equal(again.leg_lengths_mm, ds.leg_lengths_mm)
    # the same pose on two platforms would give the same row twice: each platform draws its own
    assert not torch.equal(ds.position_mm[:7], ds.position_mm[7:14])


def test_platform_dataset_refuses_bad_input():
    with pytest.raises(ValueError, match="at least one"):
        P.make_platform_dataset([], 5)
    with pytest.raises(ValueError, match="n_poses_each"):
        P.make_platform_dataset([gspfk.GSPGeometry.paper()], 0)
    with pytest.raises(ValueError, match="base origin"):
        P.make_platform_dataset([gspfk.GSPGeometry.paper(pivot="platform")], 5)


def test_dietmaier_platform_is_the_one_of_the_modes_tests():
    geom, legs = P.dietmaier_1998()
    assert legs.shape == (6,) and legs.dtype == torch.float64
    assert torch.equal(geom.pivot_mm, torch.tensor([0.0, 0.0, 500.0], dtype=torch.float64))
    # a real pose of its 40: the solution set is tested in tests/test_modes.py; here, that every
    # hinge-point pair is as printed (base A_2 at 1107.915 mm on x, platform b_2 at 542.805 mm)
    assert float(geom.base_points_mm[1, 0]) == 1107.915 and float(geom.top_points_mm[1, 0]) == 542.805
