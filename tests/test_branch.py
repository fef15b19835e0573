"""The certified branch decisions (gspfk.solver.branch) against an oracle written here with torch."""

import math

import numpy as np
import pytest
import torch

import gspfk
from gspfk.newton import kernel as newton_kernel
from gspfk.platform import Limits, limit_margins
from gspfk.platforms.family import dietmaier_1998
from gspfk.rotations import euler_to_matrix, geodesic_angle
from gspfk.solver import branch, nearby

BOX = gspfk.TABLE1_BOX
BIG = gspfk.WorkspaceBox(1.2 * BOX.position_range_mm, 1.2 * BOX.angle_range_deg)
PLATFORMS = {
    "paper": lambda: gspfk.GSPGeometry.paper(),
    "platform pivot": lambda: gspfk.GSPGeometry.paper(pivot="platform"),
    "dietmaier": lambda: dietmaier_1998()[0],
}


def _rotations(n, seed, angle_rad=None):
    gen = torch.Generator().manual_seed(seed)
    axis = torch.nn.functional.normalize(torch.randn(n, 3, generator=gen, dtype=torch.float64), dim=-1)
    angle = math.pi * torch.rand(n, 1, generator=gen, dtype=torch.float64) if angle_rad is None else angle_rad
    return gspfk.rotations.so3_exp(axis * angle)


@pytest.mark.parametrize("angle", [None, 1e-9, 1e-4, 0.5, math.pi - 1e-6, math.pi])
def test_numpy_distance_is_the_geodesic_angle_to_rounding(angle):
    R1 = _rotations(64, 1)
    R2 = _rotations(64, 2, angle) @ R1
    x1, x2 = torch.randn(64, 3, dtype=torch.float64), torch.randn(64, 3, dtype=torch.float64)
    for radius in (1.0, 1e3):
        got = nearby.pose_distance(radius, x1.numpy(), R1.numpy(), x2.numpy(), R2.numpy())
        want = torch.maximum(torch.linalg.norm(x1 - x2, dim=-1), radius * geodesic_angle(R1, R2))
        np.testing.assert_allclose(got, want.numpy(), rtol=1e-9, atol=1e-15 * radius)
    assert (nearby.pose_distance(1.0, x1.numpy(), R1.numpy(), x1.numpy(), R1.numpy()) == 0).all()


@pytest.mark.parametrize("angle", [0.0, 1e-12, 1e-5, 1e-4, 0.3, 2.0, math.pi])
def test_the_search_starts_numpy_exponential_is_so3_exp_to_rounding(angle):
    gen = torch.Generator().manual_seed(4)
    axis = torch.nn.functional.normalize(torch.randn(50, 3, generator=gen, dtype=torch.float64), dim=-1)
    w = axis * angle * torch.rand(50, 1, generator=gen, dtype=torch.float64)
    got = nearby._so3_exp(w.numpy())
    np.testing.assert_allclose(got, gspfk.rotations.so3_exp(w).numpy(), rtol=0, atol=4e-16)
    np.testing.assert_allclose(got @ got.transpose(0, 2, 1), np.broadcast_to(np.eye(3), got.shape), atol=1e-15)


def _legs(geom, box, n, seed):
    gen = torch.Generator().manual_seed(seed)
    x, eul = box.map_unit(torch.rand(n, 6, generator=gen, dtype=torch.float64))
    R = euler_to_matrix(eul)
    return gspfk.inverse_kinematics(geom, x, R), x, R


@pytest.mark.parametrize("name", list(PLATFORMS))
def test_real_modes_say_where_each_mode_lies_with_and_without_the_kernel(name, monkeypatch):
    geom = PLATFORMS[name]().to(dtype=torch.float64)
    legs, _, _ = _legs(geom, BIG, 24, 5)
    m = branch.real_modes(geom, legs, BOX)
    assert m.position_mm.shape[0] == m.owner.shape[0] == m.in_box.shape[0] > 24
    assert torch.equal(m.in_box, BOX.contains(m.position_mm, m.rotation))
    assert torch.equal(m.near, branch.grown_box(BOX).contains(m.position_mm, m.rotation))
    assert branch.real_modes(geom, legs).in_box is None
    monkeypatch.setattr(newton_kernel, "enabled", lambda: False)
    t = branch.real_modes(geom, legs, BOX)
    assert torch.equal(t.owner, m.owner) and torch.equal(t.complete, m.complete)
    assert torch.equal(t.in_box, m.in_box) and torch.equal(t.near, m.near)
    torch.testing.assert_close(t.position_mm, m.position_mm, rtol=0, atol=1e-9)


