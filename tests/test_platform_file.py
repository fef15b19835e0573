"""Your own platform (issue 27): the platform file, its one-line errors, limits and margins, per-axis
workspace boxes, rings, pivot conventions, and a Platform wherever a geometry goes."""

import json
import math
import re

import pytest
import tomllib
import torch

import gspfk
from gspfk import cli
from gspfk.geometry import GSPGeometry, convert_pivot
from gspfk.platform import Limits, Platform, as_geometry, limit_margins
from gspfk.platforms.file import SHIPPED_DIR, PlatformFileError, load_platform, shipped_platforms
from gspfk.rotations import euler_to_matrix, matrix_to_euler
from gspfk.workspace import TABLE1_BOX, WorkspaceBox

PAPER_TEXT = Platform.paper().to_toml()
F64 = torch.float64


def _small():
    return load_platform("small-hexapod")


def _poses(n, seed, box=TABLE1_BOX):
    return gspfk.sample_poses(n, generator=torch.Generator().manual_seed(seed), box=box)


# ---------------------------------------------------------------------------- files and round trips
def test_shipped_files_load_and_the_paper_file_is_platform_paper():
    assert set(shipped_platforms()) >= {"paper", "small-hexapod"}
    assert load_platform("paper") == Platform.paper()
    assert load_platform(SHIPPED_DIR / "paper.toml") == Platform.paper()
    small = _small()
    assert small.name == "small-hexapod" and small.limits is not None and not small.workspace.symmetric
    assert small != Platform.paper()


@pytest.mark.parametrize("name", ["paper", "small-hexapod"])
def test_save_and_load_round_trip_exactly(tmp_path, name):
    p = load_platform(name)
    path = p.save(tmp_path / "p.toml")
    q = load_platform(path)
    assert q == p and q.to_toml() == p.to_toml()
    assert tomllib.loads(path.read_text())["schema"] == 1


def test_round_trip_of_per_leg_limits_axes_odd_floats_and_names(tmp_path):
    g = GSPGeometry.paper().with_pivot([0.1, -1e-7, 1.0 / 3.0])
    home = g.home_leg_lengths_mm.tolist()
    lim = Limits([h - 100 - i for i, h in enumerate(home)], [h + 0.1 + i for i, h in enumerate(home)], 80.0,
                 [85.0, 86, 87, 88, 89, 90], [(0, 0.1, 2.0)] * 6, None)  # fmt: skip
    box = WorkspaceBox(x_mm=(-1e-3, 7.25), rz_deg=(-89.5, 1e-9))
    p = Platform('quote " back\\slash ü \u00e9 [x] = # not a comment', g, box, lim)
    path = p.save(tmp_path / "odd.toml")
    q = load_platform(path)
    assert q == p and q.limits.base_axes == ((0.0, 0.1, 2.0),) * 6 and q.name == p.name
    assert tomllib.loads(path.read_text(encoding="utf-8"))["name"] == p.name


@pytest.mark.parametrize("name", ["two\nlines", "tab\there", "del\x7f", "bell\x07", "  ", "", "line\u2028sep"])
def test_a_name_is_one_printable_line_in_python_and_in_a_file(tmp_path, name):
    # the rule: str.isprintable() (no control characters, tab, DEL or line separators) and not blank
    with pytest.raises(ValueError, match="name: must be a non-empty one-line string"):
        Platform(name, GSPGeometry.paper())
    path = tmp_path / "named.toml"
    path.write_text(_edit(PAPER_TEXT, 'name = "paper"', "name = " + json.dumps(name)), encoding="utf-8")
    with pytest.raises(PlatformFileError) as e:
        load_platform(path)
    _one_line(e.value, path, "name", "one-line string")


def test_metres_and_millimetres_give_the_same_legs(tmp_path):
    small = _small()  # the shipped file is written in metres
    assert 'units = "m"' in (SHIPPED_DIR / "small-hexapod.toml").read_text()
    mm = load_platform(small.save(tmp_path / "mm.toml"))
    assert 'units = "mm"' in (tmp_path / "mm.toml").read_text()
    p = _poses(200, 1, small.workspace)
    a = gspfk.inverse_kinematics(small.geometry, p.position_mm, p.rotation)
    b = gspfk.inverse_kinematics(mm.geometry, p.position_mm, p.rotation)
    torch.testing.assert_close(a, b, rtol=0, atol=1e-9)
    assert 340 < float(a.mean()) < 380  # mm, not m: the metres were converted


