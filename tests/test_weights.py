"""Weights as safetensors + JSON: round trips, clear errors, and the shipped models."""

import json

import pytest
import torch

import gspfk
from gspfk.learning.train import CheckpointMismatchError
from gspfk.learning.weights import PRETRAINED, load_pretrained, save_pretrained
from gspfk.nn import TINY_KWARGS, build_model, model_family


@pytest.mark.parametrize("name", ["gct-fkp", "mlp-1", "resmlp"])
def test_save_and_load_round_trip(tmp_path, name):
    torch.manual_seed(0)
    model = build_model(name, **TINY_KWARGS[model_family(name)])
    path = save_pretrained(model, tmp_path / name, name=name, meta={"command": "test"})
    assert path.suffix == ".safetensors" and (tmp_path / f"{name}.json").is_file()
    back = gspfk.load_model(path)
    legs = gspfk.inverse_kinematics(
        gspfk.GSPGeometry.paper(), *gspfk.sample_poses(16, generator=torch.Generator().manual_seed(1))[::2]
    )
    torch.testing.assert_close(back.predict(legs).position_mm, model.predict(legs).position_mm)
    assert back.pretrained_info["command"] == "test" and back.registry_name == name
    with pytest.raises(CheckpointMismatchError, match="holds model"):
        gspfk.load_model(path, model="resmlp" if name != "resmlp" else "mlp-1")
    assert not list(tmp_path.glob("*.tmp*"))


def test_broken_pretrained_files_raise_clear_errors(tmp_path):
    model = build_model("mlp-1", width=8)
    path = save_pretrained(model, tmp_path / "m", name="mlp-1")
    path.write_bytes(b"\x00\x01 not safetensors")
    with pytest.raises(CheckpointMismatchError, match="safetensors"):
        gspfk.load_model(path)
    path = save_pretrained(model, tmp_path / "m", name="mlp-1")
    meta = json.loads((tmp_path / "m.json").read_text())
    meta["model_kwargs"] = {"width": 16}
    (tmp_path / "m.json").write_text(json.dumps(meta))
    with pytest.raises(CheckpointMismatchError, match="do not fit"):
        gspfk.load_model(path)
    (tmp_path / "m.json").write_text("{not json")
    with pytest.raises(CheckpointMismatchError, match="model description"):
        gspfk.load_model(path)
    with pytest.raises(FileNotFoundError):
        gspfk.load_model(tmp_path / "missing.safetensors")


@pytest.mark.skipif(not PRETRAINED, reason="no weights shipped in gspfk/pretrained")
@pytest.mark.parametrize("name", sorted(PRETRAINED))
def test_shipped_weights_reproduce_their_recorded_metrics(name):
    from gspfk.paper import table3_row

    info = PRETRAINED[name]
    model = load_pretrained(name)
    assert model.registry_name == info["model"]
    # fresh poses, a seed never used for training or for the recorded metrics
    m = table3_row(model, n=20_000, seed=4242)
    rec = info["metrics"]
    # within 15% (plus a floor) of the recorded Table 3 row: a different 20k sample, same model
    for key in ("trans_median_mm", "rot_median_deg"):
        assert m[key] <= 1.15 * rec[key] + 1e-3, (key, m[key], rec[key])
    for key in ("trans_acc_1mm", "rot_acc_1deg"):
        assert m[key] >= rec[key] - 1.0, (key, m[key], rec[key])


def test_load_pretrained_names():
    if not PRETRAINED:
        with pytest.raises(FileNotFoundError):
            load_pretrained("best")
        return
    with pytest.raises(KeyError, match="choose from"):
        load_pretrained("no-such-model")
    best = load_pretrained("best")
    # "best" is a drop-in init=... for the paper's platform: the conditioned models are not candidates
    medians = {k: v["metrics"]["trans_median_mm"] for k, v in PRETRAINED.items() if not v.get("conditioned")}
    assert best.pretrained_name == min(medians, key=medians.get)
    # shipped weights predict through ONNX Runtime where it is installed (gspfk.nn.inference)
    assert best.inference_backend == ("onnxruntime" if gspfk.nn.onnxruntime_available() else "eager")
    assert best.registry_name == PRETRAINED[best.pretrained_name]["model"]
