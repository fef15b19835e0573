"""Bad input to ``assembly_modes``, round 3 (issue 31), and feasibility of each mode (issue 27).

Each refusal is checked to come before any path is tracked: the homotopy and the search are
replaced by functions that fail the test if they run.
"""

import math

import numpy as np
import pytest
import torch

import gspfk
from gspfk.modes import assembly as asm
from gspfk.modes import homotopy
from gspfk.modes import real as modes_real
from gspfk.modes.assembly import assembly_modes
from gspfk.platforms import dietmaier_1998
from gspfk.workspace import TABLE1_BOX

PAPER = gspfk.GSPGeometry.paper()
HOME_LEGS = PAPER.home_leg_lengths_mm
SMALL = gspfk.load_platform("small-hexapod")


@pytest.fixture
def no_tracking(monkeypatch):
    """Any path tracked or search run fails the test: a refusal must come first."""

    def boom(*args, **kwargs):
        raise AssertionError("a path was tracked (or the search ran) before the refusal")

    monkeypatch.setattr(homotopy, "solve_all", boom)
    monkeypatch.setattr(asm, "_search", boom)


def _legs_near_home(geom):
    x = torch.tensor([3.0, -5.0, 10.0], dtype=torch.float64)
    R = gspfk.rotations.euler_to_matrix(torch.deg2rad(torch.tensor([2.0, -3.0, 4.0], dtype=torch.float64)))
    return gspfk.inverse_kinematics(geom, x, R)


# ------------------------------------------------------------------ legs that float64 cannot resolve
@pytest.mark.parametrize("length_mm", [1e20, 1e6])
def test_legs_beyond_the_platform_size_are_refused_before_any_tracking(no_tracking, length_mm):
    # six legs of 1e20 mm once gave 1293 "modes" with residuals up to 1.6e4 mm; equal legs of 1e6 mm
    # tracked for 4-17 s to return nothing
    with pytest.raises(ValueError, match=r"leg_lengths_mm up to .* exceed 100 x the platform's size.*give legs up"):
        assembly_modes(PAPER, torch.full((6,), length_mm, dtype=torch.float64))


def test_a_tol_below_float64_resolution_for_the_legs_is_refused_and_one_above_accepted(no_tracking):
    legs = torch.tensor([1e5, 1e5 + 1, 1e5 + 2, 1e5 + 3, 1e5 + 4, 1e5 + 5], dtype=torch.float64)
    with pytest.raises(ValueError, match=r"tol_mm=1e-10 is below float64's resolution.*give tol_mm >= "):
        assembly_modes(PAPER, legs, tol_mm=1e-10)
    with pytest.raises(ValueError, match="float64's resolution"):
        assembly_modes(PAPER, HOME_LEGS, tol_mm=1e-14)
    homotopy.check_platform(  # the floor scales with the legs: 1e-10 mm is fine for 1.6 m legs
        PAPER.base_points_mm.numpy(), (PAPER.top_points_mm - PAPER.pivot_mm).numpy(), PAPER.pivot_mm.numpy(),
        HOME_LEGS.numpy(), 1e-10,
    )  # fmt: skip


def test_a_mode_that_misses_tol_mm_is_never_returned(monkeypatch):
    real = asm._polish

    def lying_polish(g, target, x, R, tol_mm, max_iter=20):
        # every other pose moved by 1 mm after the polish, its residual reported as before
        x, R, err, it = real(g, target, x, R, tol_mm, max_iter)
        x = x.clone()
        x[::2, 0] += 1.0
        return x, R, err, it

    monkeypatch.setattr(asm, "_polish", lying_polish)  # (the search's polish)
    real_solve = modes_real.newton_solve

    def lying_solve(g, target, x, R, **kw):  # (the homotopy's, in gspfk.modes.real)
        x, R, err, it = real_solve(g, target, x, R, **kw)
        x = x.clone()
        x[::2, 0] += 1.0
        return x, R, err, it

    monkeypatch.setattr(modes_real, "newton_solve", lying_solve)
    for method in ("homotopy", "search"):
        m = assembly_modes(PAPER, HOME_LEGS, method=method, n_starts=50)
        assert len(m) > 0  # the honest half survives
        assert (m.residual_mm < 1e-10).all(), method
        ik = gspfk.inverse_kinematics(PAPER, m.position_mm, m.rotation)
        assert (ik - HOME_LEGS).abs().max() < 1e-10
        assert not m.complete  # a set that lost a mode is no longer certified


# ------------------------------------------------------------------ architecturally singular platforms
def _scaled(geom, s):
    return gspfk.GSPGeometry(geom.base_points_mm * s, geom.top_points_mm * s, geom.pivot_mm * s)


LIFT = torch.tensor([0.0, 0.0, 800.0], dtype=torch.float64)
BASE = PAPER.base_points_mm
COLLINEAR = torch.tensor([[100.0 * i, 0.0, 0.0] for i in range(6)], dtype=torch.float64)
SINGULAR = {
    "congruent hexagons (top = base, lifted)": gspfk.GSPGeometry(BASE, BASE + LIFT),
    "similar hexagons (top = 0.5 x base)": gspfk.GSPGeometry(BASE, 0.5 * BASE + LIFT),
    "collinear hinges": gspfk.GSPGeometry(COLLINEAR, COLLINEAR + LIFT),
}


