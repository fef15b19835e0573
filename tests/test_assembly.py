"""All assembly modes, and FK that says when the legs do not determine the pose."""

import pytest
import torch

import gspfk
from gspfk.modes.assembly import assembly_modes
from gspfk.rotations import geodesic_angle
from gspfk.solver import branch
from gspfk.solver.nearby import nearby_modes
from gspfk.workspace import TABLE1_BOX, WorkspaceBox

GEOM = gspfk.GSPGeometry.paper()


@pytest.fixture(scope="module")
def table1_100k():
    p = gspfk.sample_poses(100_000, generator=torch.Generator().manual_seed(0))
    return p, gspfk.inverse_kinematics(GEOM, p.position_mm, p.rotation)


def _mirror(x, R):
    """The platform reflected through the (planar) base: same legs for Table 2's coplanar hinges."""
    M = torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=x.dtype))
    return M @ R @ torch.tensor([0.0, 0.0, 1600.0], dtype=x.dtype) + M @ x, M @ R @ M


@pytest.mark.slow
@pytest.mark.parametrize("index", [0, 15620])
def test_assembly_modes(table1_100k, index):
    p, legs = table1_100k
    gen = torch.Generator().manual_seed(1)
    modes = assembly_modes(GEOM, legs[index], method="search", n_starts=1000, generator=gen)
    m = len(modes)
    assert 2 <= m <= 40 and m % 2 == 0  # at most 40 (complex) solutions for a 6-6; mirror pairs
    # every mode satisfies IK to 1e-9 mm
    ik = gspfk.inverse_kinematics(GEOM, modes.position_mm, modes.rotation)
    assert (ik - legs[index]).abs().max() < 1e-9 and modes.residual_mm.max() < 1e-9
    # distinct
    d = torch.cdist(modes.position_mm, modes.position_mm) + torch.eye(m, dtype=torch.float64) * 1e9
    assert d.min() > 1e-3
    # the true pose is among them, and in the box
    dist = torch.linalg.norm(modes.position_mm - p.position_mm[index], dim=-1)
    j = int(dist.argmin())
    assert dist[j] < 1e-6 and geodesic_angle(modes.rotation[j], p.rotation[index]) < 1e-8 and modes.in_box[j]
    # the set is closed under the base-plane mirror
    for k in range(m):
        xm, _ = _mirror(modes.position_mm[k], modes.rotation[k])
        assert torch.linalg.norm(modes.position_mm - xm, dim=-1).min() < 1e-4
    # stable when the number of starts doubles
    more = assembly_modes(GEOM, legs[index], method="search", n_starts=2000, generator=torch.Generator().manual_seed(2))
    assert len(more) == m
    assert torch.cdist(more.position_mm, modes.position_mm).min(-1).values.max() < 1e-4
    # and the certified homotopy finds the same set
    certified = assembly_modes(GEOM, legs[index])
    assert certified.complete and len(certified) == m
    assert torch.cdist(certified.position_mm, modes.position_mm).min(-1).values.max() < 1e-6
    # det J signs: both sides of the singular surface occur; the true pose of 15620 is on the far side
    assert set(modes.det_sign.tolist()) == {-1, 1}
    if index == 15620:
        assert int(modes.in_box.sum()) == 2 and int(modes.det_sign[j]) == -1


def test_assembly_modes_batched_and_bad_input(table1_100k):
    _, legs = table1_100k
    out = assembly_modes(GEOM, legs[:2], n_starts=200)
    assert isinstance(out, list) and len(out) == 2 and all(len(m) >= 2 for m in out)
    assert "AssemblyModes(n=" in repr(out[0])
    with pytest.raises(ValueError, match="n_starts"):
        assembly_modes(GEOM, legs[0], n_starts=0)
    with pytest.raises(ValueError, match=r"\(6,\) or \(B, 6\)"):
        assembly_modes(GEOM, legs[:4].reshape(2, 2, 6))


