"""Your platform in one object and one file: hinge points, workspace box and limits (issue 27).

A :class:`Platform` is a name, a :class:`~gspfk.geometry.GSPGeometry`, a
:class:`~gspfk.workspace.WorkspaceBox` and optional :class:`Limits`. Everything that takes a
geometry also takes a platform (:func:`as_geometry` is the one normaliser): its workspace is then
the box and its limits apply. :func:`gspfk.platforms.file.load_platform` (``gspfk.load_platform``)
reads a TOML file, :meth:`Platform.save` writes one (the round trip is exact)::

    schema = 1                        # the file format's version
    name = "my-hexapod"               # optional, the file's stem by default
    units = "mm"                      # "mm" or "m": the unit of base_points, top_points and pivot
    base_points = [[x, y, z], ...]    # 6 hinge centres A_1..A_6, base frame
    top_points = [[x, y, z], ...]     # 6 hinge centres B_1..B_6 at the home pose, base frame
    pivot = [0.0, 0.0, 0.0]           # optional; default the base origin (eq. (4))
    [legs]                            # optional: stroke limits, a number or 6 numbers, mm
    min_mm = 280.0
    max_mm = 420.0
    [joints]                          # optional: largest angle between a leg and its joint's axis
    base_max_deg = 40.0               # in (0, 90], a number or 6
    top_max_deg = 40.0
    base_axes = [[0, 0, 1], ...]      # optional, 6 nonzero vectors, +z by default
    top_axes = [[0, 0, 1], ...]
    [workspace]                       # optional (Table 1 by default): all six [lo, hi] about home
    x_mm = [-50, 50]                  # lo <= 0 <= hi; angles are Euler XYZ (gspfk.rotations), deg
    y_mm = [-50, 50]
    z_mm = [-50, 50]
    rx_deg = [-30, 30]
    ry_deg = [-30, 30]
    rz_deg = [-30, 30]

Keys ending in ``_mm`` are millimetres whatever ``units`` says. Joint angles: the base axes are
fixed in the base frame, the top axes turn with the platform (``R n``); both point along the leg
from base to top at zero angle (+z for a platform above its base). A bad file raises
:class:`gspfk.platforms.file.PlatformFileError`, one line naming the file, the key and the problem.
"""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import NamedTuple

import torch

from .files import atomic_write
from .geometry import GSPGeometry
from .ik import as_rotation_matrix, check_position, leg_vectors
from .workspace import TABLE1_BOX, WorkspaceBox

__all__ = [
    "SCHEMA",
    "FILE_KEYS",
    "LimitMargins",
    "Limits",
    "Platform",
    "as_geometry",
    "limit_margins",
    "platform_dict",
    "platform_from_dict",
]

#: The version of the file format this gspfk reads and writes.
SCHEMA = 1
#: Each field of :class:`Limits` -> the key of a platform file that sets it (:mod:`gspfk.platforms.file`).
FILE_KEYS = {
    "leg_min_mm": "legs.min_mm",
    "leg_max_mm": "legs.max_mm",
    "base_max_deg": "joints.base_max_deg",
    "top_max_deg": "joints.top_max_deg",
    "base_axes": "joints.base_axes",
    "top_axes": "joints.top_axes",
}
_Z = (0.0, 0.0, 1.0)


def _six(field: str, value, low: float, high: float, *, high_open: bool = True) -> tuple[float, ...] | None:
    if value is None:
        return None
    vals = [value] * 6 if isinstance(value, (int, float)) else list(value)
    if len(vals) != 6 or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in vals):
        raise ValueError(f"{field}: must be a number or 6 numbers, got {value!r}")
    vals = [float(v) for v in vals]
    ok = [math.isfinite(v) and low < v and (v < high if high_open else v <= high) for v in vals]
    if not all(ok):
        side = ")" if high_open else "]"
        raise ValueError(f"{field}: every value must be finite and in ({low:g}, {high:g}{side}, got {vals}")
    return tuple(vals)


def _axes(field: str, value) -> tuple[tuple[float, float, float], ...]:
    if value is None:
        return (_Z,) * 6
    rows = [list(r) if isinstance(r, (list, tuple)) else None for r in value]
    if len(rows) != 6 or any(r is None or len(r) != 3 for r in rows):
        raise ValueError(f"{field}: must be 6 vectors [x, y, z], got {value!r}")
    out = []
    for i, r in enumerate(rows):
        if not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in r):
            raise ValueError(f"{field}: axis {i + 1} must be 3 finite numbers, got {r}")
        n = math.sqrt(sum(float(v) ** 2 for v in r))
        if n < 1e-12:
            raise ValueError(f"{field}: axis {i + 1} is the zero vector (it has no direction)")
        out.append(tuple(float(v) for v in r))  # as given (normalised where used): saving is exact
    return tuple(out)


