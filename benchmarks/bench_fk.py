"""Exact FK: the hybrid solver (learned initial value + Newton), the single-pose path, and the
batched solve beside a busy process.

    python -m benchmarks.bench_fk [--model NAME|PATH ...] [--n 4000] [--n-check 100000] [--only-outside]
                                  [--threshold-scale F] [--band B]
                                  [--pivot base|platform]

* hybrid: ``forward_kinematics(geom, legs, init=model, tol_mm=1e-9)`` for ``--n`` Table 1 poses,
  end to end (network + Newton + box and ambiguity checks), against the home start (also through
  the torch loop instead of the compiled Newton kernel); then the
  exactness check on ``--n-check`` fresh poses: every pose not flagged ambiguous within 1e-6 mm
  and 1e-6 deg of the truth, and how often the learned start lands on the true branch where the
  legs are ambiguous.
* single pose (this script owns single-pose latency): ``forward_kinematics`` for one set of legs
  (the one-pose shortcut, no gradient) from home and from a warm start 0.5 mm off the truth, the
  same through torch (``requires_grad``, the gradient path), and ``SinglePoseSolver.solve`` from
  home and from the warm start; 1e-4 mm, the default tolerance.
* outside: the cost of a pose just outside the Table 1 box (a box 20% larger, its poses outside
  Table 1's) against one inside it, and where each answer stands (exact, ambiguous, marked outside
  the workspace, silent); ``--only-outside`` runs this part alone; ``--threshold-scale F`` runs it
  again with the branch threshold times F (what a higher threshold costs, in the same process), and
  ``--band B`` with that local search band (``gspfk.solver.branch.LOCAL_SEARCH_BAND``; 1: none).
* yardstick: the default exact path against a plain Newton loop (``benchmarks/plain_newton.py``,
  numba ``prange``, no checks) on the same 4000 legs, quiet and busy: the cost of the checks.
* busy: the 4000-pose solve with 1 and 2 intra-op threads, through the compiled kernel
  (:mod:`gspfk.newton.kernel`) and through torch's tensor operations (``GSPFK_NO_NUMBA=1``), and
  the hybrid end to end, on a quiet machine and beside a process that keeps one core busy (the
  solve's ``threads=`` sets the count; its default policy, ``gspfk.solver.fk.SMALL_SOLVE_POSES``, is 1 thread).

Timings: median and min of ``--repeats`` calls (``torch.utils.benchmark.Timer``); single-pose
latencies are medians of ``time.perf_counter`` around single calls on 200 poses (below the
resolution where ``torch.utils.benchmark.Timer``'s per-call set-up is free).
"""

from __future__ import annotations

import argparse
import functools
import os
import statistics
import time

import torch

import gspfk
from gspfk.settings import intra_op_threads
from gspfk.solver import branch
from gspfk.solver.branch import branch_survey
from gspfk.solver.fk import SMALL_SOLVE_POSES

from ._common import (
    RESULTS,
    add_output_argument,
    emit,
    environment,
    just_outside_table1,
    machine,
    machine_condition,
    timeit,
    timeit_interleaved,
)
from .bench_heldout import scale_threshold

#: the learned starts measured by default: the fastest shipped network, and the most accurate one
DEFAULT_MODELS = ("resmlp-fast", "best")


def _model(name: str):
    if name in gspfk.PRETRAINED or name == "best":
        return gspfk.load_pretrained(name)
    return gspfk.load_model(name)


