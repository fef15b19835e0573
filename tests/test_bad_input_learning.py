"""Bad input to the data and learning layers (issue 31, round 3): the shared atomic writer, the
training folder's lock, the checksums of the platform-splits cache and of the weights' geometry,
weights files that are not what they claim, and seeds and thread counts out of range."""

import json
import os
import signal
import subprocess
import sys
import tempfile

import pytest
import torch

from gspfk.data import MAX_SEED, atomic_write, check_seed
from gspfk.learning.lock import LOCK_NAME, FolderLockedError, folder_lock


# ---------------------------------------------------------------------------- atomic_write
def test_atomic_write_never_follows_a_link_planted_at_the_old_temporary_name(tmp_path):
    """The old writer wrote ``NAME.tmpPID`` with a plain open(): a link planted there sent the bytes to
    any file the attacker chose. The victim must stay untouched, the target must be written."""
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    folder = tmp_path / "cache"
    folder.mkdir()
    target = folder / "data.pt"
    (folder / f"data.pt.tmp{os.getpid()}").symlink_to(victim)
    atomic_write(target, b"new bytes")
    assert victim.read_text() == "precious"
    assert target.read_bytes() == b"new bytes" and not target.is_symlink()


def test_atomic_write_skips_a_link_at_the_name_it_drew(tmp_path, monkeypatch):
    """O_EXCL: even where an attacker guessed the random name, the existing link makes the open fail
    and another name is drawn (tempfile.mkstemp), so nothing is written through the link."""
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    folder = tmp_path / "out"
    folder.mkdir()
    (folder / ".checkpoint.pt.guessed.tmp").symlink_to(victim)
    names = iter(["guessed", "fresh"])
    monkeypatch.setattr(tempfile, "_get_candidate_names", lambda: names)
    atomic_write(folder / "checkpoint.pt", lambda f: torch.save({"x": torch.ones(2)}, f))
    assert victim.read_text() == "precious"
    assert torch.equal(torch.load(folder / "checkpoint.pt", weights_only=True)["x"], torch.ones(2))
    assert sorted(p.name for p in folder.iterdir()) == [".checkpoint.pt.guessed.tmp", "checkpoint.pt"]


@pytest.mark.parametrize(
    "content, expected",
    [("naïve\n", "naïve\n".encode()), (b"\x00\x01", b"\x00\x01"), (lambda p: p.write_text("via path"), b"via path")],
)
def test_atomic_write_takes_text_bytes_and_writers(tmp_path, content, expected):
    path = tmp_path / "f"
    path.write_bytes(b"old")
    atomic_write(path, content)
    assert path.read_bytes() == expected
    assert list(tmp_path.iterdir()) == [path]
    mask = os.umask(0)
    os.umask(mask)
    assert path.stat().st_mode & 0o777 == 0o666 & ~mask  # (not mkstemp's private 0o600)


def test_atomic_write_interrupted_keeps_the_old_file_and_no_temporary(tmp_path):
    path = tmp_path / "report.md"
    path.write_text("old")

    def interrupted(f):
        f.write(b"half")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        atomic_write(path, interrupted)
    assert path.read_text() == "old" and list(tmp_path.iterdir()) == [path]


# ---------------------------------------------------------------------------- one writer per folder
def test_second_writer_is_refused_with_one_line(tmp_path):
    with folder_lock(tmp_path / "run", "training run"):
        assert (tmp_path / "run" / LOCK_NAME).read_text() == str(os.getpid())
        with pytest.raises(FolderLockedError, match=rf"in use by another training run \(pid {os.getpid()}\)") as e:
            with folder_lock(tmp_path / "run", "training run"):
                pass
        assert "\n" not in str(e.value) and str(tmp_path / "run") in str(e.value)
    with folder_lock(tmp_path / "run"):  # released on exit
        pass


_HOLDER = """
import sys, time
from gspfk.learning.lock import folder_lock
with folder_lock(sys.argv[1]):
    print("locked", flush=True)
    time.sleep(120)
"""


def test_a_killed_holder_leaves_no_stale_lock(tmp_path):
    """Another process holds the folder: refused. Killed with SIGKILL (no cleanup runs): the kernel drops
    its lock, and the next writer gets the folder although the .lock file is still there."""
    run = tmp_path / "run"
    child = subprocess.Popen([sys.executable, "-c", _HOLDER, str(run)], stdout=subprocess.PIPE, text=True)
    try:
        assert child.stdout.readline().strip() == "locked"
        with pytest.raises(FolderLockedError, match=rf"pid {child.pid}"):
            with folder_lock(run):
                pass
    finally:
        child.send_signal(signal.SIGKILL)
        child.wait(timeout=30)
        child.stdout.close()
    assert (run / LOCK_NAME).exists()
    with folder_lock(run):
        pass


