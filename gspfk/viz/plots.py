"""Plots of the platform, the graph, training and the paper's figures (matplotlib, headless-safe).

matplotlib is imported inside each function and never selects a backend itself: under
``MPLBACKEND=Agg`` (set by the test configuration) nothing needs a display. ``gspfk reproduce``,
the lessons and the benchmarks draw Figs. 6-8 with the same functions: :func:`plot_predicted_poses`
(Fig. 6), :func:`plot_accuracy_during_training` (Fig. 7), :func:`plot_newton_study` (Fig. 8).
"""

from __future__ import annotations

import math

import torch

from ..geometry import GSPGeometry
from ..ik import top_hinge_points
from ..platform import as_geometry

__all__ = [
    "plot_accuracy_curves",
    "plot_accuracy_during_training",
    "plot_adjacency",
    "plot_graph",
    "plot_leg_length_histograms",
    "plot_newton_study",
    "plot_platform",
    "plot_predicted_poses",
    "plot_training_curves",
    "platform_size_mm",
    "prism_layout",
    "set_equal_aspect",
]


def _geometry(geom) -> GSPGeometry:
    """The :class:`~gspfk.geometry.GSPGeometry` of a geometry or of a :class:`~gspfk.platform.Platform`."""
    g = as_geometry(geom)[0]
    if not isinstance(g, GSPGeometry):
        raise TypeError(f"geom must be a GSPGeometry or a gspfk.Platform, got {type(geom).__name__}")
    return g


def platform_size_mm(geom) -> float:
    """The platform's size, mm: the largest distance of a hinge point (home pose) from the centroid
    of the twelve. 1491 mm for the paper's platform. Scenes and plots scale their sizes, line
    widths, grid and camera by it, so that a 0.5 m platform looks like the 3 m one."""
    P = _geometry(geom).points_mm.detach().double().cpu()
    return float(torch.linalg.norm(P - P.mean(0), dim=-1).max())


def set_equal_aspect(ax, points_mm, *, margin: float = 0.05):
    """Make a 3D axis show ``points_mm`` (``(..., 3)``) at one scale on x, y and z: the limits are the
    points' bounding box (joined with the box of what earlier calls of this function showed on
    ``ax``), padded by ``margin`` of the largest extent, and the box aspect is their extents.
    A flat extent gets at least 5 % of the largest, so that a planar drawing keeps a visible depth."""
    P = torch.as_tensor(points_mm, dtype=torch.float64).reshape(-1, 3)
    lo, hi = P.min(0).values, P.max(0).values
    seen = getattr(ax, "_gspfk_extent_mm", None)
    if seen is not None:
        lo, hi = torch.minimum(lo, seen[0]), torch.maximum(hi, seen[1])
    ax._gspfk_extent_mm = (lo, hi)
    span = float((hi - lo).max()) or 1.0
    half = torch.clamp((hi - lo) / 2, min=0.025 * span) + margin * span
    mid = (hi + lo) / 2
    ax.set_xlim(float(mid[0] - half[0]), float(mid[0] + half[0]))
    ax.set_ylim(float(mid[1] - half[1]), float(mid[1] + half[1]))
    ax.set_zlim(float(mid[2] - half[2]), float(mid[2] + half[2]))
    ax.set_box_aspect(tuple(float(h) for h in half))
    return ax


def _pose(geom, position_mm, rotation):
    dt = geom.dtype
    x = torch.zeros(3, dtype=dt) if position_mm is None else torch.as_tensor(position_mm, dtype=dt)
    R = torch.eye(3, dtype=dt) if rotation is None else torch.as_tensor(rotation, dtype=dt)
    return x, R


def plot_platform(geom, position_mm=None, rotation=None, ax=None, color="C0", label=None, alpha=1.0):
    """Draw base hexagon, top hexagon and legs at a pose (default: home) on a 3D axis.

    ``geom`` is a :class:`~gspfk.geometry.GSPGeometry` or a :class:`~gspfk.platform.Platform`. The axis shows x, y and z
    at one scale (:func:`set_equal_aspect`), fitted to every platform drawn on it, whatever its size.
    """
    import matplotlib.pyplot as plt

    geom = _geometry(geom)
    if ax is None:
        ax = plt.figure(figsize=(6, 5)).add_subplot(projection="3d")
    x, R = _pose(geom, position_mm, rotation)
    A = geom.base_points_mm.cpu().double()
    C = top_hinge_points(geom, x, R).cpu().double()
    ring = list(range(6)) + [0]
    ax.plot(*A[ring].T, color="0.4", lw=2)
    ax.plot(*C[ring].T, color=color, lw=2, label=label, alpha=alpha)
    for i in range(6):
        ax.plot(*torch.stack([A[i], C[i]]).T, color=color, lw=1.2, alpha=alpha)
    ax.scatter(*A.T, color="0.2", s=12)
    ax.scatter(*C.T, color=color, s=12, alpha=alpha)
    for i in range(6):
        ax.text(*A[i].tolist(), f"A{i + 1}", fontsize=7)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_zlabel("z (mm)")
    set_equal_aspect(ax, torch.cat([A, C]))
    return ax


