"""The ablation study of Tables 6 and 7 at one equal budget, as a record: seed statistics and verdicts.

``python -m benchmarks.bench_ablations`` trains every Table 6 and Table 7 variant of GCT-FKP with
the current best recipe (Muon on the hidden matrices, AdamW on the rest, one-cycle to 2e-3,
clipping at 1, batch 512, beta = 50 in eq. (19)) for the *same number of optimiser steps*, several
seeds each, and evaluates every run on fresh Table 1 poses (seed 2024). A copy of its record ships
inside the package (``gspfk/records/ablations.json``); :func:`load_record` reads it, so the course
and ``gspfk reproduce`` can show it without the repository's ``benchmarks/`` folder.

The statistics are the textbook ones, written out so a lesson can rebuild them:

* :func:`t_quantile` – the Student-t quantile, by bisection on the CDF (the regularised
  incomplete beta function by its continued fraction; no SciPy);
* :func:`mean_interval` – the mean of ``n`` seeds and its t-interval
  ``mean +- t_{n-1} s / sqrt(n)`` (``s`` the sample standard deviation, ``s / sqrt(n)`` the
  standard error of the mean);
* :func:`welch_interval` – the interval of a difference of two means with Welch's standard error
  and Welch-Satterthwaite degrees of freedom (no equal-variance assumption);
* :func:`paired_interval` – the t-interval of the per-seed differences, for runs matched by seed:
  one seed fixes the batch order for every variant and, for variants that share layers, their
  initial weights (a Table 7 variant shares all but its last rotation layer with the full model),
  so the seed's luck largely cancels in the difference;
* :func:`verdict` – a paper's claim "A is better than B on metric m" against the record:
  ``"replicates"`` (the difference interval excludes 0 on the paper's side), ``"contradicted"``
  (it excludes 0 on the other side) or ``"cannot be told apart"`` (it contains 0).
"""

from __future__ import annotations

import json
import math
from pathlib import Path

__all__ = [
    "CLAIMS",
    "RECORD_PATH",
    "TABLE6_MODELS",
    "TABLE7_MODELS",
    "evaluate_claims",
    "load_record",
    "mean_interval",
    "paired_interval",
    "record_markdown",
    "summarize",
    "t_quantile",
    "verdict",
    "welch_interval",
]

RECORD_PATH = Path(__file__).resolve().parents[1] / "records" / "ablations.json"

#: The rows of Table 6 (the full model first) and Table 7 (9D is the full model, ``gct-fkp``).
TABLE6_MODELS = ("gct-fkp", "gct-fkp-no-chebgac", "gct-fkp-single-decoder")
TABLE7_MODELS = ("gct-fkp-euler", "gct-fkp-quaternion", "gct-fkp-6d", "gct-fkp", "gct-fkp-10d")

#: The paper's claims as ``(claim, better, worse, metric)``: "``better`` beats ``worse`` on
#: ``metric``" (lower is better for errors, higher for accuracies). Section 4.4(c)-(d): the full
#: model is best in Table 6 (ChebGAC and the dual decoder each help); 9D is best and Euler angles
#: worst in Table 7.
_MEDIANS = ("trans_median_mm", "rot_median_deg")
_ROT = "rot_median_deg"


def _short(name: str) -> str:
    return "9d" if name == "gct-fkp" else name.removeprefix("gct-fkp-")


CLAIMS = tuple(
    [(f"ChebGAC helps ({m})", "gct-fkp", "gct-fkp-no-chebgac", m) for m in _MEDIANS]
    + [(f"dual decoder helps ({m})", "gct-fkp", "gct-fkp-single-decoder", m) for m in _MEDIANS]
    + [(f"9D beats {_short(o)}", "gct-fkp", o, _ROT) for o in TABLE7_MODELS if o != "gct-fkp"]
    + [(f"Euler is worse than {_short(o)}", o, "gct-fkp-euler", _ROT)
       for o in TABLE7_MODELS if o not in ("gct-fkp-euler", "gct-fkp")]
)  # fmt: skip


