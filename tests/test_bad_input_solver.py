"""Issue 20, the solver's classes: no silent wrong answer, bounded work, one-line errors. Each test
failed on the code before the fix (calibration's are in tests/test_calibration.py)."""

import numpy as np
import pytest
import torch
from _compare import assert_same_stops

import gspfk
from gspfk.geometry import PAPER_BASE_POINTS_MM, PAPER_TOP_POINTS_MM

GEOM = gspfk.GSPGeometry.paper()


@pytest.fixture(scope="module")
def ambiguous_15620():
    # the known ambiguous pose of tests/test_assembly.py: seed 0, index 15620
    p = gspfk.sample_poses(15621, generator=torch.Generator().manual_seed(0))
    x, R = p.position_mm[15620], p.rotation[15620]
    return x, R, gspfk.inverse_kinematics(GEOM, x, R)


# ---------------------------------------------------------------------------- one-pose paths
def test_single_pose_solver_flags_the_known_ambiguous_pose(ambiguous_15620):
    x, _, legs = ambiguous_15620
    sol = gspfk.SinglePoseSolver(GEOM).solve(legs.numpy())
    assert sol.converged and sol.in_box
    assert np.linalg.norm(sol.position_mm - x.numpy()) > 5  # the far side of the singular surface ...
    assert sol.ambiguous  # ... and it says so, as FKSolution does
    assert bool(gspfk.forward_kinematics(GEOM, legs).ambiguous) and bool(
        gspfk.forward_kinematics(GEOM, legs[None]).ambiguous
    )
    plain = gspfk.SinglePoseSolver(GEOM, box=None).solve(legs.numpy())
    assert plain.in_box is None and not plain.ambiguous


def test_single_pose_solver_reports_in_box_and_unflagged_poses():
    x, _, R = gspfk.sample_poses(5, generator=torch.Generator().manual_seed(3))
    legs = gspfk.inverse_kinematics(GEOM, x, R)
    solver = gspfk.SinglePoseSolver(GEOM)
    for i in range(5):
        s = solver.solve(legs[i])  # a float64 tensor is accepted too
        assert s.converged and s.in_box is True and s.ambiguous is False
    out = solver.solve(gspfk.inverse_kinematics(GEOM, torch.tensor([0.0, 0.0, 120.0], dtype=torch.float64),
                                                torch.eye(3, dtype=torch.float64)))  # fmt: skip
    assert out.converged and out.in_box is False


def _singular_at_home():
    # legs all parallel at home: J has no x, y translation columns there
    base = GEOM.base_points_mm
    return gspfk.GSPGeometry(base, base + torch.tensor([0.0, 0.0, 800.0], dtype=torch.float64))


@pytest.mark.parametrize("no_numba", ["0", "1"])
def test_one_pose_and_a_batch_of_one_agree_on_a_geometry_singular_at_home(no_numba, monkeypatch):
    monkeypatch.setenv("GSPFK_NO_NUMBA", no_numba)
    geom = _singular_at_home()
    for legs in (geom.home_leg_lengths_mm, geom.home_leg_lengths_mm + torch.arange(1.0, 7.0, dtype=torch.float64)):
        one = gspfk.forward_kinematics(geom, legs)  # raised LinAlgError without numba
        batch = gspfk.forward_kinematics(geom, legs[None])
        for f in ("converged", "ambiguous"):
            assert torch.equal(getattr(one, f), getattr(batch, f)[0]), f
        # the one-pose path and the batch path are two implementations: equal within rounding
        assert_same_stops(one.iterations[None], batch.iterations, one.residual_mm[None], batch.residual_mm, 1e-4)
        torch.testing.assert_close(one.position_mm, batch.position_mm[0], rtol=0, atol=1e-9)
    assert bool(one.converged) is False and bool(batch.ambiguous.any()) is False
    home = gspfk.forward_kinematics(geom, geom.home_leg_lengths_mm)
    assert bool(home.converged) and bool(home.ambiguous)  # on the singular surface: flagged
    s = gspfk.SinglePoseSolver(geom).solve(geom.home_leg_lengths_mm.numpy())
    assert s.converged and s.ambiguous


@pytest.mark.parametrize("no_numba", ["0", "1"])
def test_huge_legs_are_a_clean_not_converged(no_numba, monkeypatch):
    monkeypatch.setenv("GSPFK_NO_NUMBA", no_numba)
    big = torch.full((6,), 1e300, dtype=torch.float64)
    sol = gspfk.forward_kinematics(GEOM, big)  # "math domain error" without numba
    assert not bool(sol.converged) and torch.isfinite(sol.position_mm).all()
    s = gspfk.SinglePoseSolver(GEOM).solve(big.numpy())
    assert not s.converged and np.isfinite(s.position_mm).all() and np.isfinite(s.rotation).all()


