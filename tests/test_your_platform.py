"""Your platform through the command line and the trainer (issue 27): ``train`` and ``evaluate`` with
``--platform``, a platform's own dataset, ``workspace``, ``calibrate`` from a CSV with an outlier, and
``export`` as URDF and MJCF."""

import json
import xml.etree.ElementTree as ET

import pytest
import torch

import gspfk
from gspfk import cli
from gspfk.calibration import hinge_error_mm, perturbed_geometry
from gspfk.calibration.measurements import read_measurements, write_measurements
from gspfk.data import DatasetSpec, build_dataset
from gspfk.learning.config import TrainConfig
from gspfk.platform import Platform, platform_dict, platform_from_dict
from gspfk.platforms.file import load_platform


def _small() -> Platform:
    return load_platform("small-hexapod")


# ---------------------------------------------------------------------------- a platform's dataset
def test_a_platforms_dataset_lies_in_its_box_within_its_limits_and_has_its_own_key():
    p = _small()
    spec = DatasetSpec.for_platform(p, n=600, seed=4)
    train, test = build_dataset(spec)
    x, R = torch.cat([train.position_mm, test.position_mm]), torch.cat([train.rotation, test.rotation])
    assert len(x) == 600 and bool(p.workspace.contains(x, R).all()) and bool(p.margins(x, R).feasible.all())
    legs = gspfk.inverse_kinematics(p.geometry, x, R)
    assert torch.allclose(torch.cat([train.leg_lengths_mm, test.leg_lengths_mm]), legs, atol=1e-9)
    assert spec.key() != DatasetSpec(n=600, seed=4).key()
    assert spec.platform().geometry == p.geometry and spec.platform().limits == p.limits
    assert "workspace" not in DatasetSpec(n=600, seed=4).as_dict()  # (the paper's key is unchanged)


def test_platform_plain_data_round_trips_and_names_a_bad_key():
    p = _small()
    d = json.loads(json.dumps(platform_dict(p)))
    q = platform_from_dict(d)
    assert (q.name, q.geometry, q.workspace, q.limits) == (p.name, p.geometry, p.workspace, p.limits)
    with pytest.raises(ValueError, match="keys geometry, limits, name, workspace"):
        platform_from_dict({k: v for k, v in d.items() if k != "limits"})
    with pytest.raises(TypeError, match="Platform"):
        platform_dict(p.geometry)


def test_train_config_keeps_the_platform_as_plain_data_and_refuses_a_pivot():
    p = _small()
    c = TrainConfig.preset("fast", platform=p)
    assert isinstance(c.platform, dict) and c.get_platform().geometry == p.geometry
    assert c.dataset_spec().workspace is not None
    with pytest.raises(ValueError, match="pivot"):
        TrainConfig.preset("fast", platform=p, pivot="platform")


