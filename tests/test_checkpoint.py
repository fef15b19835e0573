"""gspfk.learning.checkpoint: checksums, the metadata schema checked before anything is built, NaN weights."""

import json
import resource

import pytest
import torch

import gspfk
from gspfk.learning.checkpoint import METADATA_SCHEMA, CheckpointMismatchError, file_sha256, load_weights
from gspfk.learning.weights import PRETRAINED, PRETRAINED_DIR, save_pretrained
from gspfk.nn import build_model


@pytest.fixture
def saved(tmp_path):
    torch.manual_seed(0)
    path = save_pretrained(build_model("mlp-1", width=8), tmp_path / "m", name="mlp-1", meta={"command": "test"})
    return path, tmp_path / "m.json"


def _edit(meta_path, **changes):
    info = json.loads(meta_path.read_text())
    info.update(changes)
    meta_path.write_text(json.dumps(info))


def test_a_bit_flipped_weights_file_is_refused(saved):
    path, _ = saved
    gspfk.load_model(path)  # intact: loads
    data = bytearray(path.read_bytes())
    data[-3] ^= 0x04  # one bit of the last tensor's bytes: still valid safetensors
    path.write_bytes(bytes(data))
    with pytest.raises(CheckpointMismatchError, match="checksum"):
        gspfk.load_model(path)


def test_shipped_metadata_carries_the_checksum_of_its_weights():
    assert PRETRAINED
    for name, info in PRETRAINED.items():
        assert set(METADATA_SCHEMA) <= set(info), name
        assert info["sha256"] == file_sha256(PRETRAINED_DIR / f"{name}.safetensors"), name


@pytest.mark.parametrize(
    "content,match",
    [
        ([], "JSON object"),
        ({"model": 5}, "'model' must be a str"),
        ({"dtype": "os"}, "dtype must be one of"),
        ({"model": "no-such-net"}, "unknown model"),
        ({"model_kwargs": {"width": float("nan")}}, "finite JSON scalars"),
        ({"model_kwargs": []}, "'model_kwargs' must be a dict"),
        ({"sha256": 3}, "'sha256' must be a str"),
        ({"sha256": "ab"}, "64 lowercase hex"),
    ],
)
def test_metadata_is_validated_before_anything_is_built(saved, content, match):
    path, meta_path = saved
    if isinstance(content, list):
        meta_path.write_text(json.dumps(content))
    else:
        _edit(meta_path, **content)
    with pytest.raises(CheckpointMismatchError, match=match):
        gspfk.load_model(path)


def test_a_huge_width_is_refused_without_allocating_the_model(saved):
    path, meta_path = saved
    _edit(meta_path, model_kwargs={"width": 10_000_000})  # 0.67 GB of weights if built
    before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss  # kB on Linux
    with pytest.raises(CheckpointMismatchError, match="do not fit"):
        gspfk.load_model(path)
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before < 200_000


def test_nan_weights_are_refused_and_solve_init_says_so_in_one_line(tmp_path, capsys):
    model = build_model("mlp-1", width=8)
    with torch.no_grad():
        next(model.parameters())[0, 0] = float("nan")
    path = save_pretrained(model, tmp_path / "nan", name="mlp-1")  # checksum of the NaN file: consistent
    with pytest.raises(CheckpointMismatchError, match="NaN"):
        load_weights(path)
    from gspfk import cli

    assert cli.main(["solve", *["1306.7"] * 6, "--init", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "NaN" in err and "Traceback" not in err


def test_shipped_names_are_accepted_wherever_a_model_is(capsys):
    from gspfk import cli

    best = gspfk.load_model("best")
    assert best.pretrained_name == gspfk.load_pretrained("best").pretrained_name
    assert cli.main(["solve", *["1306.7"] * 6, "--init", "best"]) == 0
    assert json.loads(capsys.readouterr().out)["converged"] is True
    assert cli.main(["evaluate", "resmlp-fast", "--n-test", "200", "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    assert m["model"] == "resmlp" and m["n"] == 200
    assert cli.main(["evaluate", str(PRETRAINED_DIR / "mlp-1.safetensors"), "--n-test", "100"]) == 0
    with pytest.raises(FileNotFoundError, match="shipped names"):
        gspfk.load_model("no-such-name")
