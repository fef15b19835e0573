"""The paper's numbers, as data, and the protocols that produce our side of its tables.

Every number GCT-FKP reports that gspfk compares against lives here, keyed by gspfk's model names
(:data:`gspfk.nn.models.MODEL_NAMES`); benchmarks, notebooks, the README and tests read them from here.

* :data:`TABLE1` workspace, :data:`TABLE2_A5Y_PRINTED_MM` (the erratum; the corrected points are
  :data:`gspfk.geometry.PAPER_BASE_POINTS_MM`), :data:`SECTION_4_3` training settings;
* :data:`TABLE3` (translation per axis, rotation geodesic), :data:`TABLE4` (parameters, runtimes,
  E-trans / E-rot, NR success at 1e-4 mm), :data:`TABLE5`, :data:`TABLE6` (ablations),
  :data:`TABLE7` (rotation representations), :data:`FIG8` (what the text says of Fig. 8).

Protocols: :func:`table3_row` (a model's Table 3 row on fresh Table 1 poses) and
:func:`newton_study` (Fig. 8 / Tables 4-5: Newton from each initialiser at each precision).
Formatting helpers print our rows beside the paper's.
"""

from __future__ import annotations

import math
import time

import torch

from .data import make_dataset
from .geometry import GSPGeometry
from .learning.metrics import TABLE3_KEYS, pose_metrics
from .rotations import geodesic_angle
from .solver.fk import forward_kinematics, initial_pose, success_mask

__all__ = [
    "FIG8",
    "NEWTON_SEED",
    "SECTION_4_3",
    "TABLE1",
    "TABLE2_A5Y_PRINTED_MM",
    "TABLE3",
    "TABLE3_HEADER",
    "TABLE4",
    "TABLE4_NR_CPU",
    "TABLE5",
    "TABLE6",
    "TABLE7",
    "TEST_SEED",
    "format_table3_row",
    "newton_study",
    "table3_row",
    "table4_markdown",
    "table4_text",
    "table5_markdown",
    "table5_rows",
    "table5_text",
]

# ---------------------------------------------------------------------------- the paper's numbers
#: Table 1, the workspace box (each coordinate uniform and independent) and the dataset size.
TABLE1 = {"position_range_mm": 50.0, "angle_range_deg": 30.0, "n_poses": 500_000, "train_fraction": 0.8}

#: Table 2 prints A_5y = +923.7 mm; it must be -923.7 (mirror symmetry; see :mod:`gspfk.geometry`).
TABLE2_A5Y_PRINTED_MM = 923.7

#: The seed of gspfk's Table 3, 6 and 7 test poses, fresh Table 1 poses and never a training seed
#: (the shipped weights' metrics, ``gspfk reproduce``, ``gspfk evaluate`` of weights, the benchmarks).
TEST_SEED = 2024
#: The seed of gspfk's Tables 4-5 / Fig. 8 test poses (the Newton study).
NEWTON_SEED = 2025

#: Section 4.3, the training settings of GCT-FKP.
SECTION_4_3 = {"optimizer": "Adam", "lr": 1e-3, "batch_size": 4000, "epochs": 800, "beta": 200.0, "gpu": "RTX 3090"}
#: The CPU of Table 4. The networks ran on the GPU of section 4.3, the NR solver (pose by pose, in
#: Python) on this CPU.
TABLE4_NR_CPU = "i7-11800H"


def _row(*values) -> dict[str, float]:
    return dict(zip(TABLE3_KEYS, values, strict=True))


#: Table 3, translation Md / Mn (mm, per-axis absolute error), Acc 0.5 / 1 mm (%); rotation Md / Mn
#: (deg, geodesic), Acc 0.5 / 1 deg (%). Keys as :data:`gspfk.learning.metrics.TABLE3_KEYS`.
TABLE3 = {
    "mlp-1": _row(2.33, 3.17, 11.9, 26.3, 5.51, 6.32, 2.1, 7.3),
    "mlp-2": _row(1.72, 2.45, 16.7, 35.1, 5.35, 6.14, 2.2, 7.4),
    "mlp-3": _row(1.34, 1.93, 21.3, 45.8, 5.34, 6.03, 2.3, 7.5),
    "mlp-4": _row(0.95, 1.55, 28.1, 54.8, 5.31, 6.03, 2.3, 7.5),
    "mlp-5": _row(1.08, 1.64, 23.5, 49.6, 5.42, 6.19, 2.2, 7.4),
    "gct-fkp-small": _row(0.59, 0.83, 42.7, 75.5, 0.51, 0.58, 52.1, 91.8),
    "gct-fkp": _row(0.47, 0.70, 53.4, 81.9, 0.44, 0.52, 57.6, 96.7),
}

