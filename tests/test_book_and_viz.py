import re
import shutil
import subprocess
from pathlib import Path

import pytest
import torch

import gspfk
import gspfk.viz

ROOT = Path(__file__).resolve().parents[1]


def test_book_toc_lists_every_notebook_in_order():
    toc = (ROOT / "book" / "_toc.yml").read_text()
    listed = re.findall(r"file: notebooks/(\S+)", toc)
    on_disk = sorted(p.stem for p in (ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb"))
    assert listed == on_disk and len(on_disk) >= 10
    assert (ROOT / "book" / "notebooks").resolve() == (ROOT / "notebooks").resolve()


def _code_cells(nb_path):
    import json

    cells = json.loads(nb_path.read_text())["cells"]
    return [c for c in cells if c["cell_type"] == "code"]


def _notebook_ast(nb_path):
    import ast

    src = []
    for c in _code_cells(nb_path):
        lines = "".join(c["source"]).splitlines()
        src.append("\n".join(ln for ln in lines if not ln.lstrip().startswith(("%", "!"))))
    return ast.parse("\n\n".join(src), filename=nb_path.name)


@pytest.mark.parametrize("nb", sorted((ROOT / "notebooks").glob("[0-9][0-9]_*.ipynb")), ids=lambda p: p.stem)
def test_notebooks_are_stripped_import_gspfk_and_use_its_switch(nb):
    import ast

    assert all(not c.get("outputs") for c in _code_cells(nb)), f"{nb.name} has outputs"
    tree = _notebook_ast(nb)
    imported = {a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    imported |= {n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert any(m == "gspfk" or m.startswith("gspfk.") for m in imported), f"{nb.name} does not import gspfk"
    # one fast-mode switch: gspfk.FAST, never a notebook's own reading of the environment
    strings = {n.value for n in ast.walk(tree) if isinstance(n, ast.Constant) and isinstance(n.value, str)}
    assert "GSPFK_FAST" not in strings, f"{nb.name} reads GSPFK_FAST itself; use gspfk.FAST"
    uses_fast = any(isinstance(n, ast.Attribute) and n.attr == "FAST" for n in ast.walk(tree))
    assert uses_fast, f"{nb.name} does not read gspfk.FAST"
    # each lesson checks something (its from-scratch version against the package, or a result)
    assert any(isinstance(n, ast.Assert) for n in ast.walk(tree)), f"{nb.name} asserts nothing"


def test_notebook_checker_can_fail(tmp_path):
    import json

    bad = tmp_path / "99_bad.ipynb"
    cell = {"cell_type": "code", "metadata": {}, "outputs": [], "execution_count": None}
    src = 'import os\nFAST = os.environ.get("GSPFK_FAST")  # import gspfk is only a comment\n'
    bad.write_text(
        json.dumps({"cells": [{**cell, "source": [src]}], "metadata": {}, "nbformat": 4, "nbformat_minor": 5})
    )
    with pytest.raises(AssertionError, match="does not import gspfk"):
        test_notebooks_are_stripped_import_gspfk_and_use_its_switch(bad)


def test_api_reference_documents_every_module():
    api = (ROOT / "book" / "api.md").read_text()
    documented = set(re.findall(r"automodule:: (gspfk[\w.]*)", api))
    modules = {
        "gspfk." + ".".join(p.relative_to(ROOT / "gspfk").with_suffix("").parts)
        for p in (ROOT / "gspfk").rglob("*.py")
        if p.name not in ("__init__.py", "__main__.py", "version.py")
    }
    assert modules <= documented, f"missing from book/api.md: {sorted(modules - documented)}"
    toc = (ROOT / "book" / "_toc.yml").read_text()
    assert "file: api" in toc


def test_matplotlib_helpers_headless(tmp_path):
    geom = gspfk.GSPGeometry.paper()
    ax = gspfk.viz.plot_platform(geom, torch.tensor([10.0, 0, 5]), torch.eye(3, dtype=torch.float64))
    ax.figure.savefig(tmp_path / "p.png")
    assert (tmp_path / "p.png").stat().st_size > 5000
    assert len(ax.lines) == 8  # two hexagons + six legs


@pytest.fixture(scope="module")
def meshcat_page():
    pytest.importorskip("meshcat")
    geom = gspfk.GSPGeometry.paper()
    x, _, R = gspfk.sample_poses(1, generator=torch.Generator().manual_seed(0))
    return gspfk.viz.meshcat_static_html(geom, x[0], R[0])


def test_meshcat_scene_is_self_contained(meshcat_page):
    import meshcat

    assert "<html" in meshcat_page.lower() and "embedded-json" in meshcat_page
    vis = meshcat.Visualizer()
    empty = vis.static_html()
    gspfk.viz.close_visualizer(vis)
    # the scene (15 objects, packed and base64-encoded into the page) adds kilobytes to an empty one
    assert len(meshcat_page) > len(empty) + 2_000


def test_meshcat_server_is_stopped():
    pytest.importorskip("meshcat")
    vis = gspfk.viz.meshcat_platform(gspfk.GSPGeometry.paper())
    proc = vis.window.server_proc
    assert proc.poll() is None
    gspfk.viz.close_visualizer(vis)
    assert proc.poll() is not None


def _screenshot(html: str, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (.ci/run installs it)")
    page = tmp_path / "scene.html"
    page.write_text(html)
    shot = tmp_path / "scene.png"
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}", "--window-size=800,600",
             "--virtual-time-budget=5000", f"--screenshot={shot}", page.as_uri()]  # fmt: skip
    subprocess.run([chromium, *flags], check=True, capture_output=True, timeout=120)
    from matplotlib.image import imread

    return imread(shot)[..., :3]


@pytest.mark.browser
def test_meshcat_page_renders_in_chromium(meshcat_page, tmp_path):
    img = _screenshot(meshcat_page, tmp_path)
    assert img.shape[0] == 600 and img.shape[1] == 800
    assert img.std() > 0.01  # not a blank page: the scene drew something


@pytest.mark.browser
def test_meshcat_camera_sees_the_platform_from_above(tmp_path):
    """Pure-colour markers at three base hinges and above the platform: seen from above, the base
    triangle A1-A3-A5 keeps its winding about +z on screen (from below it would be mirrored), and
    the point above the platform projects higher than the base hinges."""
    import meshcat.geometry as mg
    import numpy as np

    geom = gspfk.GSPGeometry.paper()
    vis = gspfk.viz.meshcat_platform(geom, labels=False)
    A = geom.base_points_mm.numpy() / 1000
    marks = {(1, 0, 0): A[0], (0, 1, 0): A[2], (0, 0, 1): A[4], (1, 1, 0): np.array([0.0, 0.0, 1.0])}
    for k, (rgb, p) in enumerate(marks.items()):
        vis[f"mark/{k}"].set_object(
            mg.Sphere(0.09), mg.MeshBasicMaterial(color=int(rgb[0] * 0xFF0000 + rgb[1] * 0xFF00 + rgb[2] * 0xFF))
        )
        T = np.eye(4)
        T[:3, 3] = p
        vis[f"mark/{k}"].set_transform(T)
    html = vis.static_html()
    gspfk.viz.close_visualizer(vis)
    img = _screenshot(html, tmp_path)
    px = {}
    for rgb in marks:
        ys, xs = np.nonzero(np.abs(img - np.array(rgb)).max(-1) < 0.15)
        assert xs.size > 20, f"marker {rgb} not visible"
        px[rgb] = np.array([xs.mean(), -ys.mean()])  # screen coordinates, y up

    def winding(p, q, r):
        return np.sign((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    world = winding(A[0, :2], A[2, :2], A[4, :2])  # as seen from +z
    screen = winding(px[(1, 0, 0)], px[(0, 1, 0)], px[(0, 0, 1)])
    assert screen == world != 0
    assert px[(1, 1, 0)][1] > max(px[(1, 0, 0)][1], px[(0, 1, 0)][1], px[(0, 0, 1)][1])


def test_meshcat_trajectory_animation_is_in_the_page():
    pytest.importorskip("meshcat")
    geom = gspfk.GSPGeometry.paper()
    t = torch.linspace(0, 1, 12, dtype=torch.float64)
    x = torch.stack([20 * torch.sin(6.28 * t), 20 * torch.cos(6.28 * t), 10 * t], -1)
    R = gspfk.rotations.so3_exp(torch.stack([0.1 * t, 0 * t, 0.2 * t], -1))
    still = gspfk.viz.meshcat_static_html(geom, x[0], R[0])
    moving = gspfk.viz.meshcat_static_html(geom, trajectory=(x, R))
    assert len(moving) > len(still) + 1000  # the animation's tracks are packed into the page
    with pytest.raises(ValueError, match="trajectory"):
        gspfk.viz.meshcat_static_html(geom, trajectory=(x[:, :2], R))


def test_leg_colours_follow_the_length_change():
    geom = gspfk.GSPGeometry.paper()
    home = geom.home_leg_lengths_mm
    c = gspfk.viz.leg_colors(geom, home + torch.tensor([-300.0, 0, 300, 0, 0, 0], dtype=torch.float64))
    red = lambda h: h >> 16  # noqa: E731
    blue = lambda h: h & 0xFF  # noqa: E731
    assert blue(c[0]) > red(c[0]) and red(c[2]) > blue(c[2]) and abs(red(c[1]) - blue(c[1])) < 40


def test_meshcat_helpers_print_nothing(capsys):
    """meshcat prints "You can open the visualizer by visiting ..." when its server starts; inside
    the helpers that line must not reach a notebook's output."""
    pytest.importorskip("meshcat")
    html = gspfk.viz.meshcat_static_html(gspfk.GSPGeometry.paper())
    vis = gspfk.viz.new_visualizer()
    gspfk.viz.close_visualizer(vis)
    out = capsys.readouterr()
    assert "<html" in html.lower() and "visualizer" not in out.out + out.err, out


def test_shared_figures_of_the_paper_headless(tmp_path):
    geom = gspfk.GSPGeometry.paper()
    test = gspfk.make_dataset(geom, 4, seed=0)
    noisy = (test.position_mm + 1.0, test.rotation)
    fig = gspfk.viz.plot_predicted_poses(geom, test.position_mm, test.rotation, {"noisy": noisy}, gain=5.0)
    assert len(fig.axes) == 4 and "noisy (1.73 mm)" in [t.get_text() for t in fig.axes[0].get_legend().texts]
    rows = [
        {"init": name, "tol_mm": tol, "success_pct": pct, "mean_iterations": it}
        for name, pct, it in (("home", 100.0, 4.0), ("randn", 20.0, 30.0))
        for tol in (1e-1, 1e-4)
    ]
    fig = gspfk.viz.plot_newton_study(rows, paper_success_pct={"randn": 35.5})
    fig.savefig(tmp_path / "f8.png")
    assert (tmp_path / "f8.png").stat().st_size > 5000 and len(fig.axes[0].lines) == 2


def test_table4_and_5_renderers_say_units_and_what_the_paper_values_are():
    from gspfk import paper

    rows = [
        dict(init=name, tol_mm=tol, n=100, init_s=0.01, solve_s=0.002, success_pct=99.0, mean_iterations=3.0,
             init_e_trans_mm=1.0, init_e_rot_deg=0.5)
        for name in ("home", "mlp-1")
        for tol in (1e-1, 1e-2, 1e-3, 1e-4)
    ]  # fmt: skip
    t4 = paper.table4_markdown(rows, {"home": None, "mlp-1": 0.02})
    assert "@ 1e-01 / 1e-02 / 1e-03 / 1e-04 mm" in t4 and "success @1e-04 mm %" in t4
    assert f"against the paper's {paper.TABLE4['mlp-1']['params_m']:.2f}M" in t4  # the parameter note
    t5 = paper.table5_markdown(rows, 100)
    assert "acc. < 1 mm" not in t5 and "rot_acc_1deg" in t5 and "trans_acc_1mm" in t5
    assert paper.table4_text(rows, {"home": None, "mlp-1": 0.02}) == t4