@dataclass(frozen=True)
class Limits:
    """Stroke and joint-angle limits of the six legs; ``None`` where a limit is absent.

    Args:
        leg_min_mm, leg_max_mm: the stroke, a number or 6 numbers, mm, ``0 < min < max``.
        base_max_deg, top_max_deg: the largest angle between a leg and its joint's axis, a number or
            6, in (0, 90] deg.
        base_axes, top_axes: 6 joint axes each, any nonzero length (+z by default). Base axes are in
            the base frame, top axes in the platform's frame at home (they turn with it).

    Every value is stored as a tuple of 6 floats (axes as 6 3-tuples, as given).
    """

    leg_min_mm: tuple[float, ...] | None = None
    leg_max_mm: tuple[float, ...] | None = None
    base_max_deg: tuple[float, ...] | None = None
    top_max_deg: tuple[float, ...] | None = None
    base_axes: tuple[tuple[float, float, float], ...] | None = None
    top_axes: tuple[tuple[float, float, float], ...] | None = None

    def __post_init__(self) -> None:
        s = object.__setattr__
        for f in ("leg_min_mm", "leg_max_mm"):
            s(self, f, _six(f, getattr(self, f), 0.0, math.inf))
        for f in ("base_max_deg", "top_max_deg"):
            s(self, f, _six(f, getattr(self, f), 0.0, 90.0, high_open=False))
        for f in ("base_axes", "top_axes"):
            s(self, f, _axes(f, getattr(self, f)))
        if self.leg_min_mm and self.leg_max_mm:
            bad = [i for i in range(6) if self.leg_min_mm[i] >= self.leg_max_mm[i]]
            if bad:
                i = bad[0]
                raise ValueError(
                    f"leg_min_mm: leg {i + 1}'s min {self.leg_min_mm[i]} is not below its max {self.leg_max_mm[i]}"
                )


class LimitMargins(NamedTuple):
    """How far a pose is from each limit, ``(..., 6)`` per leg each; negative = violated, ``inf``
    where the platform has no such limit.

    Attributes:
        leg_min_mm: leg length minus its stroke minimum, mm.
        leg_max_mm: stroke maximum minus leg length, mm.
        base_joint_deg: the base joint's largest angle minus the angle between leg and axis, deg.
        top_joint_deg: the same at the top joint (its axis turned by the pose's rotation), deg.
    """

    leg_min_mm: torch.Tensor
    leg_max_mm: torch.Tensor
    base_joint_deg: torch.Tensor
    top_joint_deg: torch.Tensor

    @property
    def feasible(self) -> torch.Tensor:
        """``(...)`` bool: every margin >= 0."""
        return torch.stack([(m >= 0).all(-1) for m in self]).all(0)


def _angle_deg(u: torch.Tensor, n: torch.Tensor) -> torch.Tensor:
    # atan2(|u x n|, u . n): accurate near 0 deg, where acos loses half the digits
    n = n.expand_as(u)
    return torch.rad2deg(torch.atan2(torch.linalg.cross(u, n, dim=-1).norm(dim=-1), (u * n).sum(-1)))