# ---------------------------------------------------------------------------- bad files
def _edit(text, old, new):
    assert old in text, old
    return text.replace(old, new, 1)


FIVE = re.sub(r"top_points = \[\n(    .*\n){5}", "top_points = [\n", PAPER_TEXT)
BAD = {
    "not TOML": ("schema = = 1", "file", "not TOML"),
    "schema 2": (_edit(PAPER_TEXT, "schema = 1", "schema = 2"), "schema", "schema = 1"),
    "schema string": (_edit(PAPER_TEXT, "schema = 1", 'schema = "1"'), "schema", "schema = 1"),
    "no schema": (_edit(PAPER_TEXT, "schema = 1\n", ""), "schema", "missing"),
    "unknown top key": (_edit(PAPER_TEXT, "schema = 1", "schema = 1\ncolour = 3"), "colour", "unknown key"),
    "unknown legs key": (PAPER_TEXT + "[legs]\nmin_mm = 1000.0\nmax = 2.0\n", "legs.max", "unknown key"),
    "unknown joints key": (PAPER_TEXT + "[joints]\nbase_max = 2.0\n", "joints.base_max", "unknown key"),
    "unknown workspace key": (_edit(PAPER_TEXT, "rz_deg", "w_deg = [-1.0, 1.0]\nrz_deg"), "workspace.w_deg", "unknown"),
    "5 points": (_edit(PAPER_TEXT, "    [-1350.0, -490.7, 0.0],\n", ""), "base_points", "6 points"),
    "5 top points": (FIVE, "top_points", "6 points"),
    "2 coordinates": (_edit(PAPER_TEXT, "[250.0, 1414.5, 0.0]", "[250.0, 1414.5]"), "base_points", "6 points"),
    "NaN": (_edit(PAPER_TEXT, "[250.0, 1414.5, 0.0]", "[nan, 1414.5, 0.0]"), "base_points", "finite"),
    "inf": (_edit(PAPER_TEXT, "[525.0, 418.5, 800.0]", "[525.0, inf, 800.0]"), "top_points", "finite"),
    "string coordinate": (_edit(PAPER_TEXT, "[250.0, 1414.5, 0.0]", '[250.0, "a", 0.0]'), "base_points", "finite"),
    "unit cm": (_edit(PAPER_TEXT, 'units = "mm"', 'units = "cm"'), "units", '"mm" or "m"'),
    "no unit": (_edit(PAPER_TEXT, 'units = "mm"\n', ""), "units", "missing"),
    "no top points": (re.sub(r"top_points = \[\n(    .*\n){6}\]\n", "", PAPER_TEXT), "top_points", "missing"),
    "pivot of 2": (_edit(PAPER_TEXT, "pivot = [0.0, 0.0, 0.0]", "pivot = [0.0, 0.0]"), "pivot", "3 finite"),
    "min >= max": (PAPER_TEXT + "[legs]\nmin_mm = 1400.0\nmax_mm = 1300.0\n", "legs.min_mm", "not below its max"),
    "min >= max, one leg": (
        PAPER_TEXT + "[legs]\nmin_mm = [1000.0, 1000, 1000, 1000, 1000, 1500]\nmax_mm = 1500.0\n",
        "legs.min_mm",
        "leg 6",
    ),  # fmt: skip
    "negative min": (PAPER_TEXT + "[legs]\nmin_mm = -1.0\n", "legs.min_mm", "(0, inf)"),
    "7 mins": (PAPER_TEXT + "[legs]\nmin_mm = [1.0, 1, 1, 1, 1, 1, 1]\n", "legs.min_mm", "6 numbers"),
    "NaN stroke": (PAPER_TEXT + "[legs]\nmax_mm = nan\n", "legs.max_mm", "finite"),
    "home beyond the stroke": (PAPER_TEXT + "[legs]\nmin_mm = 1000.0\nmax_mm = 1300.0\n", "legs.max_mm", "home"),
    "home below the stroke": (PAPER_TEXT + "[legs]\nmin_mm = 1306.7\n", "legs.min_mm", "home"),
    "joint limit 0": (PAPER_TEXT + "[joints]\nbase_max_deg = 0.0\n", "joints.base_max_deg", "(0, 90]"),
    "joint limit 95": (PAPER_TEXT + "[joints]\ntop_max_deg = 95.0\n", "joints.top_max_deg", "(0, 90]"),
    "home beyond a joint limit": (PAPER_TEXT + "[joints]\nbase_max_deg = 10.0\n", "joints.base_max_deg", "home"),
    "zero axis": (
        PAPER_TEXT + "[joints]\nbase_max_deg = 80.0\nbase_axes = [[0, 0, 1], [0, 0, 1], [0, 0, 0], [0, 0, 1], "
        "[0, 0, 1], [0, 0, 1]]\n",
        "joints.base_axes",
        "axis 3 is the zero vector",
    ),  # fmt: skip
    "axes without a limit": (
        PAPER_TEXT + "[joints]\ntop_axes = [[0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 1], [0, 0, 1]]\n",
        "joints.top_axes",
        "without joints.top_max_deg",
    ),  # fmt: skip
    "legs not a table": (_edit(PAPER_TEXT, "schema = 1", "schema = 1\nlegs = 5"), "legs", "table"),
    "lo > hi": (_edit(PAPER_TEXT, "y_mm = [-50.0, 50.0]", "y_mm = [50.0, -50.0]"), "workspace.y_mm", "lo < hi"),
    "home outside the box": (_edit(PAPER_TEXT, "z_mm = [-50.0, 50.0]", "z_mm = [5.0, 50.0]"), "workspace.z_mm", "home"),
    "angle beyond 90": (
        _edit(PAPER_TEXT, "ry_deg = [-30.0, 30.0]", "ry_deg = [-30.0, 95.0]"),
        "workspace.ry_deg",
        "90",
    ),
    "inf bound": (_edit(PAPER_TEXT, "x_mm = [-50.0, 50.0]", "x_mm = [-inf, 50.0]"), "workspace.x_mm", "finite"),
    "3 bounds": (_edit(PAPER_TEXT, "x_mm = [-50.0, 50.0]", "x_mm = [-50.0, 0.0, 50.0]"), "workspace.x_mm", "two"),
    "missing axis": (_edit(PAPER_TEXT, "rz_deg = [-30.0, 30.0]\n", ""), "workspace.rz_deg", "missing"),
}