def _oracle(geom, legs, x, R, limits):
    """certified_check's rule, written again with torch on its modes: per set, is another mode within
    reach of an answer in the workspace, and where is the workspace mode nearest an answer outside it."""
    m = branch.real_modes(geom, legs)
    feasible = limit_margins(limits, geom, m.position_mm, m.rotation).feasible
    ws = BOX.contains(m.position_mm, m.rotation) & feasible
    reach = ws | (branch.grown_box(BOX).contains(m.position_mm, m.rotation) & feasible)
    inside = BOX.contains(x, R) & limit_margins(limits, geom, x, R).feasible
    radius = float(geom.platform_radius_mm)
    out = []
    for i in range(legs.shape[0]):
        k = (m.owner == i).nonzero().squeeze(-1)
        d = torch.maximum(
            torch.linalg.norm(m.position_mm[k] - x[i], dim=-1), radius * geodesic_angle(m.rotation[k], R[i])
        )
        own = int(k[d.argmin()])
        if bool(inside[i]):
            out.append((bool((reach[k] & (k != own)).any()), None))
        elif bool(ws[k].any()):
            dw = torch.where(ws[k], d, torch.full_like(d, math.inf))
            out.append((int(reach[k].sum()) >= 2, int(k[dw.argmin()])))
        else:
            out.append((False, None))
    return m, out


@pytest.mark.parametrize("name", ["platform pivot", "dietmaier"])
@pytest.mark.parametrize("limited", [False, True])
def test_certified_check_agrees_with_the_oracle_on_answers_inside_and_just_outside(name, limited):
    geom = PLATFORMS[name]().to(dtype=torch.float64)
    legs, x, R = _legs(geom, BIG, 400, 7)  # the truths as answers: about half outside Table 1's box
    # (a stroke that some truths and some modes exceed: infeasible modes are outside the workspace)
    longest = legs[BOX.contains(x, R)].max(-1).values
    limits = Limits(leg_max_mm=float(longest.quantile(0.8))) if limited else None
    r = branch.certified_check(geom, legs, x, R, BOX, limits)
    if limited:  # (some truths break the stroke: outside the workspace though inside the box)
        assert int((BOX.contains(x, R) & ~limit_margins(limits, geom, x, R).feasible).sum()) >= 5
    m, want = _oracle(geom, legs, x, R, limits)
    certain = r.certified.numpy()
    assert certain.sum() >= 390  # (the oracle's rule is the certified one; uncertified sets fall back)
    n_rep = 0
    for i, (amb, pick) in enumerate(want):
        if not certain[i]:
            continue
        assert bool(r.ambiguous[i]) == amb, i
        assert bool(r.replaced[i]) == (pick is not None), i
        if pick is not None:
            n_rep += 1
            assert torch.equal(r.position_mm[i], m.position_mm[pick]) and torch.equal(r.rotation[i], m.rotation[pick])
        else:
            assert torch.equal(r.position_mm[i], x[i])
    assert n_rep >= 2 and 3 <= int(r.ambiguous.sum()) < 400  # (the replaced path is exercised)
    kept = ~r.replaced
    assert torch.equal(r.position_mm[kept], x[kept]) and torch.equal(r.rotation[kept], R[kept])


def test_certified_check_of_no_answers():
    geom = gspfk.GSPGeometry.paper().to(dtype=torch.float64)
    z = torch.zeros(0, 6, dtype=torch.float64)
    r = branch.certified_check(
        geom, z, torch.zeros(0, 3, dtype=torch.float64), torch.zeros(0, 3, 3, dtype=torch.float64), BOX
    )
    assert r.ambiguous.shape == (0,) and r.max_ambiguous_det == 0.0