# ---------------------------------------------------------------------------- precision, gradients
def test_a_geometry_from_python_lists_is_float64():
    geom = gspfk.GSPGeometry([list(p) for p in PAPER_BASE_POINTS_MM], [list(p) for p in PAPER_TOP_POINTS_MM])
    assert geom.dtype == torch.float64 and geom.top_points_mm.dtype == torch.float64
    x, _, R = gspfk.sample_poses(20, generator=torch.Generator().manual_seed(4))
    legs = gspfk.inverse_kinematics(GEOM, x, R)
    sol = gspfk.forward_kinematics(geom, legs, tol_mm=1e-9)
    assert sol.converged.all() and float((sol.position_mm - x).abs().max()) < 1e-7
    assert (
        gspfk.GSPGeometry(np.array(PAPER_BASE_POINTS_MM, dtype=np.float32), PAPER_TOP_POINTS_MM).dtype == torch.float32
    )
    with pytest.raises(ValueError, match="float32 or float64"):
        gspfk.GSPGeometry(torch.tensor(PAPER_BASE_POINTS_MM, dtype=torch.float16), PAPER_TOP_POINTS_MM)


def test_gradients_on_a_solve_that_does_not_converge_leave_the_pose_alone():
    x, _, R = gspfk.sample_poses(3, generator=torch.Generator().manual_seed(5))
    legs = torch.cat([gspfk.inverse_kinematics(GEOM, x, R), torch.tensor([[100.0, 5000.0] * 3], dtype=torch.float64)])
    plain = gspfk.forward_kinematics(GEOM, legs, max_iter=2, tol_mm=1e-10)  # none converges in 2 steps
    leaf = legs.clone().requires_grad_()
    with pytest.warns(RuntimeWarning, match="did not converge"):
        sol = gspfk.forward_kinematics(GEOM, leaf, max_iter=2, tol_mm=1e-10)
    torch.testing.assert_close(sol.position_mm.detach(), plain.position_mm, rtol=0, atol=0)
    torch.testing.assert_close(sol.rotation.detach(), plain.rotation, rtol=0, atol=0)
    sol.position_mm.sum().backward()
    assert torch.equal(leaf.grad, torch.zeros_like(leaf))
    # converged poses keep their implicit-function gradient beside non-converged ones
    leaf = legs.clone().requires_grad_()
    with pytest.warns(RuntimeWarning, match="1 of 4"):
        sol = gspfk.forward_kinematics(GEOM, leaf, tol_mm=1e-10)
    sol.position_mm.sum().backward()
    assert sol.converged[:3].all() and (leaf.grad[:3].abs().sum(-1) > 0).all() and (leaf.grad[3] == 0).all()


# ---------------------------------------------------------------------------- unchecked promises
class _Model:
    rotations_orthonormal = True

    def __init__(self, position_mm, rotation):
        self.out = (position_mm, rotation)

    def predict(self, leg_lengths_mm):
        return self.out


def test_a_broken_predict_is_named_not_solved():
    x, _, R = gspfk.sample_poses(4, generator=torch.Generator().manual_seed(6))
    legs = gspfk.inverse_kinematics(GEOM, x, R)
    eye2 = 2 * torch.eye(3, dtype=torch.float64).expand(4, 3, 3)
    with pytest.raises(ValueError, match="_Model promises rotations_orthonormal=True"):
        gspfk.forward_kinematics(GEOM, legs, _Model(x, eye2))  # gave det 8 and "converged"
    bad = {
        "shape": (x[:, :2], R),
        "dtype": (x.half(), R),
        "finite": (x, torch.full_like(R, float("nan"))),
        "tensor": (x.tolist(), R),
    }
    for out in bad.values():
        with pytest.raises(ValueError, match="_Model.predict"):
            gspfk.forward_kinematics(GEOM, legs, _Model(*out))
    sol = gspfk.forward_kinematics(GEOM, legs, _Model(x + 0.5, R))  # a good one still works
    assert sol.converged.all()