def _outside(geom, a, res: dict, rows: list) -> None:
    """The cost of a pose just outside the box against one inside it (issue 30), and where each
    answer stands: ``--n-outside`` poses of a box 20% larger than Table 1's (60 mm, 36 deg), those
    outside Table 1 kept (seed 11), beside as many Table 1 poses (seed 12); default FK, 1e-9 mm."""
    sets = {
        "inside": gspfk.sample_poses(a.n_outside, generator=torch.Generator().manual_seed(12)),
        "just_outside": just_outside_table1(a.n_outside),
    }
    band = branch.LOCAL_SEARCH_BAND
    # (suffix, label, threshold factor, local search band): the default, then what was asked beside it
    variants = [("", "", 1.0, band)]
    if a.threshold_scale != 1.0:
        variants.append((f"_threshold_x{a.threshold_scale:g}", f", threshold x{a.threshold_scale:g}", a.threshold_scale,
                         band))  # fmt: skip
    if a.band is not None:
        variants.append((f"_band_{a.band:g}", f", local search band {a.band:g}", 1.0, a.band))
    legs = {k: gspfk.inverse_kinematics(geom, p.position_mm, p.rotation) for k, p in sets.items()}
    state = [None]

    def solve(scale, b, legs):
        if state[0] != (scale, b):  # (the variant's threshold and band, set where it changes)
            scale_threshold(geom, gspfk.TABLE1_BOX, scale)
            branch.LOCAL_SEARCH_BAND, state[0] = b, (scale, b)
        return gspfk.forward_kinematics(geom, legs, tol_mm=1e-9)

    calls = {k + v[0]: functools.partial(solve, v[2], v[3], legs[k]) for v in variants for k in sets}
    size = {k + v[0]: len(legs[k]) for v in variants for k in sets}
    try:
        # in turns: inside and just outside, each variant, see the same phases of the machine
        times = timeit_interleaved(calls, repeats=a.repeats)
        cost = {k: t["median_s"] / size[k] * 1e6 for k, t in times.items()}
        for suffix, extra, scale, b in variants:
            for k, p in sets.items():
                sol = solve(scale, b, legs[k])
                _outside_row(k + suffix, f"{k.replace('_', ' ')} the Table 1 box{extra}", p, sol, times[k + suffix],
                             res, rows)  # fmt: skip
    finally:
        scale_threshold(geom, gspfk.TABLE1_BOX, 1.0)
        branch.LOCAL_SEARCH_BAND = band
    res["outside_cost_ratio"] = cost["just_outside"] / cost["inside"]
    pairs = _per_pose_ratios(times, size)
    res["outside_cost_ratio_per_round"] = {"median": statistics.median(pairs), "min": min(pairs), "max": max(pairs)}
    rows.append(["just outside / inside, per pose", f"{res['outside_cost_ratio']:.1f}x",
                 f"target <= 2x (issue 30); round by round {min(pairs):.1f}-{max(pairs):.1f}x, median "
                 f"{statistics.median(pairs):.1f}x (the two sets timed in turns)"])  # fmt: skip
    _one_pose_outside(geom, legs, res, rows)
    if not a.no_busy:  # (the default only, beside a process that keeps one core busy)
        with machine_condition("busy"):
            busy = timeit_interleaved({k: calls[k] for k in sets}, repeats=a.repeats)
        pairs = _per_pose_ratios(busy, size)
        ratio = busy["just_outside"]["median_s"] / busy["inside"]["median_s"] * size["inside"] / size["just_outside"]
        res["outside_cost_ratio_busy"] = ratio
        res["outside_busy_ms"] = {k: busy[k]["median_s"] * 1e3 for k in sets}
        ms = res["outside_busy_ms"]
        rows.append(["just outside / inside, per pose, beside a busy core", f"{ratio:.1f}x",
                     f"inside {ms['inside']:.1f} ms, just outside {ms['just_outside']:.1f} ms; rounds "
                     f"{min(pairs):.1f}-{max(pairs):.1f}x"])  # fmt: skip
    for suffix, extra, scale, b in variants[1:]:
        res["threshold_scale" if scale != 1.0 else "band"] = scale if scale != 1.0 else b
        ratio = cost["inside" + suffix] / cost["inside"]
        rows.append([f"inside{extra} / the default", f"{ratio:.2f}x", "in the box, the same process, in turns"])
        res["inside_cost_over_default" + suffix] = ratio


