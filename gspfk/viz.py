"""Plots (matplotlib, headless-safe) and meshcat 3D scenes of the platform.

matplotlib is imported inside each function and never selects a backend itself: under
``MPLBACKEND=Agg`` (set by the test configuration) nothing needs a display. meshcat is optional
(``pip install gspfk[viz]``).
"""

from __future__ import annotations

import functools
import math

import torch

from .geometry import GSPGeometry
from .ik import top_hinge_points

__all__ = [
    "LEG_COLOR_RANGE_MM",
    "close_visualizer",
    "inline_html",
    "meshcat_platform",
    "leg_colors",
    "meshcat_static_html",
    "meshcat_trajectory",
    "plot_accuracy_curves",
    "plot_accuracy_during_training",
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


#: Leg-length change in mm at either end of the leg colour scale; blue is shorter than at home, red longer.
LEG_COLOR_RANGE_MM = 300.0


def _hex(rgb) -> int:
    r, g, b = (int(round(255 * float(c))) for c in rgb[:3])
    return (r << 16) | (g << 8) | b


def leg_colors(geom: GSPGeometry, leg_lengths_mm: torch.Tensor) -> list[int]:
    """Hex colours of six legs by their length change from home, on a blue-white-red scale
    spanning +-:data:`LEG_COLOR_RANGE_MM`."""
    from matplotlib import colormaps

    d = (torch.as_tensor(leg_lengths_mm, dtype=torch.float64) - geom.home_leg_lengths_mm.double()).tolist()
    cmap = colormaps["coolwarm"]
    return [_hex(cmap(0.5 + 0.5 * max(-1.0, min(1.0, v / LEG_COLOR_RANGE_MM)))) for v in d]


@functools.cache
def _label_png(text: str) -> bytes:
    # meshcat 0.3's viewer has no text geometry: a label is a PNG texture on a thin box
    import io

    from matplotlib.figure import Figure

    fig = Figure(figsize=(0.8, 0.4), dpi=100)
    fig.text(0.5, 0.5, text, ha="center", va="center", fontsize=20, weight="bold", color="#111111")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", transparent=True)
    return buf.getvalue()


def _leg_transform(a, c):
    """4x4 placing meshcat's unit cylinder (axis y, height 1, centred) from ``a`` to ``c`` (m)."""
    import numpy as np

    d = c - a
    L = float(np.linalg.norm(d))
    y = d / L
    # any unit vector not parallel to y completes the frame
    t = np.array([1.0, 0.0, 0.0]) if abs(y[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    x = np.cross(y, t)
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, y * L, z, (a + c) / 2
    return T


def _platform_transform(geom: GSPGeometry, x, R):
    """4x4 (m) moving the top hinge points from their home coordinates to the pose: ``c = R (b - p) + p + x``."""
    import numpy as np

    Rn = R.cpu().double().numpy()
    p = geom.pivot_mm.cpu().double().numpy() / 1000
    T = np.eye(4)
    T[:3, :3] = Rn
    T[:3, 3] = p + x.cpu().double().numpy() / 1000 - Rn @ p
    return T


def meshcat_platform(
    geom: GSPGeometry,
    position_mm=None,
    rotation=None,
    vis=None,
    prefix="gsp",
    color=0x3366CC,
    *,
    labels: bool = True,
    leg_radius_m: float = 0.018,
):
    """Draw the platform at a pose in a meshcat scene (metres, z up) and return the Visualizer.

    The base hexagon stands on a floor at z = 0 (meshcat's own grid is hidden); the legs are cylinders coloured by their
    length change from home (:func:`leg_colors`: blue shorter, red longer); the hinge points are
    spheres labelled A1..A6 (base) and B1..B6 (top); the top platform (``color``) is one node,
    ``{prefix}/top``, so that :func:`meshcat_static_html` can animate it. The camera looks from
    above and beside.

    ``vis.static_html()`` gives a self-contained page (works offline); :func:`meshcat_static_html`
    builds one and stops the server; :func:`inline_html` shows a page in a notebook.
    """
    import meshcat
    import meshcat.geometry as mg
    import numpy as np

    if vis is None:
        vis = meshcat.Visualizer()
    x, R = _pose(geom, position_mm, rotation)
    A = geom.base_points_mm.cpu().double().numpy() / 1000
    B = geom.top_points_mm.cpu().double().numpy() / 1000  # home coordinates; the top node moves them
    T_top = _platform_transform(geom, x, R)
    C_mm = top_hinge_points(geom, x, R).cpu().double()
    C = C_mm.numpy() / 1000

    def put(path, p):
        vis[path].set_transform(_translation(p))

    def label(path, text, p):
        tex = mg.ImageTexture(image=mg.PngImage(_label_png(text)))
        vis[path].set_object(mg.Box([0.26, 0.13, 0.001]), mg.MeshBasicMaterial(map=tex, transparent=True))
        put(path, p)

    for i in range(6):  # the hexagons as thin rods (WebGL draws lines 1 px wide whatever the width)
        j = (i + 1) % 6
        for part, P, c in (("base", A, 0x555555), ("top", B, color)):
            edge = vis[f"{prefix}/{part}/ring/{i + 1}"]
            edge.set_object(mg.Cylinder(1.0, 0.4 * leg_radius_m), mg.MeshLambertMaterial(color=c))
            edge.set_transform(_leg_transform(P[i], P[j]))
    vis[f"{prefix}/top"].set_transform(T_top)
    legs_mm = torch.linalg.norm(C_mm - geom.base_points_mm.cpu().double(), dim=-1)  # eq. (3)
    for i, c in enumerate(leg_colors(geom, legs_mm)):
        node = vis[f"{prefix}/legs/{i + 1}"]
        node.set_object(mg.Cylinder(1.0, leg_radius_m), mg.MeshLambertMaterial(color=c))
        node.set_transform(_leg_transform(A[i], C[i]))
    centre_a, centre_b = A.mean(0), B.mean(0)
    for i in range(6):
        vis[f"{prefix}/base/hinge/{i + 1}"].set_object(mg.Sphere(0.03), mg.MeshLambertMaterial(color=0x333333))
        put(f"{prefix}/base/hinge/{i + 1}", A[i])
        vis[f"{prefix}/top/hinge/{i + 1}"].set_object(mg.Sphere(0.03), mg.MeshLambertMaterial(color=color))
        put(f"{prefix}/top/hinge/{i + 1}", B[i])
        if labels:  # just outside each hinge, flat, readable from above
            out_a = (A[i] - centre_a) * 0.12 + np.array([0, 0, 0.002])
            out_b = (B[i] - centre_b) * 0.25 + np.array([0, 0, 0.04])
            label(f"{prefix}/base/label/{i + 1}", f"A{i + 1}", A[i] + out_a)
            label(f"{prefix}/top/label/{i + 1}", f"B{i + 1}", B[i] + out_b)
    _ground(vis)
    # meshcat's default camera sits low and close; look at the platform from above and to the side
    # (the camera's own frame is y-up, hence the swapped axes: this is x = 1.9, y = -1.9, z = 1.6 m).
    vis["/Cameras/default/rotated/<object>"].set_property("position", [1.9, 1.6, 1.9])
    vis["/Cameras/default"].set_transform(_translation(np.array([0.0, 0.0, 0.4])))
    return vis


def _ground(vis, half_m: float = 2.0, step_m: float = 0.25) -> None:
    """A light floor with a 25 cm grid at z = 0 (the base plane) instead of meshcat's default grid,
    whose far half reads as a ceiling from an elevated camera, and a plain light background."""
    import meshcat.geometry as mg
    import numpy as np

    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    vis["/Background"].set_property("top_color", [0.97, 0.97, 0.98])
    vis["/Background"].set_property("bottom_color", [0.80, 0.83, 0.88])
    vis["ground/floor"].set_object(
        mg.Box([2 * half_m, 2 * half_m, 0.004]), mg.MeshLambertMaterial(color=0xD9DCE1, opacity=0.85, transparent=True)
    )
    vis["ground/floor"].set_transform(_translation(np.array([0.0, 0.0, -0.003])))
    ticks = np.arange(-half_m, half_m + 1e-9, step_m)
    segs = []
    for t in ticks:
        segs += [[t, -half_m, 0.0], [t, half_m, 0.0], [-half_m, t, 0.0], [half_m, t, 0.0]]
    vis["ground/grid"].set_object(
        mg.LineSegments(
            mg.PointsGeometry(np.ascontiguousarray(np.array(segs).T, dtype=np.float32)),
            mg.LineBasicMaterial(color=0xA0A6B0),
        )
    )


def _check_trajectory(position_mm, rotation):
    x = torch.as_tensor(position_mm, dtype=torch.float64)
    R = torch.as_tensor(rotation, dtype=torch.float64)
    if x.dim() != 2 or x.shape[-1] != 3 or R.shape != x.shape[:1] + (3, 3):
        raise ValueError(
            f"a trajectory is (T, 3) positions and (T, 3, 3) rotations, got {tuple(x.shape)}, {tuple(R.shape)}"
        )
    return x, R


def meshcat_trajectory(vis, geom: GSPGeometry, position_mm, rotation, *, prefix="gsp", fps: int = 20):
    """Animate the platform drawn by :func:`meshcat_platform` under ``prefix`` along a trajectory
    (``(T, 3)`` mm, ``(T, 3, 3)``): the top node moves, each leg cylinder stretches between its
    hinges. The animation is part of ``vis.static_html()`` (the page has play controls)."""
    import meshcat.animation as ma
    import numpy as np

    x, R = _check_trajectory(position_mm, rotation)
    g = geom.to(dtype=torch.float64)
    A = g.base_points_mm.cpu().numpy() / 1000
    C_all = top_hinge_points(g, x, R).cpu().numpy() / 1000  # every frame at once
    anim = ma.Animation(default_framerate=fps)
    for k in range(x.shape[0]):
        T_top, C = _platform_transform(geom, x[k], R[k]), C_all[k]
        with anim.at_frame(vis, k) as frame:
            frame[f"{prefix}/top"].set_transform(T_top)
            for i in range(6):
                T = _leg_transform(A[i], C[i])
                length = float(np.linalg.norm(C[i] - A[i]))
                T[:3, 1] /= length  # the rotation part for the position/quaternion tracks ...
                leg = frame[f"{prefix}/legs/{i + 1}"]
                leg.set_transform(T)
                leg.set_property("scale", "vector3", [1.0, length, 1.0])  # ... and the stretch
    vis.set_animation(anim, play=True, repetitions=0)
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


def meshcat_static_html(
    geom: GSPGeometry, position_mm=None, rotation=None, *, poses=None, trajectory=None, labels: bool = True
) -> str:
    """A self-contained HTML page of the platform: builds the scene, renders it and stops the
    meshcat server again. Save it and open it in any browser, offline, or show it inline with
    :func:`inline_html`.

    Args:
        geom: the platform.
        position_mm, rotation: one pose (home if omitted), or
        poses: a list of ``(position_mm, rotation, color)`` drawn together (e.g. two assembly modes
            with the same legs, or ground truth and a prediction).
        trajectory: ``(positions (T, 3) mm, rotations (T, 3, 3))`` to animate the (first) platform
            along (:func:`meshcat_trajectory`); it is drawn at the trajectory's first pose.
        labels: hinge labels A1..A6 and B1..B6 (on the first platform only).
    """
    if trajectory is not None:
        trajectory = _check_trajectory(*trajectory)
        poses = [(trajectory[0][0], trajectory[1][0], 0x3366CC)]
    poses = poses if poses is not None else [(position_mm, rotation, 0x3366CC)]
    vis = None
    try:
        for k, (x, R, color) in enumerate(poses):
            vis = meshcat_platform(geom, x, R, vis=vis, prefix=f"gsp{k}", color=color, labels=labels and k == 0)
        if trajectory is not None:
            meshcat_trajectory(vis, geom, trajectory[0], trajectory[1], prefix="gsp0")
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