def _betacf(a: float, b: float, x: float) -> float:
    """The continued fraction of the regularised incomplete beta function (modified Lentz)."""
    tiny = 1e-300
    c, d = 1.0, 1.0 - (a + b) * x / (a + 1)
    d = 1.0 / (d if abs(d) > tiny else tiny)
    h = d
    for m in range(1, 300):
        for num in (m * (b - m) * x / ((a + 2 * m - 1) * (a + 2 * m)),
                    -(a + m) * (a + b + m) * x / ((a + 2 * m) * (a + 2 * m + 1))):  # fmt: skip
            d = 1.0 + num * d
            d = 1.0 / (d if abs(d) > tiny else tiny)
            c = 1.0 + num / c
            c = c if abs(c) > tiny else tiny
            h *= d * c
        if abs(d * c - 1.0) < 1e-15:
            break
    return h


def _betainc(a: float, b: float, x: float) -> float:
    """I_x(a, b), the regularised incomplete beta function, for 0 <= x <= 1."""
    if x <= 0.0 or x >= 1.0:
        return max(0.0, min(1.0, x))
    log_front = math.lgamma(a + b) - math.lgamma(a) - math.lgamma(b) + a * math.log(x) + b * math.log1p(-x)
    if x < (a + 1) / (a + b + 2):
        return math.exp(log_front) * _betacf(a, b, x) / a
    return 1.0 - math.exp(log_front) * _betacf(b, a, 1.0 - x) / b


def _t_cdf(x: float, df: float) -> float:
    """P(T <= x) for x >= 0: 1 - I_{df / (df + x^2)}(df / 2, 1 / 2) / 2."""
    return 1.0 - 0.5 * _betainc(df / 2, 0.5, df / (df + x * x))


def t_quantile(p: float, df: float) -> float:
    """The ``p`` quantile of Student's t with ``df`` degrees of freedom (``p`` in (0.5, 1)).

    ``t_quantile(0.975, 2)`` is 4.303, ``t_quantile(0.975, 1e6)`` the normal 1.960 (to 1e-9 up to
    df = 1e6).
    """
    if not 0.5 < p < 1:
        raise ValueError(f"p must be in (0.5, 1), got {p}")
    if not df > 0:
        raise ValueError(f"df must be positive, got {df}")
    lo, hi = 0.0, 1.0
    while _t_cdf(hi, df) < p:  # heavy tails at df = 1: 0.975 lies at 12.7
        lo, hi = hi, 2 * hi
    for _ in range(64):
        mid = (lo + hi) / 2
        lo, hi = (mid, hi) if _t_cdf(mid, df) < p else (lo, mid)
    return (lo + hi) / 2


def mean_interval(values, level: float = 0.95) -> dict:
    """Mean of ``values`` (one per seed, ``n >= 2``) with its two-sided t-interval.

    Returns ``n``, ``mean``, ``std`` (sample, ``n - 1`` in the denominator), ``sem`` (``std /
    sqrt(n)``), ``half_width`` (``t_{(1+level)/2, n-1} * sem``), ``lo`` and ``hi``.
    """
    xs = [float(v) for v in values]
    n = len(xs)
    if n < 2:
        raise ValueError(f"an interval needs at least 2 values, got {n}")
    mean = sum(xs) / n
    std = math.sqrt(sum((x - mean) ** 2 for x in xs) / (n - 1))
    sem = std / math.sqrt(n)
    half = t_quantile((1 + level) / 2, n - 1) * sem
    return dict(n=n, mean=mean, std=std, sem=sem, half_width=half, lo=mean - half, hi=mean + half)