# ---------------------------------------------------------------------------- arguments and dtypes
def test_bad_arguments_are_value_errors():
    with pytest.raises(ValueError, match="angle_range_deg"):
        gspfk.make_dataset(GEOM, 10, angle_range_deg=float("nan"))
    with pytest.raises(ValueError, match="position_range_mm"):
        gspfk.sample_poses(10, position_range_mm=-1.0)
    legs = GEOM.home_leg_lengths_mm
    solver = gspfk.SinglePoseSolver(GEOM)
    for kw in (
        {"max_iter": -5},
        {"max_iter": 2.5},
        {"tol_mm": 0.0},
        {"tol_mm": float("inf")},
        {"tol_mm": float("nan")},
    ):
        with pytest.raises(ValueError, match=next(iter(kw))):
            solver.solve(legs.numpy(), **kw)
        for one in (legs, legs[None]):
            with pytest.raises(ValueError, match=next(iter(kw))):
                gspfk.forward_kinematics(GEOM, one, **kw)
    for kw in ({"det_min": float("nan")}, {"damping": -1.0}, {"dtype": torch.float16}):
        with pytest.raises(ValueError, match=next(iter(kw))):
            gspfk.forward_kinematics(GEOM, legs[None], **kw)


@pytest.mark.parametrize("dtype", [torch.float16, torch.bfloat16, torch.int64, torch.int32])
def test_unsupported_dtypes_name_the_supported_ones(dtype):
    legs = GEOM.home_leg_lengths_mm.to(dtype)
    for call in (
        lambda: gspfk.forward_kinematics(GEOM, legs),
        lambda: gspfk.forward_kinematics(GEOM, legs[None]),
        lambda: gspfk.SinglePoseSolver(GEOM).solve(legs),
        lambda: gspfk.inverse_kinematics(GEOM, torch.zeros(3, dtype=dtype), torch.eye(3, dtype=dtype)),
    ):
        with pytest.raises(ValueError, match="float32 or float64"):
            call()


def test_five_legs_and_non_positive_legs_are_refused():
    legs = GEOM.home_leg_lengths_mm
    for five in (legs[:5], legs[None, :5]):
        with pytest.raises(ValueError, match="six leg lengths"):
            gspfk.forward_kinematics(GEOM, five)
    with pytest.raises(ValueError, match="6 finite values"):
        gspfk.SinglePoseSolver(GEOM).solve(legs[:5].numpy())
    for bad in (-5.0, 0.0):
        wrong = legs.clone()
        wrong[2] = bad
        with pytest.raises(ValueError, match="positive"):
            gspfk.forward_kinematics(GEOM, wrong)
        with pytest.raises(ValueError, match="positive"):
            gspfk.forward_kinematics(GEOM, wrong[None])
        with pytest.raises(ValueError, match="positive"):
            gspfk.SinglePoseSolver(GEOM).solve(wrong.numpy())
    # displacements may be negative
    assert gspfk.leg_lengths_from_displacements(GEOM, -torch.ones(6, dtype=torch.float64)).shape == (6,)


# ---------------------------------------------------------------------------- bounded work
def _spy(monkeypatch):
    from gspfk.solver import policy as fk_policy

    calls = []
    real = fk_policy.newton_solve

    def spy(g, target, x, R, **kw):
        calls.append((target.shape[0], kw["max_iter"]))
        return real(g, target, x, R, **kw)

    monkeypatch.setattr(fk_policy, "newton_solve", spy)
    return calls, fk_policy


def test_second_tries_cost_the_same_whatever_max_iter(monkeypatch):
    calls, fk_policy = _spy(monkeypatch)
    # legs that pass the cheap tests but have no pose in the box (the platform 150 mm up)
    legs = gspfk.inverse_kinematics(GEOM, torch.tensor([[0.0, 0.0, 150.0]], dtype=torch.float64),
                                    torch.eye(3, dtype=torch.float64))  # fmt: skip
    sol = gspfk.forward_kinematics(GEOM, legs, max_iter=100_000)
    assert calls and all(it <= fk_policy.RESCUE_MAX_ITER for _, it in calls)
    assert sum(n * it for n, it in calls) <= (fk_policy.RESCUE_STARTS + 1) * fk_policy.RESCUE_MAX_ITER
    assert bool(sol.converged) and not bool(gspfk.TABLE1_BOX.contains(sol.position_mm, sol.rotation))


