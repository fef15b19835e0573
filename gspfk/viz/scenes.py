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
import math
from dataclasses import dataclass

import torch

from ..ik import top_hinge_points
from ..platform import as_geometry
from .plots import _geometry, _pose, platform_size_mm

__all__ = [
    "LEG_COLOR_RANGE",
    "SceneLayout",
    "close_visualizer",
    "inline_html",
    "leg_colors",
    "meshcat_platform",
    "meshcat_static_html",
    "meshcat_trajectory",
    "new_visualizer",
    "scene_layout",
]


def new_visualizer():
    """A ``meshcat.Visualizer()``, its server started quietly (meshcat prints where to open it;
    here that line is swallowed). Stop it with :func:`close_visualizer`."""
    import meshcat

    with contextlib.redirect_stdout(io.StringIO()):
        return meshcat.Visualizer()


#: Leg-length change at either end of the leg colour scale, as a share of the mean home leg length
#: (300 mm on the paper's platform), for a platform without a stroke; blue is shorter than at home, red longer.
LEG_COLOR_RANGE = 0.23
#: The colour scale is drawn this much darker than matplotlib's ``coolwarm``, whose light grey middle
#: (a leg at its home length) would vanish against the scene's light floor and background.
_LEG_SHADE = 0.78


def _hex(rgb) -> int:
    r, g, b = (int(round(255 * float(c))) for c in rgb[:3])
    return (r << 16) | (g << 8) | b


def _stroke_mm(geom):
    """``(shortest (6,), longest (6,))`` leg lengths of a Platform's stroke, or None."""
    limits = as_geometry(geom)[2]
    if limits is None or not limits.leg_min_mm or not limits.leg_max_mm:
        return None
    return torch.tensor(limits.leg_min_mm, dtype=torch.float64), torch.tensor(limits.leg_max_mm, dtype=torch.float64)


def leg_colors(geom, leg_lengths_mm: torch.Tensor) -> list[int]:
    """Hex colours of six legs by their length change from home, on a blue-grey-red scale.

    With a :class:`~gspfk.platform.Platform` that has a stroke, full blue is the shortest leg and full
    red the longest; otherwise the ends are +-:data:`LEG_COLOR_RANGE` of the mean home leg length,
    so that the colours read the same on a platform of any size."""
    from matplotlib import colormaps

    g = _geometry(geom)
    home = g.home_leg_lengths_mm.detach().double().cpu()
    d = torch.as_tensor(leg_lengths_mm, dtype=torch.float64) - home
    stroke = _stroke_mm(geom)
    if stroke is None:
        reach = torch.full((6,), LEG_COLOR_RANGE * float(home.mean()), dtype=torch.float64)
        t = d / reach
    else:
        t = torch.where(d < 0, d / (home - stroke[0]).clamp(min=1e-9), d / (stroke[1] - home).clamp(min=1e-9))
    cmap = colormaps["coolwarm"]
    return [_hex([_LEG_SHADE * c for c in cmap(0.5 + 0.5 * max(-1.0, min(1.0, v)))[:3]]) for v in t.tolist()]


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


def _platform_transform(geom, x, R):
    """4x4 (m) moving the top hinge points from their home coordinates to the pose: ``c = R (b - p) + p + x``."""
    import numpy as np

    Rn = R.cpu().double().numpy()
    p = geom.pivot_mm.cpu().double().numpy() / 1000
    T = np.eye(4)
    T[:3, :3] = Rn
    T[:3, 3] = p + x.cpu().double().numpy() / 1000 - Rn @ p
    return T


@dataclass(frozen=True)
class SceneLayout:
    """Sizes and camera of a meshcat scene of one platform, metres, all proportional to its size
    (:func:`~gspfk.viz.plots.platform_size_mm`); on the paper's platform (1.49 m) they are the
    scene's sizes before it scaled: 18 mm legs, 3 cm hinges, a 25 cm grid, the camera 3.1 m away."""

    size_m: float
    leg_radius_m: float
    hinge_radius_m: float
    label_size_m: tuple[float, float]
    target_m: tuple[float, float, float]
    camera_offset_m: tuple[float, float, float]
    floor_centre_m: tuple[float, float, float]
    floor_half_m: float
    grid_step_m: float

    @property
    def camera_distance_m(self) -> float:
        return math.dist((0.0, 0.0, 0.0), self.camera_offset_m)


