"""One network for any platform: does the graph help when the geometry varies? (issue 18)

    python -m benchmarks.bench_platforms [--budget-s 360] [--seeds 0 1 2] [--models ...] [--threads 1]
    python -m benchmarks.bench_platforms --report-only   # aggregate the finished runs, train nothing
    python -m benchmarks.bench_platforms --recount-shipped [NAME ...]  # the shipped models' hybrid counts, now

Three networks conditioned on the platform (:mod:`gspfk.nn.conditioned`), at equal parameters
(496k each) and equal wall time, with one head, loss and recipe (Muon + AdamW, one-cycle to 2e-3,
clipping at 1, batch 512): ``gct-fkp-any`` (the graph network, the real eq. (6) message and the
hinge coordinates at each vertex), ``mlp-any`` and ``resmlp-any`` (the 48 flat features). They train
on the platform splits of :class:`gspfk.platforms.data.PlatformSplitSpec` (seed 0): 2,000 platforms of
each regime (calibration: the paper's platform with N(0, 2 mm) on every hinge coordinate; design:
radii and height scaled 0.8-1.2 and 10 mm in-plane scatter), 64 Table 1 poses each, and are tested on
50 unseen platforms of each regime, 200 poses each.

Equal wall time: the budget ``--budget-s`` is turned into a number of steps per model from the
median time of a training step measured for all models in the same process, interleaved, on
``--threads`` threads (``calibration.json``, measured once and reused, so a rerun trains the same
steps). The runs themselves count steps, so what else the machine runs changes their wall time,
not their result; each record keeps its measured wall time too.

For every run: the net-only Table 3 metrics per regime, and the hybrid (``forward_kinematics(geom,
legs, init=model, tol_mm=1e-9)`` on each test platform): how many poses come back exact (1e-6 mm and
1e-6 deg from the truth), flagged ``ambiguous``, or neither. Once: the bias a user gets today (the
shipped one-platform ``best`` model applied blindly to these platforms) and Newton from home with the
true geometry.

Resumable: each finished (model, seed) writes ``benchmarks/results/platforms/MODEL-sSEED.json`` and is
skipped on a rerun; an unfinished run resumes from its checkpoint in ``--work-dir``. Writes
``benchmarks/results/platforms.json`` (rows with ``model`` and ``seed``, per-model means with 95%
t-intervals, the graph-vs-MLP comparisons) and its package copy ``gspfk/records/platforms.json``
(:mod:`gspfk.report.platform_study`), ``platforms.txt`` (the table, :func:`gspfk.report.platform_study.record_markdown`)
and ``platforms.png``.
"""

from __future__ import annotations

import argparse
import json
import statistics
import time
from pathlib import Path
from types import SimpleNamespace

import torch

from gspfk.data import atomic_write
from gspfk.learning.config import make_optimizer
from gspfk.learning.metrics import pose_errors, pose_metrics
from gspfk.learning.train_platforms import PlatformTrainConfig, evaluate_platforms, train_platforms
from gspfk.nn import build_model, count_parameters
from gspfk.platforms.data import load_or_make_platform_splits
from gspfk.report.ablations import mean_interval, paired_interval, welch_interval
from gspfk.report.platform_study import RECORD_PATH, plot_platform_study, record_markdown
from gspfk.settings import intra_op_threads
from gspfk.solver.fk import forward_kinematics
from gspfk.version import __version__

from ._common import RESULTS, machine

MODELS = ("gct-fkp-any", "mlp-any", "resmlp-any")
RECIPE = dict(batch_size=512, lr=2e-3, optimizer="muon", weight_decay=1e-5, grad_clip=1.0, eval_every=100)
RUNS_DIR = RESULTS / "platforms"
EXACT_MM, EXACT_DEG = 1e-6, 1e-6
KEYS = ("trans_median_mm", "trans_acc_1mm", "rot_median_deg", "rot_acc_1deg", "e_trans_mm")


