"""Every assembly mode, certified: parameter homotopy against the random search.

    python -m benchmarks.bench_modes [--n-batch 1000] [--n-single 50] [--n-certify 10000]

On Table 1 leg sets of the paper's platform (seed 0), float64 on the CPU, numba's default threads:

* one leg set: median wall time of ``assembly_modes(geom, legs[i])`` over ``--n-single`` sets, end
  to end (homotopy, Newton polish, det J, box), and of the homotopy alone (``modes_solve.solve_all``);
* ``--n-batch`` leg sets in one batched call (median of ``--repeats``);
* the share of ``--n-certify`` Table 1 leg sets certified complete, the distribution of the number
  of real modes, and whether the true pose is always among them;
* Dietmaier's 40-real-mode platform (40 paths, no mirror halving) and a random general platform;
* the random search (``method="search"``, 2000 starts) on a few sets, for scale;
* the tracker's settings (issue 30): the batched homotopy and its certificates with the defaults
  beside the earlier steps ``h0=0.1, h_max=0.5`` and beside the corrector without its early stop
  (``extrapolate=False``), in the same process, on the Table 1 sets and on 300 leg sets of each of
  6 design-family platforms (seed 5; their poses seeds 0-5).

The first call in a process compiles the tracking kernel (or loads numba's cache) and builds the
platform's start system; it is timed separately and excluded from the rest.
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import statistics
import time
from pathlib import Path

import numpy as np
import torch

import gspfk
from gspfk.modes import homotopy as modes_solve
from gspfk.modes import track as modes_track
from gspfk.modes.assembly import assembly_modes
from gspfk.platforms import dietmaier_1998, sample_platforms

from ._common import RESULTS, add_output_argument, emit, machine, timeit

_dietmaier = dietmaier_1998  # Dietmaier (1998): 40 real modes (see gspfk.platforms)


def _median_single(fn, n):
    ts = []
    for i in range(n):
        t = time.perf_counter()
        fn(i)
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def _certify(geom, legs, x, R, chunk=2000):
    """Certified share, real-mode counts and the truth's presence over many leg sets (chunked)."""
    args = _hinges(geom)
    n_ok, n_real, worst = 0, [], 0.0
    for lo in range(0, legs.shape[0], chunk):
        r = modes_solve.solve_all(*args, legs[lo : lo + chunk].numpy())
        n_ok += int(r.complete.sum())
        n_real += r.real.sum(-1).tolist()
        d = np.linalg.norm(r.position_mm.real - x[lo : lo + chunk].numpy()[:, None], axis=-1)
        d[~r.real] = np.inf
        worst = max(worst, float(d.min(-1).max()))
    return n_ok, np.bincount(n_real).tolist(), worst


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--n-batch", type=int, default=1000)
    ap.add_argument("--n-single", type=int, default=50)
    ap.add_argument("--n-certify", type=int, default=10000)
    ap.add_argument("--n-search", type=int, default=3, help="leg sets the random search is timed on")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--note", default="", help="free text stored in the record (e.g. 'shared machine')")
    ap.add_argument("--out-txt", default=str(RESULTS / "modes_cpu2.txt"), help="the table as text ('-': none)")
    add_output_argument(ap, "modes")
    a = ap.parse_args(argv)
    geom = gspfk.GSPGeometry.paper()
    n_all = max(a.n_batch, a.n_single, a.n_certify)
    x, _, R = gspfk.sample_poses(n_all, generator=torch.Generator().manual_seed(0))
    legs = gspfk.inverse_kinematics(geom, x, R)
    res = {"benchmark": "modes", "machine": machine(), "note": a.note, "numba_threads": _threads()}
    t = time.perf_counter()
    first = assembly_modes(geom, legs[0])
    res["first_call_s"] = time.perf_counter() - t
    res["paper_platform_n_complex"] = first.n_complex
    rows = [["first call (compile or cache load + platform start)", f"{res['first_call_s']:.2f} s", ""]]
    args = _hinges(geom)
    one = _median_single(lambda i: assembly_modes(geom, legs[i]), a.n_single)
    hom = _median_single(lambda i: modes_solve.solve_all(*args, legs[i : i + 1].numpy()), a.n_single)
    res["one_set_ms"], res["one_set_homotopy_ms"] = one * 1e3, hom * 1e3
    rows.append([f"one leg set, assembly_modes (median of {a.n_single})", f"{one * 1e3:.2f} ms", "target <= 5 ms"])
    rows.append(["one leg set, homotopy alone", f"{hom * 1e3:.2f} ms", "14 paths (28 = 14 mirror pairs)"])
    batch = legs[: a.n_batch]
    tb = timeit(lambda: assembly_modes(geom, batch), a.repeats)["median_s"]
    th = timeit(lambda: modes_solve.solve_all(*args, batch.numpy()), a.repeats)["median_s"]
    res["batch_n"], res["batch_s"], res["batch_homotopy_s"] = a.n_batch, tb, th
    rows.append(
        [f"{a.n_batch} leg sets, one batched call", f"{tb:.3f} s", f"{tb / a.n_batch * 1e3:.2f} ms/set; target <= 2 s"]
    )
    rows.append([f"{a.n_batch} leg sets, homotopy alone", f"{th:.3f} s", ""])
    n_ok, hist, worst = _certify(geom, legs[: a.n_certify], x[: a.n_certify], R[: a.n_certify])
    res.update(certify_n=a.n_certify, certified=n_ok, certified_share=n_ok / a.n_certify)
    res.update(real_mode_histogram=hist, truth_worst_mm=worst)
    rows.append([f"certified complete, {a.n_certify} Table 1 leg sets", f"{100 * n_ok / a.n_certify:.3f} %",
                 f"{a.n_certify - n_ok} not; target >= 99.9 %"])  # fmt: skip
    rows.append(["real modes per set (count: sets)", ", ".join(f"{k}: {v}" for k, v in enumerate(hist) if v), ""])
    rows.append(["truth among the real modes, worst distance", f"{worst:.1e} mm", ""])
    dg, dl = _dietmaier()
    m = assembly_modes(dg, dl)
    td = timeit(lambda: assembly_modes(dg, dl), a.repeats)["median_s"]
    res.update(dietmaier_real_modes=len(m), dietmaier_complete=m.complete, dietmaier_ms=td * 1e3)
    rows.append(
        ["Dietmaier's platform: real modes, certified", f"{len(m)}, {m.complete}", f"{td * 1e3:.2f} ms (40 paths)"]
    )
    ts = _median_single(lambda i: assembly_modes(geom, legs[i], method="search"), a.n_search)
    res["search_one_set_s"] = ts
    rows.append([f"random search, one leg set (median of {a.n_search})", f"{ts:.3f} s", "2000 starts, uncertified"])
    _steps(geom, batch, a, res, rows)
    emit(res, rows, ["what", "result", "note"], a.out_json)
    if a.out_txt and a.out_txt != "-":
        lines = [f"{r[0]:<56} {r[1]:<14} {r[2]}" for r in rows]
        Path(a.out_txt).write_text(
            f"bench_modes ({res['machine']['cpu']}, {res['machine']['cores']} cores; {a.note})\n"
            + "\n".join(lines)
            + "\n"
        )


