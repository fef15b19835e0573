"""The one-pose kernel (gspfk.newton.lean): its box tests, determinant and input checks equal the
Python ones, and SinglePoseSolver's lean path gives what its full path gives."""

import math

import numpy as np
import pytest
import torch

import gspfk
from gspfk.newton import kernel as newton_kernel
from gspfk.newton import lean
from gspfk.rotations import euler_to_matrix
from gspfk.solver import branch

pytestmark = pytest.mark.skipif(not newton_kernel.AVAILABLE, reason="numba is not installed")


def _wide_poses(n, seed, scale=1.3):
    box = gspfk.WorkspaceBox(scale * gspfk.TABLE1_BOX.position_range_mm, scale * gspfk.TABLE1_BOX.angle_range_deg)
    return gspfk.sample_poses(n, generator=torch.Generator().manual_seed(seed), box=box)


def test_the_kernel_box_tests_and_det_equal_the_python_ones():
    geom = gspfk.GSPGeometry.paper().to(dtype=torch.float64)
    box = gspfk.TABLE1_BOX
    grown = branch.grown_box(box)
    p = _wide_poses(300, 3)
    legs = gspfk.inverse_kinematics(geom, p.position_mm, p.rotation)
    kg = newton_kernel.KernelGeometry(geom)
    settings = np.array([1e-9, 50, 1e-8, 1e-3])
    codes, edges = set(), lean.box_edges(box, grown)
    for i in range(300):
        # started at the truth: no step, so det is the one at the answer, and the answer is the truth
        x, R = p.position_mm[i].numpy().copy(), p.rotation[i].numpy().copy()
        code, err, it, det = lean.solve_lean(kg, legs[i].numpy().copy(), x, R, settings, edges, check_start=True)
        codes.add(code)
        assert code & lean.CONVERGED and it == 0 and err < 1e-9
        assert bool(code & lean.IN_BOX) == box.contains_one(x, R)
        assert bool(code & lean.NEAR) == grown.contains_one(x, R)
        want = float(branch.scaled_abs_det(geom, p.position_mm[i : i + 1], p.rotation[i : i + 1]))
        assert math.isclose(det, want, rel_tol=1e-9)
    # the sample has poses inside, just outside and far outside (else the test proves little)
    assert {lean.CONVERGED | lean.IN_BOX | lean.NEAR, lean.CONVERGED | lean.NEAR, lean.CONVERGED} <= codes


def test_the_kernel_refuses_what_the_python_checks_refuse():
    geom = gspfk.GSPGeometry.paper()
    kg = newton_kernel.KernelGeometry(geom.to(dtype=torch.float64))
    home = geom.home_leg_lengths_mm.double().numpy()
    settings, edges = np.array([1e-4, 50, 1e-8, 1e-3]), lean.box_edges(None, None)

    def code(legs, R=None, x=None):
        start = R is not None or x is not None
        R = np.eye(3) if R is None else np.array(R, dtype=float)
        x = np.zeros(3) if x is None else np.array(x, dtype=float)
        return lean.solve_lean(kg, np.array(legs, dtype=float), x, R, settings, edges, check_start=start)[0]

    assert code(home) == lean.CONVERGED
    for legs in ([*home[:5], math.nan], [*home[:5], -1.0], [*home[:5], 0.0], [*home[:5], math.inf]):
        assert code(legs) == lean.BAD_INPUT
    assert code(home, np.diag([1.0, 1.0, -1.0])) == lean.BAD_INPUT  # a reflection
    assert code(home, 1.01 * np.eye(3)) == lean.BAD_INPUT
    assert code(home, x=[0.0, math.nan, 0.0]) == lean.BAD_INPUT
    turn = euler_to_matrix(torch.tensor([0.1, -0.2, 0.3], dtype=torch.float64)).numpy()
    assert code(home, turn) == lean.CONVERGED
    assert code(home, turn + 2e-6) == lean.BAD_INPUT  # (the Python check's 1e-6)