def test_the_survey_threshold_covers_mode_pairs_across_the_box_boundary():
    for name, want in (("paper", 0), ("platform pivot", 6)):
        geom = PLATFORMS[name]().to(dtype=torch.float64)
        s = branch.branch_survey(geom, BOX)
        # the survey's own leg sets, and the rule said again: an in-box mode and another in the
        # grown box but not in the box; the threshold is at least the margin times their |det J|
        u = torch.rand(branch.SURVEY_POSES, 6, generator=torch.Generator().manual_seed(20270), dtype=torch.float64)
        x, eul = BOX.map_unit(u)
        m = branch.real_modes(geom, gspfk.inverse_kinematics(geom, x, euler_to_matrix(eul)), BOX)
        det = branch.scaled_abs_det(geom, m.position_mm, m.rotation)
        count, top = 0, 0.0
        for i in range(branch.SURVEY_POSES):
            k = m.owner == i
            if m.in_box[k].any() and (m.near[k] & ~m.in_box[k]).any():
                count += 1
                top = max(top, float(det[k][m.in_box[k]].max()))
        assert s.n_across == count == want and s.max_across_det == pytest.approx(top, rel=1e-12), name
        assert s.det_threshold >= branch.AMBIGUITY_MARGIN * top
    # with the pivot at the platform those pairs are well conditioned: they, not the in-box pairs or
    # the median, set the threshold
    assert s.det_threshold == pytest.approx(branch.AMBIGUITY_MARGIN * s.max_across_det) and s.max_across_det > 1


def test_single_pose_solver_can_leave_out_the_pairs_across_the_boundary():
    geom = PLATFORMS["platform pivot"]().to(dtype=torch.float64)
    s = branch.branch_survey(geom, BOX)
    want = max(branch.AMBIGUITY_FRACTION * s.median_det, branch.AMBIGUITY_MARGIN * s.max_ambiguous_det)
    assert s.det_threshold_box == pytest.approx(want)
    assert s.det_threshold_box < s.det_threshold
    legs, x, R = _legs(geom, BOX, 60, 11)
    det = branch.scaled_abs_det(geom, x, R)
    mid = ((det > 1.2 * s.det_threshold_box) & (det < 0.8 * s.det_threshold)).nonzero().squeeze(-1)
    assert mid.numel() >= 10  # (poses whose branch only the pairs across the boundary make uncertain)
    full = gspfk.SinglePoseSolver(geom, tol_mm=1e-9)
    fast = gspfk.SinglePoseSolver(geom, tol_mm=1e-9, across_boundary=False)
    for i in mid.tolist():
        a, b = full.solve(legs[i].numpy()), fast.solve(legs[i].numpy())
        assert a.converged and b.converged and a.second_tries and not b.second_tries, i
    # forward_kinematics, batched and one pose at a time: the same switch
    for kw in ({}, {"across_boundary": False}):
        batch = gspfk.forward_kinematics(geom, legs[mid], tol_mm=1e-9, **kw)
        one = [gspfk.forward_kinematics(geom, legs[i], tol_mm=1e-9, **kw) for i in mid.tolist()]
        tried = [bool(t) for t in batch.second_tries] + [bool(o.second_tries) for o in one]
        assert batch.converged.all() and tried == [not kw] * len(tried)  # (every one, or none)
    with pytest.raises(TypeError, match="across_boundary"):
        gspfk.forward_kinematics(geom, legs[0], across_boundary="no")
    paper = gspfk.GSPGeometry.paper().to(dtype=torch.float64)  # (no such pairs: the same threshold)
    p = branch.branch_survey(paper, BOX)
    assert p.n_across == 0 and p.det_threshold_box == p.det_threshold


# a pose just outside the Table 1 box (roll 33.8 deg) whose legs have a second mode in the box, 100 mm
# away, both at scaled |det J| 0.24, just above the paper's threshold (0.2375): found in 400,000 poses
# just outside (benchmarks/results/heldout_outside_400k.json), where it was the one silent answer
_RARE_PAIR_X = [-9.702305985628513, 54.234067357692645, -35.19647113187932]
_RARE_PAIR_EULER = [0.5899719143880993, 0.5266005001730988, 0.4640171400532329]


