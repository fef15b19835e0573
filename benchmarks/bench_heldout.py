"""Exact FK on platforms it was not tuned on: is every converged, unflagged answer right? (issues 27, 30)

    python -m benchmarks.bench_heldout [--n 10000] [--n-paper 100000] [--n-outside 4000] [--seed 0] [--smoke]
                                       [--threshold-scale F] [--band B]

For each held-out platform (the paper's with its pivot at the platform, with 0.3x its height, with 3x
its radii, with non-planar hinges, Dietmaier's 40-real-mode platform, a small hexapod of 0.5 m, and
the shipped ``small-hexapod.toml``: its own asymmetric box and its stroke and joint limits) and the
paper's own, ``--n`` poses (``--n-paper`` for the paper) are drawn uniformly in a workspace box
scaled to the platform's size (:func:`platform_box`; the file's platform: rejection-sampled in its
box under its limits), and ``--n-outside`` more just outside it (uniform in the box widened 20% about
its centre, outside the box; within the file platform's limits), their legs computed by IK, and
``forward_kinematics(geom, legs, box=box, tol_mm=1e-10 * unit)`` solved from home. Every answer
falls in one class:

* ``exact``: converged, unflagged, within 1e-6 mm and 1e-6 deg of the truth;
* ``flagged``: ``ambiguous`` (another solution with the same legs lies in the workspace);
* ``not_converged``;
* ``outside``: converged, unflagged, not the truth, and marked outside the workspace
  (``in_workspace`` False: no branch is promised there);
* ``silent``: converged, unflagged, in the workspace and wrong. The target is 0.

Every platform runs twice: in millimetres and in metres (hinge points, legs, box and tolerances
times 1e-3), where the counts must agree (the flag is scale-free). ``second_tries`` counts the poses
that had second tries. No timing: the counts are the record. Writes ``benchmarks/results/heldout.json``
and ``heldout.txt``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import torch

import gspfk
from gspfk.geometry import GSPGeometry
from gspfk.platform import Platform, limit_margins
from gspfk.platforms import dietmaier_1998, load_platform, shipped_platforms
from gspfk.rotations import geodesic_angle
from gspfk.solver import branch
from gspfk.solver.branch import grown_box
from gspfk.workspace import TABLE1_BOX, WorkspaceBox

from ._common import RESULTS, add_output_argument, emit, plain_table, write_table

CLASSES = ("exact", "flagged", "not_converged", "outside", "silent")
#: The poses "just outside" come from the box grown by this fraction of its half-width on every
#: side (issue 30's box 20% larger; :func:`gspfk.solver.branch.grown_box`).
OUTSIDE_MARGIN = 0.2
#: each platform's own branch survey, before ``--threshold-scale`` (:func:`scale_threshold`)
_SURVEYS: dict = {}
#: the size of the paper's platform that the Table 1 box goes with (mean hinge-ring radius, mm)
_PAPER = GSPGeometry.paper()


def ring_size_mm(geom: GSPGeometry) -> float:
    """Mean distance of the hinge points from their ring's centroid, base and top together, mm."""
    b, t = geom.base_points_mm.double(), geom.top_points_mm.double()
    return float(torch.cat([(b - b.mean(0)).norm(dim=-1), (t - t.mean(0)).norm(dim=-1)]).mean())


def platform_box(geom: GSPGeometry, angle_range_deg: float = 30.0) -> WorkspaceBox:
    """The Table 1 box with its position range scaled by the platform's size against the paper's."""
    s = ring_size_mm(geom) / ring_size_mm(_PAPER)
    return WorkspaceBox(TABLE1_BOX.position_range_mm * s, angle_range_deg)


def small_hexapod() -> GSPGeometry:
    """A 0.5 m hexapod of one's own design: base ring 250 mm, top ring 150 mm, 300 mm high, hinge
    pairs 20 deg apart, rotating about the top ring's centre."""

    def ring(radius, centres_deg, half_deg, z):
        ang = [math.radians(c + s * half_deg) for c in centres_deg for s in (-1, 1)]
        return [[radius * math.cos(a), radius * math.sin(a), z] for a in ang]

    base = ring(250.0, (90.0, 210.0, 330.0), 10.0, 0.0)
    top = ring(150.0, (30.0, 150.0, 270.0), 10.0, 300.0)
    top = top[1:] + top[:1]  # pair each base hinge with the nearer top hinge of the next top pair
    return GSPGeometry(base, top, pivot_mm=[0.0, 0.0, 300.0])