@pytest.mark.parametrize("name", list(SINGULAR))
@pytest.mark.parametrize("scale", [1.0, 1e-3])
def test_an_architecturally_singular_platform_is_a_continuum_said_before_any_tracking(no_tracking, name, scale):
    # such platforms once returned 1000-2000 "modes" after 10-19 s; in metres (scale 1e-3) alike
    geom = _scaled(SINGULAR[name], scale)
    legs = gspfk.inverse_kinematics(geom, torch.zeros(3, dtype=torch.float64), torch.eye(3, dtype=torch.float64))
    for _ in range(2):  # (the test is cached per platform: the second call is refused as the first)
        with pytest.raises(ValueError, match=r"^geom is architecturally singular.*continuum") as e:
            assembly_modes(geom, legs, tol_mm=1e-6 * scale)
        assert "\n" not in str(e.value)


@pytest.mark.parametrize("scale", [1.0, 1e-3, 10.0])
def test_general_platforms_are_not_called_singular_at_any_scale(scale):
    rng = np.random.default_rng(3)
    base, top = rng.uniform(-1, 1, (6, 3)) * 1000, rng.uniform(-1, 1, (6, 3)) * 600 + [0, 0, 900]
    for geom in (PAPER, dietmaier_1998()[0], gspfk.GSPGeometry(torch.tensor(base), torch.tensor(top)), SMALL.geometry):
        g = _scaled(geom, scale)
        args = (g.base_points_mm.numpy(), (g.top_points_mm - g.pivot_mm).numpy(), g.pivot_mm.numpy())
        assert not homotopy._architecturally_singular(*args, float(np.abs(args[0]).max()))


# ------------------------------------------------------------------ argument types
@pytest.mark.parametrize(
    "kw, error, match",
    [
        (dict(box="table1"), TypeError, r"^box must be a WorkspaceBox .* or None for no box; got str"),
        (dict(box=(-60, 60)), TypeError, r"^box must be a WorkspaceBox"),
        (dict(geom=None), TypeError, r"^geom must be a GSPGeometry or a gspfk.platform.Platform, got NoneType"),
        (dict(geom=PAPER.as_dict()), TypeError, r"^geom must be a GSPGeometry"),
        (dict(generator=np.random.default_rng(0)), TypeError, r"^generator must be a torch.Generator or None"),
        (dict(generator=0), TypeError, r"^generator must be a torch.Generator"),
        (dict(legs=HOME_LEGS.to("meta")), ValueError, r"^leg_lengths_mm is on torch's meta device"),
    ],
)
def test_bad_argument_types_name_the_argument_and_what_is_accepted(no_tracking, kw, error, match):
    geom, legs = kw.pop("geom", PAPER), kw.pop("legs", HOME_LEGS)
    with pytest.raises(error, match=match) as e:
        assembly_modes(geom, legs, **kw)
    assert "\n" not in str(e.value)


def test_box_none_means_no_box_every_mode_in_box():
    with_box = assembly_modes(PAPER, HOME_LEGS)
    no_box = assembly_modes(PAPER, HOME_LEGS, box=None)
    assert len(no_box) == len(with_box) > 1 and no_box.complete
    assert torch.equal(no_box.position_mm, with_box.position_mm)
    assert no_box.in_box.all() and not with_box.in_box.all()
    searched = assembly_modes(PAPER, HOME_LEGS, box=None, method="search", n_starts=100)
    assert len(searched) and searched.in_box.all()


def test_tol_mm_as_a_zero_dim_tensor_is_a_number_again():
    a = assembly_modes(PAPER, HOME_LEGS, tol_mm=1e-9)
    b = assembly_modes(PAPER, HOME_LEGS, tol_mm=torch.tensor(1e-9))
    assert len(a) == len(b) and torch.equal(a.position_mm, b.position_mm)
    with pytest.raises(ValueError, match="tol_mm"):
        assembly_modes(PAPER, HOME_LEGS, tol_mm=torch.tensor([1e-9, 1e-9]))


# ------------------------------------------------------------------ issue 27: feasibility with a Platform
def test_modes_of_a_platform_say_feasible_and_their_margins():
    legs = _legs_near_home(SMALL.geometry)
    m = assembly_modes(SMALL, legs)
    assert m.complete and len(m) >= 2
    lm = m.limit_margins
    assert lm is not None and all(t.shape == (len(m), 6) for t in lm)
    # the margins are those of the platform's own limits, recomputed here
    ref = gspfk.platform.limit_margins(SMALL, None, m.position_mm, m.rotation)
    for a, b in zip(lm, ref, strict=True):
        assert torch.allclose(a, b)
    assert torch.equal(m.feasible, ref.feasible)
    # the pose the legs came from is feasible with positive margins; some other mode is not
    j = int(torch.linalg.norm(m.position_mm - torch.tensor([3.0, -5.0, 10.0], dtype=torch.float64), dim=-1).argmin())
    assert m.feasible[j] and all(float(t[j].min()) > 0 for t in lm)
    assert not m.feasible.all()
    # the leg margins are the stroke's: legs equal for every mode
    assert torch.allclose(lm.leg_max_mm, 420.0 - legs.expand(len(m), 6))
    # the platform's workspace is the box
    own = assembly_modes(SMALL.geometry, legs, box=SMALL.workspace)
    assert torch.equal(own.in_box, m.in_box) and own.limit_margins is None and own.feasible.all()
    table1 = assembly_modes(SMALL, legs, box=gspfk.workspace.WorkspaceBox())  # an equal copy: Table 1 forced
    assert int(table1.in_box.sum()) >= int(m.in_box.sum())


def test_a_geometry_without_limits_is_all_feasible():
    m = assembly_modes(PAPER, HOME_LEGS)
    assert m.limit_margins is None and m.feasible.dtype == torch.bool and m.feasible.all()
    assert math.isfinite(float(m.residual_mm.max()))
    assert TABLE1_BOX.contains(m.position_mm[:1], m.rotation[:1]).all()