# ---------------------------------------------------------------------------- train, evaluate
def test_cli_train_and_evaluate_on_a_platform_file(tmp_path, capsys):
    run = tmp_path / "run"
    argv = ["train", "--platform", "small-hexapod", "--preset", "fast", "--epochs", "1", "--out", str(run)]
    assert cli.main([*argv, "--quiet", "--cache-dir", str(tmp_path / "cache")]) == 0
    capsys.readouterr()
    ckpt = torch.load(run / "checkpoint.pt", weights_only=True)
    assert ckpt["train_config"]["platform"]["name"] == "small-hexapod"
    assert (
        cli.main(["evaluate", str(run), "--platform", "small-hexapod", "--seed", "3", "--n-test", "50", "--json"]) == 0
    )
    m = json.loads(capsys.readouterr().out)
    assert m["platform"] == "small-hexapod" and m["n"] == 50
    assert cli.main(["evaluate", str(run), "--platform", "paper", "--seed", "3", "--n-test", "50"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "learned another platform" in err and "--platform" in err


# ---------------------------------------------------------------------------- workspace
def test_cli_workspace_writes_its_figures_and_a_strict_json_summary(tmp_path, capsys):
    out = tmp_path / "ws"
    argv = ["workspace", "--platform", "small-hexapod", "--out", str(out), "--resolution", "7", "--mode-grid", "0"]
    assert cli.main(argv) == 0
    summary = json.loads((out / "summary.json").read_text())  # (strict JSON: no NaN)
    assert summary["files"] and all((out / f).is_file() for f in summary["files"])
    assert any(f.endswith(".png") for f in summary["files"])
    assert "NaN" not in (out / "summary.json").read_text()


# ---------------------------------------------------------------------------- calibrate
def _measured(tmp_path, n=40, outlier=True):
    nominal = _small()
    truth = perturbed_geometry(nominal.geometry, 1.0, generator=torch.Generator().manual_seed(2))
    d = gspfk.make_dataset(Platform("built", truth, nominal.workspace), n, seed=8)
    legs = d.leg_lengths_mm.clone()
    if outlier:
        legs[7, 2] += 100.0  # one reading 100 mm off
    path = write_measurements(tmp_path / "meas.csv", legs, d.position_mm, d.rotation)
    return nominal, truth, path


def test_cli_calibrate_from_a_csv_survives_an_outlier_and_names_its_line(tmp_path, capsys):
    nominal, truth, csv = _measured(tmp_path)
    out, report = tmp_path / "calibrated.toml", tmp_path / "report.json"
    argv = ["calibrate", "--platform", "small-hexapod", "--measurements", str(csv), "--out", str(out)]
    assert cli.main([*argv, "--report", str(report)]) == 0
    capsys.readouterr()
    cal = load_platform(out)
    assert cal.limits == nominal.limits and cal.workspace == nominal.workspace
    before = float(hinge_error_mm(nominal.geometry, truth).max())
    after = float(hinge_error_mm(cal.geometry, truth).max())
    assert before > 0.5 and after < 0.05 * before, (before, after)
    rep = json.loads(report.read_text())
    assert rep["redundancy"] > 0 and rep["n_measurements"] == 40
    lines = read_measurements(csv).lines
    assert lines[7] in [o["line"] for o in rep["outliers"]]


def test_cli_calibrate_bad_csv_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("l1_mm,l2_mm\n1,2\n")
    argv = ["calibrate", "--platform", "small-hexapod", "--measurements", str(bad), "--out", str(tmp_path / "o.toml")]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "bad.csv" in err and not (tmp_path / "o.toml").exists()


# ---------------------------------------------------------------------------- export
@pytest.mark.parametrize("fmt", ["urdf", "mjcf"])
def test_cli_export_writes_xml_of_the_platform(tmp_path, capsys, fmt):
    path = tmp_path / f"hex.{'xml' if fmt == 'mjcf' else 'urdf'}"
    assert cli.main(["export", "--platform", "small-hexapod", "--format", fmt, "--out", str(path)]) == 0
    root = ET.parse(path).getroot()
    assert root.tag == ("mujoco" if fmt == "mjcf" else "robot")
    text = path.read_text()
    assert text.count("<joint") >= 18  # six legs, at least three joints each


# ---------------------------------------------------------------------------- feasibility of FK answers
def test_fk_answers_carry_feasibility_and_margins_and_the_stroke_is_enforced():
    p = _small()
    d = gspfk.make_dataset(p, 40, seed=1)
    sol = gspfk.forward_kinematics(p, d.leg_lengths_mm)
    assert bool(sol.feasible.all()) and sol.limit_margins.leg_min_mm.shape == (40, 6)
    want = p.margins(d.position_mm, d.rotation)
    for got, ref in zip(sol.limit_margins, want, strict=True):
        assert torch.allclose(got, ref, atol=1e-6)
    one = gspfk.forward_kinematics(p, d.leg_lengths_mm[0])  # (the one-pose path)
    assert one.feasible.shape == () and bool(one.feasible) and one.limit_margins.top_joint_deg.shape == (6,)
    legs = d.leg_lengths_mm.clone()
    legs[3, 2] = 500.0  # beyond the 420 mm stroke
    with pytest.raises(ValueError, match=r"pose 3 leg 3 is 500 mm, outside the platform's stroke \[280, 420\]"):
        gspfk.forward_kinematics(p, legs)
    loose = gspfk.forward_kinematics(p, legs, strict=False)
    assert not bool(loose.feasible[3]) and int(loose.feasible.sum()) == 39
    assert float(loose.limit_margins.leg_max_mm[3, 2]) < 0 and not bool(loose.in_workspace[3])
    with pytest.raises(TypeError, match="strict"):
        gspfk.forward_kinematics(p, legs, strict=0)
    plain = gspfk.forward_kinematics(p.geometry, legs)  # a geometry has no limits: nothing refused
    assert plain.limit_margins is None and bool(plain.feasible.all())
    traj = gspfk.solve_trajectory(p, d.leg_lengths_mm[:4, None])
    assert traj.feasible.shape == (4, 1) and traj.limit_margins.leg_max_mm.shape == (4, 1, 6)
