"""The long jobs pick their thread count from what the machine can give at start (issue 32): all
cores on a quiet machine, only the free ones beside busy processes; an explicit count wins."""

import pytest
import torch

from gspfk import settings


def _fake_proc_stat(monkeypatch, busy_cores: float, cores: int = 2):
    """/proc/stat as if other processes kept ``busy_cores`` of ``cores`` busy during the sample."""
    ticks = iter([(0.0, 0.0), (busy_cores * 100.0, cores * 100.0)])
    monkeypatch.setattr(settings, "_cpu_times", lambda: next(ticks))
    monkeypatch.setattr(settings, "usable_cores", lambda: cores)
    monkeypatch.setattr(settings.os, "cpu_count", lambda: cores)


@pytest.mark.parametrize(
    ("busy", "cores", "free"),
    [(0.0, 2, 2), (0.3, 2, 2), (0.6, 2, 1), (1.0, 2, 1), (2.0, 2, 1), (1.0, 8, 7), (3.4, 8, 5), (7.9, 8, 1)],
)
def test_free_cores_counts_a_core_busy_from_half_its_time(monkeypatch, busy, cores, free):
    _fake_proc_stat(monkeypatch, busy, cores)
    assert settings.free_cores(sample_s=0.0) == free


def test_without_proc_stat_the_load_average_decides_and_without_both_all_cores(monkeypatch):
    monkeypatch.setattr(settings, "_cpu_times", lambda: None)
    monkeypatch.setattr(settings, "usable_cores", lambda: 4)
    monkeypatch.setattr(settings.os, "getloadavg", lambda: (1.7, 0.0, 0.0))
    assert settings.free_cores(sample_s=0.0) == 2

    def missing():
        raise OSError("no load average here")

    monkeypatch.setattr(settings.os, "getloadavg", missing)
    assert settings.free_cores(sample_s=0.0) == 4


def test_pick_threads_keeps_an_explicit_count_and_says_when_it_takes_fewer(monkeypatch):
    monkeypatch.delenv("GSPFK_THREADS", raising=False)  # (conftest pins it)
    assert settings.pick_threads(3) == (3, None)
    full = torch.get_num_threads()
    monkeypatch.setattr(settings, "free_cores", lambda: 1)
    n, note = settings.pick_threads(None)
    assert n == 1 and ((note is None) == (full == 1))
    if full > 1:
        assert f"{full - 1} of {full} cores busy: 1 thread(s)" in note and "--threads" in note
    monkeypatch.setattr(settings, "free_cores", lambda: 64)
    assert settings.pick_threads(None) == (full, None)  # (never more than torch's default)


def test_train_takes_the_default_where_no_count_is_given(monkeypatch, tmp_path):
    from gspfk.learning import train as train_mod

    seen = []
    monkeypatch.setattr(train_mod, "pick_threads", lambda t: (seen.append(t), (1, None))[1])
    cfg = train_mod.TrainConfig.preset("fast", epochs=1, n_total=300, n_eval=0)
    train_mod.train(cfg, tmp_path / "run", progress=False, cache_dir=tmp_path / "cache")
    train_mod.train(cfg, tmp_path / "run2", progress=False, cache_dir=tmp_path / "cache", threads=2)
    assert seen == [None, 2]


def test_gspfk_threads_pins_the_default_and_is_capped(monkeypatch):
    monkeypatch.setattr(settings, "free_cores", lambda: 1)
    monkeypatch.setenv("GSPFK_THREADS", "2")
    assert settings.default_threads() == 2
    monkeypatch.setenv("GSPFK_THREADS", "100000")
    assert settings.default_threads() == settings.max_threads()
    monkeypatch.setenv("GSPFK_THREADS", "-1")
    with pytest.raises(ValueError, match="GSPFK_THREADS=-1"):
        settings.default_threads()
    monkeypatch.delenv("GSPFK_THREADS")
    assert settings.default_threads() == 1


def test_a_resumed_run_keeps_the_thread_count_it_started_with(monkeypatch, tmp_path):
    from gspfk.learning import train as train_mod

    cfg = train_mod.TrainConfig.preset("fast", epochs=1, n_total=300, n_eval=0)
    train_mod.train(cfg, tmp_path / "run", progress=False, cache_dir=tmp_path / "cache", threads=1)
    assert torch.load(tmp_path / "run" / "checkpoint.pt", weights_only=True)["threads"] == 1
    seen = []
    monkeypatch.setattr(train_mod, "pick_threads", lambda t: (seen.append(t), (t or 2, None))[1])
    longer = train_mod.TrainConfig.preset("fast", epochs=2, n_total=300, n_eval=0)
    train_mod.train(longer, tmp_path / "run", progress=False, cache_dir=tmp_path / "cache")
    train_mod.train(longer, tmp_path / "new", progress=False, cache_dir=tmp_path / "cache")
    assert seen == [1, None]  # (the resume asked for its saved count; a fresh run for the default)
    # the resume read the checkpoint once, under the folder's lock (it was read twice, once unlocked)
    reads = []
    read = train_mod.read_checkpoint
    monkeypatch.setattr(train_mod, "read_checkpoint", lambda path: (reads.append(path), read(path))[1])
    again = train_mod.TrainConfig.preset("fast", epochs=3, n_total=300, n_eval=0)
    train_mod.train(again, tmp_path / "run", progress=False, cache_dir=tmp_path / "cache")
    assert reads == [tmp_path / "run" / "checkpoint.pt"]
    (tmp_path / "bad").mkdir()
    (tmp_path / "bad" / "checkpoint.pt").write_text("not a checkpoint")
    with pytest.raises(train_mod.CheckpointMismatchError, match="cannot be read"):
        train_mod.train(again, tmp_path / "bad", progress=False, cache_dir=tmp_path / "cache")
    assert train_mod._saved_threads({"threads": 10**6}) is None and train_mod._saved_threads({"threads": 1}) == 1
