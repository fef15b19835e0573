"""Each benchmark runs end to end on tiny sizes as ``python -m benchmarks.NAME`` and writes its JSON
record (no timing asserted: speed claims live in the benchmarks' own output, not in tests)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from benchmarks import bench_strong
from gspfk.paper import TABLE4

ROOT = Path(__file__).resolve().parents[1]

pytestmark = pytest.mark.slow


def _run(name, tmp_path, *args):
    out_json = tmp_path / f"{name}.json"
    cmd = [sys.executable, "-m", f"benchmarks.{name}", *args, "--out-json", str(out_json)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
    return json.loads(out_json.read_text()), out.stdout


def test_bench_dataset(tmp_path):
    res, _ = _run("bench_dataset", tmp_path, "--n", "2000", "--repeats", "1")
    assert res["n_poses"] == 2000 and res["generate_s"] > 0


def test_bench_strong(tmp_path):
    res, text = _run(
        "bench_strong", tmp_path, "--minutes", "0.01", "--n-total", "3000", "--width", "16", "--blocks", "1",
        "--n-test", "200",
    )  # fmt: skip
    assert list(res["runs"]) == list(bench_strong.VARIANTS) and "+batch-4096" in res["runs"]
    for run in res["runs"].values():
        assert run["epochs"] >= 1 and run["metrics"]["n"] == 200
    assert "+muon" in text


def test_bench_newton(tmp_path):
    res, text = _run("bench_newton", tmp_path, "--n", "64", "--n-loop", "8", "--repeats", "1")
    assert res["newton_converged"] == 1.0 and res["batching_gain_per_pose"] > 0
    assert not any(k.startswith("single_pose") for k in res)  # single-pose latency: bench_fk
    assert res["paper_gct_fkp_plus_nr_4000_s"] == 18.3 and "Table 5" in text


@pytest.mark.parametrize("method", ["newton", "lm"])
def test_bench_newton_study(method, tmp_path):
    res, text = _run("bench_newton_study", tmp_path, "--n", "64", "--method", method)
    assert {r["init"] for r in res["rows"]} == {"randn", "home"} and len(res["rows"]) == 8
    # Tables 4 and 5 through the one renderer the report uses (gspfk.paper.table4/5_markdown)
    assert "| gct-fkp | paper |" in text and "| GCT-FKP+NR | paper (" in text


def test_bench_models(tmp_path):
    res, _ = _run("bench_models", tmp_path, "--models", "mlp-1", "--train-batch", "32", "--repeats", "1")
    (r,) = res["results"]
    assert r["model"] == "mlp-1" and r["params"] == 15006 and r["train_step_ms"] > 0
    assert r["paper_params_M"] == 0.1 and "inference_ms_batch" not in r  # inference: bench_inference


def test_bench_fk(tmp_path):
    res, text = _run("bench_fk", tmp_path, "--n", "64", "--n-check", "300", "--repeats", "1", "--no-busy")
    assert res["check_home"]["not_ambiguous_and_off_by_more_than_1e-6"] == 0
    assert res["single_pose_us"] > 0 and res["solve_quiet_1thread_ms"] > 0
    assert res["single_pose_warm_us"] > 0 and res["single_pose_numpy_warm_us"] > 0  # single pose: bench_fk only
    assert res["solve_quiet_2thread_ms"] > 0
    assert res["plain_loop_quiet_ms"] > 0 and res["default_over_plain_quiet"] > 0 and "plain Newton loop" in text
    # the yardstick solves what it times (checked in the benchmark's own process: its numba prange
    # loads a second OpenMP runtime, which a test process must not share with torch's)
    assert res["plain_loop_max_error_mm"] < 1e-6 and res["plain_loop_max_error_rot"] < 1e-9


def test_bench_fk_outside_with_the_platform_pivot(tmp_path):
    args = ("--only-outside", "--pivot", "platform", "--n-outside", "200", "--repeats", "1")
    res, _ = _run("bench_fk", tmp_path, *args)
    assert res["pivot"] == "platform" and res["outside_cost_ratio"] > 0
    # the two sets timed in turns, quiet and beside a busy core
    assert res["outside_cost_ratio_busy"] > 0 and 0 < res["outside_cost_ratio_per_round"]["min"]
    for name in ("inside", "just_outside"):
        r = res[f"outside_{name}"]
        stands = ("exact", "ambiguous", "marked_outside_not_exact", "silent", "not_converged")
        assert r["n"] == 200 and sum(r[k] for k in stands) == 200
    # with the pivot at the platform the Table 1 box holds far more ambiguous leg sets than with it at the base
    assert res["outside_inside"]["ambiguous"] > 0


def test_bench_platforms_recounts_the_shipped_models_hybrid(tmp_path):
    res, _ = _run("bench_platforms", tmp_path, "--recount-shipped", "any-platform", "--max-platforms", "1")
    assert "any-platform-calibration" not in res
    for name in ("any-platform",):
        r = res[name]
        assert r["same"] is None and set(r["now"]) == set(r["stored"])  # (a partial count is not compared)
        for regime, c in r["now"].items():
            assert c["n"] == 200 and c["exact"] + c["flagged_ambiguous"] + c["neither"] == 200, regime
            assert c["exact"] >= 190  # (the shipped hybrid is exact on 10,000 of 10,000 calibration poses)


def test_bench_workers(tmp_path):
    res, text = _run("bench_workers", tmp_path, "--sizes", "64", "2048", "--repeats", "1", "--out-txt", "-")
    rows = {(r["condition"], r["n"]): r for r in res["rows"]}
    assert set(rows) == {(c, n) for c in ("quiet", "busy") for n in (64, 2048)} and "threads=1" in text
    from gspfk.settings import usable_cores

    assert rows["quiet", 64]["workers_default"] == 1
    assert rows["quiet", 2048]["workers_default"] == min(2, usable_cores())
    assert all(r["one_worker_ms"] > 0 and r["default_ms"] > 0 for r in rows.values())
    assert rows["busy", 2048]["busy_over_quiet_default"] > 0


def test_bench_recipe(tmp_path):
    plot = tmp_path / "recipe.png"
    res, text = _run(
        "bench_recipe", tmp_path, "--n-total", "600", "--epochs", "1", "--n-test", "200", "--plot", str(plot)
    )
    assert set(res["runs"]) == {"paper", "+adamw-onecycle", "+clip", "+ema", "+muon"} and plot.stat().st_size > 5000
    assert res["runs"]["paper"]["parts"]["optimizer"] == "adam" and "+clip" in text
    assert res["runs"]["+muon"]["parts"]["optimizer"] == "muon"


def test_bench_inference(tmp_path):
    res, text = _run("bench_inference", tmp_path, "--models", "resmlp-fast,mlp-2", "--n", "64", "--repeats", "1",
                     "--no-compile", "--no-busy")  # fmt: skip
    for name in ("resmlp-fast", "mlp-2"):  # shipped weights, and an architecture with random weights
        r = res["results"][name]
        assert {"default_quiet", "eager_quiet", "torchscript_quiet"} <= set(r) and r["eager_quiet"]["median_ms"] > 0
    assert res["paper_ms"]["mlp-2"] == TABLE4["mlp-2"]["runtime_ms"] and res["paper_ms"]["gct-fkp"] == 382.2


def test_bench_gct_budget(tmp_path):
    plot, records = tmp_path / "gct_budget.png", tmp_path / "records"
    res, text = _run(
        "bench_gct_budget", tmp_path, "--only", "muon1e2b128", "muon2e3", "--n-total", "1000", "--n-train", "300",
        "--epochs", "1", "--records", str(records), "--runs", str(tmp_path / "runs"), "--plot", str(plot),
    )  # fmt: skip
    assert set(res["variants"]) == {"muon1e2b128", "muon2e3"} and plot.stat().st_size > 5000
    rec = res["variants"]["muon1e2b128"]
    assert rec["config"]["batch_size"] == 128 and rec["config"]["optimizer"] == "muon"
    assert rec["config"]["n_train"] == 300 and len(rec["history"]) == 1
    assert (tmp_path / "bench_gct_budget.txt").read_text().startswith("variant") and "muon2e3" in text
    # the report alone rebuilds the same table from the records
    again, _ = _run("bench_gct_budget", tmp_path, "--report-only", "--records", str(records), "--plot", "-")
    assert again == res


def test_bench_survey_on_the_surveys_own_sample_finds_the_surveys_maxima(tmp_path):
    # with the survey's seed and size the sample is the survey's leg sets: the maxima and the counts
    # of pairs inside and across the boundary must be the survey's own, and its threshold their rule
    res, _ = _run("bench_survey", tmp_path, "--n", "256", "--seed", "20270", "--platforms", "paper-platform-pivot",
                  "height-0.3x", "--out-txt", "-")  # fmt: skip
    assert [r["platform"] for r in res["records"]] == ["paper-platform-pivot", "height-0.3x"]
    for rec in res["records"]:
        s = rec["survey"]
        assert rec["n_sets"] == s["n_poses"] == res["survey_poses"] == 256
        assert rec["n_across_pairs"] == s["n_across"] and rec["across_max_det"] == s["max_across_det"]
        assert rec["n_inside_pairs"] == s["n_ambiguous"] and rec["inside_max_det"] == s["max_ambiguous_det"]
        rule = max(0.25 * s["median_det"], 3 * rec["inside_max_det"], 3 * rec["across_max_det"])
        assert abs(rule - s["det_threshold"]) < 1e-12 and rec["uncovered_inside"] == rec["uncovered_ring"] == 0
        assert 0 < rec["across_ring_max_det"] < s["det_threshold"]
    assert res["records"][0]["n_across_pairs"] == 6 and res["records"][1]["n_inside_pairs"] > 0


def test_bench_heldout_scales_the_threshold_once_and_gives_it_back(tmp_path):
    import torch

    import gspfk
    from benchmarks.bench_heldout import scale_threshold
    from gspfk.solver.branch import branch_survey

    g, box = gspfk.GSPGeometry.paper().to(dtype=torch.float64), gspfk.TABLE1_BOX
    own = branch_survey(g, box)
    try:
        for _ in range(2):  # (twice: the factor applies to the survey's own, never compounds)
            scale_threshold(g, box, 1.27)
            s = branch_survey(g, box)
            assert abs(s.det_threshold - 1.27 * own.det_threshold) < 1e-12 and s.median_det == own.median_det
    finally:
        scale_threshold(g, box, 1.0)
    assert branch_survey(g, box) == own
    res, _ = _run("bench_heldout", tmp_path, "--smoke", "--platforms", "paper", "--no-metres", "--threshold-scale",
                  "1.27", "--out-txt", "-")  # fmt: skip
    assert [r["poses"] for r in res["records"]] == ["in box", "just outside"]
    for r in res["records"]:
        assert r["threshold_scale"] == 1.27 and sum(r[k] for k in ("exact", "flagged", "not_converged", "outside",
                                                                   "silent")) == r["n"] == 200  # fmt: skip


def test_bench_versions_loads_a_revision_beside_this_code_and_compares_answers(tmp_path):
    import copy
    import shutil

    import torch

    from benchmarks import bench_versions

    if shutil.which("git") is None or not (ROOT / ".git").exists():
        pytest.skip("not a git checkout")
    base = bench_versions.load_base("HEAD", tmp_path)  # (the timing itself: a minute of compiling, not here)
    import gspfk

    assert base.__name__ == "gspfk_base" and base.__file__.startswith(str(tmp_path))
    assert torch.equal(base.GSPGeometry.paper().base_points_mm, gspfk.GSPGeometry.paper().base_points_mm)
    legs = bench_versions._inputs(8)["default"]
    sol = gspfk.forward_kinematics(gspfk.GSPGeometry.paper(), legs, tol_mm=1e-9, box=None)
    assert bench_versions._agree("default", sol, sol)
    moved = copy.copy(sol)
    moved.position_mm = sol.position_mm + 1e-6
    assert not bench_versions._agree("default", moved, sol)
    bad = subprocess.run([sys.executable, "-m", "benchmarks.bench_versions", "--base", "no-such-revision-xyz"],
                         capture_output=True, text=True, cwd=ROOT)  # fmt: skip
    assert bad.returncode != 0 and "cannot take gspfk at 'no-such-revision-xyz'" in bad.stderr