def held_out_platforms() -> dict[str, tuple[GSPGeometry, WorkspaceBox]]:
    """``name -> (geometry, box)``: the paper's, then the held-out platforms (mm, float64)."""
    b, t = _PAPER.base_points_mm.clone(), _PAPER.top_points_mm.clone()
    low = GSPGeometry(b, torch.cat([t[:, :2], 0.3 * t[:, 2:]], 1))
    wide = GSPGeometry(torch.cat([3 * b[:, :2], b[:, 2:]], 1), torch.cat([3 * t[:, :2], t[:, 2:]], 1))
    dz_base = torch.tensor([30.0, -30.0, 20.0, -40.0, 10.0, -20.0], dtype=torch.float64)
    dz_top = torch.tensor([-20.0, 25.0, -15.0, 30.0, -35.0, 15.0], dtype=torch.float64)
    bumpy = GSPGeometry(b + torch.nn.functional.pad(dz_base[:, None], (2, 0)),
                        t + torch.nn.functional.pad(dz_top[:, None], (2, 0)))  # fmt: skip
    dietmaier, _ = dietmaier_1998()
    small = small_hexapod()
    plats = {"paper": _PAPER, "paper-platform-pivot": GSPGeometry.paper(pivot="platform"), "height-0.3x": low,
             "radius-3x": wide, "non-planar": bumpy, "dietmaier-1998": dietmaier, "small-hexapod": small}  # fmt: skip
    out = {k: (g, TABLE1_BOX if k.startswith("paper") else platform_box(g)) for k, g in plats.items()}
    own = load_platform(shipped_platforms()["small-hexapod"])  # (its own box, stroke and joint limits)
    out["small-hexapod-file"] = (own, own.workspace)
    return out


def in_metres(geom, box: WorkspaceBox):
    """The same platform and box with every length times 1e-3 (angles unchanged); a Platform's
    stroke limits too (joint limits are angles)."""
    if isinstance(geom, Platform):
        g, _ = in_metres(geom.geometry, box)
        lim = geom.limits
        scale = {k: None if getattr(lim, k) is None else tuple(1e-3 * v for v in getattr(lim, k))
                 for k in ("leg_min_mm", "leg_max_mm")}  # fmt: skip
        lim = dataclasses.replace(lim, **scale)
        ws = WorkspaceBox.from_bounds({k: [v * (1e-3 if k.endswith("_mm") else 1.0) for v in lohi]
                                       for k, lohi in box.as_dict().items()})  # fmt: skip
        return Platform(geom.name, g, ws, lim), ws
    g = GSPGeometry(geom.base_points_mm * 1e-3, geom.top_points_mm * 1e-3, geom.pivot_mm * 1e-3)
    return g, WorkspaceBox(box.position_range_mm * 1e-3, box.angle_range_deg)


def classify(sol, x_true, R_true, box: WorkspaceBox, unit: float = 1.0) -> dict:
    """Counts of :data:`CLASSES` (and ``second_tries``) for a solve of poses ``x_true``, ``R_true``;
    ``unit`` is the length of a millimetre in the geometry's units. Also the silent poses' indices."""
    err = torch.linalg.norm(sol.position_mm - x_true, dim=-1) / unit
    ang = torch.rad2deg(geodesic_angle(sol.rotation, R_true))
    exact = (err < 1e-6) & (ang < 1e-6)
    inside = getattr(sol, "in_workspace", None)
    if inside is None:  # (before issue 27: no such field; the box test it stands for)
        inside = box.contains(sol.position_mm, sol.rotation)
    conv, flag = sol.converged, sol.ambiguous
    wrong = conv & ~flag & ~exact
    masks = {
        "exact": conv & ~flag & exact,
        "flagged": conv & flag,
        "not_converged": ~conv,
        "outside": wrong & ~inside,
        "silent": wrong & inside,
    }
    out = {k: int(v.sum()) for k, v in masks.items()}
    tries = getattr(sol, "second_tries", None)
    out["second_tries"] = None if tries is None else int(tries.sum())
    out["silent_index"] = masks["silent"].nonzero().flatten().tolist()[:50]
    out["silent_err_mm"] = [round(float(e), 3) for e in err[masks["silent"]][:50]]
    return out


def outside_poses(geom, box: WorkspaceBox, n: int, seed: int):
    """``n`` poses uniform in ``box`` grown by :data:`OUTSIDE_MARGIN` but outside ``box`` (and, for a Platform, within
    its stroke and joint limits), seeded; ``(position_mm, rotation)``."""
    g = geom.geometry if isinstance(geom, Platform) else geom
    xs, Rs, gen = [], [], torch.Generator().manual_seed(seed)
    while sum(len(x) for x in xs) < n:
        p = gspfk.sample_poses(8 * n, generator=gen, box=grown_box(box, OUTSIDE_MARGIN))
        keep = ~box.contains(p.position_mm, p.rotation)
        if isinstance(geom, Platform):
            keep &= limit_margins(geom.limits, g, p.position_mm, p.rotation).feasible
        xs.append(p.position_mm[keep])
        Rs.append(p.rotation[keep])
    return torch.cat(xs)[:n], torch.cat(Rs)[:n]