@pytest.mark.parametrize("band", [branch.LOCAL_SEARCH_BAND, 1.0])
def test_the_local_search_band_flags_a_pair_across_the_boundary_the_survey_does_not_see(band, monkeypatch):
    monkeypatch.setattr(branch, "LOCAL_SEARCH_BAND", band)  # (1.0: no band, as before stop 41)
    g = gspfk.GSPGeometry.paper().to(dtype=torch.float64)
    x = torch.tensor([_RARE_PAIR_X], dtype=torch.float64)
    R = euler_to_matrix(torch.tensor([_RARE_PAIR_EULER], dtype=torch.float64))
    legs = gspfk.inverse_kinematics(g, x, R)
    survey = branch.branch_survey(g, gspfk.TABLE1_BOX)
    assert survey.det_threshold < float(branch.scaled_abs_det(g, x, R)) < 1.1 * survey.det_threshold
    batched = gspfk.forward_kinematics(g, legs, tol_mm=1e-10)
    one = gspfk.forward_kinematics(g, legs[0], tol_mm=1e-10)  # (the one-pose shortcut)
    solver = gspfk.SinglePoseSolver(g, tol_mm=1e-10).solve(legs[0].numpy())
    for sol in (batched, one, solver):
        amb, inside = bool(torch.as_tensor(sol.ambiguous).all()), bool(torch.as_tensor(sol.in_workspace).all())
        off = float(torch.as_tensor(sol.position_mm).reshape(3).sub(x[0]).norm())
        assert sol.converged and inside and off > 50.0  # Newton from home lands on the in-box mode
        assert amb == (band > 1.0)  # with the band: flagged (without it: silent)


def _pairs_across(geom, n=256, seed=3):
    """Leg sets of ``n`` seeded Table 1 poses with one mode in the box and another just outside it:
    ``(legs (k, 6), in-box mode x, R, outside mode x, R)`` (the certified modes find them)."""
    legs, _, _ = _legs(geom, BOX, n, seed)
    m = branch.real_modes(geom, legs, BOX)
    own, ib = m.owner.numpy(), m.in_box.numpy()
    out = m.near.numpy() & ~ib
    sets = [s for s in range(n) if bool(m.complete[s]) and ib[own == s].sum() == 1 and out[own == s].any()]
    i_in = [int(np.nonzero((own == s) & ib)[0][0]) for s in sets]
    i_out = [int(np.nonzero((own == s) & out)[0][0]) for s in sets]
    return legs[sets], m.position_mm[i_in], m.rotation[i_in], m.position_mm[i_out], m.rotation[i_out]


@pytest.mark.parametrize("search_outside", [True, False])
def test_an_uncertain_answer_just_outside_is_decided_where_the_local_search_finds_a_mode_in_the_box(
    search_outside, monkeypatch
):
    # with its pivot at the platform, the paper's box has pairs across its boundary: started at the
    # mode outside, Newton answers there, below the threshold; only a mode in the box can change that
    geom = PLATFORMS["platform pivot"]().to(dtype=torch.float64)
    survey = branch.branch_survey(geom, BOX)  # (its search_outside False here: both rules are tested)
    monkeypatch.setitem(branch._CACHE, branch.cache_key(geom, BOX), survey._replace(search_outside=search_outside))
    legs, xi, Ri, xo, Ro = _pairs_across(geom)
    assert len(legs) >= 5 and (branch.scaled_abs_det(geom, xo, Ro) < survey.det_threshold).all()
    found = branch.local_suspects(geom, legs, xo, Ro, BOX, inside=False)
    assert found.sum() >= 0.8 * len(legs)  # (9 of 10 of this sample: the search is no certificate)
    if not search_outside:
        found = torch.ones_like(found)
    batched = gspfk.forward_kinematics(geom, legs, init=(xo, Ro), tol_mm=1e-10)
    solver = gspfk.SinglePoseSolver(geom, tol_mm=1e-10)
    single = [solver.solve(legs[i].numpy(), xo[i].numpy(), Ro[i].numpy()) for i in range(len(legs))]
    for k, sol in enumerate([batched, *single]):
        sel = slice(None) if k == 0 else k - 1
        f = found[sel].reshape(-1)
        amb, ws, tries = (torch.as_tensor(getattr(sol, a)).reshape(-1) for a in ("ambiguous", "in_workspace",
                                                                               "second_tries"))  # fmt: skip
        x = torch.as_tensor(sol.position_mm).reshape(-1, 3)
        # found: the certified modes put the mode in the box in its place, flagged (the other is within reach)
        assert (amb == f).all() and (ws == f).all() and (tries == f).all()
        assert torch.allclose(x[f], xi[sel].reshape(-1, 3)[f], atol=1e-6)
        # missed: the answer stays where Newton found it, marked outside the workspace (never silent)
        assert torch.allclose(x[~f], xo[sel].reshape(-1, 3)[~f], atol=1e-6)