#: Table 4, batch 4000, RTX 3090 for the networks, i7-11800H for NR. Parameters (millions),
#: network runtime (ms per 4000 poses), average time (us per pose), average NR runtime (ms per pose)
#: at precision 1e-1 / 1e-2 / 1e-3 / 1e-4 mm, E-trans (mm, mean Euclidean, eq. (20)), E-rot (deg,
#: eq. (21)) and NR success rate at 1e-4 mm (%). ``None`` where the paper prints a dash.
TABLE4 = {
    "randn": dict(params_m=None, runtime_ms=None, avg_us=None, nr_ms=(28.6, 50.1, 68.4, 96.2),
                  e_trans_mm=None, e_rot_deg=None, success_pct=35.5),
    "mlp-1": dict(params_m=0.10, runtime_ms=20.1, avg_us=5.0, nr_ms=(17.5, 25.8, 35.6, 58.7),
                  e_trans_mm=5.3, e_rot_deg=6.3, success_pct=79.8),
    "mlp-2": dict(params_m=0.18, runtime_ms=26.5, avg_us=6.6, nr_ms=(15.8, 23.4, 34.8, 55.9),
                  e_trans_mm=4.5, e_rot_deg=6.1, success_pct=81.2),
    "mlp-3": dict(params_m=0.27, runtime_ms=31.3, avg_us=7.8, nr_ms=(15.1, 22.5, 33.9, 55.1),
                  e_trans_mm=3.3, e_rot_deg=6.0, success_pct=81.9),
    "mlp-4": dict(params_m=0.36, runtime_ms=35.9, avg_us=8.9, nr_ms=(14.8, 21.9, 33.1, 54.6),
                  e_trans_mm=2.6, e_rot_deg=6.0, success_pct=82.7),
    "gct-fkp-small": dict(params_m=0.29, runtime_ms=235.3, avg_us=63.3, nr_ms=(6.9, 14.1, 21.6, 29.9),
                          e_trans_mm=1.5, e_rot_deg=0.58, success_pct=98.5),
    "gct-fkp": dict(params_m=0.52, runtime_ms=382.2, avg_us=95.5, nr_ms=(6.1, 13.4, 19.2, 26.7),
                    e_trans_mm=1.1, e_rot_deg=0.52, success_pct=99.3),
}  # fmt: skip

#: Table 5, batch 4000, success meaning "<1 mm and <1 deg". Runtime (s), success rate (%) or
#: accuracy (%), devices.
TABLE5 = {
    "NR": dict(runtime_s=89.5, success_pct=41.2, acc_pct=None, devices="CPU"),
    "MLP": dict(runtime_s=26.5e-3, success_pct=None, acc_pct=7.3, devices="GPU"),
    "MLP+NR": dict(runtime_s=63.2, success_pct=89.7, acc_pct=None, devices="GPU+CPU"),
    "GCT-FKP": dict(runtime_s=382.2e-3, success_pct=None, acc_pct=81.9, devices="GPU"),
    "GCT-FKP+NR": dict(runtime_s=18.3, success_pct=100.0, acc_pct=None, devices="GPU+CPU"),
}

#: Table 6, the ablations (800 epochs each), in Table 3's columns.
TABLE6 = {
    "gct-fkp-no-chebgac": _row(0.49, 0.74, 51.5, 80.1, 0.46, 0.53, 56.2, 95.3),
    "gct-fkp-single-decoder": _row(0.48, 0.72, 51.9, 80.6, 0.45, 0.53, 57.0, 95.8),
    "gct-fkp": _row(0.47, 0.70, 53.4, 81.9, 0.44, 0.52, 57.6, 96.7),
}