def _one_pose_outside(geom, legs: dict, res: dict, rows: list, m: int = 200) -> None:
    """One pose at a time, inside the box and just outside it: ``forward_kinematics`` (its one-pose
    shortcut) and ``SinglePoseSolver.solve``, pose by pose in turns; medians of ``m`` (a second pass
    after a warm-up)."""
    solver = gspfk.SinglePoseSolver(geom)
    paths = {"fk": lambda one: gspfk.forward_kinematics(geom, one), "solver": lambda one: solver.solve(one.numpy())}
    ts = {(k, p): [] for k in legs for p in paths}
    for _ in range(2):
        for v in ts.values():
            v.clear()
        for i in range(m):
            for k in legs:
                for p, fn in paths.items():
                    t0 = time.perf_counter()
                    fn(legs[k][i])
                    ts[(k, p)].append(time.perf_counter() - t0)
    for p, label in (("fk", "forward_kinematics, one pose"), ("solver", "SinglePoseSolver.solve")):
        inside, outside = (statistics.median(ts[(k, p)]) * 1e6 for k in ("inside", "just_outside"))
        res[f"one_pose_{p}_inside_us"], res[f"one_pose_{p}_just_outside_us"] = inside, outside
        rows.append([f"{label}, just outside / inside", f"{outside / inside:.1f}x",
                     f"{outside:.0f} us against {inside:.0f} us (medians of {m}, in turns)"])  # fmt: skip


def _per_pose_ratios(times: dict, size: dict) -> list[float]:
    """Round by round (:func:`timeit_interleaved`), just outside over inside, per pose."""
    per = size["inside"] / size["just_outside"]
    return [o / i * per for o, i in zip(times["just_outside"]["times_s"], times["inside"]["times_s"], strict=True)]


def _outside_row(name: str, label: str, p, sol, t: dict, res: dict, rows: list) -> None:
    """One row of :func:`_outside`: the poses ``p`` as solved (``sol``), timed (``t``) and classified."""
    exact = gspfk.success_mask(sol, p.position_mm, p.rotation, tol_mm=1e-6, tol_deg=1e-6).success
    stands = {
        "exact": int((exact & ~sol.ambiguous).sum()),
        "ambiguous": int(sol.ambiguous.sum()),
        "marked_outside_not_exact": int((~exact & ~sol.ambiguous & ~sol.in_workspace).sum()),
        "silent": int((~exact & ~sol.ambiguous & sol.in_workspace & sol.converged).sum()),
        "not_converged": int((~sol.converged).sum()),
        "second_tries": int(sol.second_tries.sum()),
    }
    n = len(p.position_mm)
    us = t["median_s"] / n * 1e6
    res[f"outside_{name}"] = {"n": n, "us_per_pose": us, "ms": t["median_s"] * 1e3, "min_ms": t["min_s"] * 1e3,
                              **stands}  # fmt: skip
    rows.append([f"{label}: {n} poses, 1e-9 mm", f"{t['median_s'] * 1e3:.1f} ms ({us:.1f} us/pose)",
                 ", ".join(f"{k} {v}" for k, v in stands.items())])  # fmt: skip