@pytest.mark.parametrize(
    "kw, match",
    [
        (dict(tol_mm=0.0), "tol_mm"),
        (dict(tol_mm=-1e-9), "tol_mm"),
        (dict(tol_mm=float("nan")), "tol_mm"),
        (dict(tol_mm="1e-9"), "tol_mm"),
        (dict(position_spread_mm=float("nan")), "position_spread_mm"),
        (dict(position_spread_mm=0.0), "position_spread_mm"),
        (dict(position_spread_mm=float("inf")), "position_spread_mm"),
        (dict(method="newton"), "method"),
        (dict(n_starts=10**9), "MAX_STARTS"),  # refused before allocating (it once asked for 24 GB)
        (dict(n_starts=2.5), "n_starts"),
    ],
)
def test_assembly_modes_refuses_bad_arguments_before_any_work(table1_100k, kw, match):
    _, legs = table1_100k
    with pytest.raises(ValueError, match=match):
        assembly_modes(GEOM, legs[0], **kw)


def test_assembly_modes_search_runs_in_bounded_chunks_of_leg_sets(table1_100k, monkeypatch):
    import gspfk.modes.assembly as asm

    _, legs = table1_100k
    monkeypatch.setattr(asm, "MAX_STARTS", 450)  # 3 sets x 201 starts: chunks of 2 sets, then 1
    out = assembly_modes(GEOM, legs[:3], method="search", n_starts=200)
    assert len(out) == 3 and all(len(m) >= 2 and not m.complete for m in out)
    with pytest.raises(ValueError, match="limit of 450"):
        assembly_modes(GEOM, legs[0], method="search", n_starts=450)


@pytest.mark.slow
def test_ambiguous_poses_are_flagged_and_nothing_unflagged_is_wrong(table1_100k):
    p, legs = table1_100k
    sol = gspfk.forward_kinematics(GEOM, legs)
    assert sol.converged.all()
    ok, _ = gspfk.success_mask(sol, p.position_mm, p.rotation)
    assert not (sol.converged & ~sol.ambiguous & ~ok).any()  # never converged, unflagged and wrong
    assert sol.ambiguous[15620] and sol.ambiguous[40587]  # the two known ones (another mode in the box)
    # rare: 35 in 100,000 have another mode in the box or just outside it (5 in the box alone)
    assert sol.ambiguous.double().mean() < 5e-4
    # the second solution the flag speaks of is real and in the box
    idx = torch.tensor([15620, 40587])
    found, ox, oR = nearby_modes(GEOM, legs[idx], sol.position_mm[idx], sol.rotation[idx], box=TABLE1_BOX)
    assert found.all()
    torch.testing.assert_close(gspfk.inverse_kinematics(GEOM, ox, oR), legs[idx], rtol=0, atol=1e-8)
    # without a box there is no notion of ambiguity, and the solve is plain Newton
    plain = gspfk.forward_kinematics(GEOM, legs[:1000], box=None)
    assert not plain.ambiguous.any()


@pytest.mark.slow
def test_second_tries_rescue_runaway_and_far_branch_solves():
    # found on 10^6 poses (seed 1): from home, plain Newton runs off for 171223 and converges to a
    # mode 1.6 m away (outside the box) for 587227
    p = gspfk.sample_poses(1_000_000, generator=torch.Generator().manual_seed(1))
    idx = torch.tensor([171223, 587227])
    x, R = p.position_mm[idx], p.rotation[idx]
    legs = gspfk.inverse_kinematics(GEOM, x, R)
    plain = gspfk.forward_kinematics(GEOM, legs, box=None)
    ok, _ = gspfk.success_mask(plain, x, R)
    assert not ok.any()
    sol = gspfk.forward_kinematics(GEOM, legs, tol_mm=1e-10)
    ok6, _ = gspfk.success_mask(sol, x, R, tol_mm=1e-6, tol_deg=1e-6)
    assert ok6.all() and not sol.ambiguous.any()