#: Table 7, rotation error of GCT-FKP per rotation head. Md, Mn (deg), Acc 0.5, 1 deg (%).
TABLE7 = {
    "gct-fkp-euler": dict(rot_median_deg=5.05, rot_mean_deg=5.53, **{"rot_acc_0.5deg": 3.3, "rot_acc_1deg": 8.6}),
    "gct-fkp-quaternion": dict(rot_median_deg=1.65, rot_mean_deg=1.90, **{"rot_acc_0.5deg": 6.5, "rot_acc_1deg": 24.7}),
    "gct-fkp-6d": dict(rot_median_deg=0.62, rot_mean_deg=0.67, **{"rot_acc_0.5deg": 43.4, "rot_acc_1deg": 92.1}),
    "gct-fkp-10d": dict(rot_median_deg=0.51, rot_mean_deg=0.56, **{"rot_acc_0.5deg": 47.8, "rot_acc_1deg": 94.8}),
    "gct-fkp": dict(rot_median_deg=0.44, rot_mean_deg=0.52, **{"rot_acc_0.5deg": 57.6, "rot_acc_1deg": 96.7}),
}

#: Fig. 8, Newton from torch.randn, MLP and GCT-FKP initial values, max 50 iterations, precision
#: levels 1e-1 ... 1e-4 mm. Its bars are not printed as numbers; the text gives the success rates
#: at 1e-4 mm (those of Table 4).
FIG8 = {
    "precision_levels_mm": (1e-1, 1e-2, 1e-3, 1e-4),
    "max_iter": 50,
    "success_at_1e-4_pct": {k: v["success_pct"] for k, v in TABLE4.items()},
}


# ---------------------------------------------------------------------------- protocols
def table3_row(model, n: int = 100_000, seed: int = TEST_SEED, geom: GSPGeometry | None = None) -> dict[str, float]:
    """A model's Table 3 row (and Table 4's E-trans / E-rot) on ``n`` fresh Table 1 poses.

    Args:
        model: anything with ``predict(leg_lengths_mm) -> (position_mm, rotation)``; a model
            conditioned on the platform (``needs_geometry``) is given ``geom`` too.
        n: number of test poses (the paper's test set has 100,000).
        seed: seed of the test poses (never a training seed).
        geom: the platform (Table 2 by default).

    Returns:
        :func:`gspfk.learning.metrics.pose_metrics` of the predictions.
    """
    geom = geom or GSPGeometry.paper()
    test = make_dataset(geom, n, seed=seed)
    if getattr(model, "needs_geometry", False) is True:
        position_mm, rotation = model.predict(test.leg_lengths_mm, geometry=geom)
    else:
        position_mm, rotation = model.predict(test.leg_lengths_mm)
    return pose_metrics(position_mm, rotation, test.position_mm, test.rotation)


def newton_study(
    geom: GSPGeometry,
    leg_lengths_mm: torch.Tensor,
    gt_position_mm: torch.Tensor,
    gt_rotation: torch.Tensor,
    inits: dict,
    tols_mm=FIG8["precision_levels_mm"],
    max_iter: int = FIG8["max_iter"],
    method: str = "newton",
    seed: int = 0,
) -> list[dict]:
    """Fig. 8 / Tables 4-5: Newton-Raphson from each initialiser at each precision level.

    Args:
        geom: the platform.
        leg_lengths_mm: ``(N, 6)`` test legs; gt_position_mm ``(N, 3)``; gt_rotation ``(N, 3, 3)``.
        inits: name -> anything :func:`gspfk.solver.fk.initial_pose` takes. The initial values are
            computed once per initialiser (timed apart as ``init_s``).
        tols_mm: precision levels, mm.
        max_iter: iteration cap.
        method: ``"newton"`` or ``"lm"``.
        seed: seed of ``"randn"``.

    Returns:
        A list with one dict per initialiser and precision level, holding ``success_pct``
        (converged and within 1 mm / 1 deg), ``other_mode_pct`` (converged to another assembly
        mode), ``not_converged_pct``, ``mean_iterations``, ``solve_s``, ``init_s``, and the E-trans /
        E-rot of the initial values.
    """
    rows = []
    # untimed first calls: the first solve loads the compiled Newton kernel (gspfk.newton.kernel),
    # a network's first forward pass sets up its kernels
    forward_kinematics(geom, leg_lengths_mm[:2], method=method, box=None)
    for init in inits.values():
        if hasattr(init, "predict"):
            init.predict(leg_lengths_mm[:8])
    for name, init in inits.items():
        t0 = time.perf_counter()
        x0, R0 = initial_pose(init, geom, leg_lengths_mm, generator=torch.Generator().manual_seed(seed))
        init_s = time.perf_counter() - t0
        # E-trans / E-rot of the initial values themselves (eqs. 20-21), before any Newton step
        e_trans = float(torch.linalg.norm(x0.double() - gt_position_mm.double(), dim=-1).mean())
        e_rot = math.degrees(float(geodesic_angle(R0.double(), gt_rotation.double()).mean()))
        for tol_mm in tols_mm:
            t0 = time.perf_counter()
            # box=None: the plain method from this initial value, no second tries (what Fig. 8 measures)
            sol = forward_kinematics(
                geom, leg_lengths_mm, (x0, R0), tol_mm=tol_mm, max_iter=max_iter, method=method, box=None
            )
            solve_s = time.perf_counter() - t0
            ok, other = success_mask(sol, gt_position_mm, gt_rotation)
            rows.append(
                {
                    "init": name,
                    "tol_mm": tol_mm,
                    "success_pct": 100 * float(ok.double().mean()),
                    "other_mode_pct": 100 * float(other.double().mean()),
                    "not_converged_pct": 100 * float((~sol.converged).double().mean()),
                    "mean_iterations": float(sol.iterations.double().mean()),
                    "solve_s": solve_s,
                    "init_s": init_s,
                    "init_e_trans_mm": e_trans,
                    "init_e_rot_deg": e_rot,
                    "n": int(ok.numel()),
                }
            )
    return rows


