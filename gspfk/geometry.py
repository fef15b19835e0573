"""Hinge-point geometry of a 6-6 Gough-Stewart platform (GSP).

Conventions
-----------
* Lengths in millimetres, points as rows: ``base_points_mm`` and ``top_points_mm`` are ``(6, 3)``.
* Vertex numbering of the 12-vertex graph (paper section 3.1): vertices ``0..5`` are the base hinge
  points A_1..A_6, vertices ``6..11`` the top hinge points B_1..B_6.
* The 18 physical connections: 6 legs A_i - B_i, the base hexagon A_1-A_2-...-A_6-A_1 and the top
  hexagon B_1-...-B_6-B_1 (the ring order of Table 2, as in the authors' code).
* A pose (x, R) places the top hinge points at ``c_i = R (b_i - p) + p + x`` where ``p`` is the
  rotation pivot, ``GSPGeometry.pivot_mm``. The literal eq. (4), ``c_i = T [b_i; 1] = R b_i + x``
  applied to the Table 2 coordinates (B_z = 800 mm), is the case ``p = 0``: rotation about the base
  origin O_A. That is the default and the convention of the dataset of :mod:`gspfk.data` (a re-run
  of the paper's MLP matched Table 3 better with it than with a platform-centred pivot).
  ``GSPGeometry.paper(pivot="platform")`` rotates about the centroid
  of the top hinge points instead, which keeps leg-length changes small for the same angles.

Erratum
-------
Table 2 of the paper prints A_5y = +923.7 mm. It must be **-923.7 mm**: with that sign the base
hinge set is mirror-symmetric about the y-z plane (A_1<->A_2, A_3<->A_6, A_4<->A_5) like the top set,
the three base hinge pairs are all 500 mm apart, and the six home leg lengths agree to 0.13 mm
(1306.64-1306.77 mm). With the printed +923.7 leg 5 would be 2039.7 mm long at home, 733 mm longer than the others.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import torch

__all__ = ["GSPGeometry", "PAPER_BASE_POINTS_MM", "PAPER_TOP_POINTS_MM", "convert_pivot", "ring_edges"]

#: Table 2 of the paper, base hinge points A_1..A_6 (mm), with the erratum A_5y = -923.7 (printed +923.7).
PAPER_BASE_POINTS_MM = (
    (-250.0, 1414.5, 0.0),
    (250.0, 1414.5, 0.0),
    (1350.0, -490.7, 0.0),
    (1100.0, -923.7, 0.0),
    (-1100.0, -923.7, 0.0),  # erratum: Table 2 prints +923.7
    (-1350.0, -490.7, 0.0),
)
#: Table 2, top hinge points B_1..B_6 at the home pose (mm).
PAPER_TOP_POINTS_MM = (
    (-525.0, 418.5, 800.0),
    (525.0, 418.5, 800.0),
    (625.0, 245.3, 800.0),
    (100.0, -663.9, 800.0),
    (-100.0, -663.9, 800.0),
    (-625.0, 245.3, 800.0),
)


def ring_edges(n: int = 6, offset: int = 0) -> list[tuple[int, int]]:
    """Edges of the closed ring ``offset, offset+1, ..., offset+n-1, offset``."""
    return [(offset + i, offset + (i + 1) % n) for i in range(n)]


def _as_points(points, name: str) -> torch.Tensor:
    # Python numbers (lists, tuples) and integers become float64: torch's default float32 would
    # cost FK its last digits (a 1e-9 mm solve would be 1e-5 mm off). A tensor or array that is
    # float32 or float64 keeps its dtype.
    t = torch.as_tensor(points) if isinstance(points, torch.Tensor) else torch.as_tensor(np.asarray(points))
    if not t.is_floating_point() and not t.is_complex():
        t = t.to(torch.float64)
    if t.dtype not in (torch.float32, torch.float64):
        raise ValueError(f"{name} must be float32 or float64 (or Python numbers), got {t.dtype}")
    if t.shape != (6, 3):
        raise ValueError(f"{name} must have shape (6, 3) (six hinge points, xyz in mm), got {tuple(t.shape)}")
    if not torch.isfinite(t).all():
        raise ValueError(f"{name} contains NaN or inf values")
    return t


class GSPGeometry:
    """The 12 hinge points of a 6-6 Gough-Stewart platform and its rotation pivot.

    Args:
        base_points_mm: ``(6, 3)`` base hinge points A_1..A_6 in the base frame O_A (a tensor or
            array keeps its dtype, float32 or float64; Python numbers become float64).
        top_points_mm: ``(6, 3)`` top hinge points B_1..B_6 at the home pose, in the base frame.
        pivot_mm: ``(3,)`` point (base frame, home pose) that a rotation of the platform turns
            about; ``None`` means the base origin O_A, i.e. the literal eq. (4).
        min_separation_mm: hinge points closer than this are rejected as coincident.

    Raises:
        ValueError: wrong shapes, non-finite values, coincident hinge points, or a leg of zero length.
    """

    def __init__(
        self,
        base_points_mm,
        top_points_mm,
        pivot_mm=None,
        *,
        min_separation_mm: float = 1e-6,
    ) -> None:
        base = _as_points(base_points_mm, "base_points_mm")
        top = _as_points(top_points_mm, "top_points_mm").to(base.dtype)
        if pivot_mm is None:
            pivot = torch.zeros(3, dtype=base.dtype, device=base.device)
        else:
            pivot = torch.as_tensor(pivot_mm, dtype=base.dtype, device=base.device)
            if pivot.shape != (3,):
                raise ValueError(f"pivot_mm must have shape (3,), got {tuple(pivot.shape)}")
            if not torch.isfinite(pivot).all():
                raise ValueError("pivot_mm contains NaN or inf values")
        top = top.to(base.device)
        for name, pts in (("base_points_mm", base), ("top_points_mm", top)):
            d = torch.cdist(pts, pts) + torch.eye(6, dtype=pts.dtype, device=pts.device) * 1e30
            if d.min() < min_separation_mm:
                i, j = divmod(int(d.argmin()), 6)
                raise ValueError(f"{name}: hinge points {i + 1} and {j + 1} coincide")
        if (torch.linalg.norm(top - base, dim=-1) < min_separation_mm).any():
            raise ValueError("a top hinge point coincides with its base hinge point (zero-length leg)")
        self.base_points_mm = base
        self.top_points_mm = top
        self.pivot_mm = pivot

    # ------------------------------------------------------------------ constructors
    @classmethod
    def paper(cls, pivot: str = "base", dtype=torch.float64, device=None) -> GSPGeometry:
        """The GSP of Table 2 with the erratum A_5y = -923.7 mm.

        Args:
            pivot: ``"base"`` (default; literal eq. (4), rotation about O_A, used by the dataset)
                or ``"platform"`` (rotation about the centroid of the top hinge points).
        """
        base = torch.tensor(PAPER_BASE_POINTS_MM, dtype=dtype, device=device)
        top = torch.tensor(PAPER_TOP_POINTS_MM, dtype=dtype, device=device)
        if pivot == "base":
            p = None
        elif pivot == "platform":
            p = top.mean(dim=0)
        else:
            raise ValueError(f"pivot must be 'base' or 'platform', got {pivot!r}")
        return cls(base, top, p)

    @classmethod
    def from_rings(
        cls,
        base_radius_mm: float,
        base_angles_deg: Sequence[float],
        top_radius_mm: float,
        top_angles_deg: Sequence[float],
        height_mm: float,
        pivot="base",
        *,
        dtype=torch.float64,
        device=None,
    ) -> GSPGeometry:
        """A platform as engineers draw it: two circles of hinge points, the top one ``height_mm`` above.

        ``A_i = (r_b cos a_i, r_b sin a_i, 0)`` and ``B_i = (r_t cos b_i, r_t sin b_i, h)``, the angles
        in deg from +x towards +y (counter-clockwise seen from above), in the ring order of the legs.

        Args:
            base_radius_mm, top_radius_mm: the circles' radii, mm, > 0.
            base_angles_deg, top_angles_deg: 6 angles each, deg.
            height_mm: the top circle's height above the base plane at home, mm, != 0.
            pivot: ``"base"`` (the base origin, eq. (4)), ``"platform"`` (the top circle's centre
                ``(0, 0, h)``) or a point ``(3,)`` in mm.
        """
        for name, v in (("base_radius_mm", base_radius_mm), ("top_radius_mm", top_radius_mm)):
            if not (isinstance(v, (int, float)) and 0 < v < math.inf):
                raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
        if not (isinstance(height_mm, (int, float)) and math.isfinite(height_mm) and height_mm != 0):
            raise ValueError(f"height_mm must be a finite nonzero number, got {height_mm!r}")
        rings = []
        for name, r, angles, z in (("base_angles_deg", base_radius_mm, base_angles_deg, 0.0),
                                   ("top_angles_deg", top_radius_mm, top_angles_deg, height_mm)):  # fmt: skip
            a = torch.deg2rad(torch.as_tensor(np.asarray(angles, dtype=np.float64)))
            if a.shape != (6,) or not torch.isfinite(a).all():
                raise ValueError(f"{name} must be 6 finite angles in deg, got {angles!r}")
            rings.append(torch.stack([r * torch.cos(a), r * torch.sin(a), torch.full_like(a, float(z))], -1))
        if isinstance(pivot, str):
            if pivot not in ("base", "platform"):
                raise ValueError(f"pivot must be 'base', 'platform' or a point (3,) in mm, got {pivot!r}")
            pivot = None if pivot == "base" else torch.tensor([0.0, 0.0, float(height_mm)], dtype=torch.float64)
        return cls(*(t.to(dtype=dtype, device=device) for t in rings), pivot)

    def with_pivot(self, pivot_mm) -> GSPGeometry:
        """The same hinge points with another rotation pivot ``(3,)`` mm (``None``: the base origin).
        A pose of ``self`` becomes the same physical pose of the result by :func:`convert_pivot`."""
        return GSPGeometry(self.base_points_mm, self.top_points_mm, pivot_mm)

    # ------------------------------------------------------------------ conversions
    def to(self, dtype=None, device=None) -> GSPGeometry:
        """A copy with every tensor moved to ``dtype`` and/or ``device``."""
        return GSPGeometry._unchecked(
            *(t.to(dtype=dtype, device=device) for t in (self.base_points_mm, self.top_points_mm, self.pivot_mm))
        )

    @staticmethod
    def _unchecked(base_points_mm, top_points_mm, pivot_mm) -> GSPGeometry:
        # Without the constructor's checks: for tensors already checked (``to``) or traced by
        # autograd transforms on every iteration (``gspfk.calibration``, checked once at the end).
        new = object.__new__(GSPGeometry)
        new.base_points_mm, new.top_points_mm, new.pivot_mm = base_points_mm, top_points_mm, pivot_mm
        return new

    @property
    def dtype(self) -> torch.dtype:
        return self.base_points_mm.dtype

    @property
    def device(self) -> torch.device:
        return self.base_points_mm.device

    @property
    def pivot_name(self) -> str:
        if torch.all(self.pivot_mm == 0):
            return "base"
        if torch.allclose(self.pivot_mm, self.top_points_mm.mean(0)):
            return "platform"
        return "custom"

    def as_dict(self) -> dict:
        """Plain-Python description (lists of floats), for checkpoints and dataset caches."""
        return {
            "base_points_mm": self.base_points_mm.double().cpu().tolist(),
            "top_points_mm": self.top_points_mm.double().cpu().tolist(),
            "pivot_mm": self.pivot_mm.double().cpu().tolist(),
        }

    @classmethod
    def from_dict(cls, d: dict, dtype=torch.float64, device=None) -> GSPGeometry:
        return cls(
            torch.tensor(d["base_points_mm"], dtype=dtype, device=device),
            torch.tensor(d["top_points_mm"], dtype=dtype, device=device),
            torch.tensor(d["pivot_mm"], dtype=dtype, device=device),
        )

    def __eq__(self, other) -> bool:
        if not isinstance(other, GSPGeometry):
            return NotImplemented
        return all(
            torch.equal(getattr(self, n).double().cpu(), getattr(other, n).double().cpu())
            for n in ("base_points_mm", "top_points_mm", "pivot_mm")
        )

    __hash__ = None  # mutable tensors

    def __repr__(self) -> str:
        return f"GSPGeometry(pivot={self.pivot_name!r}, dtype={self.dtype}, device={self.device})"

    # ------------------------------------------------------------------ graph-side facts
    @property
    def points_mm(self) -> torch.Tensor:
        """``(12, 3)``: the 12 graph vertices at the home pose (A_1..A_6, B_1..B_6)."""
        return torch.cat([self.base_points_mm, self.top_points_mm], dim=0)

    @staticmethod
    def leg_edges() -> list[tuple[int, int]]:
        """The 6 legs as vertex pairs ``(i, i + 6)``."""
        return [(i, i + 6) for i in range(6)]

    @staticmethod
    def base_edges() -> list[tuple[int, int]]:
        return ring_edges(6, 0)

    @staticmethod
    def top_edges() -> list[tuple[int, int]]:
        return ring_edges(6, 6)

    @classmethod
    def edges(cls) -> list[tuple[int, int]]:
        """All 18 physical connections: legs, base ring, top ring (in that order)."""
        return cls.leg_edges() + cls.base_edges() + cls.top_edges()

    @property
    def base_edge_lengths_mm(self) -> torch.Tensor:
        """``(6,)``: ``norm(A_i - A_{i+1})`` (cyclic), constant."""
        return torch.linalg.norm(self.base_points_mm - self.base_points_mm.roll(-1, 0), dim=-1)

    @property
    def top_edge_lengths_mm(self) -> torch.Tensor:
        """``(6,)``: ``norm(B_i - B_{i+1})`` (cyclic), constant for a rigid platform."""
        return torch.linalg.norm(self.top_points_mm - self.top_points_mm.roll(-1, 0), dim=-1)

    @property
    def platform_radius_mm(self) -> torch.Tensor:
        """``()``: mean distance of the top hinge points from the pivot, mm. The FK solvers divide
        the rotation columns of the Jacobian by it, so that all six columns are in mm."""
        return torch.linalg.norm(self.top_points_mm - self.pivot_mm, dim=-1).mean()

    @property
    def home_leg_lengths_mm(self) -> torch.Tensor:
        """``(6,)``: leg lengths at the home pose (x = 0, R = I), the l-bar_i of eq. (3)."""
        return torch.linalg.norm(self.top_points_mm - self.base_points_mm, dim=-1)


def mirror_pairs() -> Sequence[tuple[int, int]]:
    """0-based hinge index pairs that the Table 2 layout maps onto each other under x -> -x."""
    return ((0, 1), (2, 5), (3, 4))


def _pivot_of(p, like: torch.Tensor, name: str) -> torch.Tensor:
    if isinstance(p, GSPGeometry):
        p = p.pivot_mm
    t = torch.as_tensor(p if isinstance(p, torch.Tensor) else np.asarray(p, dtype=np.float64))
    if t.shape != (3,) or not torch.isfinite(t).all():
        raise ValueError(f"{name} must be a point (3,) in mm or a GSPGeometry, got {p!r}")
    return t.to(dtype=like.dtype, device=like.device)


def convert_pivot(position_mm: torch.Tensor, rotation: torch.Tensor, from_pivot_mm, to_pivot_mm) -> torch.Tensor:
    """The position of the same physical pose in another pivot convention; the rotation is unchanged.

    With pivot p the top hinge points are ``c_i = R (b_i - p) + p + x`` (module docstring). The same
    ``c_i`` with pivot p' need ``x' = x + (R - I)(p' - p)``: the two conventions agree at R = I and
    differ by the pivot offset turned by R otherwise.

    Args:
        position_mm: ``(..., 3)`` x in the ``from`` convention, mm.
        rotation: ``(..., 3, 3)`` rotation matrices (the same in both conventions).
        from_pivot_mm, to_pivot_mm: the pivots, points ``(3,)`` in mm or geometries (their ``pivot_mm``).

    Returns:
        ``(..., 3)`` x' in the ``to`` convention.
    """
    if not (isinstance(rotation, torch.Tensor) and rotation.dim() >= 2 and rotation.shape[-2:] == (3, 3)):
        raise ValueError(f"rotation must be a tensor (..., 3, 3), got {getattr(rotation, 'shape', type(rotation))}")
    if not (isinstance(position_mm, torch.Tensor) and position_mm.shape[-1:] == (3,)):
        raise ValueError(f"position_mm must be a tensor (..., 3), got {getattr(position_mm, 'shape', position_mm)}")
    d = _pivot_of(to_pivot_mm, rotation, "to_pivot_mm") - _pivot_of(from_pivot_mm, rotation, "from_pivot_mm")
    return position_mm + (rotation @ d) - d
