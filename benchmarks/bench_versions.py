"""This code against an earlier revision, timed in turns in one process: what a change bought.

    python -m benchmarks.bench_versions --base REV [--n 4000] [--repeats 31] [--cases default just_outside ...]

The earlier revision's package is taken out of git (``git archive REV gspfk``) into a temporary
folder and imported as ``gspfk_base`` beside this checkout's ``gspfk`` (the package imports itself
by relative imports), so that both run in one process and each case's two calls are timed in turns
(:func:`benchmarks._common.timeit_interleaved`): on this VM, whose speed drifts 2x within a minute,
two runs of one code in separate processes can differ more than two codes do. The cases, each on the
paper's platform, float64, from home, 1e-9 mm, the inputs drawn once (seeded) and handed to both:

* ``default``: ``forward_kinematics`` on ``--n`` Table 1 poses (seed 0), box, branch and ambiguity checks;
* ``just_outside``: the same on ``--n`` poses of a box 20% larger that lie outside Table 1's (seed 11);
* ``modes_one``: ``assembly_modes`` on 20 leg sets, one call each (a set's fixed cost);
* ``one_pose_outside``: ``forward_kinematics`` on 50 single poses just outside the box, one call each.

Before timing, the answers of the two codes are compared: the flags of each pose equal and the
poses within 1e-9 mm and 1e-9 rad (``agree`` in the record). Writes ``benchmarks/results/versions.json``
and ``versions_cpu2.txt``: ``ratio`` is this code's median over the base's (below 1: faster now).
"""

from __future__ import annotations

import argparse
import importlib
import subprocess
import sys
import tarfile
import tempfile
from pathlib import Path

import torch

import gspfk

from ._common import RESULTS, add_output_argument, emit, just_outside_table1, machine, timeit_interleaved, write_table

CASES = ("default", "just_outside", "modes_one", "one_pose_outside")
_FLAGS = ("converged", "ambiguous", "in_workspace", "second_tries")


def load_base(rev: str, folder: Path):
    """The package at git revision ``rev`` of this repository, imported as ``gspfk_base``."""
    repo = Path(__file__).resolve().parent.parent
    try:
        blob = subprocess.run(["git", "-C", str(repo), "archive", "--format=tar", rev, "gspfk"], check=True,
                              capture_output=True).stdout  # fmt: skip
    except (OSError, subprocess.CalledProcessError) as e:
        err = getattr(e, "stderr", b"") or b""
        raise SystemExit(f"bench_versions: cannot take gspfk at {rev!r} out of git: {err.decode().strip() or e}") from e
    tar = folder / "base.tar"
    tar.write_bytes(blob)
    with tarfile.open(tar) as t:
        t.extractall(folder, filter="data")
    (folder / "gspfk").rename(folder / "gspfk_base")
    sys.path.insert(0, str(folder))
    return importlib.import_module("gspfk_base")


def _inputs(n: int) -> dict:
    geom = gspfk.GSPGeometry.paper().to(dtype=torch.float64)
    inside = gspfk.sample_poses(n, generator=torch.Generator().manual_seed(0))
    outside = just_outside_table1(n)
    legs_in = gspfk.inverse_kinematics(geom, inside.position_mm, inside.rotation)
    legs_out = gspfk.inverse_kinematics(geom, outside.position_mm, outside.rotation)
    return {"default": legs_in, "just_outside": legs_out, "modes_one": legs_in[:20], "one_pose_outside": legs_out[:50]}


def _call(pkg, case: str, legs: torch.Tensor):
    geom = pkg.GSPGeometry.paper().to(dtype=torch.float64)
    if case in ("default", "just_outside"):
        return lambda: pkg.forward_kinematics(geom, legs, tol_mm=1e-9)
    if case == "modes_one":
        return lambda: [pkg.assembly_modes(geom, one) for one in legs]
    return lambda: [pkg.forward_kinematics(geom, one, tol_mm=1e-9) for one in legs]


def _agree(case: str, new, base) -> bool:
    """The two codes' answers: the same flags, poses within 1e-9 mm and 1e-9 rad."""
    if case == "modes_one":
        pairs = [(m.position_mm, b.position_mm) for m, b in zip(new, base, strict=True)]
        return all(a.shape == b.shape and (a.numel() == 0 or float((a - b).abs().max()) < 1e-9) for a, b in pairs)
    new, base = (s if isinstance(s, list) else [s] for s in (new, base))
    for a, b in zip(new, base, strict=True):
        if any(not torch.equal(torch.as_tensor(getattr(a, f)), torch.as_tensor(getattr(b, f))) for f in _FLAGS):
            return False
        if (
            float((a.position_mm - b.position_mm).abs().max()) > 1e-9
            or float((a.rotation - b.rotation).abs().max()) > 1e-9
        ):
            return False
    return True


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--base", required=True, help="the git revision to compare with (a commit, tag or branch)")
    ap.add_argument("--n", type=int, default=4000, help="poses of the batched cases")
    ap.add_argument("--repeats", type=int, default=31)
    ap.add_argument("--cases", nargs="+", choices=CASES, default=list(CASES))
    ap.add_argument("--out-txt", default=str(RESULTS / "versions_cpu2.txt"), help="the table as text ('-': none)")
    add_output_argument(ap, "versions")
    a = ap.parse_args(argv)
    rev = subprocess.run(["git", "-C", str(Path(__file__).resolve().parent.parent), "rev-parse", "--short", a.base],
                         capture_output=True, text=True).stdout.strip() or a.base  # fmt: skip
    res = {"benchmark": "versions", "base": a.base, "base_commit": rev, "n": a.n, "machine": machine(), "cases": {}}
    rows = []
    with tempfile.TemporaryDirectory(prefix="gspfk-base-") as tmp:
        base = load_base(a.base, Path(tmp))
        inputs = _inputs(a.n)
        for case in a.cases:
            fns = {"now": _call(gspfk, case, inputs[case]), "base": _call(base, case, inputs[case])}
            agree = _agree(case, fns["now"](), fns["base"]())  # (also the warm-up: compiles, caches)
            t = timeit_interleaved(fns, repeats=a.repeats)
            ms = {k: (v["median_s"] * 1e3, v["min_s"] * 1e3) for k, v in t.items()}
            ratio = ms["now"][0] / ms["base"][0]
            res["cases"][case] = {"now_ms": ms["now"][0], "base_ms": ms["base"][0], "now_min_ms": ms["now"][1],
                                  "base_min_ms": ms["base"][1], "ratio": ratio, "agree": agree}  # fmt: skip
            rows.append([case, *(f"{ms[k][0]:.2f} / {ms[k][1]:.2f} ms" for k in ("now", "base")), f"{ratio:.2f}x",
                         "yes" if agree else "NO"])  # fmt: skip
    header = ["case", "now (median / min)", f"base {rev} (median / min)", "now / base", "same answers"]
    write_table(rows, header, a.out_txt)
    emit(res, rows, header, a.out_json)


if __name__ == "__main__":
    main()