def welch_interval(a, b, level: float = 0.95) -> dict:
    """The interval of ``mean(a) - mean(b)`` with Welch's standard error and degrees of freedom.

    ``se = sqrt(s_a^2/n_a + s_b^2/n_b)``, ``df = se^4 / ((s_a^2/n_a)^2/(n_a-1) + (s_b^2/n_b)^2/(n_b-1))``.
    Returns ``diff``, ``se``, ``df``, ``lo``, ``hi``.
    """
    ia, ib = mean_interval(a, level), mean_interval(b, level)
    va, vb = ia["sem"] ** 2, ib["sem"] ** 2
    se = math.sqrt(va + vb)
    diff = ia["mean"] - ib["mean"]
    if se == 0:
        return dict(diff=diff, se=0.0, df=math.inf, lo=diff, hi=diff)
    df = (va + vb) ** 2 / (va**2 / (ia["n"] - 1) + vb**2 / (ib["n"] - 1))
    half = t_quantile((1 + level) / 2, df) * se
    return dict(diff=diff, se=se, df=df, lo=diff - half, hi=diff + half)


def paired_interval(a: dict, b: dict, level: float = 0.95) -> dict | None:
    """The t-interval of ``a[seed] - b[seed]`` over the seeds both dicts hold (``None`` with fewer
    than two): :func:`mean_interval` of the differences, keys ``diff`` (the mean), ``lo``, ``hi``,
    ``n``, ``sem``."""
    seeds = sorted(set(a) & set(b))
    if len(seeds) < 2:
        return None
    iv = mean_interval([a[s] - b[s] for s in seeds], level)
    return dict(diff=iv["mean"], lo=iv["lo"], hi=iv["hi"], n=iv["n"], sem=iv["sem"])


def _side(lo: float, hi: float, sign: float) -> str:
    lo, hi = sorted((sign * lo, sign * hi))
    if hi < 0:
        return "replicates"
    if lo > 0:
        return "contradicted"
    return "cannot be told apart"


def verdict(better, worse, lower_is_better: bool = True, level: float = 0.95) -> str:
    """A claim "``better`` beats ``worse``" (per-seed values of one metric) against the data.

    ``"replicates"`` where the Welch interval of ``mean(better) - mean(worse)`` lies wholly on the
    claimed side of 0, ``"contradicted"`` where it lies wholly on the other side, and ``"cannot be
    told apart"`` where it contains 0.
    """
    w = welch_interval(better, worse, level)
    return _side(w["lo"], w["hi"], 1.0 if lower_is_better else -1.0)


def summarize(rows: list[dict], keys, level: float = 0.95) -> dict:
    """``{model: {metric: mean_interval(...)}}`` over the rows (``{"model", "seed", "metrics"}``)
    of models with at least two seeds."""
    by_model: dict[str, list[dict]] = {}
    for r in rows:
        by_model.setdefault(r["model"], []).append(r)
    return {
        name: {k: mean_interval([r["metrics"][k] for r in rs], level) for k in keys}
        for name, rs in by_model.items()
        if len(rs) >= 2
    }


def evaluate_claims(rows: list[dict], claims=CLAIMS, level: float = 0.95) -> list[dict]:
    """Each claim of ``CLAIMS`` whose two models have >= 2 seeds: the Welch interval and its
    ``verdict`` (unpaired), whether the two means' own intervals overlap, and, where >= 2 seeds
    match, the paired interval and ``paired_verdict``."""
    out = []
    for claim, better, worse, metric in claims:
        a = {r["seed"]: r["metrics"][metric] for r in rows if r["model"] == better}
        b = {r["seed"]: r["metrics"][metric] for r in rows if r["model"] == worse}
        if len(a) < 2 or len(b) < 2:
            continue
        sign = -1.0 if "acc" in metric else 1.0
        w = welch_interval(list(a.values()), list(b.values()), level)
        ia, ib = mean_interval(a.values(), level), mean_interval(b.values(), level)
        overlap = ia["lo"] <= ib["hi"] and ib["lo"] <= ia["hi"]
        v = dict(claim=claim, better=better, worse=worse, metric=metric, diff=w["diff"], lo=w["lo"], hi=w["hi"],
                 df=w["df"], intervals_overlap=overlap, verdict=_side(w["lo"], w["hi"], sign))  # fmt: skip
        p = paired_interval(a, b, level)
        if p is not None:
            v.update(paired_n=p["n"], paired_lo=p["lo"], paired_hi=p["hi"])
            v["paired_verdict"] = _side(p["lo"], p["hi"], sign)
        out.append(v)
    return out


