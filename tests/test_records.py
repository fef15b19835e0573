"""What the package carries for an installed gspfk: the paper's settings tied to the trainer's
presets, the shipped ablation record, the shipped training curves."""

import json
from pathlib import Path

from gspfk import paper
from gspfk.learning.train import PRESETS, TrainConfig
from gspfk.learning.weights import PRETRAINED
from gspfk.nn.losses import DEFAULT_BETA
from gspfk.report.reproduce import ABLATIONS_RECORD, TABLE6_RUNS, TABLE7_RUNS, ablation_record, shipped_ablations

ROOT = Path(__file__).resolve().parents[1]


def test_the_paper_preset_is_section_4_3_and_table_1():
    p = PRESETS["paper"]
    s = paper.SECTION_4_3
    assert (p["epochs"], p["batch_size"], p["lr"]) == (s["epochs"], s["batch_size"], s["lr"])
    assert DEFAULT_BETA == s["beta"] and TrainConfig.preset("paper").beta == s["beta"]
    assert TrainConfig.preset("paper").optimizer == s["optimizer"].lower()
    assert p["n_total"] == paper.TABLE1["n_poses"]
    assert p["n_eval"] == round(paper.TABLE1["n_poses"] * (1 - paper.TABLE1["train_fraction"]))
    assert TrainConfig.preset("paper").dataset_spec().n_train == round(
        paper.TABLE1["n_poses"] * paper.TABLE1["train_fraction"]
    )


def test_the_test_seeds_live_in_paper():
    import inspect

    assert inspect.signature(paper.table3_row).parameters["seed"].default == paper.TEST_SEED
    assert paper.TEST_SEED != paper.NEWTON_SEED


def test_the_package_carries_the_ablation_runs_of_the_committed_report():
    record = shipped_ablations()
    assert ABLATIONS_RECORD.is_relative_to(Path(paper.__file__).resolve().parent)  # inside the package
    expected = {f"run_{name}_s{s}" for name, n in (TABLE6_RUNS | TABLE7_RUNS).items() for s in range(n)}
    assert set(record["runs"]) == expected and record["preset"] == "cpu"
    committed = ROOT / "benchmarks" / "results" / "reproduce"
    if committed.is_dir():  # a checkout: the record is the committed report's runs
        assert record == json.loads(json.dumps(ablation_record(committed)))


def test_the_shipped_weights_carry_their_training_curves():
    for name, info in PRETRAINED.items():
        h = info["history"]
        if info.get("conditioned"):  # trained by steps (gspfk.learning.train_platforms): a row per eval_every steps
            assert h[-1]["step"] == info["steps"], name
            regimes = info["platform_splits"]["regimes"]  # (a specialist has one)
            keys = {"wall_s"} | {f"{r}_{k}" for r in regimes for k in ("trans_median_mm", "rot_median_deg")}
        else:
            assert len(h) == info["epochs"], name
            keys = {"wall_s", "trans_median_mm", "rot_median_deg"}
        assert all(keys <= set(r) for r in h), name
        assert [r["wall_s"] for r in h] == sorted(r["wall_s"] for r in h), name