def test_legs_of_a_pose_just_outside_the_box_get_that_pose_when_newton_from_home_fails():
    """Found on 2000 poses of a box 20% larger (seed 11), outside Table 1's: plain Newton from home
    does not converge for these; the second tries find no start converging in the box, and answer
    with one converging just outside it (they answered "not converged" before)."""
    big = WorkspaceBox(1.2 * TABLE1_BOX.position_range_mm, 1.2 * TABLE1_BOX.angle_range_deg)
    p = gspfk.sample_poses(2000, generator=torch.Generator().manual_seed(11), box=big)
    idx = torch.tensor([419, 1007, 1043])
    x, R = p.position_mm[idx], p.rotation[idx]
    assert not TABLE1_BOX.contains(x, R).any()
    legs = gspfk.inverse_kinematics(GEOM, x, R)
    assert not gspfk.forward_kinematics(GEOM, legs, box=None).converged.any()
    sol = gspfk.forward_kinematics(GEOM, legs, tol_mm=1e-9)
    assert sol.converged.all() and sol.second_tries.all() and not sol.in_workspace.any()
    assert (sol.residual_mm < 1e-9).all() and branch.grown_box(TABLE1_BOX).contains(sol.position_mm, sol.rotation).all()
    assert gspfk.success_mask(sol, x, R).success.any()  # (the truth itself for some of them)


def test_workspace_box():
    p = gspfk.sample_poses(1000, generator=torch.Generator().manual_seed(3))
    assert TABLE1_BOX.contains(p.position_mm, p.rotation).all()
    small = WorkspaceBox(40.0, 25.0)
    inside = small.contains(p.position_mm, p.rotation)
    assert 0 < int(inside.sum()) < 1000
    far = p.position_mm.clone()
    far[:, 2] = 51.0
    assert not TABLE1_BOX.contains(far, p.rotation).any()
    with pytest.raises(ValueError, match="angle_range_deg"):
        WorkspaceBox(10.0, 95.0)


def test_box_membership_agrees_with_matrix_to_euler():
    from gspfk.rotations import matrix_to_euler

    g = torch.Generator().manual_seed(5)
    R = gspfk.rotations.euler_to_matrix((2 * torch.rand(2000, 3, generator=g, dtype=torch.float64) - 1) * 0.8)
    x = torch.zeros(2000, 3, dtype=torch.float64)
    want = (matrix_to_euler(R).abs() <= torch.deg2rad(torch.tensor(30.0, dtype=torch.float64))).all(-1)
    assert torch.equal(TABLE1_BOX.contains(x, R), want) and 0 < int(want.sum()) < 2000


def test_box_membership_of_one_pose_agrees_with_the_batched_test():
    g = torch.Generator().manual_seed(6)
    R = gspfk.rotations.euler_to_matrix((2 * torch.rand(300, 3, generator=g, dtype=torch.float64) - 1) * 0.7)
    x = (2 * torch.rand(300, 3, generator=g, dtype=torch.float64) - 1) * 60
    batched = TABLE1_BOX.contains(x, R)
    one = [TABLE1_BOX.contains_one(x[i].numpy(), R[i].numpy()) for i in range(300)]
    assert one == batched.tolist() and 0 < int(batched.sum()) < 300


def test_nearby_modes_reaches_a_second_mode_100_mm_away_on_a_design_platform():
    """A test platform of the design family (gspfk.platforms.data's seed 21) whose pose has a second
    in-box solution 62 mm and 4.7 deg away: found with the 96 mm step, missed with steps up to 48."""
    from gspfk.platforms import make_platform_dataset, sample_platforms

    plats = sample_platforms(37, "design", generator=torch.Generator().manual_seed(21)).platforms
    ds = make_platform_dataset(plats, 200, seed=21)
    g = plats[36]
    # the splits draw every platform's 200 poses from one generator, in order: re-draw them
    sel = ds.platform_index == 36
    x, R, legs = ds.position_mm[sel][3:4], ds.rotation[sel][3:4], ds.leg_lengths_mm[sel][3:4]
    found, ox, oR = gspfk.solver.nearby.nearby_modes(g, legs, x, R, box=TABLE1_BOX)
    assert bool(found[0]) and float((ox - x).norm()) > 50
    torch.testing.assert_close(gspfk.inverse_kinematics(g, ox, oR), legs, rtol=0, atol=1e-6)
    short, _, _ = gspfk.solver.nearby.nearby_modes(g, legs, x, R, box=TABLE1_BOX, steps_mm=(3.0, 6.0, 12.0, 24.0, 48.0))
    assert not bool(short[0])
