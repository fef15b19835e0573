"""Pose sampling: the Table 1 box, a platform's own box, and rejection under its limits (section 4.1).

Sampling (Table 1, whose one home is :mod:`gspfk.workspace`): x, y, z uniform in
``+-TABLE1_POSITION_RANGE_MM`` and rx, ry, rz in ``+-TABLE1_ANGLE_RANGE_DEG``, independently,
Euler convention ``XYZ`` (``R = Rx Ry Rz``, see :mod:`gspfk.rotations`); or uniform in the per-axis
bounds of a :class:`~gspfk.workspace.WorkspaceBox` (a platform's workspace). With a ``keep`` test
(a platform's stroke and joint limits, :meth:`gspfk.platform.LimitMargins.feasible`) the poses it
rejects are drawn again from the same generator: uniform in the part of the box the limits allow.
:func:`gspfk.data.make_dataset` builds its datasets from these draws; seeds and sizes are checked
here (:func:`check_seed`, :data:`MAX_POSES`).
"""

from __future__ import annotations

import math
import numbers
from typing import NamedTuple

import torch

from .rotations import euler_to_matrix
from .workspace import TABLE1_BOX, WorkspaceBox

__all__ = [
    "MAX_POSES",
    "MAX_SEED",
    "MIN_KEPT_FRACTION",
    "PoseSample",
    "check_count",
    "check_seed",
    "sample_feasible_poses",
    "sample_poses",
]

#: The most poses one dataset (or one draw of :func:`sample_poses`) may hold: 168 bytes a pose in
#: float64 and a few times that while it is made, so about 2 GB at most (the paper's set is 500,000).
MAX_POSES = 10_000_000
#: Seeds are integers in ``[0, MAX_SEED]`` (NumPy's range; the trainers derive per-epoch seeds
#: from them, which must stay inside torch's 64 bits).
MAX_SEED = 2**32 - 1
#: :func:`sample_feasible_poses` gives up when fewer than this fraction of the poses it drew are kept.
MIN_KEPT_FRACTION = 1e-3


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


def check_count(n, name: str = "n") -> int:
    """``n`` as an ``int`` in ``[0, MAX_POSES]``, or a one-line ``ValueError`` naming ``name``."""
    if isinstance(n, bool) or not isinstance(n, numbers.Integral) or not 0 <= n <= MAX_POSES:
        raise ValueError(f"{name} must be an integer in [0, {MAX_POSES:,}] (gspfk.data.MAX_POSES), got {n!r:.40}")
    return int(n)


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
    n = check_count(n)
    if generator is not None and not isinstance(generator, torch.Generator):
        kind = f"{type(generator).__module__}.{type(generator).__qualname__}"
        raise TypeError(f"generator must be a torch.Generator or None, got {kind}")
    for name, r in (("position_range_mm", position_range_mm), ("angle_range_deg", angle_range_deg)):
        if not (isinstance(r, (int, float)) and not isinstance(r, bool) and math.isfinite(r) and r >= 0):
            raise ValueError(f"{name} must be a finite number >= 0, got {r!r}")
    if box is not None and not isinstance(box, WorkspaceBox):
        raise TypeError(f"box must be a gspfk.workspace.WorkspaceBox or None, got {type(box).__name__}")
    u = torch.rand(n, 6, generator=generator, dtype=torch.float64)
    if box is not None:
        pos, eul = box.map_unit(u)
        return PoseSample(pos.to(dtype), eul.to(dtype), euler_to_matrix(eul).to(dtype))
    pos = (2 * u[:, :3] - 1) * position_range_mm
    eul = (2 * u[:, 3:] - 1) * math.radians(angle_range_deg)
    return PoseSample(pos.to(dtype), eul.to(dtype), euler_to_matrix(eul).to(dtype))


def sample_feasible_poses(n: int, generator: torch.Generator, keep, **ranges) -> PoseSample:
    """``n`` poses of :func:`sample_poses` (``ranges``: its keywords, ``box=`` among them) that ``keep``
    accepts: ``keep(position_mm (m, 3), rotation (m, 3, 3)) -> (m,) bool``. Rejected poses are drawn
    again from ``generator``, in chunks, until ``n`` are kept (rejection sampling: uniform in the part
    of the box that ``keep`` accepts; the same generator state gives the same poses).

    Raises:
        ValueError: ``keep`` returns a mask of another shape, or accepts fewer than
            :data:`MIN_KEPT_FRACTION` of the poses drawn (the box lies almost wholly outside the limits).
    """
    n = check_count(n)
    parts, kept, drawn = [sample_poses(0, generator=generator, **ranges)], 0, 0
    while kept < n:
        chunk = max(4096, 2 * (n - kept))
        s = sample_poses(chunk, generator=generator, **ranges)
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
