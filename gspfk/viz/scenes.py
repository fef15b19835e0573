"""meshcat 3D scenes of the platform (optional: ``pip install gspfk[viz]``).

Scenes are built in a ``meshcat.Visualizer`` (metres, z up) and turned into self-contained pages
(:func:`meshcat_static_html`, shown in a notebook by :func:`inline_html`). A visualizer made here
(:func:`new_visualizer`, or any helper given ``vis=None``) starts meshcat's server without printing
its "You can open the visualizer" line, which would otherwise land in notebook outputs.
"""

from __future__ import annotations

import contextlib
import functools
import io

import torch

from ..geometry import GSPGeometry
from ..ik import top_hinge_points
from .plots import _pose

__all__ = [
    "LEG_COLOR_RANGE_MM",
    "close_visualizer",
    "inline_html",
    "leg_colors",
    "meshcat_platform",
    "meshcat_static_html",
    "meshcat_trajectory",
    "new_visualizer",
]


def new_visualizer():
    """A ``meshcat.Visualizer()``, its server started quietly (meshcat prints where to open it;
    here that line is swallowed). Stop it with :func:`close_visualizer`."""
    import meshcat

    with contextlib.redirect_stdout(io.StringIO()):
        return meshcat.Visualizer()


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
    import meshcat.geometry as mg
    import numpy as np

    if vis is None:
        vis = new_visualizer()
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