def test_a_link_at_the_lock_name_is_refused(tmp_path):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious")
    (tmp_path / "run").mkdir()
    (tmp_path / "run" / LOCK_NAME).symlink_to(victim)
    with pytest.raises(FolderLockedError, match="symbolic link"):
        with folder_lock(tmp_path / "run"):
            pass
    assert victim.read_text() == "precious"


def test_train_into_a_locked_folder_is_refused_before_it_writes(tmp_path):
    from gspfk.learning.train import TrainConfig, train

    cfg = TrainConfig(model="resmlp", model_kwargs={"width": 16, "blocks": 1}, epochs=1, n_total=200, n_eval=50)
    with folder_lock(tmp_path / "run"):
        with pytest.raises(FolderLockedError, match="in use by another training run"):
            train(cfg, tmp_path / "run", progress=False, cache_dir=False)
    assert sorted(p.name for p in (tmp_path / "run").iterdir()) == [LOCK_NAME]


# ---------------------------------------------------------------------------- seeds
@pytest.mark.parametrize("seed, error", [(2**70, ValueError), (-1, ValueError), ("abc", TypeError), (1.7, TypeError)])
def test_bad_seeds_get_one_line(seed, error):
    with pytest.raises(error, match=r"seed must be an integer in \[0, 4294967295\]") as e:
        check_seed(seed)
    assert "\n" not in str(e.value)


def test_good_seeds_pass_as_int():
    import numpy as np

    assert check_seed(np.int64(7)) == 7 and type(check_seed(np.int64(7))) is int
    assert check_seed(MAX_SEED) == MAX_SEED
    with pytest.raises(TypeError):
        check_seed(True)
    assert json.dumps(check_seed(np.uint32(3))) == "3"


def _seed_entry_points():
    """Every public place a seed enters the data and learning layers, as ``seed -> call``."""
    from gspfk.data import DatasetSpec, make_dataset
    from gspfk.geometry import GSPGeometry
    from gspfk.learning.config import TrainConfig
    from gspfk.learning.train import evaluate
    from gspfk.learning.train_platforms import PlatformTrainConfig
    from gspfk.platforms.data import PlatformSplitSpec
    from gspfk.platforms.family import make_platform_dataset

    geom = GSPGeometry.paper()
    return {
        "make_dataset": lambda s: make_dataset(geom, 4, seed=s),
        "DatasetSpec": lambda s: DatasetSpec(n=10, seed=s),
        "TrainConfig.seed": lambda s: TrainConfig(seed=s),
        "TrainConfig.data_seed": lambda s: TrainConfig(data_seed=s),
        "PlatformTrainConfig": lambda s: PlatformTrainConfig(seed=s),
        "PlatformSplitSpec": lambda s: PlatformSplitSpec(seed=s),
        "make_platform_dataset": lambda s: make_platform_dataset([geom], 2, seed=s),
        "evaluate": lambda s: evaluate("no-such-checkpoint.pt", seed=s),  # (the seed is checked first)
    }


@pytest.mark.parametrize("where", sorted(_seed_entry_points()))
@pytest.mark.parametrize("seed, error", [(2**70, ValueError), ("abc", TypeError), (1.7, TypeError)])
def test_every_seed_entry_refuses_bad_seeds_with_one_line(where, seed, error):
    with pytest.raises(error, match=r"seed must be an integer in \[0, 4294967295\]") as e:
        _seed_entry_points()[where](seed)
    assert "\n" not in str(e.value)


# ---------------------------------------------------------------------------- threads
@pytest.mark.parametrize("threads", [10**6, 1000, 0, 2.0])
def test_threads_are_bounded_by_a_small_multiple_of_the_cores(threads):
    from gspfk.settings import THREADS_PER_CORE, intra_op_threads, max_threads

    assert max_threads() == THREADS_PER_CORE * os.cpu_count() <= 4 * os.cpu_count()
    if isinstance(threads, int) and 1 <= threads <= max_threads():
        pytest.skip(f"{threads} threads are allowed on a machine of {os.cpu_count()} cores")
    before = torch.get_num_threads()
    with pytest.raises(ValueError, match=rf"threads must be None or an integer in \[1, {max_threads()}\]") as e:
        with intra_op_threads(threads):
            pass
    assert "\n" not in str(e.value) and torch.get_num_threads() == before


def test_train_with_a_million_threads_is_refused_before_it_starts(tmp_path):
    from gspfk.learning.train import TrainConfig, train

    with pytest.raises(ValueError, match="threads must be"):
        train(TrainConfig(n_total=100, n_eval=10, epochs=1), tmp_path / "run", threads=10**6, cache_dir=False)
    assert not (tmp_path / "run").exists()