def load_record(path=None) -> dict:
    """The ablation record (default: the copy shipped in the package, ``RECORD_PATH``).

    Keys: ``budget`` (steps, epochs, batch size, poses), ``recipe``, ``rows`` (one per run:
    ``model``, ``seed``, ``metrics`` on fresh poses, ``steps``, ``train_wall_s``, ``history``),
    ``summary`` (:func:`summarize`), ``verdicts`` (:func:`evaluate_claims`) and ``paper``.
    """
    path = Path(path) if path is not None else RECORD_PATH
    if not path.is_file():
        raise FileNotFoundError(f"no ablation record at {path}; run `python -m benchmarks.bench_ablations`")
    return json.loads(path.read_text())


def _cell(iv: dict, digits: int) -> str:
    return f"{iv['mean']:.{digits}f} ± {iv['half_width']:.{digits}f}"


def record_markdown(record: dict | None = None) -> str:
    """The record as a markdown section (what ``gspfk reproduce`` prints beside its own short runs):
    per-variant means with 95% t half-widths, the paper's 800-epoch values, and the verdicts."""
    from ..paper import TABLE6, TABLE7  # the paper's rows; top layer, like this module

    record = record if record is not None else load_record()
    b, s = record["budget"], record["summary"]
    lines = [
        f"### The committed ablation study: {b['steps']} steps a run, {len(record['rows'])} runs",
        "",
        f"Made by `{record.get('command', 'python -m benchmarks.bench_ablations')}`: every variant with the "
        f"same recipe ({record.get('recipe_name', '')}) for {b['steps']} optimiser steps ({b['epochs']} epochs "
        f"of {b['n_train']:,} poses, batch {b['batch_size']}), evaluated on {record['test']['n']:,} fresh "
        f"poses (seed {record['test']['seed']}). Mean ± 95% t half-width over seeds.",
        "",
        "| variant | seeds | trans Md mm | < 1 mm % | rot Md deg | < 1 deg % | paper Md mm / deg |",
        "|---|---|---|---|---|---|---|",
    ]
    for name in dict.fromkeys(TABLE6_MODELS + TABLE7_MODELS):
        seeds = sum(r["model"] == name for r in record["rows"])
        paper = {**TABLE7.get(name, {}), **TABLE6.get(name, {})}
        trans = f"{paper['trans_median_mm']:.2f}" if "trans_median_mm" in paper else "-"
        if name not in s:
            lines.append(f"| {name} | {seeds} | - | - | - | - | {trans} / {paper['rot_median_deg']:.2f} |")
            continue
        m = s[name]
        lines.append(
            f"| {name} | {seeds} | {_cell(m['trans_median_mm'], 3)} | {_cell(m['trans_acc_1mm'], 1)} | "
            f"{_cell(m['rot_median_deg'], 3)} | {_cell(m['rot_acc_1deg'], 1)} | "
            f"{trans} / {paper['rot_median_deg']:.2f} |"
        )
    lines += [
        "",
        "| the paper's claim | metric | difference, 95% Welch interval | verdict | paired by seed | paired verdict |",
        "|---|---|---|---|---|---|",
    ]
    for v in record["verdicts"]:
        interval = f"{v['diff']:+.3f} [{v['lo']:+.3f}, {v['hi']:+.3f}]"
        paired = f"[{v['paired_lo']:+.3f}, {v['paired_hi']:+.3f}]" if "paired_lo" in v else "-"
        lines.append(
            f"| {v['claim']} | {v['metric']} | {interval} | {v['verdict']} | {paired} | "
            f"{v.get('paired_verdict', '-')} |"
        )
    if not record["verdicts"]:
        lines.append("| (no claim has two variants with two seeds or more yet) | | | | | |")
    return "\n".join(lines) + "\n"