def plot_leg_length_histograms(leg_lengths_mm: torch.Tensor, home_mm=None, bins: int = 60):
    """One histogram per leg of ``(N, 6)`` leg lengths, home length marked."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 3, figsize=(10, 5), sharex=True, sharey=True)
    for i, ax in enumerate(axes.flat):
        ax.hist(leg_lengths_mm[:, i].cpu().numpy(), bins=bins, color=f"C{i}", alpha=0.8)
        if home_mm is not None:
            ax.axvline(float(home_mm[i]), color="k", ls="--", lw=1)
        ax.set_title(f"leg {i + 1}")
    for ax in axes[1]:
        ax.set_xlabel("leg length (mm)")
    fig.tight_layout()
    return fig


def prism_layout() -> torch.Tensor:
    """2D positions of the 12 vertices: base hexagon outside, top hexagon inside."""
    ang = torch.arange(6, dtype=torch.float64) * (2 * math.pi / 6) + math.pi / 2
    ring = torch.stack([torch.cos(ang), torch.sin(ang)], -1)
    return torch.cat([2.0 * ring, 1.0 * ring])


def plot_graph(ax=None, adjacency=None, title="GSP graph (12 vertices, 18 edges)"):
    """The prism graph (or any 12-vertex adjacency) drawn on the two-hexagon layout."""
    import matplotlib.pyplot as plt

    from .. import graph

    if ax is None:
        _, ax = plt.subplots(figsize=(4, 4))
    A = graph.adjacency() if adjacency is None else adjacency
    P = prism_layout()
    for i in range(12):
        for j in range(i + 1, 12):
            if A[i, j]:
                ax.plot(*P[[i, j]].T, color="0.5", lw=1, zorder=1)
    ax.scatter(*P[:6].T, s=250, color="C0", zorder=2)
    ax.scatter(*P[6:].T, s=250, color="C1", zorder=2)
    for i in range(12):
        ax.text(*P[i].tolist(), f"{'AB'[i // 6]}{i % 6 + 1}", ha="center", va="center", fontsize=7, color="w")
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(title, fontsize=9)
    return ax


def plot_adjacency(mats, titles):
    """Side-by-side images of ``(12, 12)`` matrices."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(mats), figsize=(3.2 * len(mats), 3.2))
    labels = [f"A{i}" for i in range(1, 7)] + [f"B{i}" for i in range(1, 7)]
    for ax, M, t in zip(axes, mats, titles, strict=True):
        ax.imshow(M.cpu().numpy(), cmap="Blues")
        ax.set_xticks(range(12), labels, fontsize=6, rotation=90)
        ax.set_yticks(range(12), labels, fontsize=6)
        ax.set_title(t, fontsize=9)
    fig.tight_layout()
    return fig


def plot_training_curves(histories: dict, keys=("train_loss", "trans_mean_mm", "rot_mean_deg")):
    """``{name: history}`` (as returned by :func:`gspfk.learning.train.train`) -> one panel per key."""
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, len(keys), figsize=(4 * len(keys), 3.2))
    for ax, k in zip(axes, keys, strict=True):
        for name, h in histories.items():
            ax.plot([r["epoch"] + 1 for r in h], [r[k] for r in h], marker="o", ms=3, label=name)
        ax.set_xlabel("epoch")
        ax.set_title(k)
        ax.set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_accuracy_during_training(histories: dict, paper_rows: dict | None = None):
    """Fig. 7 on a time axis: the share of test errors under 0.5 and 1 (mm per axis, deg) after every
    epoch against the training wall time, translation on top and rotation below, one column per run.

    Args:
        histories: name -> per-epoch rows with ``wall_s`` and ``{trans,rot}_acc_{0.5,1}{mm,deg}``
            (a training history, or ``gspfk.PRETRAINED[name]["history"]``).
        paper_rows: name -> a Table 3 row (:data:`gspfk.paper.TABLE3`): its < 1 mm / < 1 deg accuracy is
            drawn as a dashed line where the name has one.

    Returns:
        The matplotlib figure; panels are lettered column by column within a row, as in the paper.
    """
    import matplotlib.pyplot as plt

    names = list(histories)
    fig, axes = plt.subplots(2, len(names), figsize=(5.5 * len(names), 7), squeeze=False)
    for j, n in enumerate(names):
        hist = histories[n]
        t_min = [r["wall_s"] / 60 for r in hist]
        for i, (kind, unit, what) in enumerate((("trans", "mm", "translation"), ("rot", "deg", "rotation"))):
            ax = axes[i][j]
            for thr in ("0.5", "1"):
                ax.plot(t_min, [r[f"{kind}_acc_{thr}{unit}"] for r in hist], marker=".", label=f"< {thr} {unit}")
            if paper_rows and n in paper_rows:
                ax.axhline(paper_rows[n][f"{kind}_acc_1{unit}"], ls="--", c="k", lw=1, label=f"paper, < 1 {unit}")
            letter = chr(ord("a") + i * len(names) + j)
            ax.set(
                xlabel="training wall time (min)",
                ylabel="% of test poses",
                ylim=(0, 101),
                title=f"({letter}) {what}, {n}",
            )
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.tight_layout()
    return fig