def calibrate(models, threads: int, path: Path, splits) -> dict:
    """Median seconds per training step of each model (interleaved rounds, one process)."""
    if path.is_file():
        cal = json.loads(path.read_text())
        if set(models) <= set(cal["step_s"]) and cal["threads"] == threads:
            return cal
    tr = splits.train
    legs, hinges = tr.leg_lengths_mm[:512], tr.hinge_points_mm()[:512]
    target = SimpleNamespace(position_mm=tr.position_mm[:512].float(), rotation=tr.rotation[:512].float())
    nets = {}
    with intra_op_threads(threads):
        for m in models:
            net = build_model(m)
            net.fit_platform_scaling(legs, hinges, tr.position_mm[:512])
            nets[m] = (net, make_optimizer("muon", net, 1e-3), net.encode(legs, hinges))
        times = {m: [] for m in models}
        for _ in range(6):  # rounds: every model sees the same machine state
            for m, (net, opt, x) in nets.items():
                for _ in range(3):
                    t0 = time.perf_counter()
                    opt.zero_grad()
                    net.loss(net(x), target).backward()
                    opt.step()
                    times[m].append(time.perf_counter() - t0)
    cal = {
        "threads": threads,
        "step_s": {m: statistics.median(ts[3:]) for m, ts in times.items()},
        "machine": machine(),
        "measured": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
    }
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda p: p.write_text(json.dumps(cal, indent=1) + "\n"))
    return cal


def hybrid_counts(model, datasets: dict, max_platforms: int | None = None) -> dict:
    """Per regime: poses the hybrid returns exact, flagged ambiguous (and not exact), or neither (on
    the first ``max_platforms`` test platforms of each regime, default all)."""
    out = {}
    for regime, ds in datasets.items():
        exact = flagged = wrong = 0
        for i in range(min(len(ds.base_points_mm), max_platforms or len(ds.base_points_mm))):
            sel = ds.platform_index == i
            geom = ds.geometry(i)
            sol = forward_kinematics(geom, ds.leg_lengths_mm[sel], init=model, tol_mm=1e-9)
            e = pose_errors(sol.position_mm, sol.rotation, ds.position_mm[sel], ds.rotation[sel])
            ok = (e.euclid_mm < EXACT_MM) & (e.rot_deg < EXACT_DEG)
            amb = sol.ambiguous if sol.ambiguous is not None else torch.zeros_like(ok)
            exact += int(ok.sum())
            flagged += int((~ok & amb).sum())
            wrong += int((~ok & ~amb).sum())
        out[regime] = dict(exact=exact, flagged_ambiguous=flagged, neither=wrong, n=exact + flagged + wrong)
    return out


def baselines(splits) -> dict:
    """The nominal ``best`` model applied blindly, and Newton from home with the true geometry."""
    from gspfk.learning.weights import load_pretrained

    best = load_pretrained("best")
    out = {"nominal_model": best.pretrained_name}
    for regime, ds in splits.test.items():
        pos, rot = best.predict(ds.leg_lengths_mm)
        out[f"{regime}_nominal_blind"] = pose_metrics(pos, rot, ds.position_mm, ds.rotation)
        conv = exact = 0
        for i in range(len(ds.base_points_mm)):
            sel = ds.platform_index == i
            sol = forward_kinematics(ds.geometry(i), ds.leg_lengths_mm[sel], init="home", tol_mm=1e-9)
            e = pose_errors(sol.position_mm, sol.rotation, ds.position_mm[sel], ds.rotation[sel])
            conv += int(sol.converged.sum())
            exact += int(((e.euclid_mm < EXACT_MM) & (e.rot_deg < EXACT_DEG)).sum())
        n = len(ds.leg_lengths_mm)
        out[f"{regime}_newton_home"] = dict(converged_pct=100 * conv / n, exact_pct=100 * exact / n, n=n)
    return out


