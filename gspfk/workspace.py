"""Workspace boxes and membership tests: the one home of Table 1 in the package.

A :class:`WorkspaceBox` bounds each of the six pose coordinates about the home pose on its own:
``x, y, z`` in mm and the XYZ Euler angles ``rx, ry, rz`` in deg (``R = Rx Ry Rz``, see
:mod:`gspfk.rotations`), each in an interval ``[lo, hi]`` with ``lo <= 0 <= hi`` (home inside) and
the angles within +-90 deg (Euler XYZ is unique there). ``WorkspaceBox(r_mm, r_deg)`` is the
symmetric box ``|x|, |y|, |z| <= r_mm``, ``|rx|, |ry|, |rz| <= r_deg``; the keywords ``x_mm=(lo,
hi)`` ... ``rz_deg=(lo, hi)`` set single axes. :data:`TABLE1_BOX` is the paper's (+-50 mm, +-30 deg);
:func:`gspfk.sampling.sample_poses` draws from a box, and :func:`gspfk.modes.assembly.assembly_modes` and
``FKSolution.ambiguous`` ask whether another solution lies in one.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import torch

__all__ = [
    "AXES",
    "TABLE1_ANGLE_RANGE_DEG",
    "TABLE1_BOX",
    "TABLE1_POSITION_RANGE_MM",
    "WorkspaceBox",
    "pose_coordinates",
]

#: Half-width of the Table 1 box in x, y and z, mm (each uniform in +-50 mm in the paper).
TABLE1_POSITION_RANGE_MM = 50.0
#: Half-width of the Table 1 box in rx, ry and rz (Euler XYZ), deg (+-30 deg in the paper).
TABLE1_ANGLE_RANGE_DEG = 30.0
#: The six bounded coordinates, in the order of :attr:`WorkspaceBox.low` and of a pose vector.
AXES = ("x_mm", "y_mm", "z_mm", "rx_deg", "ry_deg", "rz_deg")


def _bound(name: str, value) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"workspace bound {name} must be two numbers [lo, hi], got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise ValueError(f"workspace bound {name} must be finite, got [{lo}, {hi}]")
    if lo >= hi:
        raise ValueError(f"workspace bound {name} must have lo < hi, got [{lo}, {hi}]")
    if not lo <= 0 <= hi:
        raise ValueError(f"workspace bound {name} must contain home (lo <= 0 <= hi), got [{lo}, {hi}]")
    if name.endswith("_deg") and not (-90 < lo and hi < 90):
        raise ValueError(
            f"workspace bound {name} must lie within (-90, 90) deg (Euler XYZ is unique there), got [{lo}, {hi}]"
        )
    return lo, hi


@dataclass(frozen=True, init=False)
class WorkspaceBox:
    """An axis-aligned box in (x, y, z, rx, ry, rz) about the home pose, one interval per axis.

    Args:
        position_range_mm: half-width in x, y and z, mm, > 0 (the symmetric box; Table 1 by default).
        angle_range_deg: half-width in each XYZ Euler angle, deg, in (0, 90).
        x_mm, y_mm, z_mm: ``(lo, hi)`` mm, replacing the symmetric range on that axis.
        rx_deg, ry_deg, rz_deg: ``(lo, hi)`` deg, likewise.

    Each axis's ``(lo, hi)`` is an attribute of that name (``x_mm``, ``y_mm``, ``z_mm``, ``rx_deg``,
    ``ry_deg``, ``rz_deg``; floats); two boxes are equal when all six are.

    Raises:
        ValueError: a range <= 0 or not finite, an angle range outside (0, 90), a bound with
            ``lo >= hi``, one that leaves out home (``lo <= 0 <= hi``), or an angle beyond +-90 deg.
    """

    x_mm: tuple[float, float]
    y_mm: tuple[float, float]
    z_mm: tuple[float, float]
    rx_deg: tuple[float, float]
    ry_deg: tuple[float, float]
    rz_deg: tuple[float, float]

    def __init__(
        self,
        position_range_mm: float = TABLE1_POSITION_RANGE_MM,
        angle_range_deg: float = TABLE1_ANGLE_RANGE_DEG,
        *,
        x_mm=None,
        y_mm=None,
        z_mm=None,
        rx_deg=None,
        ry_deg=None,
        rz_deg=None,
    ) -> None:
        try:
            p, a = float(position_range_mm), float(angle_range_deg)
        except (TypeError, ValueError):
            p = a = math.nan
        if not (0 < p < math.inf and 0 < a < 90):
            raise ValueError(
                "a workspace box needs position_range_mm > 0 and 0 < angle_range_deg < 90 (Euler XYZ is "
                f"unique there), got {position_range_mm}, {angle_range_deg}"
            )
        given = dict(x_mm=x_mm, y_mm=y_mm, z_mm=z_mm, rx_deg=rx_deg, ry_deg=ry_deg, rz_deg=rz_deg)
        for name, value in given.items():
            r = p if name.endswith("_mm") else a
            object.__setattr__(self, name, (-r, r) if value is None else _bound(name, value))

    @classmethod
    def from_bounds(cls, bounds: dict) -> WorkspaceBox:
        """A box from ``{"x_mm": (lo, hi), ..., "rz_deg": (lo, hi)}``, all six axes (as :meth:`as_dict`)."""
        missing = [k for k in AXES if k not in bounds]
        unknown = sorted(set(bounds) - set(AXES))
        if missing or unknown:
            raise ValueError(f"workspace bounds need exactly the axes {AXES}; missing {missing}, unknown {unknown}")
        return cls(**{k: bounds[k] for k in AXES})

    def as_dict(self) -> dict[str, tuple[float, float]]:
        """``{"x_mm": (lo, hi), ..., "rz_deg": (lo, hi)}``."""
        return {k: getattr(self, k) for k in AXES}

    @functools.cached_property  # (the box is frozen: computed once; the one-pose FK path reads it)
    def low(self) -> tuple[float, ...]:
        """The six lower bounds (x, y, z mm; rx, ry, rz deg)."""
        return tuple(getattr(self, k)[0] for k in AXES)

    @functools.cached_property
    def high(self) -> tuple[float, ...]:
        """The six upper bounds (x, y, z mm; rx, ry, rz deg)."""
        return tuple(getattr(self, k)[1] for k in AXES)

    @functools.cached_property
    def symmetric(self) -> bool:
        """Every axis is ``(-r, r)`` (and all positions share one r, all angles another)."""
        return all(lo == -hi for lo, hi in zip(self.low, self.high, strict=True)) and (
            len(set(self.high[:3])) == 1 and len(set(self.high[3:])) == 1
        )

    @functools.cached_property
    def position_range_mm(self) -> float:
        """The largest ``|bound|`` of x, y, z, mm: the half-width of the smallest symmetric box holding
        this one (this box's half-width when it is symmetric)."""
        return max(abs(v) for k in AXES[:3] for v in getattr(self, k))

    @functools.cached_property
    def angle_range_deg(self) -> float:
        """The largest ``|bound|`` of rx, ry, rz, deg (as :attr:`position_range_mm`)."""
        return max(abs(v) for k in AXES[3:] for v in getattr(self, k))

    def map_unit(self, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``u (..., 6)`` in [0, 1] mapped linearly onto the box: ``(position_mm (..., 3), euler_rad (..., 3))``.

        Computed as ``centre + (2 u - 1) half_width``; on a symmetric box ``(2 u - 1) r``, the bits of
        :func:`gspfk.sampling.sample_poses` for Table 1."""
        centre = torch.tensor([(lo + hi) / 2 for lo, hi in zip(self.low, self.high, strict=True)], dtype=u.dtype)
        half = torch.tensor([(hi - lo) / 2 for lo, hi in zip(self.low, self.high, strict=True)], dtype=u.dtype)
        deg = torch.tensor([1.0, 1, 1, math.pi / 180, math.pi / 180, math.pi / 180], dtype=u.dtype)
        if self.symmetric:  # (2u - 1) r exactly: Table 1 samples keep their bits
            pos = (2 * u[..., :3] - 1) * self.position_range_mm
            return pos, (2 * u[..., 3:] - 1) * math.radians(self.angle_range_deg)
        v = centre * deg + (2 * u - 1) * (half * deg)
        return v[..., :3], v[..., 3:]

    def _edges(self, slack: float) -> tuple[list[float], list[float]]:
        # the angle edges in rad; each edge widened by slack times the axis's largest |bound|
        lo, hi = [], []
        for k in AXES:
            a, b = getattr(self, k)
            s = slack * max(abs(a), abs(b))
            f = math.pi / 180 if k.endswith("_deg") else 1.0
            lo.append((a - s) * f)
            hi.append((b + s) * f)
        return lo, hi

    def contains(self, position_mm: torch.Tensor, rotation: torch.Tensor, *, slack: float = 1e-9) -> torch.Tensor:
        """Which poses lie inside the box.

        Args:
            position_mm: ``(..., 3)``.
            rotation: ``(..., 3, 3)``.
            slack: relative tolerance on the box edges (a pose sampled on the edge counts as inside).

        Returns:
            ``(...)`` bool.
        """
        R = rotation.double()
        # R = Rx Ry Rz: R[0, 2] = sin ry, and rx, rz from the last column and the first row (as
        # gspfk.rotations.matrix_to_euler, written out: this runs on every FK result)
        ry = torch.asin(R[..., 0, 2].clamp(-1.0, 1.0))
        rx = torch.atan2(-R[..., 1, 2], R[..., 2, 2])
        rz = torch.atan2(-R[..., 0, 1], R[..., 0, 0])
        x = position_mm.double()
        if self.symmetric:  # the cheap test of a symmetric box (and Table 1's exact edges)
            lim = math.radians(self.angle_range_deg) * (1 + slack)
            ok_rot = (ry.abs() <= lim) & (rx.abs() <= lim) & (rz.abs() <= lim)
            return (x.abs() <= self.position_range_mm * (1 + slack)).all(-1) & ok_rot
        lo, hi = self._edges(slack)
        ok = (x >= x.new_tensor(lo[:3])) & (x <= x.new_tensor(hi[:3]))
        ok = ok.all(-1)
        for v, a, b in ((rx, lo[3], hi[3]), (ry, lo[4], hi[4]), (rz, lo[5], hi[5])):
            ok = ok & (v >= a) & (v <= b)
        return ok

    def contains_one(self, position_mm, rotation, *, slack: float = 1e-9) -> bool:
        """:meth:`contains` for one pose given as NumPy arrays or sequences (``(3,)``, ``(3, 3)``),
        in plain Python: the single-pose FK path cannot afford tensor dispatch."""
        return self.contains_coordinates(pose_coordinates(position_mm, rotation), slack=slack)

    def contains_coordinates(self, coordinates, *, slack: float = 1e-9) -> bool:
        """:meth:`contains_one` on a pose's six coordinates from :func:`pose_coordinates` (one pose
        tested against several boxes converts once)."""
        lo, hi = self._edges_cached(slack)
        return all(a <= v <= b for v, a, b in zip(coordinates, lo, hi, strict=True))

    def _edges_cached(self, slack: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
        # the symmetric box's edges as contains() tests them, r (1 + slack); others as _edges
        cache = self.__dict__.setdefault("_edge_cache", {})
        if slack not in cache:
            if self.symmetric:
                p, a = self.position_range_mm * (1 + slack), math.radians(self.angle_range_deg) * (1 + slack)
                cache[slack] = ((-p, -p, -p, -a, -a, -a), (p, p, p, a, a, a))
            else:
                lo, hi = self._edges(slack)
                cache[slack] = (tuple(lo), tuple(hi))
        return cache[slack]


def pose_coordinates(position_mm, rotation) -> tuple[float, ...]:
    """``(x, y, z mm, rx, ry, rz rad)`` of one pose (NumPy arrays or sequences ``(3,)``, ``(3, 3)``),
    the XYZ Euler angles as :meth:`WorkspaceBox.contains` reads them, in plain Python."""
    (r00, r01, r02), r1, r2 = rotation.tolist() if hasattr(rotation, "tolist") else rotation
    x, y, z = (float(v) for v in (position_mm.tolist() if hasattr(position_mm, "tolist") else position_mm))
    return x, y, z, math.atan2(-r1[2], r2[2]), math.asin(max(-1.0, min(1.0, r02))), math.atan2(-r01, r00)


#: The box of the paper's Table 1 (:data:`TABLE1_POSITION_RANGE_MM`, :data:`TABLE1_ANGLE_RANGE_DEG`).
TABLE1_BOX = WorkspaceBox(TABLE1_POSITION_RANGE_MM, TABLE1_ANGLE_RANGE_DEG)
