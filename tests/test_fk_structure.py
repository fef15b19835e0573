"""The solver room's structure (issue 16, item 1 and the core parts of item 4): one backend picker,
the policy beside assembly, a per-geometry cache that leaves the user's object alone, one parser for
every environment switch, and one home for Table 1."""

import ast
import gc
from pathlib import Path

import pytest
import torch

import gspfk
from gspfk import settings, workspace
from gspfk.data import DatasetSpec
from gspfk.newton import kernel as newton_kernel
from gspfk.solver import fk
from gspfk.solver import one_pose as fk_numpy
from gspfk.solver import policy as fk_policy

PKG = Path(gspfk.__file__).resolve().parent
ROOM = ["solver/fk", "solver/initial", "solver/single", "solver/policy", "solver/nearby", "solver/one_pose",
        "newton/loop", "newton/kernel", "newton/lean", "newton/workers", "workspace", "geometry", "ik",
        "calibration/fit", "calibration/identify", "calibration/measurements", "calibration/robust", "data",
        "settings"]  # fmt: skip


@pytest.mark.parametrize("name", ROOM)
def test_room_modules_and_functions_are_short(name):
    src = (PKG / f"{name}.py").read_text()
    assert len(src.splitlines()) <= 400, f"gspfk/{name}.py has {len(src.splitlines())} lines"
    for node in ast.walk(ast.parse(src)):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            n = node.end_lineno - node.lineno + 1
            assert n <= 80, f"gspfk/{name}.py: {node.name} has {n} lines"


@pytest.mark.parametrize("name", [n for n in ROOM if n != "settings"])
def test_no_environment_reads_outside_settings(name):
    src = (PKG / f"{name}.py").read_text()
    assert "os.environ" not in src and "getenv" not in src, f"gspfk/{name}.py reads the environment"


@pytest.mark.parametrize("no_numba", ["0", "1"])
def test_the_per_geometry_cache_writes_nothing_onto_the_geometry(no_numba, monkeypatch):
    monkeypatch.setenv("GSPFK_NO_NUMBA", no_numba)
    geom = gspfk.GSPGeometry.paper()
    before = set(vars(geom))
    legs = geom.home_leg_lengths_mm + 3.0
    one = gspfk.forward_kinematics(geom, legs)
    assert bool(one.converged) and set(vars(geom)) == before
    # an in-place edit of the geometry is seen (the cache is keyed on the tensors' versions)
    with torch.no_grad():
        geom.top_points_mm[:, 2] += 10.0
    moved = gspfk.forward_kinematics(geom, legs)
    ref = gspfk.forward_kinematics(geom, legs[None])
    torch.testing.assert_close(moved.position_mm, ref.position_mm[0], rtol=0, atol=1e-9)
    # the entry goes with the geometry
    mine = [k for k in fk_numpy._CACHE if k[0] == id(geom)]
    assert mine
    del geom, one, moved, ref
    gc.collect()
    assert not any(k in fk_numpy._CACHE for k in mine)  # nothing in the cache keeps the geometry alive


def test_one_function_picks_the_backend(monkeypatch):
    legs = gspfk.GSPGeometry.paper().home_leg_lengths_mm
    kernel = "kernel" if newton_kernel.AVAILABLE else "torch"
    assert fk.pick_backend(legs[None]) == fk.Backend(False, kernel)
    assert fk.pick_backend(legs) == fk.Backend(True, "kernel" if newton_kernel.AVAILABLE else "numpy")
    assert fk.pick_backend(legs, needs_grad=True).one_pose is False
    assert fk.pick_backend(legs, method="lm") == fk.Backend(False, kernel)  # (LM is compiled too; batched)
    assert fk.pick_backend(legs.float(), dtype=None) == fk.Backend(False, "torch")
    assert fk.pick_backend(legs, "randn").one_pose is False
    monkeypatch.setenv("GSPFK_NO_NUMBA", "1")
    assert fk.pick_backend(legs) == fk.Backend(True, "numpy")
    assert fk.pick_backend(legs[None]) == fk.Backend(False, "torch")


@pytest.mark.parametrize("value,on", [("", False), ("0", False), ("false", False), ("No", False), (" off ", False),
                                       ("1", True), ("true", True), ("yes", True)])  # fmt: skip
def test_one_parser_for_every_switch(monkeypatch, value, on):
    monkeypatch.setenv("GSPFK_NO_NUMBA", value)
    assert settings.numba_disabled() is on and settings.env_flag("GSPFK_NO_NUMBA") is on
    assert newton_kernel.enabled() is (newton_kernel.AVAILABLE and not on)  # GSPFK_NO_NUMBA=false keeps numba
    monkeypatch.setenv("GSPFK_FAST", value)
    assert settings.fast_mode() is on
    with pytest.raises(KeyError, match="GSPFK_NO_NUMBER"):
        settings.env_flag("GSPFK_NO_NUMBER")


def test_paths_and_integers_from_the_environment(monkeypatch, tmp_path):
    monkeypatch.setenv("GSPFK_CACHE", str(tmp_path))
    assert settings.cache_dir() == tmp_path and gspfk.data.default_cache_dir() == tmp_path
    monkeypatch.setenv("GSPFK_CACHE", "")
    assert settings.cache_dir() == Path.home() / ".cache" / "gspfk"
    monkeypatch.setenv("WORLD_SIZE", "4")
    assert settings.env_int("WORLD_SIZE", 1) == 4
    monkeypatch.setenv("WORLD_SIZE", "four")
    with pytest.raises(ValueError, match="WORLD_SIZE"):
        settings.env_int("WORLD_SIZE", 1)
    assert set(settings.ENVIRONMENT) >= {"GSPFK_FAST", "GSPFK_NO_NUMBA", "GSPFK_CACHE"}


def test_table1_has_one_home_and_the_sampler_uses_it():
    box = workspace.TABLE1_BOX
    assert (box.position_range_mm, box.angle_range_deg) == (
        workspace.TABLE1_POSITION_RANGE_MM,
        workspace.TABLE1_ANGLE_RANGE_DEG,
    )
    assert workspace.WorkspaceBox() == box
    spec = DatasetSpec()
    assert (spec.position_range_mm, spec.angle_range_deg) == (box.position_range_mm, box.angle_range_deg)
    p = gspfk.sample_poses(4000, generator=torch.Generator().manual_seed(0))
    assert bool(box.contains(p.position_mm, p.rotation).all())
    assert float(p.position_mm.abs().max()) > 0.99 * box.position_range_mm  # it fills the box


def test_success_mask_is_documented_in_metrics_and_importable_from_the_core():
    from gspfk.learning import metrics

    assert metrics.success_mask is gspfk.success_mask is fk_policy.success_mask is fk.success_mask
    assert metrics.SuccessMasks is gspfk.SuccessMasks
    assert "success_mask" in metrics.__all__ and "success_mask" not in fk.__all__