def plot_accuracy_curves(errors: dict, thresholds, xlabel: str, ax=None):
    """Fig. 7-style: % of errors below each threshold, one curve per entry of ``errors``."""
    import matplotlib.pyplot as plt

    from ..learning.metrics import accuracy_curve

    if ax is None:
        _, ax = plt.subplots(figsize=(4.5, 3.2))
    for name, e in errors.items():
        ax.plot(thresholds, accuracy_curve(e, thresholds), marker="o", ms=3, label=name)
    ax.set_xscale("log")
    ax.set_xlabel(xlabel)
    ax.set_ylabel("% below threshold")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    return ax


def plot_predicted_poses(geom, position_mm, rotation, predictions: dict, *, gain: float = 20.0):
    """Fig. 6: ground-truth top platforms against predicted ones, the prediction error magnified.

    Args:
        geom: the platform (a :class:`~gspfk.geometry.GSPGeometry` or a :class:`~gspfk.platform.Platform`).
        position_mm, rotation: ``(N, 3)`` mm and ``(N, 3, 3)`` ground-truth poses (N even, drawn in
            two rows).
        predictions: name -> ``(position_mm (N, 3), rotation (N, 3, 3))``, e.g. ``model.predict(legs)``.
        gain: the magnification of each predicted hinge point's offset from the truth.

    Returns:
        The matplotlib figure; each legend gives the model's position error at that pose (mm).
    """
    import matplotlib.pyplot as plt

    geom = _geometry(geom)
    n_poses = len(position_mm)
    colors = ("C3", "C0", "C2", "C4", "C1")
    fig = plt.figure(figsize=(2 * n_poses, 7.5))
    ring = list(range(6)) + [0]
    A = geom.base_points_mm.cpu().double()
    for k in range(n_poses):
        ax = fig.add_subplot(2, (n_poses + 1) // 2, k + 1, projection="3d")
        C_gt = top_hinge_points(geom, position_mm[k], rotation[k]).cpu().double()
        ax.plot(*A[ring].T, color="0.5", lw=1.5)
        for i in range(6):
            ax.plot(*torch.stack([A[i], C_gt[i]]).T, color="0.7", lw=0.8)
        ax.plot(*C_gt[ring].T, color="k", lw=2, label="ground truth")
        for (name, (x, R)), c in zip(predictions.items(), colors, strict=False):
            C = top_hinge_points(geom, x[k], R[k]).cpu().double()
            C_mag = C_gt + gain * (C - C_gt)
            err = float(torch.linalg.norm(x[k].double() - position_mm[k].double()))
            ax.plot(*C_mag[ring].T, color=c, lw=1.5, ls="--", label=f"{name} ({err:.2f} mm)")
        ax.view_init(elev=25, azim=-60)
        set_equal_aspect(ax, torch.cat([A, C_gt]))
        ax.set_xticks([])
        ax.set_yticks([])
        ax.set_zticks([])
        ax.legend(fontsize=6, loc="upper left")
        ax.set_title(f"test pose {k}", fontsize=8)
    return fig


def plot_newton_study(rows: list[dict], *, paper_success_pct: dict | None = None):
    """Fig. 8: success rate and mean iterations of Newton-Raphson from each initial value at each
    precision level.

    Args:
        rows: :func:`gspfk.paper.newton_study`'s rows (``init``, ``tol_mm``, ``success_pct``,
            ``mean_iterations``).
        paper_success_pct: name -> the paper's success rate at the tightest level (Table 4's
            ``success_pct``), marked with a cross.

    Returns:
        The matplotlib figure, panels (a) success rate and (b) mean iterations.
    """
    import matplotlib.pyplot as plt

    tols = sorted({r["tol_mm"] for r in rows}, reverse=True)
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8))
    colors = {}
    for k, name in enumerate(dict.fromkeys(r["init"] for r in rows)):
        rr = sorted((r for r in rows if r["init"] == name), key=lambda r: -r["tol_mm"])
        colors[name] = f"C{k}"
        axes[0].plot(range(len(tols)), [r["success_pct"] for r in rr], marker="o", label=name, color=colors[name])
        axes[1].plot(range(len(tols)), [r["mean_iterations"] for r in rr], marker="o", label=name, color=colors[name])
    for name, pct in (paper_success_pct or {}).items():
        axes[0].scatter([len(tols) - 1], [pct], marker="x", color=colors.get(name, "k"), s=60, zorder=5)
    for ax, lab in zip(axes, ("(a) success rate (%)", "(b) mean iterations"), strict=True):
        ax.set_xticks(range(len(tols)), [f"{t:.0e}" for t in tols])
        ax.set(xlabel="precision level (mm)", ylabel=lab)
        ax.grid(alpha=0.3)
    title = f"x: paper at {tols[-1]:.0e} mm" if paper_success_pct else None
    axes[0].legend(fontsize=7, title=title, title_fontsize=7)
    return fig
