"""Cached datasets over many platforms: what a network conditioned on the geometry trains and is
tested on.

A :class:`PlatformSplitSpec` fixes everything: the regimes of :func:`gspfk.platforms.family.sample_platforms`,
how many platforms each split draws from each regime and how many Table 1 poses each platform gets.
The three splits draw their platforms from *different* seeded generators, so a test platform is never
a training platform (and a pose is never shared, see :func:`gspfk.platforms.family.make_platform_dataset`):

* ``train``: ``n_platforms`` per regime, ``poses_per_platform`` each, the regimes concatenated;
* ``val``: per regime, ``n_val_platforms`` platforms (the training curves);
* ``test``: per regime, ``n_test_platforms`` platforms never seen in training or validation.

Drawing a reachable platform costs tens of milliseconds (its reachability check), so the splits are
cached like :func:`gspfk.data.load_or_make_dataset`'s: ``gspfk-platforms-<key>.pt`` in
:func:`gspfk.settings.cache_dir`, tensors only (read with ``weights_only=True``), written atomically,
checked against the spec it was made for and against its checksum.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import warnings
from dataclasses import dataclass
from pathlib import Path
from typing import NamedTuple

import torch

from ..data import check_seed
from ..files import atomic_write
from ..settings import cache_dir as default_cache_dir
from .family import REGIMES, PlatformDataset, make_platform_dataset, sample_platforms

__all__ = [
    "PlatformSplitSpec",
    "PlatformSplits",
    "load_or_make_platform_splits",
    "make_platform_splits",
]

_SPLITS = ("train", "val", "test")
_FIELDS = PlatformDataset._fields


#: A fixed number per regime (not its position in ``regimes``), so a regime's platforms do not
#: change when another regime is added to a spec.
REGIME_NUMBERS = {name: i for i, name in enumerate(sorted(REGIMES))}


@dataclass(frozen=True)
class PlatformSplitSpec:
    """Everything that determines the platform splits (stored beside them in the cache)."""

    regimes: tuple[str, ...] = ("calibration", "design")
    n_platforms: int = 2000
    poses_per_platform: int = 64
    n_val_platforms: int = 20
    n_test_platforms: int = 50
    test_poses_per_platform: int = 200
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "regimes", tuple(self.regimes))
        if (
            not self.regimes
            or any(r not in REGIMES for r in self.regimes)
            or len(set(self.regimes)) < len(self.regimes)
        ):
            raise ValueError(f"regimes must be distinct names from {sorted(REGIMES)}, got {self.regimes!r}")
        for name in ("n_platforms", "poses_per_platform", "n_val_platforms", "n_test_platforms",
                     "test_poses_per_platform"):  # fmt: skip
            v = getattr(self, name)
            if not (isinstance(v, int) and not isinstance(v, bool) and v >= 1):
                raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
        object.__setattr__(self, "seed", check_seed(self.seed))

    def as_dict(self) -> dict:
        return {**dataclasses.asdict(self), "regimes": list(self.regimes)}

    def key(self) -> str:
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True).encode()).hexdigest()[:16]

    def split_sizes(self, split: str) -> tuple[int, int]:
        """``(platforms per regime, poses per platform)`` of a split."""
        if split == "train":
            return self.n_platforms, self.poses_per_platform
        if split == "val":
            return self.n_val_platforms, self.test_poses_per_platform
        return self.n_test_platforms, self.test_poses_per_platform


class PlatformSplits(NamedTuple):
    """What :func:`load_or_make_platform_splits` returns: ``train`` (every regime), ``val`` and
    ``test`` (regime name -> :class:`~gspfk.platforms.family.PlatformDataset`)."""

    train: PlatformDataset
    val: dict[str, PlatformDataset]
    test: dict[str, PlatformDataset]


def _concat(parts: list[PlatformDataset]) -> PlatformDataset:
    offsets = torch.tensor([0] + [len(p.base_points_mm) for p in parts[:-1]]).cumsum(0)
    return PlatformDataset(
        torch.cat([p.base_points_mm for p in parts]),
        torch.cat([p.top_points_mm for p in parts]),
        torch.cat([p.platform_index + int(o) for p, o in zip(parts, offsets, strict=True)]),
        *(torch.cat([getattr(p, f) for p in parts]) for f in _FIELDS[3:]),
    )


def make_platform_splits(spec: PlatformSplitSpec) -> PlatformSplits:
    """Draw the splits of ``spec`` (no cache). Split ``s`` of regime ``r`` draws its platforms from
    a generator seeded with ``1000 * seed + 10 * s + REGIME_NUMBERS[r]`` and its poses with the same number."""
    out = {}
    for s, split in enumerate(_SPLITS):
        n_plat, n_poses = spec.split_sizes(split)
        parts = {}
        for regime in spec.regimes:
            number = 1000 * spec.seed + 10 * s + REGIME_NUMBERS[regime]
            platforms = sample_platforms(n_plat, regime, generator=torch.Generator().manual_seed(number)).platforms
            parts[regime] = make_platform_dataset(platforms, n_poses, seed=number)
        out[split] = _concat(list(parts.values())) if split == "train" else parts
    return PlatformSplits(out["train"], out["val"], out["test"])


def _checksum(blob: dict) -> str:
    """SHA-256 of the spec and of every tensor's name, dtype, shape and bytes (in name order)."""
    h = hashlib.sha256(blob["spec"].encode())
    for k in sorted(k for k in blob if k not in ("spec", "sha256")):
        t = blob[k]
        h.update(f"{k}:{t.dtype}:{tuple(t.shape)}".encode())
        h.update(t.contiguous().cpu().numpy().tobytes())
    return h.hexdigest()


