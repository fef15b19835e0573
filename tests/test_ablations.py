"""The ablation record's statistics (t quantile, t-interval, Welch interval, verdicts) and the record itself."""

import json
import math
import random

import pytest

from gspfk.learning.metrics import TABLE3_KEYS
from gspfk.paper import TABLE6, TABLE7
from gspfk.report import ablations
from gspfk.report.ablations import (
    CLAIMS,
    TABLE6_MODELS,
    TABLE7_MODELS,
    evaluate_claims,
    load_record,
    mean_interval,
    summarize,
    t_quantile,
    verdict,
    welch_interval,
)

# Student-t quantiles from printed tables (df: t_0.975), and t_0.95 at df 4
T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 10: 2.228, 30: 2.042}


@pytest.mark.parametrize("df", sorted(T975))
def test_t_quantile_matches_the_printed_table(df):
    assert t_quantile(0.975, df) == pytest.approx(T975[df], abs=6e-4)


def test_t_quantile_tends_to_the_normal_and_rejects_bad_arguments():
    assert t_quantile(0.95, 4) == pytest.approx(2.132, abs=6e-4)
    assert t_quantile(0.975, 1e6) == pytest.approx(1.95996, abs=1e-4)
    assert t_quantile(0.975, 2.5) > t_quantile(0.975, 3)  # heavier tails at fewer degrees of freedom
    for p, df in ((0.5, 3), (1.0, 3), (0.3, 3), (0.975, 0)):
        with pytest.raises(ValueError):
            t_quantile(p, df)


def test_mean_interval_is_mean_plus_minus_t_times_the_standard_error():
    iv = mean_interval([1.0, 1.3, 0.9])
    mean = 3.2 / 3
    std = math.sqrt(((1 - mean) ** 2 + (1.3 - mean) ** 2 + (0.9 - mean) ** 2) / 2)
    assert iv["mean"] == pytest.approx(mean) and iv["std"] == pytest.approx(std)
    assert iv["sem"] == pytest.approx(std / math.sqrt(3))
    assert iv["half_width"] == pytest.approx(4.3027 * std / math.sqrt(3), rel=1e-4)
    assert iv["lo"] < mean < iv["hi"]
    with pytest.raises(ValueError):
        mean_interval([1.0])


def test_the_95_percent_interval_covers_the_true_mean_about_95_percent_of_the_time():
    rng = random.Random(0)
    covered = 0
    for _ in range(2000):
        iv = mean_interval([rng.gauss(5.0, 2.0) for _ in range(3)])
        covered += iv["lo"] <= 5.0 <= iv["hi"]
    assert 0.93 < covered / 2000 < 0.97  # a z-interval (1.96) would cover about 80% at n = 3


def test_welch_interval_matches_the_hand_computed_formula():
    a, b = [1.0, 1.3, 0.9], [2.0, 2.4, 1.7, 2.2]
    w = welch_interval(a, b)
    va, vb = mean_interval(a)["sem"] ** 2, mean_interval(b)["sem"] ** 2
    df = (va + vb) ** 2 / (va**2 / 2 + vb**2 / 3)
    assert w["diff"] == pytest.approx(sum(a) / 3 - sum(b) / 4)
    assert w["se"] == pytest.approx(math.sqrt(va + vb)) and w["df"] == pytest.approx(df)
    assert w["hi"] - w["lo"] == pytest.approx(2 * t_quantile(0.975, df) * math.sqrt(va + vb))


def test_verdicts_replicate_contradict_or_cannot_tell():
    good, bad = [1.0, 1.1, 0.9], [2.0, 2.1, 1.9]
    assert verdict(good, bad) == "replicates"
    assert verdict(bad, good) == "contradicted"
    assert verdict([1.0, 2.0, 0.5], [1.2, 2.2, 0.4]) == "cannot be told apart"
    assert verdict(bad, good, lower_is_better=False) == "replicates"  # accuracies: higher is better


def test_claims_cover_tables_6_and_7_and_name_models_the_paper_has():
    assert {c[1] for c in CLAIMS} | {c[2] for c in CLAIMS} == set(TABLE6_MODELS) | set(TABLE7_MODELS)
    assert set(TABLE6_MODELS) == set(TABLE6) and set(TABLE7_MODELS) == set(TABLE7)
    for _, better, worse, metric in CLAIMS:  # each claim is the paper's own ordering
        paper = TABLE6 if metric == "trans_median_mm" else {**TABLE7, **TABLE6}
        assert paper[better][metric] < paper[worse][metric]


def _fake_rows(seed=0):
    rng = random.Random(seed)
    rows = []
    for i, model in enumerate(dict.fromkeys(TABLE6_MODELS + TABLE7_MODELS)):
        for s in range(3):
            m = {k: 1.0 + i + 0.01 * rng.random() for k in TABLE3_KEYS}
            rows.append({"model": model, "seed": s, "metrics": m})
    return rows


