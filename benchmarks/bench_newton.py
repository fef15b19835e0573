"""Batched Newton-Raphson FK vs a per-pose Python loop of the same solver; single-pose latency.

    python benchmarks/bench_newton.py [--n 4000] [--n-loop 4000] [--tol 1e-4]

From the home pose, on Table 1 poses (seed 0), float64 on the CPU. The paper reports 18.3 s for
4000 poses with GCT-FKP initial values (Table 5) and 6.1-26.7 ms per pose (Table 4).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import torch  # noqa: E402
from _common import emit, machine, timeit  # noqa: E402

import gspfk  # noqa: E402


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--n-loop", type=int, default=4000, help="poses solved one by one in the loop")
    ap.add_argument("--tol", type=float, default=1e-4)
    ap.add_argument("--repeats", type=int, default=5)
    a = ap.parse_args(argv)
    geom = gspfk.GSPGeometry.paper()
    x, _, R = gspfk.sample_poses(a.n, generator=torch.Generator().manual_seed(0))
    legs = gspfk.inverse_kinematics(geom, x, R)
    res = {"benchmark": "newton", "n": a.n, "tol_mm": a.tol, "machine": machine()}
    rows = []
    for method in ("newton", "lm"):
        sol = gspfk.forward_kinematics(geom, legs, "home", tol=a.tol, method=method)
        t = timeit(lambda m=method: gspfk.forward_kinematics(geom, legs, "home", tol=a.tol, method=m), a.repeats)
        res[f"{method}_batch_s"] = t["median_s"]
        res[f"{method}_converged"] = float(sol.converged.double().mean())
        res[f"{method}_mean_iterations"] = float(sol.iterations.double().mean())
        rows.append(
            [f"{method}: batch of {a.n}", f"{t['median_s'] * 1e3:.1f} ms", f"{t['median_s'] / a.n * 1e6:.1f} us/pose"]
        )
    # The same solver called once per pose, as the paper's per-pose NR would be.
    n_loop = min(a.n_loop, a.n)
    t0 = time.perf_counter()
    for i in range(n_loop):
        gspfk.forward_kinematics(geom, legs[i], "home", tol=a.tol)
    loop_s = time.perf_counter() - t0
    res["loop_s"] = loop_s
    res["loop_poses"] = n_loop
    res["batching_gain_per_pose"] = (loop_s / n_loop) / (res["newton_batch_s"] / a.n)
    rows.append(
        [f"newton: python loop over {n_loop}", f"{loop_s * 1e3:.0f} ms", f"{loop_s / n_loop * 1e6:.1f} us/pose"]
    )
    # Single-pose latency (median of repeats), cold from home and warm from a nearby pose.
    singles, warms = [], []
    m = min(200, a.n)
    near = (x[:m] + 0.5, R[:m])
    for i in range(m):
        t = time.perf_counter()
        gspfk.forward_kinematics(geom, legs[i], "home", tol=a.tol)
        singles.append(time.perf_counter() - t)
        t = time.perf_counter()
        gspfk.forward_kinematics(geom, legs[i], (near[0][i], near[1][i]), tol=a.tol)
        warms.append(time.perf_counter() - t)
    solver = gspfk.SinglePoseSolver(geom, tol=a.tol)
    legs_np = legs.numpy()
    np_cold, np_warm = [], []
    for i in range(m):
        t = time.perf_counter()
        solver.solve(legs_np[i])
        np_cold.append(time.perf_counter() - t)
        t = time.perf_counter()
        solver.solve(legs_np[i], near[0][i].numpy(), near[1][i].numpy())
        np_warm.append(time.perf_counter() - t)
    res["single_pose_numpy_home_median_ms"] = statistics.median(np_cold) * 1e3
    res["single_pose_numpy_warm_median_ms"] = statistics.median(np_warm) * 1e3
    res["single_pose_home_median_ms"] = statistics.median(singles) * 1e3
    res["single_pose_warm_median_ms"] = statistics.median(warms) * 1e3
    rows.append([f"single pose from home (median of {m})", f"{res['single_pose_home_median_ms']:.3f} ms", ""])
    rows.append([f"single pose warm start (median of {m})", f"{res['single_pose_warm_median_ms']:.3f} ms", ""])
    rows.append(["SinglePoseSolver (numpy) from home", f"{res['single_pose_numpy_home_median_ms']:.3f} ms", ""])
    rows.append(["SinglePoseSolver (numpy) warm start", f"{res['single_pose_numpy_warm_median_ms']:.3f} ms", ""])
    rows.append(["batching gain per pose", f"{res['batching_gain_per_pose']:.0f}x", ""])
    emit(res, rows, ["what", "time", "per pose"])


if __name__ == "__main__":
    main()