def limit_margins(platform_or_limits, geometry: GSPGeometry | None, position_mm, rotation) -> LimitMargins:
    """The margins of poses to the stroke and joint limits (batched, differentiable).

    Args:
        platform_or_limits: a :class:`Platform` (its limits; ``geometry`` may then be ``None``), or
            :class:`Limits`, or ``None`` (no limits: every margin ``inf``).
        geometry: the platform's hinge points (required with :class:`Limits`).
        position_mm: ``(..., 3)``.
        rotation: ``(..., 3, 3)`` or wxyz ``(..., 4)``.

    Returns:
        :class:`LimitMargins`, each ``(..., 6)`` in the rotation's dtype; ``.feasible`` is ``(...)``.
    """
    limits = platform_or_limits
    if isinstance(limits, Platform):
        geometry = limits.geometry if geometry is None else geometry
        limits = limits.limits
    if not isinstance(geometry, GSPGeometry):
        raise TypeError(f"geometry must be a GSPGeometry (or pass a Platform), got {type(geometry).__name__}")
    if limits is not None and not isinstance(limits, Limits):
        raise TypeError(f"platform_or_limits must be a Platform, Limits or None, got {type(limits).__name__}")
    R = as_rotation_matrix(rotation)
    x = check_position(position_mm).to(dtype=R.dtype, device=R.device)
    g = geometry.to(dtype=R.dtype, device=R.device)
    v = leg_vectors(g, x, R)
    lengths, u = v.lengths_mm, v.leg_mm / v.lengths_mm.unsqueeze(-1)
    inf = torch.full_like(lengths, math.inf)
    if limits is None:
        return LimitMargins(inf, inf, inf, inf)

    def t(vals):
        return torch.tensor(vals, dtype=R.dtype, device=R.device)

    def unit(axes):
        n = t(axes)
        return n / n.norm(dim=-1, keepdim=True)

    lo = lengths - t(limits.leg_min_mm) if limits.leg_min_mm else inf
    hi = t(limits.leg_max_mm) - lengths if limits.leg_max_mm else inf
    base = inf if not limits.base_max_deg else t(limits.base_max_deg) - _angle_deg(u, unit(limits.base_axes))
    top_axes = torch.einsum("...ij,kj->...ki", R, unit(limits.top_axes))
    top = inf if not limits.top_max_deg else t(limits.top_max_deg) - _angle_deg(u, top_axes)
    return LimitMargins(lo, hi, base, top)


@dataclass
class Platform:
    """A hexapod: its name, hinge points, workspace box and limits.

    Attributes:
        name: a one-line name.
        geometry: the hinge points and pivot (:class:`~gspfk.geometry.GSPGeometry`, mm).
        workspace: the box about home it works in (:data:`~gspfk.workspace.TABLE1_BOX` by default).
        limits: stroke and joint limits, or ``None`` (no limits).

    Raises:
        ValueError: a wrong type, or a home pose outside the limits (``"FIELD: problem"``).
    """

    name: str
    geometry: GSPGeometry
    workspace: WorkspaceBox = TABLE1_BOX
    limits: Limits | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.name, str) or not self.name.strip() or not self.name.isprintable():
            raise ValueError(
                "name: must be a non-empty one-line string (printable: no tab, newline or control character), "
                f"got {self.name!r}"
            )
        for f, cls, what in (("geometry", GSPGeometry, "GSPGeometry"), ("workspace", WorkspaceBox, "WorkspaceBox"),
                             ("limits", (Limits, type(None)), "Limits or None")):  # fmt: skip
            if not isinstance(getattr(self, f), cls):
                raise ValueError(f"{f}: must be a {what}, got {type(getattr(self, f)).__name__}")
        if self.limits is not None:
            self._check_home()

    def _check_home(self) -> None:
        m = self.margins(torch.zeros(3, dtype=torch.float64), torch.eye(3, dtype=torch.float64))
        legs = self.geometry.home_leg_lengths_mm.double()
        for field, margin in zip(FILE_KEYS, m, strict=False):
            bad = (margin < 0).nonzero().flatten().tolist()
            if bad:
                i = bad[0]
                lim = getattr(self.limits, field)[i]
                what = f"leg {i + 1} is {float(legs[i]):.6g} mm long at home" if "leg" in field else (
                    f"leg {i + 1} makes {lim - float(margin[i]):.4g} deg with its joint's axis at home")  # fmt: skip
                raise ValueError(f"{field}: the home pose is outside the limits: {what}, limit {lim:.6g}")

    def margins(self, position_mm, rotation) -> LimitMargins:
        """:func:`limit_margins` of poses of this platform."""
        return limit_margins(self.limits, self.geometry, position_mm, rotation)

    @classmethod
    def paper(cls) -> Platform:
        """The paper's platform: Table 2 (erratum A_5y = -923.7 mm, pivot O_A), the Table 1 box, no limits."""
        return cls("paper", GSPGeometry.paper(), TABLE1_BOX, None)

    def to_toml(self) -> str:
        """The file :meth:`save` writes (mm; floats as ``repr``, so that loading it is exact)."""
        g = self.geometry.as_dict()
        text = ["schema = 1", f"name = {_toml_str(self.name)}", 'units = "mm"']
        text += [f"base_points = {_rows(g['base_points_mm'])}", f"top_points = {_rows(g['top_points_mm'])}"]
        text += [f"pivot = {_list(g['pivot_mm'])}", ""]
        lim = self.limits
        if lim is not None and (lim.leg_min_mm or lim.leg_max_mm):
            text += ["[legs]"] + [
                f"{k} = {_one_or_six(v)}" for k, v in (("min_mm", lim.leg_min_mm), ("max_mm", lim.leg_max_mm)) if v
            ]
            text += [""]
        if lim is not None and (lim.base_max_deg or lim.top_max_deg):
            text += ["[joints]"]
            for side in ("base", "top"):
                if getattr(lim, f"{side}_max_deg"):
                    text += [f"{side}_max_deg = {_one_or_six(getattr(lim, f'{side}_max_deg'))}"]
                    if getattr(lim, f"{side}_axes") != (_Z,) * 6:
                        text += [f"{side}_axes = {_rows(getattr(lim, f'{side}_axes'))}"]
            text += [""]
        text += ["[workspace]"] + [f"{k} = {_list(v)}" for k, v in self.workspace.as_dict().items()]
        return "\n".join(text) + "\n"

    def save(self, path) -> Path:
        """Write :meth:`to_toml` to ``path`` (atomically); returns the path."""
        path = Path(path)
        text = self.to_toml()
        atomic_write(path, lambda p: p.write_text(text, encoding="utf-8"))
        return path


