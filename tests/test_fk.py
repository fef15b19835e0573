import math

import pytest
import torch
from _compare import assert_same_stops

import gspfk
from gspfk import rotations
from gspfk.geometry import GSPGeometry
from gspfk.ik import jacobian_from_vectors, leg_vectors
from gspfk.rotations import euler_to_matrix, geodesic_angle


def _data(n, seed=0, dtype=torch.float64, pivot="base"):
    geom = GSPGeometry.paper(pivot=pivot)
    x, _, R = gspfk.sample_poses(n, generator=torch.Generator().manual_seed(seed), dtype=dtype)
    return geom, x, R, gspfk.inverse_kinematics(geom, x, R)


@pytest.mark.parametrize("tol", [1e-1, 1e-2, 1e-3, 1e-4])
@pytest.mark.parametrize("method", ["newton", "lm"])
def test_from_home_recovers_table1_poses(tol, method):
    geom, x, R, legs = _data(300, seed=1)
    sol = gspfk.forward_kinematics(geom, legs, "home", tol_mm=tol, method=method)
    assert sol.converged.all()
    assert (sol.residual_mm < tol).all()
    # the returned residual is the true one
    torch.testing.assert_close(
        gspfk.inverse_kinematics(geom, sol.position_mm, sol.rotation).sub(legs).abs().amax(-1),
        sol.residual_mm,
        rtol=0,
        atol=1e-9,
    )
    # pose error scales with the leg tolerance (|J^-1| is a few mm per mm here)
    assert (sol.position_mm - x).norm(dim=-1).max() < 50 * tol
    ok, branch = gspfk.success_mask(sol, x, R)
    assert ok.all() and not branch.any()
    assert 1 <= sol.iterations.min() and sol.iterations.max() <= 8


@pytest.mark.parametrize("pivot", ["base", "platform"])
def test_from_perturbed_ground_truth(pivot):
    geom, x, R, legs = _data(200, seed=2, pivot=pivot)
    g = torch.Generator().manual_seed(3)
    x0 = x + torch.randn(x.shape, generator=g, dtype=torch.float64)
    R0 = rotations.so3_exp(0.02 * torch.randn(x.shape, generator=g, dtype=torch.float64)) @ R
    sol = gspfk.forward_kinematics(geom, legs, (x0, R0), tol_mm=1e-6)
    assert sol.converged.all()
    assert (sol.position_mm - x).abs().max() < 1e-4
    assert rotations.geodesic_angle(sol.rotation, R).max() < 1e-7


def test_masks_iterations_and_batch_shape():
    geom, x, R, legs = _data(6, seed=4)
    x0 = x.clone()
    x0[:3] = 0  # three start at the solution's neighbourhood of home, three at their solution
    R0 = R.clone()
    R0[:3] = torch.eye(3, dtype=torch.float64)
    sol = gspfk.forward_kinematics(geom, legs.reshape(2, 3, 6), (x0.reshape(2, 3, 3), R0.reshape(2, 3, 3, 3)))
    assert sol.position_mm.shape == (2, 3, 3) and sol.rotation.shape == (2, 3, 3, 3)
    assert sol.converged.shape == sol.iterations.shape == sol.residual_mm.shape == (2, 3)
    assert torch.all(sol.iterations[1] == 0)  # already converged: not moved
    assert torch.equal(sol.position_mm[1], x[3:])
    assert torch.all(sol.iterations[0] > 0)
    one = gspfk.forward_kinematics(geom, legs[0], "home")
    assert one.position_mm.shape == (3,) and one.converged.shape == ()
    assert "converged=" in repr(sol)


def test_max_iter_cap_flags_not_converged():
    geom, x, R, legs = _data(50, seed=5)
    sol = gspfk.forward_kinematics(geom, legs, "home", tol_mm=1e-10, max_iter=2)
    assert not sol.converged.any() and torch.all(sol.iterations == 2)
    assert (sol.residual_mm > 1e-10).all()


@pytest.mark.parametrize("method", ["newton", "lm"])
def test_unreachable_leg_lengths(method):
    geom = GSPGeometry.paper()
    # [100, 5000, ...]: |c2 - a2| <= |c2 - c1| + |c1 - a1| + |a1 - a2| = 1050 + 100 + 500 < 5000
    bad = torch.tensor(
        [[100.0] * 6, [100.0, 5000.0] * 3, [1306.7, 1306.7, 1306.6, 1306.7, 1306.7, 100.0], [5.0] * 6],
        dtype=torch.float64,
    )
    sol = gspfk.forward_kinematics(geom, bad, "home", method=method)
    assert not sol.converged.any()
    for t in (sol.position_mm, sol.rotation, sol.residual_mm):
        assert torch.isfinite(t).all()
    with pytest.raises(ValueError, match="NaN"):
        gspfk.forward_kinematics(geom, torch.full((6,), float("nan")))
    with pytest.raises(ValueError, match=r"\(\.\.\., 6\)"):
        gspfk.forward_kinematics(geom, torch.ones(5))


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_dtypes(dtype):
    geom, x, R, legs = _data(100, seed=6, dtype=dtype)
    sol = gspfk.forward_kinematics(geom, legs.to(dtype), "home")  # computes in float64
    assert sol.position_mm.dtype == dtype and sol.converged.all()
    sol32 = gspfk.forward_kinematics(geom, legs.to(dtype), "home", tol_mm=1e-2, dtype=None)  # native dtype
    assert sol32.rotation.dtype == dtype and sol32.converged.all()