def _degenerate_texts():
    base = PAPER_TEXT.split("top_points")[0].split("base_points = ")[1]
    top_equal = re.sub(r"top_points = \[\n(    .*\n){6}\]", "top_points = " + base.strip(), PAPER_TEXT)
    lifted = re.sub(r"0\.0\],\n", "0.0],\n", base).replace(", 0.0]", ", 800.0]")
    vertical = re.sub(r"top_points = \[\n(    .*\n){6}\]", "top_points = " + lifted.strip(), PAPER_TEXT)
    same = _edit(PAPER_TEXT, "[250.0, 1414.5, 0.0]", "[-250.0, 1414.5, 0.0]")
    return {
        "top points equal base points": (top_equal, "top_points", "zero-length leg"),
        "vertical legs: singular at home": (vertical, "top_points", "singular at home"),
        "coincident base points": (same, "base_points", "coincide"),
    }


BAD.update(_degenerate_texts())


def _one_line(err: Exception, path, key: str, fragment: str):
    text = str(err)
    assert "\n" not in text, text
    assert text.startswith(f"{path}: {key}: "), text
    assert fragment in text, (fragment, text)


@pytest.mark.parametrize("case", sorted(BAD))
def test_every_bad_file_is_one_line_naming_the_file_and_the_key(tmp_path, case):
    text, key, fragment = BAD[case]
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(PlatformFileError) as e:
        load_platform(path)
    assert isinstance(e.value, ValueError)
    _one_line(e.value, path, key, fragment)


