import json

import numpy as np
import pytest
import torch

from gspfk import cli
from gspfk.learning.train import CheckpointMismatchError, TrainConfig, evaluate, load_checkpoint, steps_per_epoch, train
from gspfk.nn import build_model

TINY = dict(model_kwargs={"hidden": 32, "blocks": 1}, n_total=2500, n_eval=500, batch_size=100, lr=2e-3)


def test_training_cuts_loss_and_errors(tmp_path):
    cfg = TrainConfig(model="gct-fkp", epochs=10, **TINY)  # 10 epochs x 20 steps = 200 steps
    res = train(cfg, tmp_path / "run", progress=False, cache_dir=tmp_path)
    h = res.history
    assert len(h) == 10
    assert h[-1]["train_loss"] < 0.5 * h[0]["train_loss"]
    assert h[-1]["trans_mean_mm"] < 0.9 * h[0]["trans_mean_mm"]
    assert h[-1]["rot_mean_deg"] < 0.7 * h[0]["rot_mean_deg"]
    assert (tmp_path / "run" / "metrics.csv").read_text().count("\n") == 11


def test_mlp_baseline_trains(tmp_path):
    cfg = TrainConfig(model="mlp-1", epochs=4, model_kwargs={"width": 64}, n_total=2500, n_eval=500, batch_size=100)
    h = train(cfg, None, progress=False, cache_dir=tmp_path).history
    assert h[-1]["train_loss"] < h[0]["train_loss"]