def test_gradients_flow_through_refined_pose():
    geom, x, R, legs = _data(8, seed=7)
    legs = legs.clone().requires_grad_()
    sol = gspfk.forward_kinematics(geom, legs, "home", tol_mm=1e-10)
    assert sol.converged.all()
    sol.position_mm.sum().backward()
    # implicit function theorem: d pose / d legs = J^-1 at the solution
    J = gspfk.leg_jacobian(geom, x, R)
    want = torch.linalg.inv(J)[:, :3, :].sum(1)
    torch.testing.assert_close(legs.grad, want, atol=1e-06, rtol=1e-05)


def test_randn_initial_value_is_poor_and_seeded():
    geom, x, R, legs = _data(400, seed=8)
    # box=None: the plain method from the paper's random start, without second tries
    a = gspfk.forward_kinematics(geom, legs, "randn", generator=torch.Generator().manual_seed(0), box=None)
    b = gspfk.forward_kinematics(geom, legs, "randn", generator=torch.Generator().manual_seed(0), box=None)
    assert torch.equal(a.position_mm, b.position_mm)
    ok, branch = gspfk.success_mask(a, x, R)
    home = gspfk.forward_kinematics(geom, legs, "home")
    assert ok.double().mean() < 0.8 <= gspfk.success_mask(home, x, R)[0].double().mean()
    assert (ok & branch).sum() == 0
    # with the default box, poses the random start loses are solved again from inside the box
    rescued = gspfk.forward_kinematics(geom, legs, "randn", generator=torch.Generator().manual_seed(0))
    assert gspfk.success_mask(rescued, x, R).success.all()


def test_warm_started_trajectory():
    geom = GSPGeometry.paper()
    t = torch.linspace(0, 1, 20, dtype=torch.float64)
    x = torch.stack([30 * torch.sin(2 * math.pi * t), 20 * torch.cos(2 * math.pi * t), 10 * t], -1)
    R = rotations.euler_to_matrix(torch.stack([0.3 * t, -0.2 * t, 0.4 * torch.sin(3 * t)], -1))
    legs = gspfk.inverse_kinematics(geom, x, R)
    sol = gspfk.solve_trajectory(geom, legs, "home")
    assert sol.converged.all() and sol.position_mm.shape == (20, 3)
    assert (sol.position_mm - x).abs().max() < 1e-2
    cold = gspfk.forward_kinematics(geom, legs, "home")
    assert sol.iterations[1:].double().mean() < cold.iterations[1:].double().mean()


def test_model_and_checkpoint_initialisers(tmp_path):
    from gspfk.learning.train import TrainConfig, train
    from gspfk.nn import build_model

    geom, x, R, legs = _data(20, seed=9)
    model = build_model("mlp-1", width=16).eval()
    sol = gspfk.forward_kinematics(geom, legs, model)
    assert sol.converged.shape == (20,)
    cfg = TrainConfig(model="mlp-1", epochs=1, model_kwargs={"width": 16}, n_total=500, n_eval=100, batch_size=100)
    res = train(cfg, tmp_path / "r", progress=False, cache_dir=tmp_path)
    sol2 = gspfk.forward_kinematics(geom, legs, gspfk.load_model(res.checkpoint))
    assert sol2.converged.shape == (20,)
    # the core reads no files: a path is refused with a pointer to the loader
    with pytest.raises(TypeError, match="load_model"):
        gspfk.forward_kinematics(geom, legs, str(res.checkpoint))


class _Oracle:
    """Not a gspfk model: any object with predict() is an initial value."""

    def __init__(self, x, R):
        self.x, self.R = x, R

    def predict(self, leg_lengths_mm):
        return self.x + 0.3, self.R


def test_any_object_with_predict_is_an_initialiser():
    geom, x, R, legs = _data(20, seed=19)
    sol = gspfk.forward_kinematics(geom, legs, _Oracle(x, R), tol_mm=1e-8)
    assert sol.converged.all() and sol.iterations.max() <= 3
    torch.testing.assert_close(sol.position_mm, x, rtol=0, atol=1e-6)


def test_bad_solver_arguments():
    geom, x, R, legs = _data(2, seed=20)
    with pytest.raises(ValueError, match="tol_mm"):
        gspfk.forward_kinematics(geom, legs, tol_mm=0)
    with pytest.raises(ValueError, match="max_iter"):
        gspfk.forward_kinematics(geom, legs, max_iter=-1)
    with pytest.raises(ValueError, match="method"):
        gspfk.forward_kinematics(geom, legs, method="bfgs")
    with pytest.raises(TypeError, match="floating"):
        gspfk.forward_kinematics(geom, legs.long())
    with pytest.raises(TypeError, match="unsupported init"):
        gspfk.forward_kinematics(geom, legs, 3)