def test_missing_and_undecodable_files(tmp_path):
    with pytest.raises(PlatformFileError) as e:
        load_platform(tmp_path / "nowhere.toml")
    _one_line(e.value, tmp_path / "nowhere.toml", "file", "no such platform file")
    assert "small-hexapod" in str(e.value)  # it names the shipped ones
    path = tmp_path / "latin1.toml"
    path.write_bytes(b'name = "\xe9"\n')
    with pytest.raises(PlatformFileError) as e:
        load_platform(path)
    _one_line(e.value, path, "file", "cannot be read")
    with pytest.raises(PlatformFileError) as e:
        load_platform(tmp_path)  # a folder
    assert "cannot be read" in str(e.value)


def test_the_bad_cases_differ_from_a_good_file_only_where_they_say(tmp_path):
    # each case is an edit of a valid file: the valid one loads (the checks can fail and pass)
    path = tmp_path / "good.toml"
    good = PAPER_TEXT + "[legs]\nmin_mm = 1000.0\nmax_mm = 1500.0\n[joints]\nbase_max_deg = 80.0\n"
    path.write_text(good)
    p = load_platform(path)
    assert p.limits.leg_max_mm == (1500.0,) * 6 and p.limits.top_max_deg is None and p.name == "paper"
    path.write_text(_edit(good, 'name = "paper"\n', ""))  # without a name: the file's stem
    assert load_platform(path).name == "good"


# ---------------------------------------------------------------------------- limits and margins
def test_a_leg_exactly_at_its_stroke_limit_is_feasible_and_just_beyond_is_not():
    g = GSPGeometry.paper()
    x = torch.tensor([[10.0, -5.0, 30.0]], dtype=F64)
    R = euler_to_matrix(torch.tensor([[0.05, -0.02, 0.1]], dtype=F64))
    legs = gspfk.inverse_kinematics(g, x, R)[0]
    lim = Limits(1000.0, legs.tolist())  # max = this pose's legs, bit for bit
    m = limit_margins(lim, g, x, R)
    assert torch.equal(m.leg_max_mm, torch.zeros(1, 6, dtype=F64)) and bool(m.feasible.all())
    up = limit_margins(lim, g, x + torch.tensor([0.0, 0.0, 1e-6], dtype=F64), R)
    assert not bool(up.feasible.any()) and float(up.leg_max_mm.min()) < 0
    torch.testing.assert_close(m.leg_min_mm, legs[None] - 1000.0, rtol=0, atol=0)
    assert torch.isinf(m.base_joint_deg).all() and torch.isinf(m.top_joint_deg).all()


def test_joint_angles_by_hand_and_the_top_axes_turn_with_the_platform():
    g = GSPGeometry.paper()
    lim = Limits(base_max_deg=80.0, top_max_deg=80.0)
    eye, zero = torch.eye(3, dtype=F64), torch.zeros(3, dtype=F64)
    m = limit_margins(lim, g, zero, eye)
    leg = g.top_points_mm - g.base_points_mm
    by_hand = torch.rad2deg(torch.acos(leg[:, 2] / leg.norm(dim=-1)))
    torch.testing.assert_close(80.0 - m.base_joint_deg, by_hand, rtol=0, atol=1e-10)
    torch.testing.assert_close(m.base_joint_deg, m.top_joint_deg, rtol=0, atol=1e-10)  # same axis at home
    R = euler_to_matrix(torch.tensor([0.3, 0.0, 0.0], dtype=F64))
    m = limit_margins(lim, g, zero, R)
    u = gspfk.top_hinge_points(g, zero, R) - g.base_points_mm
    u = u / u.norm(dim=-1, keepdim=True)
    top = torch.rad2deg(torch.acos(u @ R[:, 2]))
    base = torch.rad2deg(torch.acos(u[:, 2]))
    torch.testing.assert_close(80.0 - m.top_joint_deg, top, rtol=0, atol=1e-9)
    torch.testing.assert_close(80.0 - m.base_joint_deg, base, rtol=0, atol=1e-9)
    assert float((top - base).abs().max()) > 5  # the top axis turned by 17 deg