def _nice_step(v: float) -> float:
    """The largest of 1, 2, 2.5, 5 times a power of ten that is at most ``v``."""
    p = 10.0 ** math.floor(math.log10(v))
    return max(m * p for m in (1.0, 2.0, 2.5, 5.0) if m * p <= v * (1 + 1e-9))


def scene_layout(geom) -> SceneLayout:
    """The :class:`SceneLayout` of a :class:`~gspfk.geometry.GSPGeometry` or :class:`~gspfk.platform.Platform`."""
    g = _geometry(geom)
    size = platform_size_mm(g) / 1000
    P = g.points_mm.detach().double().cpu() / 1000
    centre = P.mean(0).tolist()
    floor_z = float(g.base_points_mm.detach().double().cpu()[:, 2].min()) / 1000
    return SceneLayout(
        size_m=size,
        leg_radius_m=0.012 * size,
        hinge_radius_m=0.02 * size,
        label_size_m=(0.175 * size, 0.087 * size),
        target_m=tuple(centre),
        # above and beside (x, -y, +z of the target), 1.27/1.27/1.07 sizes away
        camera_offset_m=(1.27 * size, -1.27 * size, 1.07 * size),
        floor_centre_m=(centre[0], centre[1], floor_z),
        floor_half_m=1.35 * size,
        grid_step_m=_nice_step(size / 5),
    )


def meshcat_platform(
    geom,
    position_mm=None,
    rotation=None,
    vis=None,
    prefix="gsp",
    color=0x3366CC,
    *,
    labels: bool = True,
    leg_radius_m: float | None = None,
):
    """Draw the platform at a pose in a meshcat scene (metres, z up) and return the Visualizer.

    ``geom`` is a :class:`~gspfk.geometry.GSPGeometry` or a :class:`~gspfk.platform.Platform`. The base
    hexagon stands on a floor at its lowest hinge (meshcat's own grid is hidden); the legs are cylinders coloured by
    their length change from home (:func:`leg_colors`: blue shorter, red longer); the hinge points
    are spheres labelled A1..A6 (base) and B1..B6 (top); the top platform (``color``) is one node,
    ``{prefix}/top``, so that :func:`meshcat_static_html` can animate it. The camera looks from
    above and beside. Every size (legs, hinges, labels, floor, grid) and the camera's distance are
    proportional to the platform's size (:func:`scene_layout`); ``leg_radius_m`` overrides the legs'.

    ``vis.static_html()`` gives a self-contained page (works offline); :func:`meshcat_static_html`
    builds one and stops the server; :func:`inline_html` shows a page in a notebook.
    """
    import numpy as np

    layout = scene_layout(geom)
    g = _geometry(geom)
    if vis is None:
        vis = new_visualizer()
    x, R = _pose(g, position_mm, rotation)
    A = g.base_points_mm.cpu().double().numpy() / 1000
    B = g.top_points_mm.cpu().double().numpy() / 1000  # home coordinates; the top node moves them
    C_mm = top_hinge_points(g, x, R).cpu().double()
    r_leg = layout.leg_radius_m if leg_radius_m is None else float(leg_radius_m)
    _rings(vis, prefix, A, B, color, 0.4 * r_leg)
    vis[f"{prefix}/top"].set_transform(_platform_transform(g, x, R))
    legs_mm = torch.linalg.norm(C_mm - g.base_points_mm.cpu().double(), dim=-1)  # eq. (3)
    _legs(vis, prefix, A, C_mm.numpy() / 1000, leg_colors(geom, legs_mm), r_leg)
    _hinges(vis, prefix, A, B, color, layout, labels)
    _ground(vis, layout)
    # meshcat's default camera sits low and close; look at the platform from above and to the side
    # (the camera's own frame is y-up, hence the swapped axes: offset (x, y, z) is (x, z, -y) there)
    off = layout.camera_offset_m
    vis["/Cameras/default/rotated/<object>"].set_property("position", [off[0], off[2], -off[1]])
    vis["/Cameras/default"].set_transform(_translation(np.array(layout.target_m)))
    return vis


def _rings(vis, prefix, A, B, color, radius_m) -> None:
    """The hexagons as thin rods (WebGL draws lines 1 px wide whatever the width)."""
    import meshcat.geometry as mg

    for i in range(6):
        j = (i + 1) % 6
        for part, P, c in (("base", A, 0x555555), ("top", B, color)):
            edge = vis[f"{prefix}/{part}/ring/{i + 1}"]
            edge.set_object(mg.Cylinder(1.0, radius_m), mg.MeshLambertMaterial(color=c))
            edge.set_transform(_leg_transform(P[i], P[j]))