# ---------------------------------------------------------------------------- formatting
#: The header line over :func:`format_table3_row` lines.
TABLE3_HEADER = (
    f"{'method':<24} {'Md mm':>7} {'Mn mm':>7} {'<0.5mm':>7} {'<1mm':>7} | "
    f"{'Md deg':>7} {'Mn deg':>7} {'<0.5d':>7} {'<1deg':>7}"
)


def format_table3_row(name: str, m: dict) -> str:
    """One Table 3-style line (translation Md, Mn, Acc 0.5, Acc 1 | rotation ...), under :data:`TABLE3_HEADER`."""
    v = [m[k] for k in TABLE3_KEYS]
    return (
        f"{name:<24} {v[0]:7.2f} {v[1]:7.2f} {v[2]:7.1f} {v[3]:7.1f} | {v[4]:7.2f} {v[5]:7.2f} {v[6]:7.1f} {v[7]:7.1f}"
    )


def table5_rows(rows: list[dict]) -> tuple[float, list[tuple[str, float, float]], list[tuple[str, str, str, float]]]:
    """Table 5's content: ``(tightest tol_mm, ours, paper's)``. Ours: ``(init, runtime_ms, success_pct)``
    per initialiser at the tightest precision (network + NR, whole batch); the paper's:
    ``(method, devices, runtime text, success or accuracy %)``."""
    tight = min(r["tol_mm"] for r in rows)
    ours = [(r["init"], (r["init_s"] + r["solve_s"]) * 1e3, r["success_pct"]) for r in rows if r["tol_mm"] == tight]
    theirs = []
    for name, p in TABLE5.items():
        rate = p["success_pct"] if p["success_pct"] is not None else p["acc_pct"]
        rt = f"{p['runtime_s']:.1f} s" if p["runtime_s"] >= 1 else f"{p['runtime_s'] * 1e3:.1f} ms"
        theirs.append((name, p["devices"], rt, rate))
    return tight, ours, theirs


def _network_accuracy_notes() -> list[str]:
    """What each of Table 5's network accuracies is: the Table 3 figure of that model it equals."""
    names = {"MLP": "mlp-1", "GCT-FKP": "gct-fkp"}
    notes = []
    for method, p in TABLE5.items():
        row = TABLE3.get(names.get(method, ""), {})
        keys = [k for k, v in row.items() if p["acc_pct"] is not None and v == p["acc_pct"]]
        if keys:
            notes.append(f"{method} {p['acc_pct']} = Table 3 {names[method]} {keys[0]}")
    return notes