def test_margins_are_batched_in_float32_and_none_means_no_limits():
    small = _small()
    p = _poses(20, 2, small.workspace)
    x, R = p.position_mm.reshape(4, 5, 3), p.rotation.reshape(4, 5, 3, 3)
    m = limit_margins(small, None, x.float(), R.float())
    assert all(t.shape == (4, 5, 6) and t.dtype == torch.float32 for t in m) and m.feasible.shape == (4, 5)
    m64 = small.margins(x, R)
    torch.testing.assert_close(m.leg_max_mm.double(), m64.leg_max_mm, rtol=0, atol=1e-3)
    free = limit_margins(Platform.paper(), None, x, R)
    assert bool(free.feasible.all()) and all(torch.isinf(t).all() for t in free)
    box_poses = _poses(4000, 3, small.workspace)
    frac = float(small.margins(box_poses.position_mm, box_poses.rotation).feasible.double().mean())
    assert 0.5 < frac < 0.99  # the limits cut the box: some poses of it are not reachable


def test_limits_and_platform_check_their_values_in_python():
    with pytest.raises(ValueError, match="leg_min_mm"):
        Limits(500.0, 400.0)
    with pytest.raises(ValueError, match="top_max_deg"):
        Limits(top_max_deg=90.5)
    with pytest.raises(ValueError, match="base_axes: axis 1"):
        Limits(base_max_deg=10.0, base_axes=[(0, 0, 0)] + [(0, 0, 1)] * 5)
    with pytest.raises(ValueError, match="leg_max_mm: the home pose"):
        Platform("p", GSPGeometry.paper(), TABLE1_BOX, Limits(100.0, 1000.0))
    with pytest.raises(ValueError, match="geometry"):
        Platform("p", "not a geometry")
    assert Limits(base_max_deg=90.0).base_max_deg == (90.0,) * 6


# ---------------------------------------------------------------------------- workspace boxes
def test_asymmetric_box_membership_agrees_with_matrix_to_euler_and_contains_one():
    box = WorkspaceBox(x_mm=(-10.0, 40.0), y_mm=(-5.0, 0.0), z_mm=(0.0, 30.0), rx_deg=(-20.0, 5.0),
                       ry_deg=(-3.0, 25.0), rz_deg=(-1.0, 1.0))  # fmt: skip
    g = torch.Generator().manual_seed(7)
    lo, hi = torch.tensor(box.low, dtype=F64), torch.tensor(box.high, dtype=F64)
    # each axis 25% beyond the box on either side: about (1/1.5)^6 = 9% of the poses inside, the rest
    # outside on one axis or more
    u = lo - 0.25 * (hi - lo) + 1.5 * (hi - lo) * torch.rand(3000, 6, generator=g, dtype=F64)
    x, R = u[:, :3], euler_to_matrix(torch.deg2rad(u[:, 3:]))
    e = torch.rad2deg(matrix_to_euler(R))
    v = torch.cat([x, e], -1)
    want = ((v >= lo - 1e-9) & (v <= hi + 1e-9)).all(-1)
    got = box.contains(x, R)
    assert torch.equal(got, want) and 0 < int(got.sum())
    x[:, 1] = -2.0  # more poses inside on this thin axis
    assert [box.contains_one(x[i].numpy(), R[i].numpy()) for i in range(3000)] == box.contains(x, R).tolist()
    assert box.contains(torch.zeros(3, dtype=F64), torch.eye(3, dtype=F64))  # home on the edges z = y = 0


def test_sampling_a_box_fills_it_and_table1_keeps_its_bits():
    a, b = _poses(2000, 4), gspfk.sample_poses(2000, generator=torch.Generator().manual_seed(4))
    assert all(torch.equal(s, t) for s, t in zip(a, b, strict=True))
    box = _small().workspace
    p = _poses(4000, 5, box)
    assert bool(box.contains(p.position_mm, p.rotation).all())
    v = torch.cat([p.position_mm, torch.rad2deg(p.euler_rad)], -1)
    lo, hi = torch.tensor(box.low, dtype=F64), torch.tensor(box.high, dtype=F64)
    assert bool(((v.amin(0) - lo) < 0.02 * (hi - lo)).all() and ((hi - v.amax(0)) < 0.02 * (hi - lo)).all())