def run_one(model: str, seed: int, steps: int, budget_s: float, splits, work_dir: Path, threads: int) -> dict:
    path = RUNS_DIR / f"{model}-s{seed}.json"
    if path.is_file():
        return json.loads(path.read_text())
    config = PlatformTrainConfig(model=model, seed=seed, steps=steps, **RECIPE)
    result = train_platforms(config, work_dir / f"{model}-s{seed}-{steps}", progress=False, threads=threads)
    rec = {
        "model": model,
        "seed": seed,
        "steps": steps,
        "budget_s": budget_s,
        "params": count_parameters(result.model),
        "train_wall_s": result.history[-1]["wall_s"],
        "threads": threads,
        "metrics": evaluate_platforms(result.model, splits.test),
        "hybrid": hybrid_counts(result.model, splits.test),
        "history": result.history,
        "config": config.as_dict(),
        "gspfk_version": __version__,
        "machine": machine(),
    }
    RUNS_DIR.mkdir(parents=True, exist_ok=True)
    atomic_write(path, lambda p: p.write_text(json.dumps(rec, indent=1) + "\n"))
    return rec


def refresh_hybrid(splits, work_dir: Path) -> None:
    """Recompute the hybrid counts of every finished run from its checkpoint (after a solver fix)."""
    from gspfk.learning.checkpoint import read_checkpoint

    for path in sorted(RUNS_DIR.glob("*-s*.json")):
        rec = json.loads(path.read_text())
        ckpt = read_checkpoint(work_dir / f"{rec['model']}-s{rec['seed']}-{rec['steps']}" / "checkpoint.pt")
        model = build_model(rec["model"], **rec["config"]["model_kwargs"])
        model.load_state_dict(ckpt["state_dict"])
        rec["hybrid"] = hybrid_counts(model.eval(), splits.test)
        atomic_write(path, lambda p, rec=rec: p.write_text(json.dumps(rec, indent=1) + "\n"))
        print(path.name, rec["hybrid"], flush=True)


#: the shipped conditioned networks whose hybrid counts their metadata keeps (``platform_hybrid``)
SHIPPED = ("any-platform", "any-platform-calibration")


def recount_shipped(out: Path, max_platforms: int | None = None, names: tuple[str, ...] = SHIPPED) -> dict:
    """The hybrid counts of the shipped conditioned networks on their own test platforms, under the
    solver as it is now, beside the counts their metadata stored when they were made (a solver
    change that moves one shows here; ``max_platforms`` a regime for a quick run, then not compared)."""
    from gspfk.learning.weights import PRETRAINED, load_pretrained
    from gspfk.platforms.data import PlatformSplitSpec

    rec = {"benchmark": "bench_platforms --recount-shipped", "gspfk_version": __version__, "machine": machine()}
    for name in names:
        meta = PRETRAINED[name]
        split = {k: tuple(v) if isinstance(v, list) else v for k, v in meta["platform_splits"].items()}
        spec = PlatformSplitSpec(**split)
        t0 = time.perf_counter()
        now = hybrid_counts(load_pretrained(name), load_or_make_platform_splits(spec).test, max_platforms)
        same = None if max_platforms else now == meta["platform_hybrid"]
        rec[name] = dict(now=now, stored=meta["platform_hybrid"], same=same, wall_s=round(time.perf_counter() - t0, 1))
        print(name, rec[name], flush=True)
    atomic_write(out, lambda p: p.write_text(json.dumps(rec, indent=1) + "\n"))
    return rec


def compare(rows: list[dict], regimes) -> list[dict]:
    """Graph vs each MLP, per regime and metric: Welch and paired 95% intervals of the difference."""
    out = []
    for other in ("mlp-any", "resmlp-any"):
        for regime in regimes:
            for key in ("trans_median_mm", "rot_median_deg"):
                a = {r["seed"]: r["metrics"][regime][key] for r in rows if r["model"] == "gct-fkp-any"}
                b = {r["seed"]: r["metrics"][regime][key] for r in rows if r["model"] == other}
                if len(a) < 2 or len(b) < 2:
                    continue
                w = welch_interval(list(a.values()), list(b.values()))
                p = paired_interval(a, b)
                lo, hi = w["lo"], w["hi"]
                said = "graph better" if hi < 0 else "graph worse" if lo > 0 else "cannot be told apart"
                out.append(dict(graph="gct-fkp-any", other=other, regime=regime, metric=key, diff=w["diff"],
                                lo=lo, hi=hi, paired=p, verdict=said))  # fmt: skip
    return out