def test_unreachable_legs_skip_the_second_tries(monkeypatch):
    calls, fk_policy = _spy(monkeypatch)
    g = torch.Generator().manual_seed(0)
    legs = torch.cat([
        torch.tensor([[100.0, 5000.0] * 3, [100.0] * 6, [1e300] * 6], dtype=torch.float64),
        300 + 2700 * torch.rand(200, 6, generator=g, dtype=torch.float64),  # random legs
    ])  # fmt: skip
    sol = gspfk.forward_kinematics(GEOM, legs, max_iter=100_000)
    assert torch.isfinite(sol.position_mm).all() and not sol.converged[:3].any()
    lo, hi = fk_policy.box_leg_bounds(GEOM, gspfk.TABLE1_BOX)
    tried = fk_policy.reachable(GEOM, legs) & ((legs >= lo) & (legs <= hi)).all(-1)
    assert int(tried.sum()) < 40 and not tried[:3].any()
    assert sum(n for n, _ in calls) <= (fk_policy.RESCUE_STARTS + 1) * int(tried.sum())


def test_the_later_starts_run_only_where_the_first_ones_found_nothing(monkeypatch):
    calls, fk_policy = _spy(monkeypatch)
    box = gspfk.TABLE1_BOX
    grown = fk_policy.grown_box(box)
    # legs with no pose in or near the box (the platform 150 mm up), and poses just outside the box
    # (a box 20% larger) whose Newton from home runs off: the first starts bring each of those near
    up = gspfk.inverse_kinematics(GEOM, torch.tensor([[0.0, 0.0, 150.0]], dtype=torch.float64),
                                  torch.eye(3, dtype=torch.float64))  # fmt: skip
    big = gspfk.WorkspaceBox(1.2 * box.position_range_mm, 1.2 * box.angle_range_deg)
    wide = gspfk.sample_poses(4000, generator=torch.Generator().manual_seed(11), box=big, dtype=torch.float64)
    legs = gspfk.inverse_kinematics(GEOM, wide.position_mm, wide.rotation)
    first = gspfk.forward_kinematics(GEOM, legs, tol_mm=1e-9, box=None)  # (Newton from home alone)
    off = (~first.converged | ~grown.contains(first.position_mm, first.rotation)) & ~box.contains(
        wide.position_mm, wide.rotation)  # fmt: skip
    assert off.sum() >= 10
    legs = torch.cat([up, legs[off][:20]])
    k, n = fk_policy.RESCUE_FIRST_STARTS, len(legs)
    # which legs the first round leaves without a pose in or just outside the box (the rule's own terms)
    sx, sR = fk_policy._spread_starts(box, torch.float64, torch.device("cpu"))
    g64 = GEOM.to(dtype=torch.float64)
    starts = (sx[:k].repeat(n, 1), sR[:k].repeat(n, 1, 1))
    x, R, e, _ = gspfk.newton.loop.newton_solve(g64, legs.double().repeat_interleave(k, 0), *starts, tol_mm=1e-9,
                                                max_iter=50, method="lm")  # fmt: skip
    found = ((e < 1e-9) & grown.contains(x, R)).reshape(n, k).any(-1)
    assert not found[0] and found[1:].sum() >= 18  # (150 mm up: nothing; just outside: nearly all at once)
    calls.clear()
    sol = gspfk.forward_kinematics(GEOM, legs, tol_mm=1e-9)
    later = fk_policy.RESCUE_STARTS + 1 - k
    assert [c for c, _ in calls] == [k * n, later * int((~found).sum())]  # (the later starts: where none found)
    assert sol.converged[1:].all() and grown.contains(sol.position_mm[1:], sol.rotation[1:]).all()
    assert not grown.contains(sol.position_mm[:1], sol.rotation[:1]).any()


def test_the_box_bounds_hold_every_table1_pose():
    from gspfk.solver import policy as fk_policy

    for pivot in ("base", "platform"):
        geom = gspfk.GSPGeometry.paper(pivot=pivot)
        p = gspfk.sample_poses(50_000, generator=torch.Generator().manual_seed(7))
        legs = gspfk.inverse_kinematics(geom, p.position_mm, p.rotation)
        lo, hi = fk_policy.box_leg_bounds(geom, gspfk.TABLE1_BOX)
        assert (legs >= lo).all() and (legs <= hi).all() and fk_policy.reachable(geom, legs).all()


# ---------------------------------------------------------------------------- round 3 (issue 31)
def test_tol_mm_may_be_a_0d_tensor_again():
    g = gspfk.GSPGeometry.paper()
    legs = g.home_leg_lengths_mm.double() + 3.0
    a = gspfk.forward_kinematics(g, legs[None], tol_mm=torch.tensor(1e-6))
    b = gspfk.forward_kinematics(g, legs[None], tol_mm=1e-6)
    assert bool(a.converged) and torch.equal(a.position_mm, b.position_mm)
    s = gspfk.SinglePoseSolver(g).solve(legs.numpy(), tol_mm=torch.tensor(1e-6))
    assert s.converged and s.residual_mm < 1e-6
    with pytest.raises(ValueError, match="tol_mm"):
        gspfk.forward_kinematics(g, legs[None], tol_mm=torch.tensor([1e-6, 1e-6]))