def _to_blob(spec: PlatformSplitSpec, splits: PlatformSplits) -> dict:
    blob = {"spec": json.dumps(spec.as_dict(), sort_keys=True)}
    for f in _FIELDS:
        blob[f"train/{f}"] = getattr(splits.train, f)
    for split in ("val", "test"):
        for regime, ds in getattr(splits, split).items():
            for f in _FIELDS:
                blob[f"{split}/{regime}/{f}"] = getattr(ds, f)
    blob["sha256"] = _checksum(blob)
    return blob


def _from_blob(spec: PlatformSplitSpec, blob: dict) -> PlatformSplits:
    train = PlatformDataset(*(blob[f"train/{f}"] for f in _FIELDS))
    val, test = (
        {r: PlatformDataset(*(blob[f"{split}/{r}/{f}"] for f in _FIELDS)) for r in spec.regimes}
        for split in ("val", "test")
    )
    return PlatformSplits(train, val, test)


def load_or_make_platform_splits(
    spec: PlatformSplitSpec | None = None, cache_dir: str | os.PathLike | bool | None = None
) -> PlatformSplits:
    """The splits of ``spec`` (default :class:`PlatformSplitSpec()`), from the cache when it holds them.

    ``cache_dir=False`` disables the cache; a cache file that cannot be read, was made for
    another spec or fails its SHA-256 (of the spec and every tensor, stored beside them) is rebuilt
    (with a warning), never trusted.
    """
    spec = spec or PlatformSplitSpec()
    if cache_dir is False:
        return make_platform_splits(spec)
    cache = Path(cache_dir) if cache_dir not in (None, True) else default_cache_dir()
    path = cache / f"gspfk-platforms-{spec.key()}.pt"
    if path.is_file():
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
            if json.loads(blob["spec"]) != spec.as_dict():
                raise ValueError("it was made for another spec")
            if blob.get("sha256") != _checksum(blob):
                raise ValueError("its checksum does not match its contents")
            return _from_blob(spec, blob)
        except Exception as e:  # a damaged or foreign file: rebuild it
            warnings.warn(f"platform cache {path} rejected ({e}); rebuilding it", stacklevel=2)
    splits = make_platform_splits(spec)
    try:
        cache.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda f: torch.save(_to_blob(spec, splits), f))
    except OSError as e:
        warnings.warn(f"platform splits built but not cached ({path}: {e})", stacklevel=2)
    return splits