def aggregate(rows: list[dict], base: dict, cal: dict, budget_s: float, regimes) -> dict:
    summary = {}
    for m in MODELS:
        mine = [r for r in rows if r["model"] == m]
        if len(mine) >= 2:
            summary[m] = {
                regime: {k: mean_interval([r["metrics"][regime][k] for r in mine]) for k in KEYS} for regime in regimes
            }
    return {
        "benchmark": "platforms",
        "command": f"python -m benchmarks.bench_platforms --budget-s {budget_s:g}",
        "budget_s": budget_s,
        "calibration": cal,
        "recipe": RECIPE,
        "rows": rows,
        "summary": summary,
        "comparisons": compare(rows, regimes),
        "baselines": base,
        "targets": {"calibration": [0.05, 0.05], "design": [0.5, 0.5]},
        "machine": machine(),
    }


def plot(record: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig = plot_platform_study(record)
    atomic_write(path, lambda p: fig.savefig(p, dpi=110, format="png"))
    plt.close(fig)


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--budget-s", type=float, default=360.0, help="training wall time per run (default 360)")
    ap.add_argument("--seeds", type=int, nargs="+", default=[0, 1, 2])
    ap.add_argument("--models", nargs="+", default=list(MODELS), choices=MODELS)
    ap.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    ap.add_argument("--work-dir", default="runs/platforms", help="checkpoints of unfinished runs")
    ap.add_argument("--report-only", action="store_true", help="aggregate the finished runs, train nothing")
    ap.add_argument(
        "--refresh-hybrid", action="store_true", help="recompute every finished run's hybrid counts from its checkpoint"
    )
    ap.add_argument("--recount-shipped", nargs="*", choices=SHIPPED, default=None, metavar="NAME",
                    help="recount shipped models' hybrid (default: both), train nothing")  # fmt: skip
    ap.add_argument("--max-platforms", type=int, default=None, help="with --recount-shipped: test platforms a regime")
    ap.add_argument("--out-json", default=None, help="with --recount-shipped: where (default the record)")
    a = ap.parse_args(argv)
    if a.recount_shipped is not None:
        names = tuple(a.recount_shipped) or SHIPPED
        recount_shipped(Path(a.out_json or RESULTS / "platforms_recount.json"), a.max_platforms, names)
        return
    splits = load_or_make_platform_splits()
    regimes = list(splits.test)
    cal = calibrate(MODELS, a.threads, RUNS_DIR / "calibration.json", splits)
    steps = {m: max(int(a.budget_s / cal["step_s"][m]), 1) for m in MODELS}
    print("steps per run at equal wall time:", steps, flush=True)
    if not a.report_only:
        for seed in a.seeds:
            for m in a.models:
                t0 = time.perf_counter()
                rec = run_one(m, seed, steps[m], a.budget_s, splits, Path(a.work_dir), a.threads)
                med = {r: round(rec["metrics"][r]["trans_median_mm"], 4) for r in regimes}
                print(
                    f"{m} s{seed}: {rec['steps']} steps, medians {med} mm ({time.perf_counter() - t0:.0f} s)",
                    flush=True,
                )
    if a.refresh_hybrid:
        refresh_hybrid(splits, Path(a.work_dir))
    base_path = RUNS_DIR / "baselines.json"
    if base_path.is_file():
        base = json.loads(base_path.read_text())
    else:
        base = baselines(splits)
        atomic_write(base_path, lambda p: p.write_text(json.dumps(base, indent=1) + "\n"))
    rows = [json.loads(p.read_text()) for p in sorted(RUNS_DIR.glob("*-s*.json"))]
    rows.sort(key=lambda r: (MODELS.index(r["model"]), r["seed"]))
    record = aggregate(rows, base, cal, a.budget_s, regimes)
    for out in (RESULTS / "platforms.json", RECORD_PATH):  # the package copy: what the course reads
        out.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(out, lambda p: p.write_text(json.dumps(record, indent=1) + "\n"))
    text = record_markdown(record)  # (the table lesson 11 and the README show)
    atomic_write(RESULTS / "platforms.txt", lambda p: p.write_text(text))
    plot(record, RESULTS / "platforms.png")
    print(text)


if __name__ == "__main__":
    main()
