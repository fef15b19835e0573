"""``gspfk reproduce --out DIR``: the paper's Tables 3-7 and Figs. 6-8, ours beside theirs, in one report.

What each part uses (and every row of the report names it):

* **Table 3, Fig. 6, Fig. 7** – the shipped weights (:data:`gspfk.learning.weights.PRETRAINED`), evaluated on fresh
  Table 1 poses (:data:`gspfk.paper.TEST_SEED`, never a training seed); Fig. 7 comes from the shipped runs' own
  per-epoch logs, on a wall-time axis.
* **Tables 4 and 5, Fig. 8** – Newton-Raphson from each initialiser (home, ``torch.randn``, the
  shipped networks) at the paper's four precision levels, on fresh poses (:data:`gspfk.paper.NEWTON_SEED`).
* **Tables 6 and 7** – training is the point, so they are trained here: the full GCT-FKP, its two
  ablations and four rotation representations, each for the *same number of steps* with the same
  recipe; the full model and the ChebGAC ablation with two seeds, so seed noise is visible. On the
  default ``cpu`` preset these are short runs (each one's minutes are in the report): they rank, they
  do not reach the paper's accuracy.

Presets: ``cpu`` (default, minutes on 2 CPU cores), ``fast`` (tiny models, tests), ``paper`` (section 4.3,
:data:`gspfk.paper.SECTION_4_3`, for every ablation: a GPU job). The report's header gives its steps' time.

Resuming: every finished step is saved in ``DIR/steps/*.json`` and every training run checkpoints
each epoch in ``DIR/runs/``; the same command after an interrupt picks up where it stopped. A saved
step is reused only when its key matches: the preset, the package version, and the sha256 of the
shipped weights it used (or the run's training configuration); otherwise it runs again, and a
training run written by another version starts afresh. The report (``DIR/report.md``, ``report.html``,
``fig6.png``, ``fig7.png``, ``fig8.png``) is rewritten from the saved steps at the end of every run.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

from ..data import make_dataset
from ..files import atomic_write, read_json
from ..geometry import GSPGeometry
from ..learning.checkpoint import read_checkpoint
from ..learning.train import TrainConfig, steps_per_epoch, train
from ..learning.weights import ONE_PLATFORM_PRETRAINED, PRETRAINED, load_pretrained
from ..nn.base import count_parameters
from ..paper import (
    FIG8,
    NEWTON_SEED,
    SECTION_4_3,
    TABLE3,
    TABLE4,
    TABLE4_NR_CPU,
    TABLE6,
    TABLE7,
    TEST_SEED,
    newton_study,
    table3_row,
    table4_markdown,
    table5_markdown,
)
from ..settings import intra_op_threads, machine, pick_threads
from ..version import __version__
from .render import (
    ROTATION_KEYS,
    TRANSLATION_KEYS,
    ablation_markdown,
    committed_study_markdown,
    html_page,
    table3_markdown,
)

__all__ = [
    "ABLATIONS_RECORD",
    "REPRODUCE_PRESETS",
    "ReproducePreset",
    "ablation_record",
    "reproduce",
    "shipped_ablations",
    "step_key",
]


@dataclass(frozen=True)
class ReproducePreset:
    """Sizes of one ``gspfk reproduce`` run."""

    n_test: int  # Table 3 test poses
    n_newton: int  # Tables 4-5 / Fig. 8 poses
    train_preset: str  # the trainer preset of the Table 6-7 runs
    train_overrides: dict = field(default_factory=dict)
    n_ablation_test: int = 20_000
    seeds: tuple = (0, 1)


#: The presets of ``gspfk reproduce``: ``cpu`` (default), ``fast`` (tests) and ``paper`` (a GPU job).
REPRODUCE_PRESETS = {
    # short, equal-step runs, laptop recipe: 32k poses x 3 epochs at batch 512 (189 steps), < 1 min each; 9 runs
    "cpu": ReproducePreset(
        n_test=100_000,
        n_newton=4000,
        train_preset="laptop",
        train_overrides=dict(n_total=40_000, epochs=3, batch_size=512, beta=50.0, n_eval=2_000),
    ),
    "fast": ReproducePreset(n_test=2_000, n_newton=300, train_preset="fast", n_ablation_test=1_000),
    "paper": ReproducePreset(n_test=100_000, n_newton=100_000, train_preset="paper", n_ablation_test=100_000),
}

#: Table 6 rows and Table 7 rows: (registry name, seeds trained)
TABLE6_RUNS = {"gct-fkp": 2, "gct-fkp-no-chebgac": 2, "gct-fkp-single-decoder": 1}
TABLE7_RUNS = {"gct-fkp-euler": 1, "gct-fkp-quaternion": 1, "gct-fkp-6d": 1, "gct-fkp-10d": 1}
NEWTON_INITS = ("home", "randn", "mlp-1", "gct-fkp-small", "gct-fkp", "resmlp-fast", "resmlp")


# ---------------------------------------------------------------------------- steps
def _shipped_command(name: str) -> str:
    return f"gspfk.load_pretrained({name!r}) (made by `{PRETRAINED[name].get('command', '?')}`)"


def _step_table3(p: ReproducePreset, out: Path) -> dict:
    rows = {}
    for name in sorted(ONE_PLATFORM_PRETRAINED):  # Table 3 is the paper's platform's table
        t0 = time.perf_counter()
        m = table3_row(load_pretrained(name), n=p.n_test, seed=TEST_SEED)
        rows[name] = {
            "metrics": m,
            "command": _shipped_command(name),
            "eval_s": time.perf_counter() - t0,
            "train_wall_min": PRETRAINED[name].get("train_wall_s", 0) / 60,
        }
    return {"n": p.n_test, "seed": TEST_SEED, "rows": rows}


def _step_newton(p: ReproducePreset, out: Path) -> dict:
    geom = GSPGeometry.paper()
    test = make_dataset(geom, p.n_newton, seed=NEWTON_SEED)
    inits, params = {}, {}
    for name in NEWTON_INITS:
        if name in ("home", "randn"):
            inits[name], params[name] = name, None
        elif name in PRETRAINED:
            inits[name] = load_pretrained(name)
            params[name] = count_parameters(inits[name]) / 1e6
    rows = newton_study(geom, test.leg_lengths_mm, test.position_mm, test.rotation, inits)
    return {"n": p.n_newton, "seed": NEWTON_SEED, "rows": rows, "params_m": params}


def _run_config(p: ReproducePreset, name: str, seed: int) -> TrainConfig:
    return TrainConfig.preset(p.train_preset, model=name, seed=seed, **p.train_overrides)


def _written_by_this_version(run_dir: Path) -> bool:
    try:
        return read_checkpoint(run_dir / "checkpoint.pt").get("gspfk_version") == __version__
    except (OSError, ValueError):
        return False


def _step_ablation(p: ReproducePreset, out: Path, name: str, seed: int, progress: bool) -> dict:
    config = _run_config(p, name, seed)
    run_dir = out / "runs" / f"{name}-s{seed}"
    resume = _written_by_this_version(run_dir)  # another version's run starts afresh
    result = train(config, run_dir, resume=resume, progress=progress, cache_dir=out / "cache")
    n_train = config.n_train or config.dataset_spec().n_train
    return {
        "model": name,
        "seed": seed,
        "metrics": table3_row(result.model, n=p.n_ablation_test, seed=TEST_SEED),
        "train_wall_s": sum(r["epoch_s"] for r in result.history),
        "epochs": len(result.history),
        "steps": steps_per_epoch(n_train, config.batch_size) * len(result.history),
        "config": dict(vars(config)),
        "command": f"gspfk.report.reproduce(preset) run {name} seed {seed}",
    }


def step_key(preset: str, step: str) -> dict:
    """What a saved step must have been computed with to be reused: the preset, the package version,
    and the sha256 of each shipped model it evaluates (Table 3, the Newton study) or the training
    configuration of its run (``run_NAME_sSEED``)."""
    key = {"preset": preset, "gspfk_version": __version__}
    if step in ("table3", "newton"):
        names = sorted(ONE_PLATFORM_PRETRAINED) if step == "table3" else [n for n in NEWTON_INITS if n in PRETRAINED]
        key["weights_sha256"] = {n: PRETRAINED[n].get("sha256") for n in names}
    else:
        name, seed = step[len("run_") :].rsplit("_s", 1)
        key["train_config"] = _run_config(REPRODUCE_PRESETS[preset], name, int(seed)).as_dict()
    return json.loads(json.dumps(key))  # as it reads back from the step's JSON


#: The Table 6-7 runs of the committed ``gspfk reproduce --preset cpu`` report, inside the package so
#: that an installed gspfk (and lesson 07) has them; ``python -m tools.ship_ablations DIR`` refreshes
#: it from a finished report directory.
ABLATIONS_RECORD = Path(__file__).resolve().parents[1] / "records" / "ablations-cpu.json"


def ablation_record(out_dir) -> dict:
    """The Table 6-7 runs saved in a report directory: ``{"preset", "gspfk_version", "runs": {step:
    run}}``, each run as its step saved it (model, seed, metrics, steps, wall time, configuration)."""
    steps = Path(out_dir) / "steps"
    preset = read_json(steps / "preset.json", "the run's preset").get("preset")
    runs = {p.stem: json.loads(p.read_text()) for p in sorted(steps.glob("run_*.json"))}
    versions = {r.get("key", {}).get("gspfk_version") for r in runs.values()}
    return {"preset": preset, "gspfk_version": versions.pop() if len(versions) == 1 else None, "runs": runs}


def shipped_ablations() -> dict:
    """The record at :data:`ABLATIONS_RECORD` (as :func:`ablation_record` returns it)."""
    return json.loads(ABLATIONS_RECORD.read_text())


# ---------------------------------------------------------------------------- figures
def _save(fig, path: Path) -> Path:
    import matplotlib.pyplot as plt

    fig.tight_layout()
    atomic_write(path, lambda f: fig.savefig(f, dpi=110, format="png"))
    plt.close(fig)
    return path


def _fig6(out: Path, n_poses: int = 8) -> Path | None:
    """Fig. 6: ground truth against MLP-1 and GCT-FKP on test poses, errors magnified."""
    from ..viz.plots import plot_predicted_poses

    names = [n for n in ("mlp-1", "gct-fkp") if n in PRETRAINED]
    if not names:
        return None
    geom = GSPGeometry.paper()
    test = make_dataset(geom, n_poses, seed=TEST_SEED)
    preds = {n: load_pretrained(n).predict(test.leg_lengths_mm) for n in names}
    gain = 20.0
    fig = plot_predicted_poses(geom, test.position_mm, test.rotation, preds, gain=gain)
    fig.suptitle(
        f"Fig. 6: ground truth and predicted top platforms, prediction error magnified x{gain:g} (seed {TEST_SEED})"
    )
    return _save(fig, out / "fig6.png")


def _fig7(out: Path) -> Path | None:
    """Fig. 7: test accuracy during training (MLP-1 and GCT-FKP), on a wall-time axis."""
    from ..viz import plot_accuracy_during_training

    histories = {n: PRETRAINED[n]["history"] for n in ("mlp-1", "gct-fkp") if PRETRAINED.get(n, {}).get("history")}
    if not histories:
        return None
    fig = plot_accuracy_during_training(histories, TABLE3)
    fig.suptitle("Fig. 7: accuracy of the test errors during training (the shipped runs' logs)")
    return _save(fig, out / "fig7.png")


def _fig8(out: Path, newton: dict) -> Path:
    """Fig. 8: success rate and mean iterations of Newton-Raphson from each initialiser."""
    from ..viz.plots import plot_newton_study

    inits = {r["init"] for r in newton["rows"]}
    paper = {name: TABLE4[name]["success_pct"] for name in ("randn", "mlp-1", "gct-fkp") if name in inits}
    fig = plot_newton_study(newton["rows"], paper_success_pct=paper)
    fig.suptitle(
        f"Fig. 8: Newton-Raphson from each initial value, {newton['n']} poses, max {FIG8['max_iter']} iterations"
    )
    return _save(fig, out / "fig8.png")


# ---------------------------------------------------------------------------- report
def _report(out: Path, preset: str, p: ReproducePreset, steps: dict, figs: dict, wall_s: float) -> str:
    runs = [v for k, v in steps.items() if k.startswith("run_")]
    cfg = _run_config(p, "gct-fkp", 0)
    steps_n = runs[0]["steps"] if runs else 0
    mach = machine()
    total_s = sum(v.get("step_s", 0.0) for v in steps.values())
    toy = " (tiny models: a toy, for tests)" if p.train_preset == "fast" else ""
    md = [
        f"# GCT-FKP reproduced with gspfk {__version__}",
        "",
        f"Command: `gspfk reproduce --out {out} --preset {preset}`; the steps took {total_s / 60:.1f} min in "
        f"all, {wall_s / 60:.1f} min of it in the last run (a resumed run reuses finished steps). "
        f"Machine: {mach['cpu']}, {mach['cores']} cores, "
        f"torch {mach['torch']}{', GPU ' + mach['cuda'] if mach['cuda'] else ', no GPU'}.",
        "",
        "Metrics: translation = per-axis absolute error (Table 3), E-trans = mean Euclidean error (eq. 20), "
        "rotation = exact geodesic angle. Test poses are fresh Table 1 poses, never seen in training.",
        "",
        f"## Table 3: the shipped models on {steps['table3']['n']:,} fresh test poses (seed {TEST_SEED})",
        "",
        table3_markdown(steps["table3"]),
        "",
    ]
    if figs.get("fig6"):
        md += ["## Fig. 6: predicted poses", "", "![Fig. 6](fig6.png)", ""]
    if figs.get("fig7"):
        md += [
            "## Fig. 7: accuracy during training, on a time axis",
            "",
            "From the per-epoch logs of the shipped runs (`PRETRAINED[name]['history']`); the paper trained "
            f"{SECTION_4_3['epochs']} epochs on an {SECTION_4_3['gpu']}.",
            "",
            "![Fig. 7](fig7.png)",
            "",
        ]
    nw = steps["newton"]
    md += [
        f"## Table 4: initial values for Newton-Raphson ({nw['n']:,} poses, seed {NEWTON_SEED}, max "
        f"{FIG8['max_iter']} iterations)",
        "",
        "Network time: `predict` on all poses at once; NR: batched solve time divided by the number of poses. "
        f"The paper's NR ran pose by pose in Python on an {TABLE4_NR_CPU}, its networks on an {SECTION_4_3['gpu']}.",
        "",
        table4_markdown(nw["rows"], nw["params_m"]),
        "",
        "## Table 5: the methods end to end",
        "",
        table5_markdown(nw["rows"], nw["n"]),
        "",
        "## Fig. 8: Newton-Raphson from each initial value",
        "",
        "![Fig. 8](fig8.png)",
        "",
        "## Table 6: ablations at one equal budget",
        "",
        f"Every run: trainer preset `{p.train_preset}`{toy} with {p.train_overrides or 'its defaults'}: "
        f"{steps_n} optimiser steps of batch {cfg.batch_size}, the same for every row; evaluated on "
        f"{p.n_ablation_test:,} fresh poses (seed {TEST_SEED}). Compare a difference between rows with the "
        "seed spread of the rows trained twice.",
        "",
        ablation_markdown(runs, TABLE6, TRANSLATION_KEYS + ROTATION_KEYS, list(TABLE6_RUNS)),
        "",
        "## Table 7: rotation representations at the same budget",
        "",
        ablation_markdown(runs, TABLE7, ROTATION_KEYS, list(TABLE7_RUNS) + ["gct-fkp"]),
        "",
    ]
    md += committed_study_markdown()
    return "\n".join(md)


def _read_step(path: Path) -> dict | None:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):  # missing, or a file damaged by hand: the step runs again
        return None


def reproduce(out_dir, preset: str = "cpu", *, progress: bool = True, threads: int | None = None, log=print) -> Path:
    """Run (or resume) every step and write ``out_dir/report.md`` and ``report.html``.

    Args:
        out_dir: output directory (created; holds the steps, runs, figures and report).
        preset: ``"cpu"`` (default), ``"fast"`` or ``"paper"`` (see :data:`REPRODUCE_PRESETS`).
        progress: progress bars.
        threads: torch intra-op threads (default: :func:`gspfk.settings.default_threads`, the free cores).
        log: where one-line status messages go.

    Returns:
        The path of ``report.md``.
    """
    threads, note = pick_threads(threads)
    with intra_op_threads(threads):
        log(note) if note else None
        return _reproduce(out_dir, preset, progress=progress, log=log)


def _reproduce(out_dir, preset: str, *, progress: bool, log) -> Path:
    from tqdm.auto import tqdm

    if preset not in REPRODUCE_PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose from {list(REPRODUCE_PRESETS)}")
    if not PRETRAINED:
        raise FileNotFoundError("no shipped weights in this installation (gspfk/pretrained/ is empty)")
    p = REPRODUCE_PRESETS[preset]
    out = Path(out_dir)
    (out / "steps").mkdir(parents=True, exist_ok=True)
    marker = out / "steps" / "preset.json"
    if marker.exists() and read_json(marker, "the run's preset").get("preset") != preset:
        raise ValueError(f"{out} holds a run of another preset; use a new --out or the same --preset")
    atomic_write(marker, json.dumps({"preset": preset}))

    todo = [("table3", lambda: _step_table3(p, out)), ("newton", lambda: _step_newton(p, out))]
    for name, n_seeds in (TABLE6_RUNS | TABLE7_RUNS).items():
        for seed in p.seeds[:n_seeds]:
            todo.append((f"run_{name}_s{seed}", lambda n=name, s=seed: _step_ablation(p, out, n, s, progress)))
    t0 = time.perf_counter()
    steps = {}
    bar = tqdm(todo, desc="gspfk reproduce", unit="step", disable=not progress)
    for key, fn in bar:
        path = out / "steps" / f"{key}.json"
        bar.set_postfix_str(key)
        want = step_key(preset, key)
        saved = _read_step(path)
        if saved is not None and saved.get("key") == want:
            steps[key] = saved
            continue
        t_step = time.perf_counter()
        result = fn()
        result["step_s"] = time.perf_counter() - t_step
        result["key"] = want
        atomic_write(path, json.dumps(result, indent=1))
        steps[key] = result
    bar.close()
    figs = {"fig6": _fig6(out), "fig7": _fig7(out), "fig8": _fig8(out, steps["newton"])}
    text = _report(out, preset, p, steps, figs, time.perf_counter() - t0)
    md_path = out / "report.md"
    atomic_write(md_path, text)
    atomic_write(out / "report.html", html_page(text, out))
    log(f"report: {md_path} and {out / 'report.html'}")
    return md_path
