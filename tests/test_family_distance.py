"""any-platform knows how far a platform lies from its training family, and says so (issue 27): no
warning inside the family (both regimes), an OffFamilyWarning that points to the hybrid outside it,
and none from the hybrid itself."""

import warnings

import pytest
import torch

import gspfk
import gspfk.learning.weights
from gspfk.geometry import GSPGeometry
from gspfk.nn.conditioned import FAMILY_DISTANCE_LIMIT, FAMILY_SHAPE_LIMIT, OffFamilyWarning
from gspfk.platforms import dietmaier_1998, sample_platforms

PAPER = GSPGeometry.paper()


@pytest.fixture(scope="module")
def model():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # (older metadata: no geometry digest)
        return gspfk.load_model("any-platform")


def _off_family():
    b, t = PAPER.base_points_mm, PAPER.top_points_mm
    low = GSPGeometry(b, torch.cat([t[:, :2], 0.3 * t[:, 2:]], 1))
    wide = GSPGeometry(torch.cat([3 * b[:, :2], b[:, 2:]], 1), torch.cat([3 * t[:, :2], t[:, 2:]], 1))
    bumps = torch.tensor([30.0, -30.0, 20.0, -40.0, 10.0, -20.0], dtype=torch.float64)
    bumpy = GSPGeometry(b + torch.nn.functional.pad(bumps[:, None], (2, 0)), t)
    d = dietmaier_1998()[0]
    return [low, wide, bumpy, GSPGeometry(d.base_points_mm, d.top_points_mm)]


@pytest.mark.parametrize("regime", ["calibration", "design"])
def test_platforms_of_the_family_are_near_and_give_no_warning(model, regime):
    platforms = sample_platforms(40, regime, generator=torch.Generator().manual_seed(5)).platforms
    d = torch.stack([model.family_distance(g) for g in platforms])
    assert d.shape == (len(platforms),) and float(d.max()) < FAMILY_DISTANCE_LIMIT
    assert float(model.family_distance(PAPER)) < 0.5 * FAMILY_DISTANCE_LIMIT
    shape = torch.stack([model.family_shape_distance(g) for g in platforms])
    assert float(shape.max()) < FAMILY_SHAPE_LIMIT and float(model.family_shape_distance(PAPER)) < 0.5
    legs = torch.stack([g.home_leg_lengths_mm for g in platforms]).double()
    pts = torch.stack([torch.cat([g.base_points_mm, g.top_points_mm]) for g in platforms]).double()
    with warnings.catch_warnings():
        warnings.simplefilter("error", OffFamilyWarning)
        model.predict(legs, pts)


@pytest.mark.parametrize("k", range(4))
def test_platforms_off_the_family_are_far_and_warned_about(model, k):
    g = _off_family()[k]
    assert float(model.family_distance(g)) > FAMILY_DISTANCE_LIMIT
    if k:  # 3x radius, non-planar base, Dietmaier's: unlike the family's shapes too (0.3x height: 2.7)
        assert float(model.family_shape_distance(g)) > FAMILY_SHAPE_LIMIT
    with pytest.warns(OffFamilyWarning, match="off the family.*only the hybrid"):
        model.predict(g.home_leg_lengths_mm[None].double(), g)


def test_a_batch_of_platforms_names_how_many_are_off_and_the_hybrid_does_not_warn(model):
    low = _off_family()[0]
    pts = torch.stack([torch.cat([g.base_points_mm, g.top_points_mm]) for g in (PAPER, low)]).double()
    legs = torch.stack([PAPER.home_leg_lengths_mm, low.home_leg_lengths_mm]).double()
    assert model.family_distance(pts).shape == (2,)
    with pytest.warns(OffFamilyWarning, match="1 of 2 poses' platforms"):
        model.predict(legs, pts)
    with warnings.catch_warnings():
        warnings.simplefilter("error", OffFamilyWarning)
        gspfk.forward_kinematics(low, low.home_leg_lengths_mm[None].double(), init=model, box=None)


def test_a_conditioned_model_takes_a_platform_and_any_pivot(model):
    """The pose comes back in the geometry's own pivot convention (the model learned the base origin's)."""
    top_pivot = GSPGeometry(PAPER.base_points_mm, PAPER.top_points_mm, pivot_mm=[0.0, 0.0, 800.0])
    p = gspfk.sample_poses(20, generator=torch.Generator().manual_seed(3))
    legs = gspfk.inverse_kinematics(PAPER, p.position_mm, p.rotation)
    base = model.predict(legs, PAPER)
    moved = model.predict(legs, top_pivot)
    want = gspfk.convert_pivot(base.position_mm, base.rotation, PAPER, top_pivot)
    assert torch.allclose(moved.position_mm, want, atol=1e-9) and torch.equal(moved.rotation, base.rotation)
    platform = gspfk.Platform("paper-top-pivot", top_pivot)
    on_platform = model.predict(legs, platform)
    assert torch.equal(on_platform.position_mm, moved.position_mm)
    sol = gspfk.forward_kinematics(platform, legs, init=model)  # the hybrid, in the platform's convention
    truth = gspfk.convert_pivot(p.position_mm, p.rotation, PAPER, top_pivot)
    assert bool(sol.converged.all()) and torch.allclose(sol.position_mm, truth, atol=1e-3)


def test_a_shape_the_family_never_takes_is_warned_about_though_each_coordinate_is_near(model):
    # alternate top hinges 50 mm up and down: every coordinate within the family's spread (the RMS
    # distance is small), but the network is about 12 mm wrong there; the shape distance sees it
    top = PAPER.top_points_mm.clone()
    top[::2, 2] += 50.0
    top[1::2, 2] -= 50.0
    alternating = GSPGeometry(PAPER.base_points_mm, top)
    assert float(model.family_distance(alternating)) < FAMILY_DISTANCE_LIMIT
    assert float(model.family_shape_distance(alternating)) > FAMILY_SHAPE_LIMIT
    with pytest.warns(OffFamilyWarning, match="shape distance"):
        model.predict(alternating.home_leg_lengths_mm[None].double(), alternating)


def test_a_model_that_does_not_name_its_regimes_has_no_shape_distance(model, monkeypatch):
    monkeypatch.setattr(model, "pretrained_info", {}, raising=False)
    assert torch.isnan(model.family_shape_distance(PAPER))
    with warnings.catch_warnings():
        warnings.simplefilter("error", OffFamilyWarning)
        model.predict(PAPER.home_leg_lengths_mm[None].double(), PAPER)


@pytest.mark.skipif("any-platform-calibration" not in gspfk.learning.weights.PRETRAINED, reason="not shipped")
def test_the_calibration_specialist_knows_its_family_is_built_copies_of_the_paper_s_platform():
    # its inputs are standardised by the calibration spread (2 mm): a design platform (tens of mm
    # away) lies far off its family, where the general model takes it in
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        spec = gspfk.load_model("any-platform-calibration")
    gen = torch.Generator().manual_seed(7)
    built = sample_platforms(20, "calibration", generator=gen).platforms
    designed = sample_platforms(20, "design", generator=gen).platforms
    near = torch.stack([spec.family_distance(g) for g in built])
    far = torch.stack([spec.family_distance(g) for g in designed])
    assert float(near.max()) < FAMILY_DISTANCE_LIMIT < float(far.min())
    assert float(torch.stack([spec.family_shape_distance(g) for g in built]).max()) < FAMILY_SHAPE_LIMIT
    g = designed[0]
    with pytest.warns(OffFamilyWarning, match="off the family"):
        spec.predict(g.home_leg_lengths_mm[None].double(), g)
