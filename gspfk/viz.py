"""Plots (matplotlib, headless-safe) and meshcat 3D scenes of the platform.

matplotlib is imported inside each function and never selects a backend itself: under
``MPLBACKEND=Agg`` (set by the test configuration) nothing needs a display. meshcat is optional
(``pip install gspfk[viz]``).
"""

from __future__ import annotations

import math

import torch

from .geometry import GSPGeometry
from .ik import top_hinge_points

__all__ = [
    "close_visualizer",
    "inline_html",
    "meshcat_platform",
    "meshcat_static_html",
    "plot_accuracy_curves",
    "plot_adjacency",
    "plot_graph",
    "plot_leg_length_histograms",
    "plot_platform",
    "plot_training_curves",
]


def _pose(geom, position_mm, rotation):
    dt = geom.dtype
    x = torch.zeros(3, dtype=dt) if position_mm is None else torch.as_tensor(position_mm, dtype=dt)
    R = torch.eye(3, dtype=dt) if rotation is None else torch.as_tensor(rotation, dtype=dt)
    return x, R


def plot_platform(geom: GSPGeometry, position_mm=None, rotation=None, ax=None, color="C0", label=None, alpha=1.0):
    """Draw base hexagon, top hexagon and legs at a pose (default: home) on a 3D axis."""
    import matplotlib.pyplot as plt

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
    ax.set_box_aspect((1, 1, 0.45))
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

    from . import graph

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
    """``{name: history}`` (as returned by :func:`gspfk.train.train`) -> one panel per key."""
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


def plot_accuracy_curves(errors: dict, thresholds, xlabel: str, ax=None):
    """Fig. 7-style: % of errors below each threshold, one curve per entry of ``errors``."""
    import matplotlib.pyplot as plt

    from .metrics import accuracy_curve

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


def meshcat_platform(geom: GSPGeometry, position_mm=None, rotation=None, vis=None, prefix="gsp", color=0x3366CC):
    """Draw the platform at a pose in a meshcat scene (metres) and return the Visualizer.

    ``vis.static_html()`` gives a self-contained page (works offline); in Jupyter,
    ``IPython.display.HTML(vis.static_html())`` or ``vis.jupyter_cell()`` shows it.
    """
    import meshcat
    import meshcat.geometry as mg
    import numpy as np

    if vis is None:
        vis = meshcat.Visualizer()
    x, R = _pose(geom, position_mm, rotation)
    A = geom.base_points_mm.cpu().double().numpy() / 1000
    C = top_hinge_points(geom, x, R).cpu().double().numpy() / 1000
    ring = list(range(6)) + [0]

    def lines(name, pts, c):
        vis[f"{prefix}/{name}"].set_object(
            mg.Line(mg.PointsGeometry(np.ascontiguousarray(pts.T, dtype=np.float32)), mg.LineBasicMaterial(color=c))
        )

    lines("base", A[ring], 0x555555)
    lines("top", C[ring], color)
    segs = np.empty((12, 3))
    segs[0::2], segs[1::2] = A, C
    vis[f"{prefix}/legs"].set_object(
        mg.LineSegments(
            mg.PointsGeometry(np.ascontiguousarray(segs.T, dtype=np.float32)), mg.LineBasicMaterial(color=color)
        )
    )
    for i in range(6):
        for tag, p, c in (("a", A[i], 0x333333), ("c", C[i], color)):
            node = vis[f"{prefix}/hinges/{tag}{i + 1}"]
            node.set_object(mg.Sphere(0.025), mg.MeshLambertMaterial(color=c))
            T = np.eye(4)
            T[:3, 3] = p
            node.set_transform(T)
    # meshcat's default camera sits low and close; look at the platform from above and to the side
    # (meshcat's camera frame is y-up, hence the swapped axes).
    vis["/Cameras/default/rotated/<object>"].set_property("position", [1.9, 1.6, 1.9])
    vis["/Cameras/default"].set_transform(_translation(np.array([0.0, 0.0, 0.4])))
    return vis


def _translation(p):
    import numpy as np

    T = np.eye(4)
    T[:3, 3] = p
    return T


def close_visualizer(vis) -> None:
    """Stop the zmq server process a ``meshcat.Visualizer()`` started (meshcat has no call for it,
    and the process otherwise outlives the Python session)."""
    proc = getattr(getattr(vis, "window", None), "server_proc", None)
    if proc is not None and proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout=5)
        except Exception:
            proc.kill()


def meshcat_static_html(geom: GSPGeometry, position_mm=None, rotation=None, *, poses=None) -> str:
    """A self-contained HTML page of the platform: builds the scene, renders it and stops the
    meshcat server again. Save it and open it in any browser, offline, or show it inline with
    :func:`inline_html`.

    Args:
        geom: the platform.
        position_mm, rotation: one pose (home if omitted), or
        poses: a list of ``(position_mm, rotation, color)`` drawn together (e.g. two assembly modes
            with the same legs, or ground truth and a prediction).
    """
    poses = poses if poses is not None else [(position_mm, rotation, 0x3366CC)]
    vis = None
    try:
        for k, (x, R, color) in enumerate(poses):
            vis = meshcat_platform(geom, x, R, vis=vis, prefix=f"gsp{k}", color=color)
        return vis.static_html()
    finally:
        if vis is not None:
            close_visualizer(vis)


def inline_html(html: str, height_px: int = 420):
    """An ``IPython.display.HTML`` iframe holding a whole page (a meshcat scene) in a notebook cell
    or a book page, self-contained (``srcdoc``), so it works offline."""
    import html as _html

    from IPython.display import HTML

    return HTML(
        f'<iframe srcdoc="{_html.escape(html, quote=True)}" style="width:100%;height:{height_px}px;border:0"></iframe>'
    )