def test_summarize_and_evaluate_claims_on_synthetic_rows():
    rows = _fake_rows()
    s = summarize(rows, TABLE3_KEYS)
    assert set(s) == set(TABLE6_MODELS) | set(TABLE7_MODELS) and s["gct-fkp"]["rot_median_deg"]["n"] == 3
    v = {c["claim"]: c for c in evaluate_claims(rows)}
    assert len(v) == len(CLAIMS)
    # gct-fkp is first (the smallest errors), so "9D beats X" replicates; Euler comes right after it
    assert v["9D beats euler"]["verdict"] == "replicates"
    assert v["Euler is worse than quaternion"]["verdict"] == "contradicted"
    assert not summarize(rows[:1], TABLE3_KEYS)  # one seed: no interval
    assert all(c["paired_n"] == 3 for c in v.values())


def test_pairing_by_seed_removes_the_shared_seed_effect():
    luck = {0: 0.4, 1: -0.3, 2: 0.1}  # what a seed does to every variant alike
    a = {s: 1.0 + x + 0.01 * s for s, x in luck.items()}
    b = {s: 1.2 + x - 0.01 * s for s, x in luck.items()}
    assert verdict(list(a.values()), list(b.values())) == "cannot be told apart"
    p = ablations.paired_interval(a, b)
    assert p["hi"] < 0 and p["diff"] == pytest.approx(-0.18) and p["n"] == 3
    assert ablations.paired_interval(a, {0: 1.0, 5: 2.0}) is None  # one common seed


def test_the_shipped_record_has_three_seeds_per_variant():
    rec = load_record()
    for name in set(TABLE6_MODELS) | set(TABLE7_MODELS):
        seeds = [r["seed"] for r in rec["rows"] if r["model"] == name]
        assert len(set(seeds)) >= 3, (name, seeds)


def test_the_shipped_record_is_one_equal_budget_with_consistent_verdicts():
    rec = load_record()
    assert ablations.RECORD_PATH.is_file() and rec["rows"]
    assert {r["steps"] for r in rec["rows"]} == {rec["budget"]["steps"]}  # one equal budget
    assert {r["model"] for r in rec["rows"]} <= set(TABLE6_MODELS) | set(TABLE7_MODELS)
    assert all(len(r["history"]) == rec["budget"]["epochs"] for r in rec["rows"])
    assert rec["test"]["seed"] == 2024

    # the stored summary and verdicts are what the rows give (nothing edited by hand)
    def as_json(x):
        return json.loads(json.dumps(x))  # floats survive the round trip exactly

    assert as_json(summarize(rec["rows"], TABLE3_KEYS)) == rec["summary"]
    assert as_json(evaluate_claims(rec["rows"])) == rec["verdicts"]


def test_load_record_names_a_missing_file(tmp_path):
    with pytest.raises(FileNotFoundError, match="bench_ablations"):
        load_record(tmp_path / "nope.json")


def test_the_benchmark_aggregates_runs_into_a_table_and_a_plot(tmp_path, monkeypatch):
    from benchmarks import bench_ablations as bench

    monkeypatch.setattr(bench, "PACKAGE_COPY", tmp_path / "pkg" / "ablations.json")
    runs = tmp_path / "runs"
    runs.mkdir()
    for r in _fake_rows():
        (runs / f"{r['model']}-s{r['seed']}.json").write_text(json.dumps({**r, "steps": 252, "history": []}))
    rec = bench.aggregate(runs, 4, tmp_path / "ablations.json")
    assert rec["budget"]["steps"] == 252 and len(rec["rows"]) == 21
    assert json.loads((tmp_path / "pkg" / "ablations.json").read_text()) == rec
    text = bench.table_text(rec)
    assert "9D beats euler" in text and "replicates" in text and "gct-fkp-10d" in text
    bench.plot(rec, tmp_path / "ablations.png")
    assert (tmp_path / "ablations.png").stat().st_size > 10_000


def test_record_markdown_lists_every_variant_and_verdict():
    rows = _fake_rows()
    rec = {
        "budget": dict(steps=252, epochs=4, n_train=32_000, batch_size=512),
        "test": dict(n=20_000, seed=2024),
        "rows": rows,
        "summary": summarize(rows, TABLE3_KEYS),
        "verdicts": evaluate_claims(rows),
    }
    text = ablations.record_markdown(rec)
    for name in set(TABLE6_MODELS) | set(TABLE7_MODELS):
        assert f"| {name} | 3 |" in text
    assert text.count("replicates") + text.count("contradicted") + text.count("cannot be told") == 2 * len(CLAIMS)
    partial = {**rec, "rows": rows[:2], "summary": summarize(rows[:2], TABLE3_KEYS), "verdicts": []}
    assert "no claim has two variants" in ablations.record_markdown(partial)