def _toml_str(s: str) -> str:
    # JSON's escapes are TOML's (\", \\, \n, \uXXXX); DEL is the one character TOML wants escaped besides
    return json.dumps(s, ensure_ascii=False).replace("\x7f", "\\u007f")


def _list(vals) -> str:
    return "[" + ", ".join(repr(float(v)) for v in vals) + "]"


def _rows(rows) -> str:
    return "[\n" + "".join(f"    {_list(r)},\n" for r in rows) + "]"


def _one_or_six(vals) -> str:
    return repr(vals[0]) if len(set(vals)) == 1 else _list(vals)


def as_geometry(geom_or_platform, box: WorkspaceBox | None = TABLE1_BOX, limits: Limits | None = None):
    """``(geometry, box, limits)`` of what a solver was given: the one normaliser of FK, modes and calibration.

    A :class:`Platform` gives its geometry, its workspace where ``box`` is left at its default (the
    object :data:`~gspfk.workspace.TABLE1_BOX`: pass ``WorkspaceBox()``, an equal copy, to force
    Table 1 on a platform; ``None`` stays ``None``) and its limits where ``limits`` is ``None``.
    Anything else (a :class:`~gspfk.geometry.GSPGeometry`) passes through with ``box`` and ``limits``.
    """
    if isinstance(geom_or_platform, Platform):
        p = geom_or_platform
        return p.geometry, (p.workspace if box is TABLE1_BOX else box), (p.limits if limits is None else limits)
    return geom_or_platform, box, limits


# ---------------------------------------------------------------------------- one platform as plain data
def platform_dict(platform: Platform) -> dict:
    """A :class:`Platform` as plain data (lists, floats, ``None``): ``name``, ``geometry``
    (:meth:`~gspfk.geometry.GSPGeometry.as_dict`), ``workspace`` (six ``[lo, hi]``) and ``limits`` (``None``, or each
    field of :class:`Limits` as lists). JSON- and checkpoint-safe (a dataset spec, a training config
    and a weights file keep it); :func:`platform_from_dict` inverts it exactly."""
    if not isinstance(platform, Platform):
        raise TypeError(f"platform must be a gspfk.platform.Platform, got {type(platform).__name__}")
    lim = platform.limits
    limits = None if lim is None else {k: _plain(v) for k, v in asdict(lim).items()}
    workspace = {k: [float(lo), float(hi)] for k, (lo, hi) in platform.workspace.as_dict().items()}
    return {"name": platform.name, "geometry": platform.geometry.as_dict(), "workspace": workspace, "limits": limits}


def _plain(v):
    return [_plain(x) for x in v] if isinstance(v, (list, tuple)) else v


def platform_from_dict(d: dict) -> Platform:
    """The :class:`Platform` of :func:`platform_dict` (a ``ValueError`` naming the key that is missing
    or wrong)."""
    if not isinstance(d, dict) or sorted(d) != ["geometry", "limits", "name", "workspace"]:
        keys = sorted(d) if isinstance(d, dict) else type(d).__name__
        raise ValueError(f"platform must be a dict with keys geometry, limits, name, workspace, got {keys}")
    try:
        limits = None if d["limits"] is None else Limits(**d["limits"])
        return Platform(
            d["name"], GSPGeometry.from_dict(d["geometry"]), WorkspaceBox.from_bounds(d["workspace"]), limits
        )
    except (TypeError, KeyError) as e:
        raise ValueError(f"platform: {e}") from None
