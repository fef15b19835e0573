import pytest
import torch

import gspfk
from gspfk.geometry import PAPER_BASE_POINTS_MM, GSPGeometry, mirror_pairs


def test_erratum_a5y_negative():
    geom = GSPGeometry.paper()
    assert geom.base_points_mm[4, 1].item() == -923.7
    assert geom.base_points_mm.shape == (6, 3) and geom.top_points_mm.shape == (6, 3)


@pytest.mark.parametrize("which", ["base_points_mm", "top_points_mm"])
def test_mirror_symmetry(which):
    pts = getattr(GSPGeometry.paper(), which)
    for i, j in mirror_pairs():
        torch.testing.assert_close(
            pts[i] * torch.tensor([-1.0, 1.0, 1.0], dtype=pts.dtype), pts[j], rtol=1e-05, atol=1e-08
        )


def test_home_leg_lengths_and_pair_spacing():
    geom = GSPGeometry.paper()
    home = geom.home_leg_lengths_mm
    assert home.min() > 1306.64 and home.max() < 1306.78
    # base hinge pairs (1,2), (3,4), (5,6) are 500 mm apart; top pairs 1050/200 mm
    e = geom.base_edge_lengths_mm
    torch.testing.assert_close(e[[0, 2, 4]], torch.full((3,), 500.0, dtype=e.dtype), atol=0.02, rtol=1e-05)
    t = geom.top_edge_lengths_mm
    torch.testing.assert_close(t[[0, 2, 4]], torch.full((3,), 1050.0, dtype=t.dtype), atol=0.2, rtol=1e-05)
    torch.testing.assert_close(t[[1, 3, 5]], torch.full((3,), 200.0, dtype=t.dtype), atol=0.01, rtol=1e-05)


def test_printed_table_would_break_symmetry():
    printed = torch.tensor(PAPER_BASE_POINTS_MM)
    printed[4, 1] = 923.7
    geom = GSPGeometry(printed, GSPGeometry.paper().top_points_mm)
    assert geom.home_leg_lengths_mm.max() - geom.home_leg_lengths_mm.min() > 100


def test_edges_and_pivots():
    assert len(GSPGeometry.edges()) == 18
    assert len(set(map(frozenset, GSPGeometry.edges()))) == 18
    assert GSPGeometry.paper().pivot_name == "base"
    plat = GSPGeometry.paper(pivot="platform")
    assert plat.pivot_name == "platform"
    torch.testing.assert_close(plat.pivot_mm, plat.top_points_mm.mean(0), rtol=1e-05, atol=1e-08)
    with pytest.raises(ValueError, match="pivot"):
        GSPGeometry.paper(pivot="middle")


def test_custom_platform_and_validation():
    geom = GSPGeometry.paper()
    GSPGeometry(geom.base_points_mm * 0.5, geom.top_points_mm * 0.5)  # any 6-6 platform
    with pytest.raises(ValueError, match=r"\(6, 3\)"):
        GSPGeometry(torch.zeros(5, 3), geom.top_points_mm)
    bad = geom.base_points_mm.clone()
    bad[2, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        GSPGeometry(bad, geom.top_points_mm)
    dup = geom.top_points_mm.clone()
    dup[3] = dup[1]
    with pytest.raises(ValueError, match="coincide"):
        GSPGeometry(geom.base_points_mm, dup)
    with pytest.raises(ValueError, match="pivot_mm"):
        GSPGeometry(geom.base_points_mm, geom.top_points_mm, pivot_mm=[0.0, 1.0])


def test_to_dtype_and_dict_roundtrip():
    geom = GSPGeometry.paper(pivot="platform")
    g32 = geom.to(dtype=torch.float32)
    assert g32.top_points_mm.dtype == torch.float32 and g32.pivot_mm.dtype == torch.float32
    assert geom.dtype == torch.float64  # original untouched
    assert GSPGeometry.from_dict(geom.as_dict()) == geom
    assert gspfk.GSPGeometry is GSPGeometry
