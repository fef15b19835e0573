"""Pose sampling and the cached FK dataset (section 4.1).

Sampling (Table 1, whose one home is :mod:`gspfk.workspace`): x, y, z uniform in
``+-TABLE1_POSITION_RANGE_MM`` and rx, ry, rz in ``+-TABLE1_ANGLE_RANGE_DEG``, independently,
Euler convention ``XYZ`` (``R = Rx Ry Rz``, see :mod:`gspfk.rotations`). Poses act
on the geometry with its own pivot; the paper's dataset uses ``GSPGeometry.paper()``, the literal
eq. (4) with the pivot at the base origin O_A.

The graph-geometric message of eq. (6) is :func:`gspfk.graph.graph_geometric_message`.
"""

from __future__ import annotations

import errno
import hashlib
import json
import math
import numbers
import os
import tempfile
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import NamedTuple

import torch

from .geometry import GSPGeometry
from .graph import graph_geometric_message
from .ik import leg_vectors
from .rotations import euler_to_matrix
from .settings import cache_dir
from .workspace import TABLE1_BOX, WorkspaceBox

__all__ = [
    "MAX_POSES",
    "MAX_SEED",
    "MIN_KEPT_FRACTION",
    "CacheMismatchError",
    "DatasetSpec",
    "FKDataset",
    "PoseSample",
    "atomic_write",
    "build_dataset",
    "check_seed",
    "default_cache_dir",
    "load_or_make_dataset",
    "make_dataset",
    "sample_poses",
]

DATASET_FORMAT_VERSION = 1
#: The most poses one dataset (or one draw of :func:`sample_poses`) may hold: 168 bytes a pose in
#: float64 and a few times that while it is made, so about 2 GB at most (the paper's set is 500,000).
MAX_POSES = 10_000_000
#: Seeds are integers in ``[0, MAX_SEED]`` (NumPy's range; the trainers derive per-epoch seeds
#: from them, which must stay inside torch's 64 bits).
MAX_SEED = 2**32 - 1


def check_seed(seed, name: str = "seed") -> int:
    """``seed`` as an ``int``, or a one-line error naming ``name``.

    Raises:
        TypeError: not an integer (a float such as 1.7, a string, a bool).
        ValueError: outside ``[0, MAX_SEED]``.
    """
    if isinstance(seed, bool) or not isinstance(seed, numbers.Integral):
        raise TypeError(f"{name} must be an integer in [0, {MAX_SEED}], got {type(seed).__name__} {seed!r:.40}")
    if not 0 <= seed <= MAX_SEED:
        raise ValueError(f"{name} must be an integer in [0, {MAX_SEED}] (2**32 - 1), got {seed}")
    return int(seed)


def _check_count(n, name: str = "n") -> int:
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or not 0 <= n <= MAX_POSES:
        raise ValueError(f"{name} must be an integer in [0, {MAX_POSES:,}] (gspfk.data.MAX_POSES), got {n!r:.40}")
    return int(n)


class CacheMismatchError(ValueError):
    """A cached dataset does not match the parameters asked for, or fails its checksum."""


# ---------------------------------------------------------------------------- sampling
class PoseSample(NamedTuple):
    """Poses drawn by :func:`sample_poses`: ``position_mm (n, 3)``, ``euler_rad (n, 3)`` (XYZ) and
    ``rotation (n, 3, 3)``."""

    position_mm: torch.Tensor
    euler_rad: torch.Tensor
    rotation: torch.Tensor


