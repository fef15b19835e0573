"""The FK dataset: poses and their leg lengths, on the paper's platform or yours, cached on disk (section 4.1).

Poses come from :mod:`gspfk.sampling` (Table 1, a platform's own box, rejection under its limits;
``sample_poses``, ``check_seed`` and the size caps are importable from here too). Poses act on the
geometry with its own pivot; the paper's dataset uses ``GSPGeometry.paper()``, the literal eq. (4)
with the pivot at the base origin O_A. A :class:`~gspfk.platform.Platform` given instead of a
geometry brings its workspace box and its stroke and joint limits: :func:`make_dataset` then samples
only poses the machine can reach, and :class:`DatasetSpec` records box and limits beside the hinge
points (:func:`gspfk.platform.platform_dict` is the plain-data form a checkpoint keeps).

The graph-geometric message of eq. (6) is :func:`gspfk.graph.graph_geometric_message`.
"""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from .files import atomic_write
from .geometry import GSPGeometry
from .graph import graph_geometric_message
from .ik import leg_vectors
from .platform import Platform, platform_dict, platform_from_dict
from .sampling import (  # (importable from here as before; documented in gspfk.sampling)
    MAX_POSES,  # noqa: F401
    MAX_SEED,  # noqa: F401
    MIN_KEPT_FRACTION,  # noqa: F401
    PoseSample,  # noqa: F401
    check_count,
    check_seed,
    sample_feasible_poses,
    sample_poses,
)
from .settings import cache_dir
from .workspace import TABLE1_BOX, WorkspaceBox

__all__ = [
    "CacheMismatchError",
    "DatasetSpec",
    "FKDataset",
    "build_dataset",
    "default_cache_dir",
    "load_or_make_dataset",
    "make_dataset",
]

DATASET_FORMAT_VERSION = 1


class CacheMismatchError(ValueError):
    """A cached dataset does not match the parameters asked for, or fails its checksum."""


@dataclass
class FKDataset:
    """Poses and their leg lengths, all float64 on the CPU unless moved.

    Attributes:
        position_mm: ``(N, 3)``; euler_rad: ``(N, 3)`` (XYZ); rotation: ``(N, 3, 3)``;
        leg_lengths_mm: ``(N, 6)`` (eq. (3)).
    """

    position_mm: torch.Tensor
    euler_rad: torch.Tensor
    rotation: torch.Tensor
    leg_lengths_mm: torch.Tensor

    def __len__(self) -> int:
        return self.position_mm.shape[0]

    def __getitem__(self, idx) -> FKDataset:
        return FKDataset(*(t[idx] for t in self.tensors()))

    def tensors(self) -> tuple[torch.Tensor, ...]:
        return (self.position_mm, self.euler_rad, self.rotation, self.leg_lengths_mm)

    def to(self, dtype=None, device=None) -> FKDataset:
        return FKDataset(*(t.to(dtype=dtype, device=device) for t in self.tensors()))

    def message(self, geom: GSPGeometry) -> torch.Tensor:
        """``(N, 12, 3)`` graph-geometric messages."""
        return graph_geometric_message(geom, self.leg_lengths_mm)

    def __repr__(self) -> str:
        return f"FKDataset(n={len(self)}, dtype={self.position_mm.dtype})"