class _ThreadRecorder(_Oracle):
    """An initialiser that records the intra-op threads the solve runs on."""

    def predict(self, leg_lengths_mm):
        self.seen = torch.get_num_threads()
        return super().predict(leg_lengths_mm)


@pytest.mark.parametrize("no_numba", ["0", "1"])  # the compiled kernel, or the torch loop
def test_threads_override_the_policy_and_leave_the_result_alone(no_numba, monkeypatch):
    monkeypatch.setenv("GSPFK_NO_NUMBA", no_numba)
    geom, x, R, legs = _data(200, seed=22)
    before = torch.get_num_threads()
    sols = {}
    for threads, want in ((None, 1), (1, 1), (2, 2)):  # None: 200 poses is a small solve, 1 thread
        init = _ThreadRecorder(x, R)
        sols[threads] = gspfk.forward_kinematics(geom, legs, init, tol_mm=1e-9, threads=threads)
        assert init.seen == want
        assert torch.get_num_threads() == before
    # one thread against two: the same result within rounding (the order of a reduction may
    # differ between thread counts on some BLAS builds), not bit for bit
    a, b = sols[1], sols[2]
    for f in ("converged", "ambiguous"):
        assert torch.equal(getattr(a, f), getattr(b, f)), f
    assert_same_stops(a.iterations, b.iterations, a.residual_mm, b.residual_mm, 1e-9)
    torch.testing.assert_close(a.position_mm, b.position_mm, rtol=0, atol=1e-8)
    torch.testing.assert_close(a.rotation, b.rotation, rtol=0, atol=1e-10)
    for bad in (0, -1, 1.5, "2", True):
        with pytest.raises(ValueError, match=f"threads .* got {bad!r}"):
            gspfk.forward_kinematics(geom, legs, threads=bad)


def test_fk_second_derivatives_are_exact_not_zero():
    geom, x, R, legs = _data(2, seed=21)
    legs = legs.clone().requires_grad_()

    def position(legs):
        return gspfk.forward_kinematics(geom, legs, "home", tol_mm=1e-11).position_mm

    assert torch.autograd.gradgradcheck(position, (legs,), atol=1e-6)
    (g,) = torch.autograd.grad(position(legs)[:, 0].sum(), legs, create_graph=True)
    (h,) = torch.autograd.grad(g.pow(2).sum(), legs)
    assert h.abs().max() > 0  # a constant-J implicit step would give exactly zero here


def test_iterations_never_exceed_max_iter_when_a_second_try_solves_the_pose():
    # a start below the base lands on the mirror mode, outside the box; the second tries solve it,
    # and the count reported is that of the solve that produced the pose (the CLI documents a cap of
    # max_iter; it was the sum over all 33 second-try starts, 134 here)
    geom = gspfk.GSPGeometry.paper()
    legs = geom.home_leg_lengths_mm[None] + 5.0
    below = (torch.tensor([[0.0, 0.0, -2600.0]], dtype=torch.float64), torch.eye(3, dtype=torch.float64)[None])
    for max_iter in (3, 20):
        sol = gspfk.forward_kinematics(geom, legs, init=below, max_iter=max_iter)
        assert bool(sol.converged.all()) and 1 <= int(sol.iterations.max()) <= max_iter


def test_an_ill_conditioned_answer_is_polished_past_tol_on_every_path():
    # a Table 1 pose with the platform pivot 0.0007 from singular (smallest singular value of J): its
    # answer at 1e-9 mm lay 1.4e-6 mm from it before the polish of the settled answers
    g = gspfk.GSPGeometry.paper(pivot="platform")
    x = torch.tensor([[10.504483546496058, -49.60460741433018, -49.80594206419512]], dtype=torch.float64)
    R = euler_to_matrix(torch.tensor([[-0.3953565050989009, -0.523475669900609, -0.20700199196930574]],
                                     dtype=torch.float64))  # fmt: skip
    legs = gspfk.inverse_kinematics(g, x, R)
    assert torch.linalg.svdvals(jacobian_from_vectors(leg_vectors(g, x, R)))[0, -1] < 1e-3
    batched = gspfk.forward_kinematics(g, legs, tol_mm=1e-9)
    one = gspfk.forward_kinematics(g, legs[0], tol_mm=1e-9)
    single = gspfk.SinglePoseSolver(g, tol_mm=1e-9).solve(legs[0].numpy())
    for pos, rot, res in [(batched.position_mm[0], batched.rotation[0], batched.residual_mm[0]),
                          (one.position_mm, one.rotation, one.residual_mm),
                          (torch.from_numpy(single.position_mm), torch.from_numpy(single.rotation),
                           torch.tensor(single.residual_mm))]:  # fmt: skip
        assert float(torch.linalg.norm(pos - x[0])) < 1e-7
        assert math.degrees(float(geodesic_angle(rot, R[0]))) < 1e-7
        assert float(res) < 1e-9
    assert bool(batched.in_workspace[0]) and bool(batched.second_tries[0])  # (decided by the certified modes)
