"""The compiled Newton kernel (gspfk.newton.kernel) against the torch loop it replaces."""

import math

import pytest
import torch
from _compare import assert_same_converged, assert_same_stops

import gspfk
from gspfk.newton import kernel as newton_kernel
from gspfk.newton import lean, workers
from gspfk.newton.loop import newton_solve
from gspfk.rotations import euler_to_matrix

pytestmark = pytest.mark.skipif(not newton_kernel.AVAILABLE, reason="numba is not installed")

GEOM = gspfk.GSPGeometry.paper().to(dtype=torch.float64)


def _problem(n, seed, start):
    gen = torch.Generator().manual_seed(seed)
    poses = gspfk.sample_poses(n, generator=gen)
    legs = gspfk.inverse_kinematics(GEOM, poses.position_mm, poses.rotation)
    if start == "home":
        x, R = torch.zeros(n, 3, dtype=torch.float64), torch.eye(3, dtype=torch.float64).expand(n, 3, 3).clone()
    elif start == "near":  # a learned start: ~1 mm and ~0.5 deg off
        x = poses.position_mm + torch.randn(n, 3, generator=gen, dtype=torch.float64)
        R = euler_to_matrix(0.01 * torch.randn(n, 3, generator=gen, dtype=torch.float64)) @ poses.rotation
    else:  # anywhere in the box: some runs go to other assembly modes, some run off
        u = 2 * torch.rand(n, 6, generator=gen, dtype=torch.float64) - 1
        x, R = 300 * u[:, :3], euler_to_matrix(u[:, 3:] * math.radians(60))
    return legs, x, R


def _both(legs, x, R, **kw):
    kw = dict(tol_mm=1e-9, max_iter=50, return_det=True) | kw
    x0, R0 = x.clone(), R.clone()
    fast = newton_solve(GEOM, legs, x.clone(), R.clone(), **kw)
    assert torch.equal(x, x0) and torch.equal(R, R0)  # (the kernel copies its inputs)
    slow = newton_solve(GEOM, legs, x.clone(), R.clone(), kernel=False, **kw)
    return fast, slow


@pytest.mark.parametrize("start", ["home", "near"])
@pytest.mark.parametrize("det_min", [1e-8, 10.0])  # 10 > 8, Hadamard's bound: every step is the damped one
def test_kernel_equals_torch_loop(start, det_min):
    legs, x, R = _problem(3000, 1, start)
    (xf, Rf, ef, itf, df), (xs, Rs, es, its, ds) = _both(legs, x, R, det_min=det_min)
    # the same iterates within rounding, not bit for bit: on some CPUs one pose stops an iteration
    # early in one implementation, at a residual of 9.9999e-10 against the tolerance of 1e-9
    assert_same_converged(ef, es, 1e-9)
    assert (ef < 1e-9).float().mean() > (0.99 if det_min < 1 else 0.5)
    assert_same_stops(itf, its, ef, es, 1e-9)
    torch.testing.assert_close(xf, xs, rtol=0, atol=1e-8)
    torch.testing.assert_close(Rf, Rs, rtol=0, atol=1e-11)
    torch.testing.assert_close(df, ds, rtol=1e-9, atol=0, equal_nan=True)


def test_kernel_from_anywhere_matches_torch_loop():
    # Far starts meet ill-conditioned Jacobians, which amplify rounding, and the runs are chaotic
    # after that: compare one step pose by pose, and whole solves statistically.
    legs, x, R = _problem(2000, 2, "anywhere")
    (xf, *_), (xs, *_) = _both(legs, x, R, max_iter=1)
    assert ((xf - xs).abs().amax(-1) < 1e-6).float().mean() > 0.995
    (xf, Rf, ef, itf, df), (xs, Rs, es, its, ds) = _both(legs, x, R)
    assert torch.isfinite(xf).all() and torch.isfinite(Rf).all()
    share_f, share_s = (ef < 1e-9).double().mean(), (es < 1e-9).double().mean()
    assert 0.2 < share_f < 0.9 and abs(share_f - share_s) < 0.01
    assert abs(itf.double().mean() - its.double().mean()) < 0.5


@pytest.mark.parametrize("start", ["near", "anywhere"])
def test_the_kernel_levenberg_marquardt_equals_the_torch_loop(start):
    """method="lm" (the second tries) through the kernel: the torch loop's iterates. LM takes a step
    only where it lowers the residual, so runs from anywhere stay comparable pose by pose."""
    legs, x, R = _problem(600, 7, start)
    (xf, Rf, ef, itf, df), (xs, Rs, es, its, ds) = _both(legs, x, R, method="lm")
    assert torch.isnan(df).all() and torch.isnan(ds).all()
    assert_same_converged(ef, es, 1e-9)
    assert_same_stops(itf, its, ef, es, 1e-9)
    conv = (ef < 1e-9) & (es < 1e-9)
    assert conv.float().mean() > (0.99 if start == "near" else 0.2)
    torch.testing.assert_close(xf[conv], xs[conv], rtol=0, atol=1e-8)
    torch.testing.assert_close(Rf[conv], Rs[conv], rtol=0, atol=1e-11)
    if start == "anywhere":  # some runs stall (the damping grows past its cap): the same ones
        assert (~conv).any() and ((ef >= 1e-9) == (es >= 1e-9)).all()