def test_box_constructors_and_errors():
    assert WorkspaceBox() == TABLE1_BOX and TABLE1_BOX.symmetric and TABLE1_BOX.x_mm == (-50.0, 50.0)
    box = WorkspaceBox(20.0, 10.0, z_mm=(-5, 60))
    assert box.position_range_mm == 60.0 and box.angle_range_deg == 10.0 and not box.symmetric
    assert WorkspaceBox.from_bounds(box.as_dict()) == box and hash(box) == hash(WorkspaceBox.from_bounds(box.as_dict()))
    with pytest.raises(ValueError, match="angle_range_deg"):
        WorkspaceBox(10.0, 95.0)
    for kw, msg in ((dict(x_mm=(3, 1)), "lo < hi"), (dict(y_mm=(1, 3)), "home"), (dict(rz_deg=(-90, 0)), "90"),
                    (dict(z_mm=(0, math.nan)), "finite"), (dict(z_mm=5), "two numbers")):  # fmt: skip
        with pytest.raises(ValueError, match=msg):
            WorkspaceBox(**kw)
    with pytest.raises(ValueError, match="missing"):
        WorkspaceBox.from_bounds({"x_mm": (-1, 1)})


# ---------------------------------------------------------------------------- rings and pivots
def test_from_rings_reproduces_a_hand_built_geometry():
    r3 = math.sqrt(3) / 2
    base = [(100, 0, 0), (100 * r3, 50, 0), (0, 100, 0), (-100, 0, 0), (0, -100, 0), (50, -100 * r3, 0)]
    top = [(40 * r3, 20, 70), (0, 40, 70), (-20, 40 * r3, 70), (-40, 0, 70), (-40 * r3, -20, 70), (40, 0, 70)]
    hand = GSPGeometry(base, top)
    g = GSPGeometry.from_rings(100, [0, 30, 90, 180, 270, 300], 40, [30, 90, 120, 180, 210, 0], 70)
    torch.testing.assert_close(g.points_mm, hand.points_mm, rtol=0, atol=1e-12)
    assert torch.equal(g.pivot_mm, torch.zeros(3, dtype=F64))
    assert g.with_pivot(None).pivot_name == "base"
    top_c = GSPGeometry.from_rings(100, [0, 30, 90, 180, 270, 300], 40, [30, 90, 120, 180, 210, 0], 70, "platform")
    assert top_c.pivot_mm.tolist() == [0.0, 0.0, 70.0]
    # the paper's hinge points, printed to 0.1 mm, are not on exact circles: radii 1436.392-1436.423 and
    # 671.389-671.414 mm. Each point is from_rings' point at its own radius and angle (to rounding),
    # and the mid radii put every point within 0.02 mm.
    paper = GSPGeometry.paper()
    ang = [torch.rad2deg(torch.atan2(p[:, 1], p[:, 0])).tolist() for p in (paper.base_points_mm, paper.top_points_mm)]
    rb, rt = (p[:, :2].norm(dim=-1) for p in (paper.base_points_mm, paper.top_points_mm))
    assert 0.02 < float(rb.max() - rb.min()) < 0.04 and 0.02 < float(rt.max() - rt.min()) < 0.04
    for i in range(6):
        one = GSPGeometry.from_rings(float(rb[i]), ang[0], float(rt[i]), ang[1], 800.0)
        torch.testing.assert_close(one.base_points_mm[i], paper.base_points_mm[i], rtol=0, atol=1e-9)
        torch.testing.assert_close(one.top_points_mm[i], paper.top_points_mm[i], rtol=0, atol=1e-9)
    mid = [float(r.max() + r.min()) / 2 for r in (rb, rt)]
    rings = GSPGeometry.from_rings(mid[0], ang[0], mid[1], ang[1], 800.0)
    torch.testing.assert_close(rings.points_mm, paper.points_mm, rtol=0, atol=0.02)
    a, b = ang
    for args, msg in (((0, a, 1, b, 1), "base_radius_mm"), ((1, a[:5], 1, b, 1), "base_angles"),
                      ((1, a, 1, b, 0), "height_mm"), ((1, a, 1, b, 1, "middle"), "pivot")):  # fmt: skip
        with pytest.raises(ValueError, match=msg):
            GSPGeometry.from_rings(*args)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_pivot_conversion_keeps_the_legs_and_round_trips(dtype):
    base_pivot = GSPGeometry.paper().to(dtype)
    top_pivot = GSPGeometry.paper(pivot="platform").to(dtype)
    p = _poses(300, 6)
    x, R = p.position_mm.to(dtype), p.rotation.to(dtype)
    x_top = convert_pivot(x, R, base_pivot, top_pivot)
    tol = 1e-9 if dtype == F64 else 2e-3
    torch.testing.assert_close(gspfk.inverse_kinematics(top_pivot, x_top, R),
                               gspfk.inverse_kinematics(base_pivot, x, R), rtol=0, atol=tol)  # fmt: skip
    torch.testing.assert_close(gspfk.top_hinge_points(top_pivot, x_top, R),
                               gspfk.top_hinge_points(base_pivot, x, R), rtol=0, atol=tol)  # fmt: skip
    back = convert_pivot(x_top, R, top_pivot.pivot_mm, [0.0, 0.0, 0.0])
    torch.testing.assert_close(back, x, rtol=0, atol=tol)
    assert float((x_top - x).norm(dim=-1).max()) > 100  # the conventions differ by far more than rounding
    torch.testing.assert_close(convert_pivot(x[:1] * 0, torch.eye(3, dtype=dtype)[None], base_pivot, top_pivot),
                               x[:1] * 0)  # fmt: skip
    with pytest.raises(ValueError, match="to_pivot_mm"):
        convert_pivot(x, R, base_pivot, [1.0, 2.0])