def _hinges(g) -> tuple:
    """``(base, top - pivot, pivot)`` hinge points as NumPy arrays: the homotopy's platform arguments."""
    return g.base_points_mm.numpy(), (g.top_points_mm - g.pivot_mm).numpy(), g.pivot_mm.numpy()


@contextlib.contextmanager
def _tracker_steps(**settings):
    """The homotopy's tracker with other settings (``h0``, ``h_max``, ``extrapolate``), inside the block."""
    default = modes_solve.track
    modes_solve.track = functools.partial(modes_track.track, **settings)
    try:
        yield
    finally:
        modes_solve.track = default


def _steps(geom, batch, a, res, rows) -> None:
    """The tracker's defaults beside the earlier steps (h0 0.1, h_max 0.5) and beside the corrector
    without its early stop: time and certificates."""
    args = _hinges(geom)
    design = sample_platforms(6, "design", generator=torch.Generator().manual_seed(5)).platforms
    sets = []
    for i, g in enumerate(design):
        p = gspfk.sample_poses(300, generator=torch.Generator().manual_seed(i))
        g = g.to(dtype=torch.float64)
        sets.append((_hinges(g), gspfk.inverse_kinematics(g, p.position_mm, p.rotation).numpy()))
    variants = (
        ("earlier", lambda: _tracker_steps(h0=0.1, h_max=0.5)),
        ("no_early_stop", lambda: _tracker_steps(extrapolate=False)),
        ("default", contextlib.nullcontext),
    )
    for name, ctx in variants:
        with ctx():
            modes_solve._PLATFORMS.clear()  # each variant's own step 2 (timeit's warm-up call makes it)
            t = timeit(lambda: modes_solve.solve_all(*args, batch.numpy()), max(a.repeats, 5))
            ok = sum(int(modes_solve.solve_all(*h, legs).complete.sum()) for h, legs in sets)
        res[f"steps_{name}_batch_homotopy_s"], res[f"steps_{name}_design_certified"] = t["median_s"], ok
        rows.append([f"{len(batch)} sets, homotopy alone, {name.replace('_', ' ')}", f"{t['median_s']:.3f} s",
                     f"design-family sets certified: {ok} of {300 * len(sets)}"])  # fmt: skip
    res["steps_speedup"] = res["steps_earlier_batch_homotopy_s"] / res["steps_default_batch_homotopy_s"]
    res["early_stop_speedup"] = res["steps_no_early_stop_batch_homotopy_s"] / res["steps_default_batch_homotopy_s"]
    rows.append(["  the defaults' speed-up", f"{res['steps_speedup']:.2f}x", "h0 0.5, h_max 1.0 vs 0.1, 0.5"])
    rows.append(["  the corrector's early stop", f"{res['early_stop_speedup']:.2f}x", "extrapolate True vs False"])


def _threads() -> int:
    import numba

    return int(numba.get_num_threads())


if __name__ == "__main__":
    main()