def sample_poses(
    n: int,
    *,
    generator: torch.Generator | None = None,
    position_range_mm: float = TABLE1_BOX.position_range_mm,
    angle_range_deg: float = TABLE1_BOX.angle_range_deg,
    dtype=torch.float64,
    box: WorkspaceBox | None = None,
) -> PoseSample:
    """``n`` poses uniform in the Table 1 box (each coordinate independently), or in ``box``.

    Args:
        n: number of poses, in ``[0, MAX_POSES]``.
        generator: the ``torch.Generator`` to draw from (seed it for reproducible poses).
        position_range_mm: x, y, z uniform in ``[-r, r]`` mm (finite, >= 0; Table 1 by default).
        angle_range_deg: rx, ry, rz uniform in ``[-r, r]`` deg (finite, >= 0; Table 1 by
            default), convention XYZ.
        dtype: dtype of the returned tensors (drawn in float64 either way).
        box: a :class:`gspfk.workspace.WorkspaceBox` (per-axis bounds, a platform's workspace) to draw
            from instead of the two ranges; Table 1's box draws the same bits as the ranges.

    Returns:
        :class:`PoseSample` ``(position_mm (n, 3), euler_rad (n, 3), rotation (n, 3, 3))``.
    """
    n = _check_count(n)
    if generator is not None and not isinstance(generator, torch.Generator):
        kind = f"{type(generator).__module__}.{type(generator).__qualname__}"
        raise TypeError(f"generator must be a torch.Generator or None, got {kind}")
    for name, r in (("position_range_mm", position_range_mm), ("angle_range_deg", angle_range_deg)):
        if not (isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r) and r >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {r!r}")
    u = torch.rand(n, 6, generator=generator, dtype=torch.float64)
    if box is not None:
        pos, eul = box.map_unit(u)
        return PoseSample(pos.to(dtype), eul.to(dtype), euler_to_matrix(eul).to(dtype))
    pos = (2 * u[:, :3] - 1) * position_range_mm
    eul = (2 * u[:, 3:] - 1) * math.radians(angle_range_deg)
    return PoseSample(pos.to(dtype), eul.to(dtype), euler_to_matrix(eul).to(dtype))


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


#: :func:`make_dataset` with ``keep`` gives up when fewer than this fraction of the poses it drew are kept.
MIN_KEPT_FRACTION = 1e-3


def make_dataset(geom: GSPGeometry, n: int, seed: int = 0, *, keep=None, **ranges) -> FKDataset:
    """Sample ``n`` Table 1 poses (or poses of ``box=``, see :func:`sample_poses`) with
    ``torch.Generator().manual_seed(seed)`` and compute their leg lengths by IK in float64. Same
    seed, same bytes (``seed``: :func:`check_seed`).

    ``keep``: a function ``keep(position_mm (m, 3), rotation (m, 3, 3)) -> (m,) bool`` (a platform's
    stroke and joint limits, :meth:`gspfk.platform.LimitMargins.feasible`); poses it rejects are
    drawn again, from the same generator, until ``n`` are kept (rejection sampling: the poses are
    uniform in the part of the box that ``keep`` accepts).

    Raises:
        ValueError: ``keep`` accepts fewer than :data:`MIN_KEPT_FRACTION` of the poses drawn (the box
            lies almost wholly outside the limits).
    """
    gen = torch.Generator().manual_seed(check_seed(seed))
    if keep is None:
        pos, eul, R = sample_poses(n, generator=gen, **ranges)
    else:
        pos, eul, R = _rejection_sample(n, gen, keep, ranges)
    g = geom.to(dtype=torch.float64, device="cpu")
    return FKDataset(pos, eul, R, leg_vectors(g, pos, R).lengths_mm)


def _rejection_sample(n: int, gen: torch.Generator, keep, ranges: dict) -> PoseSample:
    n = _check_count(n)
    parts, kept, drawn = [sample_poses(0, generator=gen, **ranges)], 0, 0
    while kept < n:
        chunk = max(4096, 2 * (n - kept))
        s = sample_poses(chunk, generator=gen, **ranges)
        mask = torch.as_tensor(keep(s.position_mm, s.rotation), dtype=torch.bool)
        if mask.shape != (chunk,):
            raise ValueError(f"keep must return a ({chunk},) bool mask, got shape {tuple(mask.shape)}")
        drawn += chunk
        kept += int(mask.sum())
        parts.append(PoseSample(*(t[mask] for t in s)))
        if kept < n and kept < MIN_KEPT_FRACTION * drawn:
            raise ValueError(
                f"keep accepted {kept:,} of {drawn:,} poses drawn (fewer than {MIN_KEPT_FRACTION:g}): the box lies "
                "almost wholly outside the limits; shrink the workspace or widen the limits"
            )
    return PoseSample(*(torch.cat(ts)[:n] for ts in zip(*parts, strict=True)))