def test_the_survey_says_whether_the_search_finds_its_pairs_across_the_boundary_from_outside():
    for name in ("paper", "platform pivot", "dietmaier"):
        geom = PLATFORMS[name]().to(dtype=torch.float64)
        s = branch.branch_survey(geom, BOX)
        # the survey's own sample (its seed): every set with a mode in the box and one just outside
        legs, _, _ = _legs(geom, BOX, branch.SURVEY_POSES, 20270)
        m = branch.real_modes(geom, legs, BOX)
        n_in = torch.zeros(len(legs), dtype=torch.long).index_add_(0, m.owner, m.in_box.long())
        side = m.near & ~m.in_box & (n_in[m.owner] >= 1) & m.complete[m.owner]
        found = branch.local_suspects(geom, legs[m.owner[side]], m.position_mm[side], m.rotation[side], BOX,
                                      inside=False)  # fmt: skip
        assert s.search_outside == bool(found.all()), name
        assert s.n_across > 0 or s.search_outside  # (no such pair in the sample: nothing against the search)


def test_uncertain_answers_just_outside_with_no_mode_in_the_box_take_no_certified_call(monkeypatch):
    from gspfk.solver import policy

    geom = PLATFORMS["paper"]().to(dtype=torch.float64)
    assert branch.branch_survey(geom, BOX).search_outside
    wide = gspfk.sample_poses(4000, generator=torch.Generator().manual_seed(5), box=BIG, dtype=torch.float64)
    out = ~BOX.contains(wide.position_mm, wide.rotation)
    x0, R0 = wide.position_mm[out], wide.rotation[out]
    legs = gspfk.inverse_kinematics(geom, x0, R0)
    first = gspfk.forward_kinematics(geom, legs, tol_mm=1e-9, box=None)  # (Newton alone)
    det = branch.scaled_abs_det(geom, first.position_mm, first.rotation)
    grown = branch.grown_box(BOX)
    keep = first.converged & grown.contains(first.position_mm, first.rotation) & (det < branch.branch_survey(
        geom, BOX).det_threshold) & ~BOX.contains(first.position_mm, first.rotation)  # fmt: skip
    assert keep.sum() >= 30  # (answers just outside, uncertain)
    m = branch.real_modes(geom, legs[keep], BOX)
    # (the sets with no mode in the box, and so nothing a certified call could change)
    none_in = torch.zeros(int(keep.sum()), dtype=torch.long).index_add_(0, m.owner, m.in_box.long()) == 0
    assert none_in.sum() >= 30
    keep[keep.clone()] = none_in
    legs = legs[keep]
    calls = []
    for mod in (policy, branch):
        real = mod.certified_check
        monkeypatch.setattr(mod, "certified_check", lambda *a, _r=real, **k: calls.append(len(a[1])) or _r(*a, **k))
    sol = gspfk.forward_kinematics(geom, legs, tol_mm=1e-9)
    solver = gspfk.SinglePoseSolver(geom, tol_mm=1e-9)
    one = [solver.solve(legs[i].numpy()) for i in range(10)]
    assert calls == []
    assert sol.converged.all() and not sol.in_workspace.any() and not sol.ambiguous.any()
    assert not sol.second_tries.any() and not any(o.second_tries or o.in_workspace for o in one)
    assert torch.allclose(sol.position_mm, first.position_mm[keep], atol=1e-6)