def test_kernel_edge_cases():
    legs, x, R = _problem(4, 3, "home")
    # unreachable legs: finite iterates, not converged, never an exception
    far = torch.tensor([[100.0, 5000.0] * 3], dtype=torch.float64).expand(4, 6)  # (see test_fk)
    xf, Rf, ef, itf, df = newton_solve(GEOM, far, x, R, tol_mm=1e-6, max_iter=50, return_det=True)
    assert torch.isfinite(xf).all() and torch.isfinite(Rf).all() and (ef >= 1e-6).all()
    # no steps: the start, its residual, det NaN
    xf, Rf, ef, itf, df = newton_solve(GEOM, legs, x, R, tol_mm=1e-6, max_iter=0, return_det=True)
    assert torch.equal(xf, x) and (itf == 0).all() and torch.isnan(df).all()
    torch.testing.assert_close(ef, (GEOM.home_leg_lengths_mm - legs).abs().amax(-1).double())
    # an empty batch
    out = newton_solve(GEOM, legs[:0], x[:0], R[:0], tol_mm=1e-6, max_iter=5, return_det=True)
    assert [t.shape[0] for t in out] == [0] * 5


def test_forward_kinematics_with_and_without_kernel(monkeypatch):
    legs, _, _ = _problem(500, 4, "home")
    sol = gspfk.forward_kinematics(GEOM, legs, tol_mm=1e-9)
    monkeypatch.setenv("GSPFK_NO_NUMBA", "1")
    assert not newton_kernel.enabled()
    ref = gspfk.forward_kinematics(GEOM, legs, tol_mm=1e-9)
    for f in ("converged", "ambiguous"):
        assert torch.equal(getattr(sol, f), getattr(ref, f)), f
    assert_same_stops(sol.iterations, ref.iterations, sol.residual_mm, ref.residual_mm, 1e-9)
    torch.testing.assert_close(sol.position_mm, ref.position_mm, rtol=0, atol=1e-9)


def test_the_stop_comparison_can_fail():
    # A difference of iterations is excused only by a residual within rounding of the tolerance.
    it_a, it_b = torch.tensor([3, 4, 5]), torch.tensor([3, 5, 5])
    near, far = torch.tensor([1e-12, 0.99999e-9, 1e-12]), torch.tensor([1e-12, 0.2e-9, 1e-12])
    assert_same_stops(it_a, it_b, near, torch.zeros(3), 1e-9)
    with pytest.raises(AssertionError, match="different iterations"):
        assert_same_stops(it_a, it_b, far, torch.zeros(3), 1e-9)
    with pytest.raises(AssertionError, match="different iterations"):
        assert_same_stops(torch.tensor([3]), torch.tensor([6]), torch.tensor([0.99999e-9]), torch.zeros(1), 1e-9)
    with pytest.raises(AssertionError, match="converge in one run only"):
        assert_same_converged(torch.tensor([0.5e-9]), torch.tensor([2e-9]), 1e-9)


def test_a_slow_first_call_is_announced_once_and_a_fast_one_is_not(capsys):
    import time as _time

    from gspfk.newton.first_call import announced

    calls = []

    def slow(a, b):
        calls.append((a, b))
        _time.sleep(0.3 if len(calls) == 1 else 0.0)
        return a + b

    kernel = announced(slow, "a toy kernel", after_s=0.05)
    assert kernel(1, 2) == 3 and kernel(3, 4) == 7 and calls == [(1, 2), (3, 4)]
    err = capsys.readouterr().err
    assert err.count("gspfk: compiling a toy kernel with numba, once") == 1, err

    quick = announced(lambda: 5, "a cached kernel", after_s=0.5)
    assert quick() == 5
    _time.sleep(0.6)  # the timer would have fired by now had it not been cancelled
    assert capsys.readouterr().err == ""


def test_the_real_kernels_are_wrapped_with_the_notice():
    from gspfk.modes import track
    from gspfk.newton import kernel

    if not kernel.enabled():
        pytest.skip("numba is not installed or disabled")
    assert kernel._compiled().__wrapped__ is not None
    assert kernel._compiled_lean().__wrapped__ is not None  # (the one-pose kernel)
    assert track._compiled().__wrapped__ is not None


