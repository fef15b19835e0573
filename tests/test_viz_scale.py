"""Plots and scenes fit the platform: a 0.5 m platform is drawn at the scale of the 3 m one."""

import math

import pytest
import torch

import gspfk
import gspfk.viz


def _ring(radius_mm, angles_deg, z_mm):
    a = torch.deg2rad(torch.tensor(angles_deg, dtype=torch.float64))
    return torch.stack([radius_mm * torch.cos(a), radius_mm * torch.sin(a), torch.full_like(a, z_mm)], -1)


def small_platform() -> gspfk.GSPGeometry:
    """0.5 m across: base radius 250 mm, top radius 150 mm, 300 mm high, not the paper's layout."""
    base = _ring(250.0, [10, 110, 130, 230, 250, 350], 0.0)
    top = _ring(150.0, [50, 70, 170, 190, 290, 310], 300.0)
    return gspfk.GSPGeometry(base, top)


def _spans(ax):
    return [hi - lo for lo, hi in (ax.get_xlim(), ax.get_ylim(), ax.get_zlim())]


@pytest.mark.parametrize("make", [gspfk.GSPGeometry.paper, small_platform], ids=["paper", "small"])
def test_plot_is_equal_aspect_and_fits_the_platform(make):
    geom = make()
    size = gspfk.viz.platform_size_mm(geom)
    ax = gspfk.viz.plot_platform(geom)
    spans = _spans(ax)
    aspect = ax.get_box_aspect()
    # one scale on x, y and z: each axis's data span is proportional to its box side
    per_unit = [s / a for s, a in zip(spans, aspect, strict=True)]
    assert max(per_unit) / min(per_unit) == pytest.approx(1.0, rel=1e-6)
    # the limits hug the platform: the widest span is within a small factor of its size
    assert 1.0 < max(spans) / size < 3.0, (spans, size)
    P = geom.points_mm
    for k, (lo, hi) in enumerate((ax.get_xlim(), ax.get_ylim(), ax.get_zlim())):
        assert lo <= float(P[:, k].min()) and float(P[:, k].max()) <= hi


def test_plot_limits_join_every_platform_drawn():
    geom = small_platform()
    ax = gspfk.viz.plot_platform(geom)
    before = ax.get_zlim()
    gspfk.viz.plot_platform(geom, torch.tensor([0.0, 0.0, 200.0]), torch.eye(3, dtype=torch.float64), ax=ax)
    after = ax.get_zlim()
    assert after[0] <= before[0] and after[1] >= before[1] + 150


def test_scene_layout_scales_with_the_platform():
    big, small = gspfk.GSPGeometry.paper(), small_platform()
    Lb, Ls = gspfk.viz.scene_layout(big), gspfk.viz.scene_layout(small)
    ratio = Ls.size_m / Lb.size_m
    assert 0.1 < ratio < 0.4
    for name in ("leg_radius_m", "hinge_radius_m", "floor_half_m", "camera_distance_m"):
        assert getattr(Ls, name) / getattr(Lb, name) == pytest.approx(ratio, rel=1e-9), name
    # the camera looks at the platform's centre from a few sizes away, on any platform
    assert 1.5 < Ls.camera_distance_m / Ls.size_m < 3.0
    assert Ls.target_m[2] == pytest.approx(0.15, abs=1e-9)  # halfway up the 300 mm platform
    # a grid of 0.5, 1, 2, 2.5 or 5 times a power of ten, a few cells across the platform
    assert 2 < Ls.size_m / Ls.grid_step_m < 10 and Ls.grid_step_m < Lb.grid_step_m
    # the paper's platform keeps the scene it had before scaling: 18 mm legs, a 25 cm grid
    assert Lb.leg_radius_m == pytest.approx(0.018, abs=5e-4) and Lb.grid_step_m == 0.25


def _rgb(h):
    return (h >> 16) / 255, ((h >> 8) & 0xFF) / 255, (h & 0xFF) / 255


def test_leg_colours_are_visible_on_a_small_platform():
    geom = small_platform()
    home = geom.home_leg_lengths_mm
    reach = gspfk.viz.LEG_COLOR_RANGE * float(home.mean())
    c = gspfk.viz.leg_colors(geom, home + torch.tensor([-reach, -reach / 2, 0, 0, reach / 2, reach]))
    r0, g0, b0 = _rgb(c[0])
    r5, g5, b5 = _rgb(c[5])
    assert b0 > r0 + 0.3 and r5 > b5 + 0.3  # the ends are saturated on the small platform's own scale
    r1, _, b1 = _rgb(c[1])
    assert b1 > r1 + 0.1  # half way is already clearly blue
    # a leg at its home length is a mid grey, not the near-white that vanishes on the light floor
    assert max(_rgb(c[2])) < 0.75 and max(_rgb(c[2])) - min(_rgb(c[2])) < 0.05


def test_scene_of_a_small_platform_builds():
    pytest.importorskip("meshcat")
    geom = small_platform()
    html = gspfk.viz.meshcat_static_html(geom, torch.tensor([0.0, 0.0, 20.0]), torch.eye(3, dtype=torch.float64))
    assert "<html" in html.lower() and len(html) > 10_000


def test_viz_refuses_what_is_not_a_platform():
    with pytest.raises(TypeError, match="GSPGeometry or a gspfk.Platform"):
        gspfk.viz.plot_platform("paper")
    with pytest.raises(TypeError, match="geom"):
        gspfk.viz.scene_layout(None)
    assert math.isfinite(gspfk.viz.platform_size_mm(small_platform()))