def _legs(vis, prefix, A, C, colors, radius_m) -> None:
    import meshcat.geometry as mg

    for i, c in enumerate(colors):
        node = vis[f"{prefix}/legs/{i + 1}"]
        node.set_object(mg.Cylinder(1.0, radius_m), mg.MeshLambertMaterial(color=c))
        node.set_transform(_leg_transform(A[i], C[i]))


def _hinges(vis, prefix, A, B, color, layout: SceneLayout, labels: bool) -> None:
    """Hinge spheres, and flat labels just outside each hinge, readable from above."""
    import meshcat.geometry as mg
    import numpy as np

    s = layout.size_m
    centre_a, centre_b = A.mean(0), B.mean(0)
    for i in range(6):
        for part, P, c in (("base", A, 0x333333), ("top", B, color)):
            vis[f"{prefix}/{part}/hinge/{i + 1}"].set_object(
                mg.Sphere(layout.hinge_radius_m), mg.MeshLambertMaterial(color=c)
            )
            vis[f"{prefix}/{part}/hinge/{i + 1}"].set_transform(_translation(P[i]))
        if labels:
            out_a = (A[i] - centre_a) * 0.12 + np.array([0, 0, 0.0013 * s])
            out_b = (B[i] - centre_b) * 0.25 + np.array([0, 0, 0.027 * s])
            for path, text, p in ((f"base/label/{i + 1}", f"A{i + 1}", A[i] + out_a),
                                  (f"top/label/{i + 1}", f"B{i + 1}", B[i] + out_b)):  # fmt: skip
                tex = mg.ImageTexture(image=mg.PngImage(_label_png(text)))
                box = mg.Box([*layout.label_size_m, 0.0007 * s])
                vis[f"{prefix}/{path}"].set_object(box, mg.MeshBasicMaterial(map=tex, transparent=True))
                vis[f"{prefix}/{path}"].set_transform(_translation(p))


def _ground(vis, layout: SceneLayout) -> None:
    """A light floor with a grid at the base plane instead of meshcat's default grid, whose far
    half reads as a ceiling from an elevated camera, and a plain light background."""
    import meshcat.geometry as mg
    import numpy as np

    half, step, s = layout.floor_half_m, layout.grid_step_m, layout.size_m
    cx, cy, cz = layout.floor_centre_m
    vis["/Grid"].set_property("visible", False)
    vis["/Axes"].set_property("visible", False)
    vis["/Background"].set_property("top_color", [0.97, 0.97, 0.98])
    vis["/Background"].set_property("bottom_color", [0.80, 0.83, 0.88])
    vis["ground/floor"].set_object(
        mg.Box([2 * half, 2 * half, 0.0027 * s]), mg.MeshLambertMaterial(color=0xD9DCE1, opacity=0.85, transparent=True)
    )
    vis["ground/floor"].set_transform(_translation(np.array([cx, cy, cz - 0.002 * s])))
    ticks = np.arange(-math.floor(half / step), math.floor(half / step) + 1) * step
    segs = []
    for t in ticks:
        segs += [[cx + t, cy - half, cz], [cx + t, cy + half, cz], [cx - half, cy + t, cz], [cx + half, cy + t, cz]]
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


def meshcat_trajectory(vis, geom, position_mm, rotation, *, prefix="gsp", fps: int = 20):
    """Animate the platform drawn by :func:`meshcat_platform` under ``prefix`` along a trajectory
    (``(T, 3)`` mm, ``(T, 3, 3)``): the top node moves, each leg cylinder stretches between its
    hinges. The animation is part of ``vis.static_html()`` (the page has play controls)."""
    import meshcat.animation as ma
    import numpy as np

    x, R = _check_trajectory(position_mm, rotation)
    geom = _geometry(geom)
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
    geom, position_mm=None, rotation=None, *, poses=None, trajectory=None, labels: bool = True
) -> str:
    """A self-contained HTML page of the platform: builds the scene, renders it and stops the
    meshcat server again. Save it and open it in any browser, offline, or show it inline with
    :func:`inline_html`.

    Args:
        geom: the platform (a :class:`~gspfk.geometry.GSPGeometry` or a :class:`~gspfk.platform.Platform`).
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