def test_the_kernel_split_over_threads_gives_the_same_bits_as_one_thread():
    if not newton_kernel.enabled():
        pytest.skip("numba is not installed or disabled")
    geom = gspfk.GSPGeometry.paper()
    p = gspfk.sample_poses(2 * workers.MIN_POSES_PER_WORKER + 7, generator=torch.Generator().manual_seed(5))
    legs = gspfk.inverse_kinematics(geom, p.position_mm, p.rotation)
    x0 = torch.zeros(len(legs), 3, dtype=torch.float64)
    R0 = torch.eye(3, dtype=torch.float64).expand(len(legs), 3, 3)
    with workers.workers_for(2):
        assert workers.kernel_workers(len(legs)) == 2 and workers.kernel_workers(100) == 1
        split = newton_kernel.newton_solve_kernel(geom, legs, x0, R0, tol_mm=1e-9, max_iter=50)
    with workers.workers_for(1):
        assert workers.kernel_workers(len(legs)) == 1
        one = newton_kernel.newton_solve_kernel(geom, legs, x0, R0, tol_mm=1e-9, max_iter=50)
    for a, b in zip(split, one, strict=True):
        assert torch.equal(a, b)
    assert workers._WORKERS.get() is None  # restored
    # forward_kinematics(threads=1) keeps the kernels on one thread too
    seen = []
    real = workers.kernel_workers

    def spy(n, *args):
        seen.append(real(n, *args))
        return seen[-1]

    import gspfk.newton.kernel as k

    k.kernel_workers, old = spy, k.kernel_workers
    try:
        gspfk.forward_kinematics(geom, legs, threads=1)
    finally:
        k.kernel_workers = old
    assert seen and max(seen) == 1


@pytest.mark.parametrize("n_workers", [1, 2, 3])
def test_run_chunks_runs_every_chunk_once_the_caller_among_the_threads(n_workers):
    import threading

    bounds = [0, 3, 4, 10, 11, 17, 30]
    seen, lock = [], threading.Lock()

    def run(lo, hi):
        with lock:
            seen.append((lo, hi, threading.get_ident()))

    workers.run_chunks(run, bounds, n_workers)
    assert sorted((lo, hi) for lo, hi, _ in seen) == list(zip(bounds[:-1], bounds[1:], strict=True))
    assert len({t for *_, t in seen}) <= n_workers
    if n_workers == 1:
        assert {t for *_, t in seen} == {threading.get_ident()}


def test_run_chunks_reraises_a_chunks_error_and_stops_handing_out_chunks():
    ran = []

    def run(lo, hi):
        ran.append(lo)
        if lo == 2:
            raise RuntimeError("chunk 2 failed")

    with pytest.raises(RuntimeError, match="chunk 2 failed"):
        workers.run_chunks(run, list(range(0, 40)), 1)
    assert ran == [0, 1, 2]
    with pytest.raises(RuntimeError, match="chunk 2 failed"):
        workers.run_chunks(run, list(range(0, 40)), 2)


def test_the_kernel_flags_are_the_box_tests_and_the_policy_gives_the_same_answers_with_or_without_them():
    from gspfk.solver import branch, policy

    big = gspfk.WorkspaceBox(1.3 * gspfk.TABLE1_BOX.position_range_mm, 1.3 * gspfk.TABLE1_BOX.angle_range_deg)
    p = gspfk.sample_poses(1500, generator=torch.Generator().manual_seed(9), box=big)
    legs = gspfk.inverse_kinematics(GEOM, p.position_mm, p.rotation)
    box, grown = gspfk.TABLE1_BOX, branch.grown_box(gspfk.TABLE1_BOX)
    home_x = torch.zeros(len(legs), 3, dtype=torch.float64)
    home_R = torch.eye(3, dtype=torch.float64).expand(len(legs), 3, 3).clone()
    x, R, err, it, det, flags = newton_kernel.newton_solve_kernel(
        GEOM, legs, home_x, home_R, tol_mm=1e-9, max_iter=50, edges=lean.box_edges(box, grown)
    )
    assert torch.equal((flags & newton_kernel.IN_BOX) != 0, box.contains(x, R))
    assert torch.equal((flags & newton_kernel.NEAR) != 0, grown.contains(x, R))
    assert torch.equal((flags & newton_kernel.CONVERGED) != 0, err < 1e-9)
    kinds = set(flags.tolist())
    assert {1 | 2 | 4, 1 | 4} <= kinds and any(not k & 4 for k in kinds)  # inside, just outside, far or failed
    runs = []
    for f in (flags, None):
        args = [t.clone() for t in (x, R, err, it, det)]
        runs.append(policy.apply_policy(GEOM, legs, *args, box, tol_mm=1e-9, max_iter=50, flags=f))
    for a, b in zip(*runs, strict=True):
        assert torch.equal(a, b)
