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
    assert listed == on_disk and len(on_disk) == 8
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


@pytest.mark.browser
def test_meshcat_page_renders_in_chromium(meshcat_page, tmp_path):
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("Debian's chromium is not installed (.ci/run installs it)")
    page = tmp_path / "scene.html"
    page.write_text(meshcat_page)
    shot = tmp_path / "scene.png"
    flags = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={tmp_path / 'profile'}", "--window-size=800,600",
             "--virtual-time-budget=5000", f"--screenshot={shot}", page.as_uri()]  # fmt: skip
    subprocess.run([chromium, *flags], check=True, capture_output=True, timeout=120)
    from matplotlib.image import imread

    img = imread(shot)
    assert img.shape[0] == 600 and img.shape[1] == 800
    assert img[..., :3].std() > 0.01  # not a blank page: the scene drew something