def _yardstick(geom, legs, a, cond: str, res: dict, rows: list, truth) -> None:
    """The default exact path against the plain Newton loop (``benchmarks.plain_newton``: numba
    ``prange`` over the cores, from home, no checks) on the same legs, 1e-9 mm (issue 30)."""
    from . import plain_newton

    legs_np = legs.numpy()
    x, R, _ = plain_newton.solve(geom, legs_np)  # (compile or load outside the timing; checked below)
    res["plain_loop_max_error_mm"] = float(abs(x - truth.position_mm.numpy()).max())
    res["plain_loop_max_error_rot"] = float(abs(R - truth.rotation.numpy()).max())
    t = timeit_interleaved({"plain": lambda: plain_newton.solve(geom, legs_np),
                            "default": lambda: gspfk.forward_kinematics(geom, legs, tol_mm=1e-9)},
                           repeats=max(a.repeats, 15))  # fmt: skip
    plain, default = t["plain"], t["default"]  # (in turns: the same phases of the machine)
    ratio = default["median_s"] / plain["median_s"]
    # (the fastest of the repeats too: the plain loop's thread start-up makes its median noisy)
    ratio_min = default["min_s"] / plain["min_s"]
    for name, t in (("plain_loop", plain), ("default_path", default)):
        res[f"{name}_{cond}_ms"], res[f"{name}_{cond}_min_ms"] = t["median_s"] * 1e3, t["min_s"] * 1e3
    res[f"default_over_plain_{cond}"], res[f"default_over_plain_min_{cond}"] = ratio, ratio_min
    rows.append([f"plain Newton loop (numba prange), {a.n} poses, {cond}",
                 f"{plain['median_s'] * 1e3:.1f} / {plain['min_s'] * 1e3:.1f} ms",
                 "benchmarks/plain_newton.py, 1e-9 mm, no checks (median / min)"])  # fmt: skip
    rows.append([f"default exact path, {a.n} poses, {cond}",
                 f"{default['median_s'] * 1e3:.1f} / {default['min_s'] * 1e3:.1f} ms",
                 f"{ratio:.2f}x / {ratio_min:.2f}x the plain loop (target <= 1.5x, issue 30)"])  # fmt: skip


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument(
        "--model",
        action="append",
        help="learned start: shipped weights name or checkpoint path; repeat for several "
        f"(default: {' and '.join(DEFAULT_MODELS)})",
    )
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--n-check", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--no-busy", action="store_true", help="skip the busy-process measurement")
    ap.add_argument("--n-outside", type=int, default=4000, help="poses just outside the box (0: skip)")
    ap.add_argument("--only-outside", action="store_true", help="only the in-box / just-outside comparison")
    ap.add_argument("--threshold-scale", type=float, default=1.0,
                    help="the outside comparison again, the branch threshold times this (1: not again)")  # fmt: skip
    ap.add_argument("--band", type=float, default=None,
                    help="the outside comparison again, this local search band (1: none, before stop 41)")  # fmt: skip
    ap.add_argument("--pivot", choices=("base", "platform"), default="base",
                    help="the paper's platform with its pivot at the base (default) or at the platform, whose "
                    "Table 1 box is another, far more ambiguous region (record fk_*_pivot_platform.json)")  # fmt: skip
    add_output_argument(ap, "fk")
    a = ap.parse_args(argv)
    geom = gspfk.GSPGeometry.paper(pivot=a.pivot)
    res = {"benchmark": "fk", "n": a.n, "machine": machine(), "small_solve_poses": SMALL_SOLVE_POSES,
           "pivot": a.pivot}  # fmt: skip
    rows = []
    suffix = "" if a.pivot == "base" else f"_pivot_{a.pivot}"
    if suffix and a.out_json == str(RESULTS / "fk.json"):
        a.out_json = str(RESULTS / f"fk{'_outside' if a.only_outside else ''}{suffix}.json")
    poses = gspfk.sample_poses(a.n, generator=torch.Generator().manual_seed(0))
    legs = gspfk.inverse_kinematics(geom, poses.position_mm, poses.rotation)

    if a.only_outside:  # (its own record: the full one stays benchmarks/results/fk.json)
        if a.out_json == str(RESULTS / "fk.json"):
            a.out_json = str(RESULTS / "fk_outside.json")
        _outside(geom, a, res, rows)
        emit(res, rows, ["what", "time", "note"], a.out_json)
        return

    # ---------------------------------------------------------------- single pose (first: before any
    # multi-threaded torch work, whose idle OpenMP threads keep spinning for a while)
    m = min(200, a.n)
    solver = gspfk.SinglePoseSolver(geom)
    # where pairs across the box's boundary raise the branch threshold (the platform pivot), the
    # switch that keeps the in-box one is measured beside the default
    survey = branch_survey(geom.to(dtype=torch.float64), gspfk.TABLE1_BOX)
    two_thresholds = survey.threshold(False) != survey.threshold(True)
    res["det_threshold"], res["det_threshold_box"] = survey.threshold(True), survey.threshold(False)
    solver_box = gspfk.SinglePoseSolver(geom, across_boundary=False)
    legs_np = legs.numpy()
    # warm starts: 0.5 mm off the truth in x, y and z
    near_x, near_R = poses.position_mm[:m] + 0.5, poses.rotation[:m]
    near_x_np, near_R_np = near_x.numpy(), near_R.numpy()
    fast, grad, twin, warm, twin_warm, twin_box = [], [], [], [], [], []
    # each path in its own loop (interleaved, the gradient call evicts the others' caches)
    for _ in range(2):  # the first pass warms up
        fast.clear(), grad.clear(), twin.clear(), warm.clear(), twin_warm.clear(), twin_box.clear()
        for i in range(m):
            t0 = time.perf_counter()
            gspfk.forward_kinematics(geom, legs[i])
            fast.append(time.perf_counter() - t0)
        for i in range(m):
            t0 = time.perf_counter()
            gspfk.forward_kinematics(geom, legs[i], (near_x[i], near_R[i]))
            warm.append(time.perf_counter() - t0)
        for i in range(m):
            t0 = time.perf_counter()
            solver.solve(legs_np[i])
            twin.append(time.perf_counter() - t0)
        for i in range(m):
            t0 = time.perf_counter()
            solver.solve(legs_np[i], near_x_np[i], near_R_np[i])
            twin_warm.append(time.perf_counter() - t0)
        for i in range(m if two_thresholds else 0):
            t0 = time.perf_counter()
            solver_box.solve(legs_np[i])
            twin_box.append(time.perf_counter() - t0)
        for i in range(m):
            lg = legs[i].clone().requires_grad_()
            t0 = time.perf_counter()
            gspfk.forward_kinematics(geom, lg)
            grad.append(time.perf_counter() - t0)
    for key, ts, label in (
        ("single_pose_us", fast, "forward_kinematics, one pose, no gradient"),
        ("single_pose_warm_us", warm, "the same, warm start 0.5 mm off"),
        ("single_pose_grad_us", grad, "forward_kinematics, one pose, requires_grad"),
        ("single_pose_numpy_us", twin, "SinglePoseSolver.solve"),
        ("single_pose_numpy_warm_us", twin_warm, "SinglePoseSolver.solve, warm start 0.5 mm off"),
        ("single_pose_numpy_in_box_threshold_us", twin_box, "SinglePoseSolver(across_boundary=False).solve"),
    ):
        if not ts:
            continue
        res[key] = statistics.median(ts) * 1e6
        rows.append([label, f"{res[key]:.0f} us (median of {m})", ""])

    # ---------------------------------------------------------------- hybrid
    inits = {"home": "home"}
    variants = {"home": {}}
    if two_thresholds:
        variants["home_in_box_threshold"] = {"across_boundary": False}
    for name in a.model or DEFAULT_MODELS:
        model = _model(name)
        if model is not None:
            model.predict(legs[:8])
            inits[getattr(model, "pretrained_name", name)] = model
    for name, init in inits.items():
        t = timeit(lambda i=init: gspfk.forward_kinematics(geom, legs, i, tol_mm=1e-9), repeats=a.repeats)
        sol = gspfk.forward_kinematics(geom, legs, init, tol_mm=1e-9)
        res[f"hybrid_{name}_ms"] = t["median_s"] * 1e3
        res[f"hybrid_{name}_min_ms"] = t["min_s"] * 1e3
        res[f"hybrid_{name}_iterations"] = float(sol.iterations.double().mean())
        ms = f"{t['median_s'] * 1e3:.1f} / {t['min_s'] * 1e3:.1f} ms"
        rows.append(
            [f"{name} + Newton to 1e-9 mm, {a.n} poses", ms, f"{sol.iterations.double().mean():.2f} iterations"]
        )
        if isinstance(init, str):
            continue
        # the network alone, on the one thread forward_kinematics gives it (SMALL_SOLVE_POSES)
        with intra_op_threads(1 if a.n <= SMALL_SOLVE_POSES else torch.get_num_threads()):
            t = timeit(lambda m=init: m.predict(legs), repeats=a.repeats)
        res[f"network_{name}_ms"] = t["median_s"] * 1e3
        rows.append([f"  of which the network ({name})", f"{t['median_s'] * 1e3:.1f} ms", ""])
    for name, kw in list(variants.items())[1:]:
        t = timeit(lambda kw=kw: gspfk.forward_kinematics(geom, legs, tol_mm=1e-9, **kw), repeats=a.repeats)
        res[f"hybrid_{name}_ms"], res[f"hybrid_{name}_min_ms"] = t["median_s"] * 1e3, t["min_s"] * 1e3
        rows.append([f"home + Newton to 1e-9 mm, {a.n} poses, across_boundary=False",
                     f"{t['median_s'] * 1e3:.1f} / {t['min_s'] * 1e3:.1f} ms", "the in-box threshold"])  # fmt: skip
    # the same home solve through torch's tensor operations instead of the compiled kernel
    with environment("GSPFK_NO_NUMBA", "1"):
        t = timeit(lambda: gspfk.forward_kinematics(geom, legs, tol_mm=1e-9), repeats=a.repeats)
    res["hybrid_home_torch_loop_ms"] = t["median_s"] * 1e3
    rows.append([f"home + Newton to 1e-9 mm, {a.n} poses, torch loop", f"{t['median_s'] * 1e3:.1f} ms",
                 "GSPFK_NO_NUMBA=1 (no compiled kernel)"])  # fmt: skip

    if a.n_check:
        check = gspfk.sample_poses(a.n_check, generator=torch.Generator().manual_seed(7))
        legs_c = gspfk.inverse_kinematics(geom, check.position_mm, check.rotation)
        runs = [(name, init, {}) for name, init in inits.items()]
        runs += [(name, "home", kw) for name, kw in list(variants.items())[1:]]
        for name, init, kw in runs:
            sol = gspfk.forward_kinematics(geom, legs_c, init, tol_mm=1e-9, **kw)
            exact = gspfk.success_mask(sol, check.position_mm, check.rotation, tol_mm=1e-6, tol_deg=1e-6).success
            bad = ~sol.ambiguous & ~exact
            amb = sol.ambiguous
            true_branch = gspfk.success_mask(sol, check.position_mm, check.rotation).success & amb
            res[f"check_{name}"] = {
                "n": a.n_check,
                "ambiguous": int(amb.sum()),
                "ambiguous_share": float(amb.double().mean()),
                "not_ambiguous_and_off_by_more_than_1e-6": int(bad.sum()),
                "ambiguous_on_true_branch": int(true_branch.sum()),
            }
            rows.append([f"{name}: {a.n_check} fresh poses", f"{int(bad.sum())} unflagged beyond 1e-6 mm/deg",
                         f"ambiguous {int(amb.sum())}, true branch there {int(true_branch.sum())}"])  # fmt: skip

    if a.n_outside:
        _outside(geom, a, res, rows)

    # ---------------------------------------------------------------- threads, quiet and busy
    def solve_with(threads, torch_loop):
        with environment("GSPFK_NO_NUMBA", "1" if torch_loop else os.environ.get("GSPFK_NO_NUMBA", "0")):
            # threads= overrides the solver's own policy (1 thread here) to measure both
            return timeit(lambda: gspfk.forward_kinematics(geom, legs, box=None, threads=threads), repeats=a.repeats)

    learned = next((k for k, v in inits.items() if not isinstance(v, str)), None)
    conditions = ["quiet"] if a.no_busy else ["quiet", "busy"]
    for cond in conditions:
        with machine_condition(cond):
            for torch_loop in (True, False):
                how = "torch loop" if torch_loop else "kernel"
                for threads in (1, 2):
                    t = solve_with(threads, torch_loop)
                    key = f"solve_{cond}_{threads}thread{'_torch_loop' if torch_loop else ''}_ms"
                    res[key] = t["median_s"] * 1e3
                    rows.append([f"home Newton ({how}), {a.n} poses, {cond}, {threads} thread(s)",
                                 f"{t['median_s'] * 1e3:.1f} ms", "box=None, tol 1e-4 mm"])  # fmt: skip
            _yardstick(geom, legs, a, cond, res, rows, poses)
            if learned is not None:
                m = inits[learned]
                t = timeit(lambda m=m: gspfk.forward_kinematics(geom, legs, m, tol_mm=1e-9), repeats=a.repeats)
                res[f"hybrid_{learned}_{cond}_ms"] = t["median_s"] * 1e3
                rows.append([f"{learned} + Newton to 1e-9 mm, {a.n} poses, {cond}", f"{t['median_s'] * 1e3:.1f} ms",
                             "end to end, the default thread policy"])  # fmt: skip
    emit(res, rows, ["what", "time", "note"], a.out_json)


if __name__ == "__main__":
    main()