def table5_markdown(rows: list[dict], n: int) -> str:
    """Table 5 as Markdown: our initialisers + NR at the tightest precision (network + NR, whole
    batch), then the paper's rows. The paper's +NR rows give a success rate (< 1 mm and < 1 deg); its
    network-only rows give an accuracy, which Table 5 does not define: the note under the table says
    which Table 3 figure each one equals (for the MLP a < 1 deg share, for GCT-FKP a < 1 mm share)."""
    tight, ours, theirs = table5_rows(rows)
    lines = [
        "| method | source | poses | runtime | success % (+ NR) or the paper's accuracy % (network alone) |",
        "|" + "---|" * 5,
    ]
    lines += [f"| {init} + NR @{tight:.0e} mm | ours | {n} | {ms:.1f} ms | {pct:.1f} |" for init, ms, pct in ours]
    lines += [f"| {name} | paper ({dev}) | 4000 | {rt} | {rate} |" for name, dev, rt, rate in theirs]
    notes = _network_accuracy_notes()
    if notes:
        lines += ["", "The paper's network-alone accuracies are Table 3 figures: " + "; ".join(notes) + "."]
    return "\n".join(lines)


def table4_markdown(rows: list[dict], params_m: dict[str, float | None]) -> str:
    """Table 4 as Markdown: our initialisers (network time for all poses through ``predict``; NR
    time per pose = batched solve time / n, at each precision level in mm), then the paper's rows,
    and a note where a parameter count differs from the paper's for the same name.

    Args:
        rows: :func:`newton_study`'s rows.
        params_m: initialiser -> parameters in millions (``None`` for home / randn).
    """
    tols = " / ".join(f"{t:.0e}" for t in sorted({r["tol_mm"] for r in rows}, reverse=True))
    tight = min(r["tol_mm"] for r in rows)

    def dash(v, spec=""):
        return "-" if v is None else format(v, spec)

    lines = [
        f"| initial value | source | params | network ms (all poses) | NR ms/pose @ {tols} mm | "
        f"E-trans mm | E-rot deg | success @{tight:.0e} mm % |",
        "|" + "---|" * 8,
    ]
    for name in dict.fromkeys(r["init"] for r in rows):
        rr = sorted((r for r in rows if r["init"] == name), key=lambda r: -r["tol_mm"])
        pm = params_m.get(name)
        net = f"{rr[0]['init_s'] * 1e3:.1f}" if pm is not None else "-"
        nr = " / ".join(f"{r['solve_s'] / r['n'] * 1e3:.4f}" for r in rr)
        lines.append(
            f"| {name} | ours | {'-' if pm is None else f'{pm:.2f}M'} | {net} | {nr} | "
            f"{rr[0]['init_e_trans_mm']:.2f} | {rr[0]['init_e_rot_deg']:.2f} | {rr[-1]['success_pct']:.1f} |"
        )
    for name, p in TABLE4.items():
        nr = " / ".join(f"{v:.1f}" for v in p["nr_ms"])
        params = "-" if p["params_m"] is None else f"{p['params_m']:.2f}M"
        lines.append(
            f"| {name} | paper | {params} | {dash(p['runtime_ms'], '.1f')} | {nr} | {dash(p['e_trans_mm'])} | "
            f"{dash(p['e_rot_deg'])} | {p['success_pct']} |"
        )
    notes = [
        f"`{name}` has {params_m[name]:.2f}M parameters here against the paper's {TABLE4[name]['params_m']:.2f}M"
        for name in params_m
        if params_m[name] is not None and name in TABLE4 and round(params_m[name], 2) != TABLE4[name]["params_m"]
    ]
    if notes:
        lines += [
            "",
            "; ".join(notes) + ": the MLPs follow the paper's text (N hidden layers of width 1000); Table 4's "
            "counts fit no width for N layers and seem to count hidden-to-hidden layers "
            "(`gspfk.nn.models.MLPBaseline`).",
        ]
    return "\n".join(lines)


def table5_text(rows: list[dict], n: int) -> str:
    """Table 5 for our rows and the paper's: :func:`table5_markdown` (one renderer for the report
    and the benchmarks)."""
    return table5_markdown(rows, n)


def table4_text(rows: list[dict], params_m: dict[str, float | None]) -> str:
    """Table 4 for our initialisers and the paper's rows: :func:`table4_markdown` (one renderer for
    the report and the benchmarks)."""
    return table4_markdown(rows, params_m)