def test_single_pose_solver_lean_path_equals_its_full_path():
    """Lean: the defaults (one compiled call); full: the same settings passed explicitly."""
    geom = gspfk.GSPGeometry.paper()
    solver = gspfk.SinglePoseSolver(geom)
    p = _wide_poses(120, 4, scale=1.2)
    legs = gspfk.inverse_kinematics(geom, p.position_mm, p.rotation).numpy()
    kinds = set()
    for i in range(120):
        for start in ((), (p.position_mm[i].numpy() + 0.3, p.rotation[i].numpy())):
            a = solver.solve(legs[i], *start)
            b = solver.solve(legs[i], *start, tol_mm=solver.tol_mm, max_iter=solver.max_iter)
            assert (a.converged, a.iterations, a.in_box, a.in_workspace, a.ambiguous, a.second_tries) == (
                b.converged, b.iterations, b.in_box, b.in_workspace, b.ambiguous, b.second_tries)  # fmt: skip
            np.testing.assert_allclose(a.position_mm, b.position_mm, rtol=0, atol=1e-12)
            np.testing.assert_allclose(a.rotation, b.rotation, rtol=0, atol=1e-14)
            kinds.add((a.in_workspace, a.second_tries))
    assert {(True, False), (False, False)} <= kinds  # inside; just outside and certain, kept


def test_the_twin_keeps_a_certain_answer_just_outside_as_the_batched_policy_does():
    geom = gspfk.GSPGeometry.paper()
    solver = gspfk.SinglePoseSolver(geom)
    p = _wide_poses(400, 5, scale=1.2)
    out = ~gspfk.TABLE1_BOX.contains(p.position_mm, p.rotation)
    legs = gspfk.inverse_kinematics(geom, p.position_mm[out], p.rotation[out])
    batched = gspfk.forward_kinematics(geom, legs)
    for i in range(len(legs)):
        s = solver.solve(legs[i].numpy())
        if not s.converged:  # (the twin never restarts; the batched solver's second tries may converge)
            continue
        assert bool(batched.converged[i])
        assert (s.in_workspace, s.ambiguous) == (bool(batched.in_workspace[i]), bool(batched.ambiguous[i]))
        if not bool(batched.second_tries[i]):  # the batched policy kept its answer: so does the twin
            assert not s.second_tries
            np.testing.assert_allclose(s.position_mm, batched.position_mm[i].numpy(), rtol=0, atol=1e-6)


def test_one_pose_forward_kinematics_takes_awkward_tensors():
    geom = gspfk.GSPGeometry.paper()
    p = gspfk.sample_poses(3, generator=torch.Generator().manual_seed(6))
    legs = gspfk.inverse_kinematics(geom, p.position_mm, p.rotation)
    strided = legs.t().contiguous().t()[1]  # a (6,) view with stride 3
    R_f = p.rotation[1].t().contiguous().t()  # the same rotation, column-major
    for leg_set, start in ((strided, "home"), (legs[1].float(), "home"), (legs[1], (p.position_mm[1] + 0.2, R_f))):
        sol = gspfk.forward_kinematics(geom, leg_set, start)
        assert bool(sol.converged) and sol.position_mm.dtype == leg_set.dtype
        torch.testing.assert_close(sol.position_mm.double(), p.position_mm[1], rtol=0, atol=1e-3)
    with pytest.raises(ValueError, match="orthonormal"):
        gspfk.forward_kinematics(geom, legs[1], (p.position_mm[1], 1.01 * p.rotation[1]))
    with pytest.raises(ValueError):
        gspfk.forward_kinematics(geom, torch.full((6,), math.nan, dtype=torch.float64))


def test_the_lean_path_follows_settings_changed_after_a_solve():
    geom = gspfk.GSPGeometry.paper()
    p = gspfk.sample_poses(1, generator=torch.Generator().manual_seed(8))
    legs = gspfk.inverse_kinematics(geom, p.position_mm, p.rotation)[0].numpy()
    solver = gspfk.SinglePoseSolver(geom)
    loose = solver.solve(legs)
    solver.tol_mm = 1e-10
    tight = solver.solve(legs)
    assert loose.residual_mm >= 1e-10 > tight.residual_mm and tight.iterations > loose.iterations
    assert loose.in_box and not loose.second_tries
    solver.box = gspfk.WorkspaceBox(1e-3, 1e-3)  # a box the pose lies far outside of
    assert not solver.solve(legs).in_box
    solver.box = None
    assert solver.solve(legs).in_box is None