def scale_threshold(geom, box: WorkspaceBox, factor: float) -> None:
    """Make the process's branch survey of ``geom`` and ``box`` answer with its thresholds times
    ``factor`` (``--threshold-scale``: what a higher threshold would buy, and cost, measured)."""
    g = (geom.geometry if isinstance(geom, Platform) else geom).to(dtype=torch.float64)
    key = branch.cache_key(g, box)
    s = _SURVEYS.setdefault(key, branch.branch_survey(g, box))  # (the survey's own, scaled once per call)
    branch._CACHE[key] = s._replace(det_threshold=factor * s.det_threshold,
                                    det_threshold_box=factor * s.det_threshold_box)  # fmt: skip


def run_platform(geom: GSPGeometry, box: WorkspaceBox, n: int, seed: int, *, metres: bool = False,
                 outside: bool = False, threshold_scale: float = 1.0) -> dict:  # fmt: skip
    """Sample, IK, solve from home, classify (see the module docstring); ``outside``: poses just
    outside the box (:func:`outside_poses`); ``threshold_scale``: :func:`scale_threshold`."""
    if outside:
        pos, rot = outside_poses(geom, box, n, seed)
    elif isinstance(geom, Platform):  # its own box, uniform in the part its limits allow
        p = gspfk.make_dataset(geom, n, seed)
        pos, rot = p.position_mm, p.rotation
    else:
        gen = torch.Generator().manual_seed(seed)
        p = gspfk.sample_poses(n, generator=gen, position_range_mm=box.position_range_mm,
                               angle_range_deg=box.angle_range_deg)  # fmt: skip
        pos, rot = p.position_mm, p.rotation
    unit = 1.0
    if metres:
        geom, box = in_metres(geom, box)
        unit = 1e-3
    x = pos * unit
    scale_threshold(geom, box, threshold_scale)
    legs = gspfk.inverse_kinematics(geom.geometry if isinstance(geom, Platform) else geom, x, rot)
    sol = gspfk.forward_kinematics(geom, legs, box=box, tol_mm=1e-10 * unit)
    return classify(sol, x, rot, box, unit)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=10_000, help="poses per held-out platform")
    ap.add_argument("--n-paper", type=int, default=100_000, help="Table 1 poses on the paper's platform")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--smoke", action="store_true", help="200 poses each (a quick check that it runs)")
    ap.add_argument("--platforms", nargs="*", default=None, help="a subset of the platforms, by name")
    ap.add_argument("--no-metres", action="store_true", help="skip the runs in metres")
    ap.add_argument("--n-outside", type=int, default=4000, help="poses just outside each box (0: none)")
    ap.add_argument("--threshold-scale", type=float, default=1.0,
                    help="every platform's branch threshold times this (1: the survey's own)")  # fmt: skip
    ap.add_argument("--band", type=float, default=None,
                    help="the local search band (branch.LOCAL_SEARCH_BAND; 1: none, as before stop 41)")  # fmt: skip
    ap.add_argument("--out-txt", default=str(RESULTS / "heldout.txt"), help="the table as text ('-': none)")
    add_output_argument(ap, "heldout")
    args = ap.parse_args(argv)
    torch.set_num_threads(1)
    if args.band is not None:  # (this process only)
        branch.LOCAL_SEARCH_BAND = args.band
    n, n_paper = (200, 200) if args.smoke else (args.n, args.n_paper)
    rows, records = [], []
    header = ["platform", "poses", "units", "n", *CLASSES, "second_tries"]
    n_out = 200 if args.smoke else args.n_outside
    for name, (geom, box) in held_out_platforms().items():
        if args.platforms and name not in args.platforms:
            continue
        for where in ("in box", "just outside") if n_out else ("in box",):
            for metres in (False,) if args.no_metres else (False, True):
                m = n_out if where != "in box" else n_paper if name == "paper" else n
                rec = {"platform": name, "poses": where, "units": "m" if metres else "mm", "n": m, "seed": args.seed,
                       "box": box.as_dict()}  # fmt: skip
                rec["threshold_scale"], rec["band"] = args.threshold_scale, branch.LOCAL_SEARCH_BAND
                rec.update(run_platform(geom, box, m, args.seed, metres=metres, outside=where != "in box",
                                        threshold_scale=args.threshold_scale))  # fmt: skip
                records.append(rec)
                rows.append([name, where, rec["units"], m] + [rec[k] for k in CLASSES] + [rec["second_tries"]])
                print(plain_table(rows[-1:], header), flush=True)
    result = {"benchmark": "heldout", "gspfk": gspfk.__version__, "outside_factor": 1 + OUTSIDE_MARGIN,
              "records": records}  # fmt: skip
    emit(result, rows, header, args.out_json)
    write_table(rows, header, args.out_txt)


if __name__ == "__main__":
    main()