# ---------------------------------------------------------------------------- a Platform everywhere
def test_as_geometry_gives_a_platforms_box_and_limits():
    small = _small()
    assert as_geometry(small) == (small.geometry, small.workspace, small.limits)
    assert as_geometry(small, None) == (small.geometry, None, small.limits)
    forced = WorkspaceBox()
    assert as_geometry(small, forced)[1] is forced
    g = GSPGeometry.paper()
    assert as_geometry(g) == (g, TABLE1_BOX, None)


def test_forward_kinematics_and_the_single_pose_solver_take_a_platform():
    small = _small()
    p = _poses(50, 8, small.workspace)
    legs = gspfk.inverse_kinematics(small.geometry, p.position_mm, p.rotation)
    sol = gspfk.forward_kinematics(small, legs, strict=False)  # (the box holds poses beyond the stroke)
    ok, _ = gspfk.success_mask(sol, p.position_mm, p.rotation, tol_mm=1e-3, tol_deg=1e-3)
    assert bool(sol.converged.all()) and int(ok.sum()) >= 49
    assert torch.equal(sol.feasible, small.margins(p.position_mm, p.rotation).feasible)
    one = gspfk.forward_kinematics(small, legs[0], tol_mm=1e-9)
    torch.testing.assert_close(one.position_mm, p.position_mm[0], rtol=0, atol=1e-6)
    solver = gspfk.SinglePoseSolver(small)
    assert solver.box == small.workspace
    # a pose inside Table 1 but outside the small hexapod's box (z > 35 mm)
    x, R = torch.tensor([0.0, 0.0, 40.0], dtype=F64), torch.eye(3, dtype=F64)
    s = solver.solve(gspfk.inverse_kinematics(small.geometry, x, R))
    assert s.converged and s.in_box is False
    assert gspfk.SinglePoseSolver(small.geometry).solve(gspfk.inverse_kinematics(small.geometry, x, R)).in_box


