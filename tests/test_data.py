import math

import pytest
import torch

import gspfk
from gspfk.data import CacheMismatchError, DatasetSpec, build_dataset, load_or_make_dataset
from gspfk.geometry import GSPGeometry


def test_sampling_ranges():
    x, e, R = gspfk.sample_poses(20000, generator=torch.Generator().manual_seed(0))
    assert x.abs().max() <= 50 and x.abs().max() > 49.9
    assert e.abs().max() <= math.radians(30) and e.abs().max() > math.radians(29.9)
    torch.testing.assert_close(gspfk.rotations.euler_to_matrix(e), R, rtol=1e-05, atol=1e-08)
    assert abs(x.mean()) < 1.0


def test_message_layout():
    geom = GSPGeometry.paper()
    x, _, R = gspfk.sample_poses(7, generator=torch.Generator().manual_seed(1))
    legs = gspfk.inverse_kinematics(geom, x, R)
    X = gspfk.graph_geometric_message(geom, legs)
    assert X.shape == (7, 12, 3)
    assert torch.equal(X[:, :6, 0], legs) and torch.equal(X[:, 6:, 0], legs)
    A, B = geom.base_points_mm, geom.top_points_mm
    for i in range(6):
        torch.testing.assert_close(X[0, i, 1], (A[i] - A[i - 1]).norm(), rtol=1e-05, atol=1e-08)
        torch.testing.assert_close(X[0, i, 2], (A[i] - A[(i + 1) % 6]).norm(), rtol=1e-05, atol=1e-08)
        torch.testing.assert_close(X[0, 6 + i, 1], (B[i] - B[i - 1]).norm(), rtol=1e-05, atol=1e-08)
        torch.testing.assert_close(X[0, 6 + i, 2], (B[i] - B[(i + 1) % 6]).norm(), rtol=1e-05, atol=1e-08)
    # constant columns do not depend on the pose
    assert torch.equal(X[0, :, 1:], X[-1, :, 1:])
    assert X.dtype == legs.dtype
    assert gspfk.graph_geometric_message(geom, legs.float()).dtype == torch.float32


def test_dataset_determinism_same_bytes():
    geom = GSPGeometry.paper()
    a = gspfk.make_dataset(geom, 1000, seed=3)
    b = gspfk.make_dataset(geom, 1000, seed=3)
    c = gspfk.make_dataset(geom, 1000, seed=4)
    for ta, tb in zip(a.tensors(), b.tensors(), strict=True):
        assert ta.numpy().tobytes() == tb.numpy().tobytes()
    assert not torch.equal(a.position_mm, c.position_mm)
    torch.testing.assert_close(
        gspfk.inverse_kinematics(geom, a.position_mm, a.rotation), a.leg_lengths_mm, rtol=1e-05, atol=1e-08
    )


def test_split_and_cache_roundtrip(tmp_path):
    spec = DatasetSpec(n=500, seed=1)
    train, test = load_or_make_dataset(spec, tmp_path)
    assert len(train) == 400 and len(test) == 100
    files = list(tmp_path.glob("gspfk-fk-*.pt"))
    assert len(files) == 1
    train2, test2 = load_or_make_dataset(spec, tmp_path, on_mismatch="raise")
    assert torch.equal(train.position_mm, train2.position_mm) and torch.equal(test.rotation, test2.rotation)
    # disjoint split: no pose in both
    both = torch.cat([train.position_mm, test.position_mm])
    assert torch.unique(both, dim=0).shape[0] == 500


def test_build_dataset_is_the_cached_split_without_the_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("GSPFK_CACHE", str(tmp_path / "cache"))
    spec = DatasetSpec(n=300, seed=3)
    train, test = build_dataset(spec)
    assert len(train) == 240 and len(test) == 60 and not (tmp_path / "cache").exists()
    cached_train, cached_test = load_or_make_dataset(spec, tmp_path / "elsewhere")
    for a, b in ((train, cached_train), (test, cached_test)):
        assert all(torch.equal(x, y) for x, y in zip(a.tensors(), b.tensors(), strict=True))
    other, _ = build_dataset(DatasetSpec(n=300, seed=4))
    assert not torch.equal(other.position_mm, train.position_mm)


def test_cache_rejects_tampered_and_mismatched(tmp_path):
    spec = DatasetSpec(n=200, seed=2)
    load_or_make_dataset(spec, tmp_path)
    (path,) = tmp_path.glob("gspfk-fk-*.pt")
    blob = torch.load(path, weights_only=True)
    blob["train"][0][0, 0] += 1.0  # corrupt one number
    torch.save(blob, path)
    with pytest.raises(CacheMismatchError, match="checksum"):
        load_or_make_dataset(spec, tmp_path, on_mismatch="raise")
    with pytest.warns(UserWarning, match="regenerating"):
        train, _ = load_or_make_dataset(spec, tmp_path)
    fresh, _ = load_or_make_dataset(spec, False)
    assert torch.equal(train.position_mm, fresh.position_mm)
    # parameters stored in the file differ from those asked for
    blob = torch.load(path, weights_only=True)
    blob["spec"]["seed"] = 99
    torch.save(blob, path)
    with pytest.raises(CacheMismatchError, match="parameters"):
        load_or_make_dataset(spec, tmp_path, on_mismatch="raise")
    path.write_bytes(b"not a torch file")
    with pytest.raises(CacheMismatchError, match="cannot be read"):
        load_or_make_dataset(spec, tmp_path, on_mismatch="raise")


def test_spec_key_depends_on_everything():
    assert DatasetSpec(n=10).key() != DatasetSpec(n=11).key()
    assert DatasetSpec().key() != DatasetSpec(geometry=GSPGeometry.paper(pivot="platform").as_dict()).key()
    assert DatasetSpec().n_train == 400_000


def test_failed_cache_write_keeps_the_dataset_and_leaves_no_temporary_file(tmp_path, monkeypatch):
    import errno

    def full_disk(obj, f, *a, **k):  # atomic_write hands torch.save an open binary file, not a path
        f.write(b"partial")
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(torch, "save", full_disk)
    spec = DatasetSpec(n=200)
    with pytest.warns(UserWarning, match="not cached"):
        train, test = load_or_make_dataset(spec, tmp_path)
    assert len(train) == 160 and len(test) == 40
    assert list(tmp_path.iterdir()) == []  # no half-written cache, no temporary file


def test_sample_poses_returns_named_fields():
    s = gspfk.sample_poses(5, generator=torch.Generator().manual_seed(0))
    assert isinstance(s, gspfk.PoseSample)
    assert s.position_mm.shape == (5, 3) and s.euler_rad.shape == (5, 3) and s.rotation.shape == (5, 3, 3)
    with pytest.raises(ValueError, match="n must be"):
        gspfk.sample_poses(-1)
