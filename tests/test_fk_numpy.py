import numpy as np
import pytest
import torch

import gspfk
from gspfk.geometry import GSPGeometry


@pytest.mark.parametrize("no_numba", ["0", "1"])  # the compiled kernel, or the NumPy loop
@pytest.mark.parametrize("pivot", ["base", "platform"])
def test_single_pose_solver_is_the_float64_twin_of_the_batched_solver(pivot, no_numba, monkeypatch):
    monkeypatch.setenv("GSPFK_NO_NUMBA", no_numba)
    geom = GSPGeometry.paper(pivot=pivot)
    x, _, R = gspfk.sample_poses(30, generator=torch.Generator().manual_seed(10))
    legs = gspfk.inverse_kinematics(geom, x, R)
    solver = gspfk.SinglePoseSolver(geom)
    batched = gspfk.forward_kinematics(geom, legs, "home")
    for i in range(30):
        sol = solver.solve(legs[i].numpy())
        assert isinstance(sol, gspfk.SinglePoseSolution)
        assert sol.converged and sol.residual_mm < 1e-4 and sol.iterations == int(batched.iterations[i])
        np.testing.assert_allclose(sol.position_mm, batched.position_mm[i].numpy(), rtol=0, atol=1e-6)
        np.testing.assert_allclose(sol.rotation, batched.rotation[i].numpy(), rtol=0, atol=1e-9)
    warm = solver.solve(legs[0].numpy(), sol.position_mm, sol.rotation)
    assert warm.converged


def test_single_pose_solver_bad_input():
    geom = GSPGeometry.paper()
    solver = gspfk.SinglePoseSolver(geom)
    sol = solver.solve([100.0, 5000.0] * 3)
    assert not sol.converged and np.isfinite(sol.position_mm).all()
    with pytest.raises(ValueError, match="6 finite"):
        solver.solve([1.0] * 5)
    home = geom.home_leg_lengths_mm.numpy()
    with pytest.raises(ValueError, match="det"):
        solver.solve(home, np.zeros(3), np.diag([1.0, 1.0, -1.0]))  # a reflection: a mirrored pose
    with pytest.raises(ValueError, match="orthonormal"):
        solver.solve(home, np.zeros(3), 1.01 * np.eye(3))
    with pytest.raises(ValueError, match=r"\(3, 3\)"):
        solver.solve(home, np.zeros(3), np.eye(4))
    with pytest.raises(ValueError, match="tol_mm"):
        gspfk.SinglePoseSolver(geom, tol_mm=0.0)
    with pytest.raises(ValueError, match="max_iter"):
        gspfk.SinglePoseSolver(geom, max_iter=0)


@pytest.mark.parametrize("no_numba", ["0", "1"])  # the compiled kernel, or the NumPy twin
def test_one_pose_forward_kinematics_equals_the_batched_solve(no_numba, monkeypatch):
    monkeypatch.setenv("GSPFK_NO_NUMBA", no_numba)
    geom = GSPGeometry.paper()
    x, _, R = gspfk.sample_poses(50, generator=torch.Generator().manual_seed(11))
    legs = gspfk.inverse_kinematics(geom, x, R)
    batched = gspfk.forward_kinematics(geom, legs, tol_mm=1e-9)
    for i in range(50):
        one = gspfk.forward_kinematics(geom, legs[i], tol_mm=1e-9)
        assert one.position_mm.shape == (3,) and bool(one.converged) and one.residual_mm < 1e-9
        assert int(one.iterations) == int(batched.iterations[i]) and not bool(one.ambiguous)
        torch.testing.assert_close(one.position_mm, batched.position_mm[i], rtol=0, atol=1e-8)
        torch.testing.assert_close(one.rotation, batched.rotation[i], rtol=0, atol=1e-11)
    # a warm start (a pair), already converged: no step, the start itself
    warm = gspfk.forward_kinematics(geom, legs[0], (batched.position_mm[0], batched.rotation[0]), tol_mm=1e-6)
    assert int(warm.iterations) == 0 and torch.equal(warm.position_mm, batched.position_mm[0])
    with pytest.raises(ValueError, match="finite"):
        gspfk.forward_kinematics(geom, torch.full((6,), float("nan"), dtype=torch.float64))
    with pytest.raises(ValueError, match="det"):
        gspfk.forward_kinematics(geom, legs[0], (torch.zeros(3), torch.diag(torch.tensor([1.0, 1.0, -1.0]))))
    # unreachable legs: the single-pose path hands over to the batched solver, which reports them
    bad = gspfk.forward_kinematics(geom, torch.tensor([100.0, 5000.0] * 3, dtype=torch.float64))
    assert not bool(bad.converged) and torch.isfinite(bad.position_mm).all()


@pytest.mark.parametrize("no_numba", ["0", "1"])  # the compiled kernel, or the NumPy twin
@pytest.mark.parametrize("name", ["paper", "small-hexapod"])  # (the file's stroke and joint limits: the full path)
def test_one_pose_just_outside_the_workspace_is_the_batched_answer_marked_outside(no_numba, name, monkeypatch):
    from gspfk.platforms.file import load_platform
    from gspfk.solver import branch
    from gspfk.solver import fk as fk_module

    monkeypatch.setenv("GSPFK_NO_NUMBA", no_numba)
    p = load_platform(name)
    g64 = p.geometry.to(dtype=torch.float64)
    poses = gspfk.sample_poses(400, generator=torch.Generator().manual_seed(2), box=branch.grown_box(p.workspace, 0.2))
    out = ~p.workspace.contains(poses.position_mm, poses.rotation)
    legs = gspfk.inverse_kinematics(g64, poses.position_mm[out], poses.rotation[out])
    batched = gspfk.forward_kinematics(p, legs, tol_mm=1e-9, strict=False)
    taken, real = [], fk_module.solve_one_pose
    monkeypatch.setattr(fk_module, "solve_one_pose", lambda *a, **k: _recorded(real, taken, *a, **k))
    for i in range(len(legs)):
        one = gspfk.forward_kinematics(p, legs[i], tol_mm=1e-9, strict=False)
        for flag in ("converged", "ambiguous", "in_workspace", "second_tries"):
            assert bool(getattr(one, flag)) == bool(getattr(batched, flag)[i]), (i, flag)
        torch.testing.assert_close(one.position_mm, batched.position_mm[i], rtol=0, atol=1e-8)
        torch.testing.assert_close(one.rotation, batched.rotation[i], rtol=0, atol=1e-11)
    # the shortcut answered most of them itself, marked outside (before: every one went to the batched path)
    assert len(taken) == len(legs) and sum(taken) > 0.8 * len(legs)
    assert int((~batched.in_workspace).sum()) > 0.8 * len(legs)


def _recorded(real, taken, *args, **kwargs):
    sol = real(*args, **kwargs)
    taken.append(sol is not None)
    return sol
