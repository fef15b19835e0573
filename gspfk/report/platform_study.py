"""The "one network, any platform" study as a record: what ``python -m benchmarks.bench_platforms``
measured, shipped inside the package (``gspfk/records/platforms.json``) so that the course can show
it without the repository's ``benchmarks/`` folder.

The study trains three networks conditioned on the platform (:mod:`gspfk.nn.conditioned`,
``gct-fkp-any``, ``mlp-any``, ``resmlp-any``, ~496k parameters each) for the same wall time, three
seeds each, on 2,000 calibration-regime and 2,000 design-regime platforms, and tests them on 50
unseen platforms of each regime. Keys of the record: ``budget_s``, ``calibration`` (seconds per
step of each model, and the steps that makes), ``recipe``, ``rows`` (one per run: ``model``,
``seed``, ``steps``, ``metrics`` and ``hybrid`` per regime, ``history``), ``summary`` (per model and
regime, :func:`gspfk.report.ablations.mean_interval` of each metric), ``comparisons`` (graph vs each MLP:
Welch and paired intervals and a verdict), ``baselines`` (the one-platform model applied blindly,
Newton from home) and ``targets``.
"""

from __future__ import annotations

import json
from pathlib import Path

__all__ = ["RECORD_PATH", "load_record", "plot_platform_study", "record_markdown"]

RECORD_PATH = Path(__file__).resolve().parents[1] / "records" / "platforms.json"
MODELS = ("gct-fkp-any", "mlp-any", "resmlp-any")


def load_record(path=None) -> dict:
    """The platform study's record (default: the copy shipped in the package, ``RECORD_PATH``)."""
    path = Path(path) if path is not None else RECORD_PATH
    if not path.is_file():
        raise FileNotFoundError(f"no platform study record at {path}; run `python -m benchmarks.bench_platforms`")
    return json.loads(path.read_text())


def _cell(iv: dict, digits: int) -> str:
    return f"{iv['mean']:.{digits}f} ± {iv['half_width']:.{digits}f}"


def record_markdown(record: dict | None = None) -> str:
    """The record as markdown: per model and regime the net-only medians and accuracies (mean ± 95%
    t half-width over seeds) and the hybrid's outcome, the baselines, and the graph-vs-MLP verdicts."""
    record = record if record is not None else load_record()
    lines = [
        f"Made by `{record['command']}`: {record['budget_s']:g} s of training each "
        f"({record['calibration']['threads']} thread), unseen platforms. Mean ± 95% t half-width over seeds.",
        "",
        "| model | regime | seeds | steps | trans Md mm | < 1 mm % | rot Md deg | < 1 deg % "
        "| hybrid exact / flagged / neither |",
        "|---|---|---|---|---|---|---|---|---|",
    ]  # fmt: skip
    for m, per in record["summary"].items():
        mine = [r for r in record["rows"] if r["model"] == m]
        for regime, s in per.items():
            h = [r["hybrid"][regime] for r in mine]
            hyb = " / ".join(f"{sum(x[k] for x in h):,}" for k in ("exact", "flagged_ambiguous", "neither"))
            lines.append(
                f"| {m} | {regime} | {s['trans_median_mm']['n']} | {mine[0]['steps']:,} | "
                f"{_cell(s['trans_median_mm'], 3)} | {_cell(s['trans_acc_1mm'], 1)} | "
                f"{_cell(s['rot_median_deg'], 3)} | {_cell(s['rot_acc_1deg'], 1)} | {hyb} |"
            )
    b = record["baselines"]
    lines += ["", "| baseline | regime | trans Md mm | rot Md deg | exact % |", "|---|---|---|---|---|"]
    for regime in record["targets"]:
        nb, nh = b.get(f"{regime}_nominal_blind"), b.get(f"{regime}_newton_home")
        if nb:
            lines.append(f"| one-platform `{b['nominal_model']}`, blind | {regime} | {nb['trans_median_mm']:.3f} | "
                         f"{nb['rot_median_deg']:.3f} | - |")  # fmt: skip
        if nh:
            lines.append(f"| Newton from home, true geometry | {regime} | - | - | {nh['exact_pct']:.2f} |")
    lines += ["", "| graph vs | regime | metric | difference, 95% Welch | paired by seed | verdict |",
              "|---|---|---|---|---|---|"]  # fmt: skip
    for c in record["comparisons"]:
        p = c["paired"]
        paired = f"[{p['lo']:+.4f}, {p['hi']:+.4f}]" if p else "-"
        lines.append(f"| {c['other']} | {c['regime']} | {c['metric']} | {c['diff']:+.4f} [{c['lo']:+.4f}, "
                     f"{c['hi']:+.4f}] | {paired} | {c['verdict']} |")  # fmt: skip
    return "\n".join(lines) + "\n"


def plot_platform_study(record: dict | None = None):
    """The validation curves of every run against training wall time, per regime and metric, with
    the targets and the one-platform model applied blindly; returns the matplotlib figure."""
    import matplotlib.pyplot as plt

    record = record if record is not None else load_record()
    regimes = list(record["targets"])
    fig, axes = plt.subplots(1, 2 * len(regimes), figsize=(4.2 * 2 * len(regimes), 3.8))
    for j, regime in enumerate(regimes):
        for k, (key, unit) in enumerate((("trans_median_mm", "mm"), ("rot_median_deg", "deg"))):
            ax = axes[2 * j + k]
            for i, m in enumerate(MODELS):
                for r in (r for r in record["rows"] if r["model"] == m):
                    h = r["history"]
                    ax.plot([x["wall_s"] for x in h], [x[f"{regime}_{key}"] for x in h], color=f"C{i}",
                            alpha=0.8, label=m if r["seed"] == 0 else None)  # fmt: skip
            target = record["targets"][regime][k]
            ax.axhline(target, color="k", ls=":", lw=1, label=f"target {target:g} {unit}")
            nb = record["baselines"].get(f"{regime}_nominal_blind")
            if nb:
                ax.axhline(nb[key], color="C3", ls="--", lw=1, label="one-platform model, blind")
            ax.set_yscale("log")
            ax.set_xlabel("training wall time (s)")
            ax.set_title(f"{regime}: validation {key.split('_')[0]} median ({unit})", fontsize=9)
            ax.grid(alpha=0.3, which="both")
    axes[0].legend(fontsize=7)
    fig.suptitle(f"Unseen platforms, ~496k parameters each, equal training time ({record['budget_s']:g} s a run)")
    fig.tight_layout()
    return fig