def make_dataset(geom, n: int, seed: int = 0, *, keep=None, **ranges) -> FKDataset:
    """Sample ``n`` Table 1 poses (or poses of ``box=``, see :func:`gspfk.sampling.sample_poses`) with
    ``torch.Generator().manual_seed(seed)`` and compute their leg lengths by IK in float64. Same
    seed, same bytes (``seed``: :func:`~gspfk.sampling.check_seed`).

    ``geom``: a :class:`~gspfk.geometry.GSPGeometry`, or a :class:`~gspfk.platform.Platform`, whose
    workspace is then the box (unless ``ranges`` say otherwise) and whose limits the ``keep`` test
    (unless one is given). ``keep``: a function ``keep(position_mm (m, 3), rotation (m, 3, 3)) -> (m,)
    bool`` (a platform's stroke and joint limits, :meth:`gspfk.platform.LimitMargins.feasible`);
    poses it rejects are drawn again, from the same generator, until ``n`` are kept (rejection
    sampling, :func:`gspfk.sampling.sample_feasible_poses`: uniform in the part of the box that
    ``keep`` accepts).

    Raises:
        ValueError: ``keep`` accepts fewer than :data:`~gspfk.sampling.MIN_KEPT_FRACTION` of the poses drawn (the box
            lies almost wholly outside the limits).
    """
    gen = torch.Generator().manual_seed(check_seed(seed))
    if isinstance(geom, Platform):
        if not ranges:
            ranges = {"box": geom.workspace}
        if keep is None and geom.limits is not None:
            keep = _feasible(geom)
        geom = geom.geometry
    if not isinstance(geom, GSPGeometry):
        raise TypeError(f"geom must be a GSPGeometry or a gspfk.platform.Platform, got {type(geom).__name__}")
    if keep is None:
        pos, eul, R = sample_poses(n, generator=gen, **ranges)
    else:
        pos, eul, R = sample_feasible_poses(n, gen, keep, **ranges)
    g = geom.to(dtype=torch.float64, device="cpu")
    return FKDataset(pos, eul, R, leg_vectors(g, pos, R).lengths_mm)


def _feasible(platform):
    def keep(position_mm, rotation):
        return platform.margins(position_mm, rotation).feasible

    return keep


# ---------------------------------------------------------------------------- cache
@dataclass(frozen=True)
class DatasetSpec:
    """Everything that determines a dataset's bytes; stored beside it in the cache.

    Defaults are the paper's: 500,000 poses, 8:2 train/test split (section 4.1), Table 1 ranges,
    Table 2 geometry with the erratum and the literal eq. (4) pivot. A platform's dataset
    (:meth:`~gspfk.data.DatasetSpec.for_platform`) sets ``workspace`` (six ``[lo, hi]``, replacing the two ranges) and
    ``limits`` (the fields of :class:`~gspfk.platform.Limits`, or ``None``): its poses are uniform in
    the part of the box the limits allow. Both are left out of ``as_dict()``
    (and the key) when unset.
    """

    n: int = 500_000
    seed: int = 0
    train_fraction: float = 0.8
    position_range_mm: float = TABLE1_BOX.position_range_mm
    angle_range_deg: float = TABLE1_BOX.angle_range_deg
    geometry: dict = field(default_factory=lambda: GSPGeometry.paper().as_dict())
    version: int = DATASET_FORMAT_VERSION
    workspace: dict | None = None
    limits: dict | None = None

    def __post_init__(self) -> None:
        check_count(self.n, "n")
        check_seed(self.seed)
        if self.limits is not None and self.workspace is None:
            raise ValueError("limits need a workspace: use DatasetSpec.for_platform(platform, ...)")

    @classmethod
    def for_platform(cls, platform, n: int, seed: int = 0, train_fraction: float = 0.8) -> DatasetSpec:
        """The spec of ``n`` poses of a :class:`~gspfk.platform.Platform`: its geometry, its workspace
        box, its limits."""
        d = platform_dict(platform)
        return cls(n=n, seed=seed, train_fraction=train_fraction, geometry=d["geometry"],
                   workspace=d["workspace"], limits=d["limits"])  # fmt: skip

    def platform(self):
        """The :class:`~gspfk.platform.Platform` the poses are drawn on (named ``"dataset"``; the
        Table 1 ranges as its box where ``workspace`` is unset)."""
        r_mm, r_deg = self.position_range_mm, self.angle_range_deg
        box = self.workspace or WorkspaceBox(r_mm, r_deg).as_dict()
        return platform_from_dict({"name": "dataset", "geometry": self.geometry, "workspace": box,
                                   "limits": self.limits})  # fmt: skip

    def as_dict(self) -> dict:
        d = asdict(self)
        return {k: v for k, v in d.items() if v is not None or k not in ("workspace", "limits")}

    def key(self) -> str:
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True).encode()).hexdigest()[:16]

    @property
    def n_train(self) -> int:
        return int(round(self.n * self.train_fraction))


def default_cache_dir() -> Path:
    """``$GSPFK_CACHE`` or ``~/.cache/gspfk`` (:func:`gspfk.settings.cache_dir`)."""
    return cache_dir()


def _checksum(tensors) -> str:
    h = hashlib.sha256()
    for t in tensors:
        h.update(t.contiguous().cpu().numpy().tobytes())
    return h.hexdigest()


