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
    assert listed == on_disk and len(on_disk) == 7
    assert (ROOT / "book" / "notebooks").resolve() == (ROOT / "notebooks").resolve()


def test_notebooks_are_stripped_and_import_gspfk():
    import json

    for nb in (ROOT / "notebooks").glob("*.ipynb"):
        cells = json.loads(nb.read_text())["cells"]
        assert all(not c.get("outputs") for c in cells if c["cell_type"] == "code"), f"{nb.name} has outputs"
        assert any("import gspfk" in "".join(c["source"]) for c in cells)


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
