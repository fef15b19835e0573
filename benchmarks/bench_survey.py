"""Does the branch survey's threshold cover the mode pairs a larger sample finds? (issue 30)

    python -m benchmarks.bench_survey [--n 20000] [--seed 5] [--platforms NAME ...] [--smoke]

``forward_kinematics`` decides the branch of an answer by the certified modes only where its scaled
``|det J|`` lies below the platform's threshold, which :func:`gspfk.solver.branch.branch_survey`
sets from :data:`gspfk.solver.branch.SURVEY_POSES` (256) leg sets of the box: three times the
largest ``|det J|`` at an in-box mode of a set with a second mode in the box (a pair *inside*) or
just outside it (a pair *across* the boundary, the second mode in the grown box), and at least a
quarter of the box's median. Here the same platforms as ``bench_heldout`` (the paper's and seven
held-out ones) get ``--n`` leg sets of their box (uniform, seeded), every real mode of each
(certified homotopy), and the same maxima from that larger sample, against the survey's threshold:

* ``inside_max_det``: the largest ``|det J|`` at an in-box mode of a set with two or more in the
  box; ``across_max_det``: at the in-box mode of a set with a second mode just outside;
  ``across_ring_max_det``: at that *just-outside* mode, the one an answer for a pose just outside
  the box sits on (the survey does not use it: an answer there is marked outside the workspace
  whatever the check says, and the check can only replace it by the in-box mode, flagged);
* ``uncovered_inside``: sets whose in-box modes of such a pair reach the threshold (an answer on
  one of them would keep its branch unchecked: silent if the truth is the other);
  ``uncovered_ring``: sets whose just-outside mode of a pair across reaches it (an answer there,
  marked outside, keeps its branch where the in-box mode was the truth).

Each margin is the threshold over the maximum (above 1: covered, by that factor). With ``--n 256
--seed 20270`` the sample is the survey's own, and its maxima are the survey's
(``tests/test_benchmarks.py``). No timing: the counts are the record. Writes
``benchmarks/results/survey.json`` and ``survey.txt``.
"""

from __future__ import annotations

import argparse

import torch

import gspfk
from gspfk.platform import Platform
from gspfk.solver.branch import SURVEY_POSES, branch_survey, mode_pairs

from ._common import RESULTS, add_output_argument, emit, plain_table, write_table
from .bench_heldout import held_out_platforms


def sample_pairs(g, box, n: int, seed: int) -> dict:
    """The maxima and counts of the module docstring for ``n`` leg sets of ``box``
    (:func:`gspfk.solver.branch.mode_pairs`, the survey's own sampling)."""
    p = mode_pairs(g, box, n, seed)
    thr = branch_survey(g, box).det_threshold
    high = p.det >= thr
    return {
        "n_sets": n,
        "n_uncertified": int((~p.modes.complete).sum()),
        "n_inside_pairs": p.n_sets(p.pair_inside),
        "n_across_pairs": p.n_sets(p.across_inside),
        "inside_max_det": p.max_det(p.pair_inside),
        "across_max_det": p.max_det(p.across_inside),
        "across_ring_max_det": p.max_det(p.across_outside),
        "uncovered_inside": p.n_sets((p.pair_inside | p.across_inside) & high),
        "uncovered_ring": p.n_sets(p.across_outside & high),
    }


def _margin(threshold: float, top: float) -> float | None:
    return None if top == 0.0 else threshold / top


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=20_000, help="leg sets per platform")
    ap.add_argument("--seed", type=int, default=5, help="their seed (20270: the survey's own)")
    ap.add_argument("--platforms", nargs="*", default=None, help="a subset of bench_heldout's platforms, by name")
    ap.add_argument("--smoke", action="store_true", help="200 leg sets of the paper's platform")
    ap.add_argument("--out-txt", default=str(RESULTS / "survey.txt"), help="the table as text ('-': none)")
    add_output_argument(ap, "survey")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    n = 200 if a.smoke else a.n
    names = ["paper"] if a.smoke and not a.platforms else a.platforms
    header = ["platform", "threshold", "inside max", "across max", "across ring max", "margin inside",
              "margin across", "margin ring", "uncovered inside", "uncovered ring", "pairs in/across"]  # fmt: skip
    rows, records = [], []
    for name, (geom, box) in held_out_platforms().items():
        if names and name not in names:
            continue
        g = (geom.geometry if isinstance(geom, Platform) else geom).to(dtype=torch.float64)
        survey = branch_survey(g, box)
        rec = {"platform": name, "box": box.as_dict(), "seed": a.seed, "survey": survey._asdict(),
               **sample_pairs(g, box, n, a.seed)}  # fmt: skip
        rec["margin_inside"] = _margin(survey.det_threshold, rec["inside_max_det"])
        rec["margin_across"] = _margin(survey.det_threshold, rec["across_max_det"])
        rec["margin_ring"] = _margin(survey.det_threshold, rec["across_ring_max_det"])
        records.append(rec)

        def f(v):
            return "-" if v is None else f"{v:.2f}"

        rows.append([name, f"{survey.det_threshold:.3f}", f"{rec['inside_max_det']:.3f}",
                     f"{rec['across_max_det']:.3f}",
                     f"{rec['across_ring_max_det']:.3f}", f(rec["margin_inside"]), f(rec["margin_across"]),
                     f(rec["margin_ring"]), rec["uncovered_inside"], rec["uncovered_ring"],
                     f"{rec['n_inside_pairs']}/{rec['n_across_pairs']} of {n}"])  # fmt: skip
        print(plain_table(rows[-1:], header), flush=True)
    result = {"benchmark": "survey", "gspfk": gspfk.__version__, "n": n, "seed": a.seed,
              "survey_poses": SURVEY_POSES,
              "records": records}  # fmt: skip
    emit(result, rows, header, a.out_json)
    write_table(rows, header, a.out_txt)


if __name__ == "__main__":
    main()