def test_assembly_modes_det_sign_is_relative_to_home_and_modes_carry_feasibility():
    small = _small()
    legs = small.geometry.home_leg_lengths_mm
    m = gspfk.assembly_modes(small, legs)
    assert m.home_det_sign == -1  # det J < 0 at this platform's home pose
    assert int(m.det_sign[0]) == 1 and float(m.position_mm[0].norm()) < 1e-6  # home first, on the + side
    raw = torch.linalg.det(gspfk.leg_jacobian(small.geometry, m.position_mm, m.rotation)).sign().long()
    assert torch.equal(m.det_sign * m.home_det_sign, raw) and bool((m.det_sign < 0).any())
    assert (m.det_sign[:-1] >= m.det_sign[1:]).all()  # the home side first
    assert torch.equal(m.in_box, small.workspace.contains(m.position_mm, m.rotation))
    assert m.limit_margins is not None and torch.equal(m.feasible, m.limit_margins.feasible)
    assert bool(m.feasible[0]) and not bool(m.feasible.all())
    paper = gspfk.assembly_modes(Platform.paper(), Platform.paper().geometry.home_leg_lengths_mm)
    assert paper.home_det_sign == 1 and paper.limit_margins is None and bool(paper.feasible.all())


def test_calibration_takes_a_platform():
    small = _small()
    p = _poses(12, 9, small.workspace)
    truth = gspfk.calibration.perturbed_geometry(small.geometry, 0.5, torch.Generator().manual_seed(9))
    legs = gspfk.inverse_kinematics(truth, p.position_mm, p.rotation)
    a = gspfk.calibrate(small, p.position_mm, p.rotation, legs)
    b = gspfk.calibrate(small.geometry, p.position_mm, p.rotation, legs)
    assert a.geometry == b.geometry and float(gspfk.calibration.hinge_error_mm(a.geometry, truth).max()) < 1e-6
    c = gspfk.calibrate_from_fk(small, legs[:8], p.position_mm[:8], p.rotation[:8], max_iter=3)
    d = gspfk.calibrate_from_fk(small.geometry, legs[:8], p.position_mm[:8], p.rotation[:8], max_iter=3)
    assert c.geometry == d.geometry


# ---------------------------------------------------------------------------- the command line
def test_cli_platform_check_modes_and_solve(tmp_path, capsys):
    assert cli.main(["platform", "check", "small-hexapod"]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["ok"] and s["home_det_sign"] == -1 and 0.5 < s["feasible_fraction_of_box"] < 0.99
    assert "branch_survey" not in s  # (only with --survey: it tracks 256 leg sets)
    assert cli.main(["platform", "check", "small-hexapod", "--survey"]) == 0
    b = json.loads(capsys.readouterr().out)["branch_survey"]
    assert b["n_poses"] == 256 and b["n_across"] == 0 and 0 < b["det_threshold"] < b["median_det"]
    assert b["search_outside"] is True  # (no pair across the boundary in its sample)
    assert cli.main(["platform", "list"]) == 0 and "paper" in json.loads(capsys.readouterr().out)
    legs = [str(v) for v in _small().geometry.home_leg_lengths_mm.tolist()]
    assert cli.main(["modes", "--platform", "small-hexapod", *legs]) == 0
    m = json.loads(capsys.readouterr().out)
    first = m["modes"][0]
    assert set(first) >= {"position_mm", "quaternion_wxyz", "det_sign", "in_box", "feasible"} and m["complete"]
    assert first["det_sign"] == 1 and first["in_box"] and first["feasible"] and m["n_feasible_in_box"] == 1
    assert cli.main(["solve", "--platform", "small-hexapod", *legs]) == 0
    sol = json.loads(capsys.readouterr().out)
    assert sol["converged"] and sol["feasible"] and sol["in_box"] and max(map(abs, sol["position_mm"])) < 1e-3


def test_cli_bad_platform_file_is_one_line_and_exit_2(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(BAD["5 points"][0])
    for argv in (["platform", "check", str(path)], ["solve", "--platform", str(path), *["1306.7"] * 6],
                 ["modes", "--platform", str(path), *["1306.7"] * 6]):  # fmt: skip
        assert cli.main(argv) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err and "bad.toml: base_points: " in err, err
    assert cli.main(["solve", "--platform", "paper", "--pivot", "base", *["1306.7"] * 6]) == 2
    assert "--pivot" in capsys.readouterr().err
