"""The command line's failure modes: one line on stderr, the right exit status, never a traceback."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from gspfk import cli
from gspfk.learning.train import TrainConfig

ROOT = Path(__file__).resolve().parents[1]
HOME_LEGS = ["1306.7"] * 6


def _one_line_error(capsys, *needles):
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err, err
    for n in needles:
        assert n in err, (n, err)
    return err


def test_out_naming_a_file_is_a_one_line_error(tmp_path, capsys):
    f = tmp_path / "a_file"
    f.write_text("x")
    argv = ["train", "--model", "mlp-1", "--preset", "fast", "--epochs", "1", "--quiet", "--cache-dir", str(tmp_path)]
    assert cli.main([*argv, "--out", str(f)]) == 2
    _one_line_error(capsys, "a_file")
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o500)
    try:
        if os.access(ro, os.W_OK):  # root writes anyway
            pytest.skip("running as root: a read-only directory is writable")
        assert cli.main([*argv, "--out", str(ro / "run")]) == 2
        _one_line_error(capsys, "ermission")
    finally:
        ro.chmod(0o700)


def test_bad_device_and_non_finite_numbers(tmp_path, capsys):
    argv = ["train", "--model", "mlp-1", "--preset", "fast", "--quiet", "--out", str(tmp_path / "r")]
    assert cli.main([*argv, "--device", "bogus", "--cache-dir", str(tmp_path)]) == 2
    _one_line_error(capsys, "bogus")
    for opt in ("--beta", "--lr"):
        with pytest.raises(SystemExit) as e:
            cli.main([*argv, opt, "nan"])
        assert e.value.code == 2 and opt in capsys.readouterr().err
    for field, value in (("beta", float("nan")), ("beta", -1.0), ("lr", float("inf")), ("weight_decay", float("nan"))):
        with pytest.raises(ValueError, match=field):
            TrainConfig(**{field: value})


def test_top_level_help_is_plain_text(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    out = capsys.readouterr().out
    assert "``" not in out and ":func:" not in out and "reproduce" in out


def test_a_non_checkpoint_never_suggests_unpickling(tmp_path, capsys):
    p = tmp_path / "notes.pt"
    p.write_text("not a checkpoint\n")
    assert cli.main(["evaluate", str(p)]) == 2
    err = _one_line_error(capsys, "notes.pt")
    assert "weights_only" not in err and "arbitrary code" not in err


def test_randn_init_is_seeded(capsys, monkeypatch):
    # the starts themselves are compared: from a random start the second tries often end at the same
    # pose in the same iterations (the count is that of the solve that produced the pose)
    import gspfk.solver.fk

    starts, real = [], gspfk.solver.fk.initial_pose

    def spy(*args, **kwargs):
        x0, R0 = real(*args, **kwargs)
        starts.append(x0.clone())
        return x0, R0

    monkeypatch.setattr(gspfk.solver.fk, "initial_pose", spy)
    outs = []
    for seed in ("3", "3", "4"):
        cli.main(["solve", *HOME_LEGS, "--init", "randn", "--seed", seed])
        outs.append(json.loads(capsys.readouterr().out))
    assert outs[0] == outs[1] and len(starts) == 3
    assert torch.equal(starts[0], starts[1]) and not torch.equal(starts[0], starts[2])
    assert all(o["iterations"] <= 50 for o in outs)  # the documented cap


def test_no_across_boundary_skips_the_certified_check_that_pairs_across_the_boundary_cost(capsys):
    # the paper's platform pivoted at the platform: this pose's scaled |det J| (3.66) lies between the
    # survey's in-box threshold (0.73) and the one with pairs across the box's boundary (3.77)
    import gspfk
    from gspfk.rotations import euler_to_matrix

    g = gspfk.GSPGeometry.paper(pivot="platform").to(dtype=torch.float64)
    x = torch.tensor([[10.0, -20.0, 30.0]], dtype=torch.float64)
    R = euler_to_matrix(torch.tensor([[20.0, 0.0, 0.0]], dtype=torch.float64).deg2rad())
    legs = [repr(v) for v in gspfk.inverse_kinematics(g, x, R)[0].tolist()]
    outs = []
    for extra in ([], ["--no-across-boundary"]):
        assert cli.main(["solve", "--pivot", "platform", "--tol-mm", "1e-9", *legs, *extra]) == 0
        outs.append(json.loads(capsys.readouterr().out))
    for o in outs:  # the same answer, in the workspace, unflagged
        assert o["converged"] and o["in_workspace"] and o["in_box"] and not o["ambiguous"]
        assert torch.allclose(torch.tensor(o["position_mm"], dtype=torch.float64), x[0], atol=1e-6)
    assert [o["second_tries"] for o in outs] == [True, False]


def test_warmup_makes_each_first_call_and_says_where_the_cache_is(capsys, monkeypatch):
    from gspfk.newton import first_call, kernel

    assert cli.main(["warmup"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 4 and all(" s" in line for line in lines[:3]), lines
    assert kernel._compiled.cache_info().currsize == 1  # (the kernels were compiled, or loaded)
    folder = first_call.cache_folder(kernel._compiled())
    assert lines[3].startswith("ready") and folder in lines[3] and Path(folder).is_dir()
    monkeypatch.setattr(first_call, "cache_folder", lambda k: None)
    assert cli.main(["warmup"]) == 0 and "compiles the kernels again" in capsys.readouterr().out
    monkeypatch.setattr(kernel, "enabled", lambda: False)
    assert cli.main(["warmup"]) == 0 and "nothing to compile" in capsys.readouterr().out


def _run(argv, stdout):
    # (block-buffered stdout, as a user's shell gives it: no PYTHONUNBUFFERED)
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}
    env.update(PYTHONPATH=str(ROOT), OMP_NUM_THREADS="1")
    return subprocess.run(
        [sys.executable, "-m", "gspfk", *argv], stdout=stdout, stderr=subprocess.PIPE, env=env, timeout=120, text=True
    )


@pytest.mark.slow
def test_stdout_to_a_full_device_is_a_one_line_error():
    if not Path("/dev/full").exists():
        pytest.skip("no /dev/full")
    with open("/dev/full", "w") as full:
        r = _run(["solve", *HOME_LEGS], full)
    assert r.returncode == 2 and r.stderr.count("\n") == 1, r.stderr
    assert "Traceback" not in r.stderr and "Exception ignored" not in r.stderr and "No space" in r.stderr


@pytest.mark.slow
def test_a_broken_pipe_keeps_the_commands_exit_status():
    read, write = os.pipe()
    os.close(read)  # the reader has left before the first write, as `| head -0` would
    with os.fdopen(write, "w") as w:
        failed = _run(["solve", *["100"] * 6], w)  # unreachable: the command fails
    assert failed.returncode == 1 and "Traceback" not in failed.stderr, failed.stderr
    assert "Exception ignored" not in failed.stderr


def test_cuda_missing_is_a_one_line_error(tmp_path, capsys):
    if torch.cuda.is_available():
        pytest.skip("a GPU is present")
    argv = ["train", "--model", "mlp-1", "--preset", "fast", "--quiet", "--out", str(tmp_path / "r")]
    assert cli.main([*argv, "--device", "cuda", "--cache-dir", str(tmp_path)]) == 2
    _one_line_error(capsys, "cuda")