def build_dataset(spec: DatasetSpec | None = None, progress: bool = False) -> tuple[FKDataset, FKDataset]:
    """The (train, test) split of ``spec`` (the paper's by default), generated now and never cached:
    the bytes :func:`load_or_make_dataset` caches. ``progress``: one status line on stderr."""
    import sys
    import time

    spec = spec or DatasetSpec()
    t0 = time.perf_counter()
    if progress:
        where = "Table 1" if spec.workspace is None else "platform"
        print(f"generating {spec.n:,} {where} poses and their leg lengths ...", end="", file=sys.stderr, flush=True)
    if spec.workspace is None:
        ranges = dict(position_range_mm=spec.position_range_mm, angle_range_deg=spec.angle_range_deg)
        ds = make_dataset(GSPGeometry.from_dict(spec.geometry), spec.n, spec.seed, **ranges)
    else:  # a platform's: its box, rejection under its limits
        ds = make_dataset(spec.platform(), spec.n, spec.seed)
    # Poses are i.i.d., but the split is a seeded permutation anyway so that a subset of the
    # training set is never correlated with the test set's sampling order.
    perm = torch.randperm(spec.n, generator=torch.Generator().manual_seed(int(spec.seed) + 1))
    if progress:
        print(f" done in {time.perf_counter() - t0:.1f} s", file=sys.stderr, flush=True)
    return ds[perm[: spec.n_train]], ds[perm[spec.n_train :]]


def load_or_make_dataset(
    spec: DatasetSpec | None = None,
    cache_dir: str | os.PathLike | None = None,
    *,
    on_mismatch: str = "regenerate",
    progress: bool = False,
) -> tuple[FKDataset, FKDataset]:
    """The (train, test) split of ``spec``, from the on-disk cache when it is there and valid.

    The cache file ``gspfk-fk-<key>.pt`` holds the spec and a SHA-256 of the tensors; a file whose
    spec differs from the one asked for, whose checksum fails, or that cannot be read is
    regenerated (``on_mismatch="regenerate"``, with a warning) or refused with
    :class:`CacheMismatchError` (``on_mismatch="raise"``). Writes are atomic (temporary file, then
    rename), so an interrupted run never leaves a half-written cache. ``cache_dir=False`` disables
    caching (:func:`build_dataset`). ``progress``: one status line on stderr when poses are
    generated (a line rather than a bar: it is short, ``python -m benchmarks.bench_dataset`` times it).
    """
    spec = spec or DatasetSpec()
    if on_mismatch not in ("regenerate", "raise"):
        raise ValueError("on_mismatch must be 'regenerate' or 'raise'")
    if cache_dir is False:
        return build_dataset(spec, progress)
    cache = Path(cache_dir) if cache_dir is not None else default_cache_dir()
    path = cache / f"gspfk-fk-{spec.key()}.pt"
    if path.exists():
        problem = None
        try:
            blob = torch.load(path, map_location="cpu", weights_only=True)
            if blob.get("spec") != spec.as_dict():
                problem = "its generation parameters differ from the ones asked for"
            elif _checksum(blob["train"] + blob["test"]) != blob.get("sha256"):
                problem = "its checksum does not match its contents"
        except Exception as e:  # unreadable, truncated, wrong format
            problem = f"it cannot be read ({type(e).__name__}: {e})"
        if problem is None:
            return FKDataset(*blob["train"]), FKDataset(*blob["test"])
        msg = f"dataset cache {path} rejected: {problem}"
        if on_mismatch == "raise":
            raise CacheMismatchError(msg)
        warnings.warn(msg + "; regenerating", stacklevel=2)
    train, test = build_dataset(spec, progress)
    blob = {
        "spec": spec.as_dict(),
        "train": list(train.tensors()),
        "test": list(test.tensors()),
        "sha256": _checksum(list(train.tensors()) + list(test.tensors())),
    }
    try:
        cache.mkdir(parents=True, exist_ok=True)
        atomic_write(path, lambda f: torch.save(blob, f))
    except OSError as e:  # read-only directory, full disk: the dataset itself is fine
        warnings.warn(f"dataset built but not cached ({path}: {e})", stacklevel=2)
    return train, test