def test_single_pose_solver_solve_refuses_what_its_constructor_refuses_and_says_it_has_no_gradient():
    g = gspfk.GSPGeometry.paper()
    solver = gspfk.SinglePoseSolver(g)
    legs = g.home_leg_lengths_mm.double()
    with pytest.raises(ValueError, match="max_iter must be an integer >= 1"):
        gspfk.SinglePoseSolver(g, max_iter=0)
    with pytest.raises(ValueError, match="max_iter must be an integer >= 1"):
        solver.solve(legs.numpy(), max_iter=0)
    with pytest.raises(ValueError, match="requires grad.*forward_kinematics"):
        solver.solve(legs.clone().requires_grad_(True))
    with torch.no_grad():  # (no gradient asked for: nothing is lost)
        assert solver.solve(legs.clone().requires_grad_(True)).converged


def test_a_trajectory_of_no_steps_is_one_clear_error():
    g = gspfk.GSPGeometry.paper()
    with pytest.raises(ValueError, match="no time steps"):
        gspfk.solve_trajectory(g, torch.zeros(0, 6, dtype=torch.float64))


def test_gradients_are_warned_about_at_ambiguous_poses_and_zero_not_nan_where_j_is_singular():
    g = gspfk.GSPGeometry.paper()
    p = gspfk.sample_poses(100_000, generator=torch.Generator().manual_seed(0))
    legs = gspfk.inverse_kinematics(g, p.position_mm[15620:15621], p.rotation[15620:15621])
    legs = legs.clone().requires_grad_(True)  # pose 15620 of seed 0: two modes in the box
    with pytest.warns(RuntimeWarning, match="1 of 1 poses are ambiguous.*branch returned"):
        sol = gspfk.forward_kinematics(g, legs)
    assert bool(sol.ambiguous.all())
    sol.position_mm.sum().backward()
    assert bool(torch.isfinite(legs.grad).all()) and float(legs.grad.abs().max()) > 0
    base = g.base_points_mm.double()
    vertical = gspfk.GSPGeometry(base, base + torch.tensor([0.0, 0.0, 800.0], dtype=torch.float64))
    home = vertical.home_leg_lengths_mm.double()[None].clone().requires_grad_(True)  # J singular at home
    with pytest.warns(RuntimeWarning, match="singular surface"):
        s = gspfk.forward_kinematics(vertical, home, box=None)
    assert bool(s.converged.all())
    (s.position_mm.sum() + s.rotation.sum()).backward()
    assert torch.equal(home.grad, torch.zeros_like(home))


def test_the_one_pose_path_checks_a_start_rotation_as_the_batched_path_does():
    geom = gspfk.GSPGeometry.paper()
    legs = gspfk.inverse_kinematics(
        geom, torch.zeros(1, 3, dtype=torch.float64), torch.eye(3, dtype=torch.float64)[None]
    )
    x0 = torch.zeros(3, dtype=torch.float64)
    for shape in ((6,), (1, 6)):  # the one-pose shortcut and the batched path
        batch = len(shape) == 2
        legs_s = legs.reshape(shape)
        start = lambda R, batch=batch: (x0[None], R[None]) if batch else (x0, R)  # noqa: E731
        skew = torch.eye(3, dtype=torch.float64)
        skew[0, 1] = 1e-4
        with pytest.raises(ValueError, match="orthonormal"):
            gspfk.forward_kinematics(geom, legs_s, start(skew))
        with pytest.raises(ValueError, match="det"):
            gspfk.forward_kinematics(
                geom, legs_s, start(torch.diag(torch.tensor([1.0, 1.0, -1.0], dtype=torch.float64)))
            )
        # a float32 start 1e-6 from orthonormal: within 100 eps of float32, accepted by both
        near = torch.eye(3)
        near[0, 1] = 2e-6
        assert bool(gspfk.forward_kinematics(geom, legs_s, (start(near)[0].float(), start(near)[1])).converged.all())
        q = torch.tensor([1.0, 0, 0, 0], dtype=torch.float64)  # a quaternion start
        assert bool(gspfk.forward_kinematics(geom, legs_s, start(q)).converged.all())