# ---------------------------------------------------------------------------- cache
@dataclass(frozen=True)
class DatasetSpec:
    """Everything that determines a dataset's bytes; stored beside it in the cache.

    Defaults are the paper's: 500,000 poses, 8:2 train/test split (section 4.1), Table 1 ranges,
    Table 2 geometry with the erratum and the literal eq. (4) pivot.
    """

    n: int = 500_000
    seed: int = 0
    train_fraction: float = 0.8
    position_range_mm: float = TABLE1_BOX.position_range_mm
    angle_range_deg: float = TABLE1_BOX.angle_range_deg
    geometry: dict = field(default_factory=lambda: GSPGeometry.paper().as_dict())
    version: int = DATASET_FORMAT_VERSION

    def __post_init__(self) -> None:
        _check_count(self.n, "n")
        check_seed(self.seed)

    def as_dict(self) -> dict:
        return asdict(self)

    def key(self) -> str:
        return hashlib.sha256(json.dumps(self.as_dict(), sort_keys=True).encode()).hexdigest()[:16]

    @property
    def n_train(self) -> int:
        return int(round(self.n * self.train_fraction))


def default_cache_dir() -> Path:
    """``$GSPFK_CACHE`` or ``~/.cache/gspfk`` (:func:`gspfk.settings.cache_dir`)."""
    return cache_dir()


class _TempFile:
    """The binary file :func:`atomic_write` hands its writer; ``write_text`` and ``write_bytes`` too,
    so a writer written for a ``Path`` (``lambda p: p.write_text(s)``) writes through it."""

    def __init__(self, f):
        self._f = f

    def __getattr__(self, name):
        return getattr(self._f, name)

    def write(self, data) -> int:
        return self._f.write(data)

    def write_bytes(self, data: bytes) -> int:
        return self._f.write(data)

    def write_text(self, text: str, encoding: str = "utf-8") -> int:
        return self._f.write(text.encode(encoding))


def atomic_write(path, content) -> None:
    """Write ``path`` atomically: ``content`` (a ``str``, written as UTF-8, ``bytes``, or a function
    ``write(f)`` of a binary file object) goes to a new temporary file beside ``path``, which is
    flushed to disk and then renamed onto ``path``. Readers never see a half-written file, an
    interrupt leaves the previous version intact, and the temporary file is made with ``O_EXCL``
    under an unpredictable name (``tempfile.mkstemp``), so a link planted beside ``path`` is never
    followed. The one writer of gspfk's caches, checkpoints, weights, reports and records.

    Raises:
        OSError: the file cannot be written; a full disk reads "No space left on device: PATH".
    """
    path = Path(os.fspath(path))
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    tmp = Path(name)
    try:
        with os.fdopen(fd, "wb") as f:
            if isinstance(content, str):
                f.write(content.encode("utf-8"))
            elif isinstance(content, (bytes, bytearray, memoryview)):
                f.write(content)
            else:
                content(_TempFile(f))
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0o600 would hide a shared cache from its other users
        os.replace(tmp, path)
    except BaseException as e:  # a failed or interrupted write leaves no temporary file behind
        tmp.unlink(missing_ok=True)
        if _disk_full(e, path):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path)) from None
        raise
    _fsync_folder(path.parent)


def _umask() -> int:
    """The process's umask, read without changing it where Linux says it (``/proc/self/status``)."""
    try:
        with open("/proc/self/status") as f:
            return next(int(ln.split()[1], 8) for ln in f if ln.startswith("Umask:"))
    except (OSError, StopIteration, ValueError, IndexError):
        mask = os.umask(0o022)
        os.umask(mask)
        return mask


def _disk_full(e: BaseException, path: Path) -> bool:
    """Whether a failed write ran out of space: ENOSPC, or torch's "unexpected pos" (its zip writer's
    report of a short write) on a disk that is now full."""
    if isinstance(e, OSError):
        return e.errno in (errno.ENOSPC, errno.EDQUOT)
    if isinstance(e, RuntimeError) and "unexpected pos" in str(e):
        import shutil

        try:
            return shutil.disk_usage(path.parent).free < 1 << 20
        except OSError:
            return False
    return False


def _fsync_folder(folder: Path) -> None:
    """Flush the rename itself (the folder's entry) to disk, where the platform allows it."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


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
        print(f"generating {spec.n:,} Table 1 poses and their leg lengths ...", end="", file=sys.stderr, flush=True)
    geom = GSPGeometry.from_dict(spec.geometry)
    ds = make_dataset(
        geom, spec.n, spec.seed, position_range_mm=spec.position_range_mm, angle_range_deg=spec.angle_range_deg
    )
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