def test_resume_gives_the_same_next_step(tmp_path):
    kw = dict(model="gct-fkp", **{**TINY, "model_kwargs": {"hidden": 16, "blocks": 1}, "n_total": 1000})
    full = train(TrainConfig(epochs=3, **kw), tmp_path / "a", progress=False, cache_dir=tmp_path)
    train(TrainConfig(epochs=2, **kw), tmp_path / "b", progress=False, cache_dir=tmp_path)
    resumed = train(TrainConfig(epochs=3, **kw), tmp_path / "b", progress=False, cache_dir=tmp_path)
    assert len(resumed.history) == 3
    for (k, a), b in zip(full.model.state_dict().items(), resumed.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    assert resumed.history[-1]["train_loss"] == full.history[-1]["train_loss"]


def test_muon_trains_resumes_and_raw_rotation_loss(tmp_path):
    """optimizer="muon" with the raw 9D loss: the loss falls, the Muon weights move differently from
    AdamW's, and an interrupted run resumes to the same weights (the momentum buffers are saved)."""
    kw = dict(model="resmlp", **{**TINY, "n_total": 1000})  # (constant rate: a 2-epoch run extends to 3)
    kw["model_kwargs"] = {"width": 32, "blocks": 1, "rotation_loss": "raw"}
    full = train(TrainConfig(epochs=3, optimizer="muon", **kw), tmp_path / "a", progress=False, cache_dir=tmp_path)
    assert full.history[-1]["train_loss"] < full.history[0]["train_loss"]
    adamw = train(TrainConfig(epochs=3, optimizer="adamw", **kw), None, progress=False, cache_dir=tmp_path)
    w = full.model.blocks[0].fc1.weight
    assert not torch.allclose(w, adamw.model.blocks[0].fc1.weight)
    train(TrainConfig(epochs=2, optimizer="muon", **kw), tmp_path / "b", progress=False, cache_dir=tmp_path)
    resumed = train(TrainConfig(epochs=3, optimizer="muon", **kw), tmp_path / "b", progress=False, cache_dir=tmp_path)
    for (k, a), b in zip(full.model.state_dict().items(), resumed.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    with pytest.raises(ValueError, match="rotation_loss"):
        build_model("resmlp", rotation="6d", rotation_loss="raw")


def test_weight_averaging_is_what_is_evaluated_saved_and_resumed(tmp_path):
    kw = dict(model="resmlp", **{**TINY, "model_kwargs": {"width": 16, "blocks": 1}, "n_total": 1000}, ema_decay=0.9)
    full = train(TrainConfig(epochs=3, **kw), tmp_path / "a", progress=False, cache_dir=tmp_path)
    blob = torch.load(full.checkpoint, weights_only=True)
    avg, it = blob["state_dict"], blob["train_state_dict"]
    assert blob["ema_n_averaged"] == 3 * steps_per_epoch(800, kw["batch_size"])
    assert any(not torch.equal(avg[k], it[k]) for k in avg)  # the average is not the last iterate
    for k, v in full.model.state_dict().items():  # the returned model is the average
        assert torch.equal(v, avg[k]), k
    # evaluated as saved: the logged metrics are the loaded checkpoint's
    loaded = load_checkpoint(full.checkpoint).model
    legs = full.model.geometry.home_leg_lengths_mm.expand(3, 6)
    torch.testing.assert_close(loaded.predict(legs).position_mm, full.model.predict(legs).position_mm)
    # an interrupted run resumes the average as well as the iterate
    train(TrainConfig(epochs=2, **kw), tmp_path / "b", progress=False, cache_dir=tmp_path)
    resumed = train(TrainConfig(epochs=3, **kw), tmp_path / "b", progress=False, cache_dir=tmp_path)
    for (k, a), b in zip(full.model.state_dict().items(), resumed.model.state_dict().values(), strict=True):
        assert torch.equal(a, b), k
    with pytest.raises(ValueError, match="ema_decay"):
        TrainConfig(ema_decay=1.0)


def test_mismatched_checkpoints_raise(tmp_path):
    kw = dict(**{**TINY, "model_kwargs": {"hidden": 16, "blocks": 1}, "n_total": 500})
    res = train(TrainConfig(model="gct-fkp", epochs=1, **kw), tmp_path / "r", progress=False, cache_dir=tmp_path)
    with pytest.raises(CheckpointMismatchError, match="other settings"):
        train(
            TrainConfig(model="gct-fkp", epochs=1, **{**kw, "lr": 1.0}),
            tmp_path / "r",
            progress=False,
            cache_dir=tmp_path,
        )
    with pytest.raises(CheckpointMismatchError, match="holds model 'gct-fkp', not 'mlp-1'"):
        load_checkpoint(res.checkpoint, model="mlp-1")
    with pytest.raises(CheckpointMismatchError, match="differs"):
        load_checkpoint(res.checkpoint, hidden=96)
    blob = torch.load(res.checkpoint, weights_only=False)
    blob["state_dict"].pop(next(iter(blob["state_dict"])))
    torch.save(blob, tmp_path / "broken.pt")
    with pytest.raises(CheckpointMismatchError, match="weights do not fit"):
        load_checkpoint(tmp_path / "broken.pt")
    torch.save({"x": 1}, tmp_path / "other.pt")
    with pytest.raises(CheckpointMismatchError, match="not a gspfk checkpoint"):
        load_checkpoint(tmp_path / "other.pt")
    model, ckpt = load_checkpoint(res.checkpoint)
    assert ckpt["epoch"] == 0 and not model.training


def test_cli_train_and_evaluate(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("GSPFK_CACHE", str(tmp_path / "cache"))
    out = tmp_path / "cli"
    rc = cli.main(["train", "--model", "mlp-1", "--preset", "fast", "--epochs", "1", "--out", str(out), "--quiet"])
    assert rc == 0 and "Md mm" in capsys.readouterr().out
    assert cli.main(["evaluate", str(out / "checkpoint.pt"), "--json"]) == 0
    m = json.loads(capsys.readouterr().out)
    direct = evaluate(out / "checkpoint.pt")
    assert m["trans_median_mm"] == pytest.approx(direct["trans_median_mm"]) and m["model"] == "mlp-1"
    assert cli.main(["evaluate", str(tmp_path / "missing.pt")]) == 2
    assert "no checkpoint" in capsys.readouterr().err


class _Boom:
    """Unpickling this runs code; a checkpoint loader must never do that."""

    def __reduce__(self):
        import os

        return (os.system, ("touch pwned_by_checkpoint",))


def test_crafted_checkpoint_runs_nothing(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    bad = tmp_path / "evil.pt"
    torch.save({"format": "gspfk-checkpoint-v1", "payload": _Boom()}, bad)
    with pytest.raises(CheckpointMismatchError, match="cannot be read"):
        load_checkpoint(bad)
    assert cli.main(["evaluate", str(bad)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "evil.pt" in err and "Traceback" not in err
    assert cli.main(["solve", *["1306.7"] * 6, "--init", str(bad)]) == 2
    assert not (tmp_path / "pwned_by_checkpoint").exists()


@pytest.mark.parametrize("content", [b"", b"not a checkpoint\n", b"PK\x03\x04truncated"])
def test_corrupt_checkpoints_name_the_path(tmp_path, content):
    p = tmp_path / "bad.pt"
    p.write_bytes(content)
    with pytest.raises(CheckpointMismatchError, match="bad.pt"):
        load_checkpoint(p)
    with pytest.raises(CheckpointMismatchError, match="not a file"):
        load_checkpoint(tmp_path)


@pytest.mark.parametrize(
    "field,value", [("n_train", 0), ("n_train", -5), ("batch_size", 0), ("n_total", 0), ("epochs", 0), ("n_eval", -1)]
)
def test_train_config_validates_sizes(field, value):
    with pytest.raises(ValueError, match=field):
        TrainConfig(**{field: value})


@pytest.mark.parametrize("argv", [["--n-train", "0"], ["--batch-size", "0"], ["--n-total", "0"], ["--epochs", "0"]])
def test_cli_rejects_bad_sizes_with_exit_2(tmp_path, argv, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["train", "--out", str(tmp_path / "x"), *argv])
    assert e.value.code == 2 and argv[0] in capsys.readouterr().err


def test_last_batch_of_one_trains_with_batchnorm(tmp_path):
    # 401 training poses in batches of 100: a last batch of one would break BatchNorm
    cfg = TrainConfig(
        model="mlp-1", model_kwargs={"width": 16}, epochs=1, n_total=1000, n_train=401, batch_size=100, n_eval=50
    )
    res = train(cfg, None, progress=False, cache_dir=tmp_path)
    assert torch.isfinite(torch.tensor(res.history[-1]["train_loss"]))


@pytest.mark.slow
def test_ddp_two_gloo_processes_match_one_process(tmp_path):
    import subprocess
    import sys
    from pathlib import Path

    worker = Path(__file__).parent / "helpers" / "ddp_worker.py"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--standalone", "--nproc-per-node=2", str(worker)]
    env = {**__import__("os").environ, "OMP_NUM_THREADS": "1"}
    subprocess.run(
        [*cmd, str(tmp_path), str(tmp_path / "cache")], check=True, capture_output=True, env=env, timeout=300
    )
    p0 = torch.load(tmp_path / "rank0.pt", weights_only=True)
    p1 = torch.load(tmp_path / "rank1.pt", weights_only=True)
    for k in p0:  # DDP keeps the ranks' parameters identical
        assert torch.equal(p0[k], p1[k]), k
    # one process on the same global batches gets the same parameters and the same losses
    cfg = TrainConfig(
        model="resmlp", model_kwargs={"width": 16, "blocks": 1}, epochs=2, batch_size=64, n_total=640, n_eval=64,
        optimizer="adamw", schedule="onecycle", grad_clip=1.0, standardize=True, device="cpu",
    )  # fmt: skip
    single = train(cfg, None, progress=False, cache_dir=tmp_path / "cache")
    for k, v in single.model.state_dict().items():
        torch.testing.assert_close(p0[k], v, rtol=1e-4, atol=1e-5, msg=k)
    h0 = torch.load(tmp_path / "history0.pt", weights_only=True)
    h1 = torch.load(tmp_path / "history1.pt", weights_only=True)
    for a, b in zip(h0, single.history, strict=True):
        assert a["world_size"] == 2 and b["world_size"] == 1
        assert a["train_loss"] == pytest.approx(b["train_loss"], rel=1e-4)
    # rank 0 alone evaluates the model it saves (and only it reports): rank 1 has no test metrics
    assert all("trans_median_mm" in r for r in h0) and not any("trans_median_mm" in r for r in h1)
    assert [r["train_loss"] for r in h0] == [r["train_loss"] for r in h1]
    ckpt = torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)
    assert ckpt["world_size"] == 2


def test_cli_solve_reports_unreachable_and_ambiguous(capsys):
    assert cli.main(["solve", *["100"] * 6]) == 1
    assert "no pose reproduces these legs" in capsys.readouterr().err
    import gspfk

    p = gspfk.sample_poses(100_000, generator=torch.Generator().manual_seed(0))
    legs = gspfk.inverse_kinematics(gspfk.GSPGeometry.paper(), p.position_mm[15620], p.rotation[15620])
    assert cli.main(["solve", *[str(float(v)) for v in legs]]) == 0
    out = capsys.readouterr()
    assert json.loads(out.out)["ambiguous"] is True and "ambiguous" in out.err


def _set_flush_everywhere(flag: bool) -> None:
    from gspfk.settings import _on_every_thread

    _on_every_thread(lambda: torch.set_flush_denormal(flag))


def _subnormals(n: int) -> torch.Tensor:
    # made from bits: a float conversion would itself flush to zero while flushing is on
    return torch.from_numpy(np.ones(n, dtype=np.uint32).view(np.float32))


@pytest.mark.parametrize("before", [False, True])
def test_flush_denormal_flushes_inside_and_restores(before):
    from gspfk.settings import flush_denormal, flush_denormal_enabled

    if not torch.set_flush_denormal(before):
        pytest.skip("this CPU cannot flush subnormal floats")
    try:
        _set_flush_everywhere(before)
        sub = _subnormals(4)
        assert flush_denormal_enabled() is before and bool((sub * 1.0).view(torch.int32).eq(0).all()) is before
        with flush_denormal():
            assert flush_denormal_enabled() and bool((sub * 1.0).view(torch.int32).eq(0).all())
        assert flush_denormal_enabled() is before
    finally:
        _set_flush_everywhere(False)


def test_flush_denormal_reaches_torchs_worker_threads():
    # torch.set_flush_denormal sets the calling thread's flag only; a thread pool made before it kept
    # computing its share of every 2-thread operation on subnormals (the slow path)
    from gspfk.settings import flush_denormal, intra_op_threads

    if not torch.set_flush_denormal(False):
        pytest.skip("this CPU cannot flush subnormal floats")
    sub = _subnormals(1 << 20)  # big enough for torch to split it across its threads
    with intra_op_threads(2):
        assert (sub * 1.0).view(torch.int32).ne(0).all()  # the pool exists, and nobody flushes
        try:
            with flush_denormal():
                out = (sub * 1.0).view(torch.int32)
            assert out.eq(0).all(), f"{int(out.ne(0).sum())} of {out.numel()} subnormals survived"
            assert (sub * 1.0).view(torch.int32).ne(0).all()  # restored on every thread
        finally:
            _set_flush_everywhere(False)


_SECOND_OPENMP = """
import numba, numpy as np, torch
numba.config.THREADING_LAYER = "omp"
@numba.njit(parallel=True)
def f(a):
    for i in numba.prange(a.size):
        a[i] += 1.0
f(np.zeros(1000))
assert numba.threading_layer() == "omp"
from gspfk.settings import flush_denormal, intra_op_threads
sub = torch.from_numpy(np.ones(1 << 20, dtype=np.uint32).view(np.float32))
with intra_op_threads(2):
    (sub * 1.0).sum()
    with flush_denormal():
        out = (sub * 1.0).view(torch.int32)
    print(int(out.ne(0).sum()))
"""


def test_flush_denormal_finds_torchs_pool_beside_a_second_openmp_runtime():
    # numba's OpenMP threading layer loads another libgomp; the parallel region that sets the flag
    # on every thread must run in torch's runtime, not in the first one /proc/self/maps lists
    import subprocess
    import sys

    pytest.importorskip("numba")
    if not torch.set_flush_denormal(False):
        pytest.skip("this CPU cannot flush subnormal floats")
    r = subprocess.run([sys.executable, "-c", _SECOND_OPENMP], capture_output=True, text=True, timeout=300)
    if r.returncode != 0 and "threading layer" in r.stderr.lower():
        pytest.skip("numba has no OpenMP threading layer here")
    assert r.returncode == 0, r.stderr[-2000:]
    assert r.stdout.strip() == "0", f"{r.stdout.strip()} subnormals survived on torch's threads"


@pytest.mark.parametrize("trainer", ["train", "train_platforms"])
def test_trainers_run_with_subnormals_flushed(trainer, monkeypatch):
    # late in a run the optimiser state fills with subnormals, which made epochs 2.2x slower
    import importlib

    from gspfk.settings import flush_denormal_enabled

    if not torch.set_flush_denormal(False):
        pytest.skip("this CPU cannot flush subnormal floats")
    module = importlib.import_module(f"gspfk.learning.{trainer}")
    monkeypatch.setattr(module, "_train", lambda *a, **k: flush_denormal_enabled())
    assert getattr(module, trainer)() is True
    assert flush_denormal_enabled() is False
