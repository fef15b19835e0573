"""Each benchmark script runs end to end on tiny sizes and prints its JSON line (no timing asserted:
speed claims live in the benchmarks' own output, not in tests)."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"


def _run(script, *args):
    out = subprocess.run([sys.executable, str(BENCH / script), *args], check=True, capture_output=True, text=True)
    first_json = next(line for line in out.stdout.splitlines() if line.startswith("{"))
    return json.loads(first_json), out.stdout


def test_bench_dataset():
    res, _ = _run("bench_dataset.py", "--n", "2000", "--repeats", "1")
    assert res["n_poses"] == 2000 and res["generate_s"] > 0


def test_bench_newton():
    res, _ = _run("bench_newton.py", "--n", "64", "--n-loop", "8", "--repeats", "1")
    assert res["newton_converged"] == 1.0 and res["batching_gain_per_pose"] > 0


@pytest.mark.parametrize("method", ["newton", "lm"])
def test_bench_newton_study(method):
    res, text = _run("bench_newton_study.py", "--n", "64", "--method", method)
    assert {r["init"] for r in res["rows"]} == {"randn", "home"} and len(res["rows"]) == 8
    assert "GCT-FKP (paper)" in text and "Ours+NR (paper)" in text


def test_bench_models():
    res, _ = _run("bench_models.py", "--models", "mlp-1", "--batch", "64", "--train-batch", "32", "--repeats", "1")
    (r,) = res["results"]
    assert r["model"] == "mlp-1" and r["params"] == 15006 and r["frozen_inference_ms_batch"] > 0
