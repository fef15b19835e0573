"""``gspfk reproduce``: every table and figure in the report, and resuming from what is saved."""

import json

import pytest
import torch

import gspfk.report.reproduce as rp
from gspfk.settings import intra_op_threads

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def report_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce")
    rp.reproduce(out, "fast", progress=False, threads=1, log=lambda *a: None)
    return out


def test_report_has_every_table_and_figure_beside_the_paper(report_dir):
    md = (report_dir / "report.md").read_text()
    for heading in ("Table 3", "Fig. 6", "Fig. 7", "Table 4", "Table 5", "Fig. 8", "Table 6", "Table 7"):
        assert f"## {heading}" in md, heading
    for fig in ("fig6.png", "fig7.png", "fig8.png"):
        assert (report_dir / fig).stat().st_size > 10_000
    for name in rp.ONE_PLATFORM_PRETRAINED:
        assert f"| {name} | ours |" in md and f"make_pretrained {name}" in md
    assert md.count("| paper |") >= len(rp.TABLE3) + len(rp.TABLE4)
    assert "| gct-fkp | ours, seed spread (max - min) |" in md  # two seeds
    assert "tiny models: a toy" in md  # the fast preset says what it is
    html = (report_dir / "report.html").read_text()
    assert html.count("data:image/png;base64,") == 3 and "<table>" in html
    # the numbers in the report are the saved steps' numbers
    t3 = json.loads((report_dir / "steps" / "table3.json").read_text())
    m = t3["rows"]["resmlp"]["metrics"]
    assert f"| resmlp | ours | {m['trans_median_mm']:.2f} |" in md


def test_resume_reruns_only_what_is_missing(report_dir, monkeypatch):
    step = report_dir / "steps" / "run_gct-fkp-euler_s0.json"
    before = json.loads(step.read_text())
    step.unlink()

    def must_not_run(*a, **k):
        raise AssertionError("a finished step ran again")

    monkeypatch.setattr(rp, "_step_table3", must_not_run)
    monkeypatch.setattr(rp, "_step_newton", must_not_run)
    rp.reproduce(report_dir, "fast", progress=False, threads=1, log=lambda *a: None)
    after = json.loads(step.read_text())
    # the training run itself resumed from its checkpoint: same model, same metrics
    assert after["metrics"] == before["metrics"] and after["epochs"] == before["epochs"]


def test_another_preset_in_the_same_directory_is_refused(report_dir):
    with pytest.raises(ValueError, match="another preset"):
        rp.reproduce(report_dir, "cpu", progress=False)
    with pytest.raises(ValueError, match="unknown preset"):
        rp.reproduce(report_dir / "x", "huge", progress=False)


def test_thread_setting_is_restored_and_checked():
    n = torch.get_num_threads()
    with intra_op_threads(1):
        assert torch.get_num_threads() == 1
    assert torch.get_num_threads() == n
    with intra_op_threads(None):
        assert torch.get_num_threads() == n
    with pytest.raises(ValueError, match="threads"):
        intra_op_threads(0)


def test_a_step_is_reused_only_for_the_same_version_and_weights(report_dir, monkeypatch):
    ran = []

    def record(name):
        def step(*a, **k):
            ran.append(name)
            return json.loads((report_dir / "steps" / f"{name}.json").read_text())

        return step

    monkeypatch.setattr(rp, "_step_table3", record("table3"))
    monkeypatch.setattr(rp, "_step_newton", record("newton"))
    t3 = report_dir / "steps" / "table3.json"
    saved = json.loads(t3.read_text())
    assert saved["key"] == rp.step_key("fast", "table3")
    # the shipped weights changed since the step was saved (a checksum in its key differs): it runs again
    saved["key"]["weights_sha256"]["resmlp"] = "0" * 64
    t3.write_text(json.dumps(saved))
    rp.reproduce(report_dir, "fast", progress=False, threads=1, log=lambda *a: None)
    assert ran == ["table3"]
    # another package version: every step runs again, the training runs from scratch
    monkeypatch.setattr(rp, "__version__", "0.0.0-other")
    monkeypatch.setattr(rp, "_step_ablation", lambda p, out, name, seed, progress: ran.append(name) or {})
    monkeypatch.setattr(rp, "_report", lambda *a: "")
    monkeypatch.setattr(rp, "html_page", lambda *a: "")
    monkeypatch.setattr(rp, "_fig6", lambda *a: None)
    monkeypatch.setattr(rp, "_fig7", lambda *a: None)
    monkeypatch.setattr(rp, "_fig8", lambda *a: None)
    ran.clear()
    rp.reproduce(report_dir, "fast", progress=False, threads=1, log=lambda *a: None)
    assert ran[:2] == ["table3", "newton"] and len(ran) == 2 + sum(rp.TABLE6_RUNS.values()) + len(rp.TABLE7_RUNS)
    assert not rp._written_by_this_version(report_dir / "runs" / "gct-fkp-s0")


@pytest.mark.parametrize("text", ["{not json", "[1, 2]", "\xff\xfe"])
def test_a_damaged_preset_marker_is_one_line_naming_the_file(tmp_path, text, capsys):
    from gspfk import cli

    steps = tmp_path / "out" / "steps"
    steps.mkdir(parents=True)
    (steps / "preset.json").write_bytes(text.encode("latin-1"))
    with pytest.raises(ValueError, match=r"preset\.json \(the run's preset\)"):
        rp.reproduce(tmp_path / "out", "fast", progress=False, threads=1, log=lambda *a: None)
    assert cli.main(["reproduce", "--out", str(tmp_path / "out"), "--preset", "fast", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "preset.json" in err and "Traceback" not in err
