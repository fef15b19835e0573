"""Reading platform files: :func:`load_platform` and its one-line errors (the format is in
:mod:`gspfk.platform`'s docstring; :meth:`gspfk.platform.Platform.save` writes it).

Every problem found raises :class:`PlatformFileError` (a ``ValueError``), one line
``FILE: KEY: PROBLEM``: a missing or unreadable file, text that is not TOML, a wrong or missing
``schema``, an unknown key (at the top level or in a table), anything but 6 points, NaN or inf, a
unit other than mm and m, coincident hinge points, a top point on its base point, a platform
singular at home, a stroke with min >= max, a joint angle limit outside (0, 90], a zero axis, a
workspace bound with lo >= hi or without home, and a home pose outside the limits.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import torch

from ..geometry import GSPGeometry
from ..ik import jacobian_from_vectors, leg_vectors
from ..platform import FILE_KEYS, SCHEMA, Limits, Platform
from ..workspace import AXES, TABLE1_BOX, WorkspaceBox

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

__all__ = ["SHIPPED_DIR", "PlatformFileError", "load_platform", "shipped_platforms"]

#: The folder of the shipped platform files; ``load_platform("small-hexapod")`` reads one by name.
SHIPPED_DIR = Path(__file__).resolve().parent / "files"
_UNITS = {"mm": 1.0, "m": 1000.0}
_TOP = ("schema", "name", "units", "base_points", "top_points", "pivot", "legs", "joints", "workspace")
_TABLES = {"legs": ("min_mm", "max_mm"), "joints": ("base_max_deg", "top_max_deg", "base_axes", "top_axes")}


class PlatformFileError(ValueError):
    """A platform file that cannot be read: one line, ``FILE: KEY: PROBLEM``."""


def shipped_platforms() -> dict[str, Path]:
    """The shipped platform files by name (``load_platform(name)`` reads one)."""
    return {f.stem: f for f in sorted(SHIPPED_DIR.glob("*.toml"))}


def _fail(path, key: str, problem: str):
    raise PlatformFileError(f"{path}: {key}: {problem}")


def _check_keys(path, table: dict, allowed, where: str) -> None:
    unknown = [k for k in table if k not in allowed]
    if unknown:
        _fail(
            path,
            f"{where}{unknown[0]}",
            f"unknown key; {where.rstrip('.') or 'the top level'} takes {', '.join(allowed)}",
        )


def _finite_number(v) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)


def _points(path, data: dict, key: str, scale: float):
    rows = data[key]
    if not isinstance(rows, list) or len(rows) != 6 or not all(isinstance(r, list) and len(r) == 3 for r in rows):
        got = f"{len(rows)} entries" if isinstance(rows, list) else type(rows).__name__
        _fail(path, key, f"needs 6 points [x, y, z], got {got}")
    for i, r in enumerate(rows):
        if not all(_finite_number(v) for v in r):
            _fail(path, key, f"point {i + 1} must be 3 finite numbers, got {r}")
    return [[float(v) * scale for v in r] for r in rows]


def _geometry(path, data: dict) -> GSPGeometry:
    units = data.get("units")
    if units not in _UNITS:
        _fail(
            path,
            "units",
            f'must be "mm" or "m", got {units!r}' if "units" in data else 'missing (write units = "mm" or "m")',
        )
    for key in ("base_points", "top_points"):
        if key not in data:
            _fail(path, key, "missing: 6 hinge centres [x, y, z]")
    base, top = (_points(path, data, k, _UNITS[units]) for k in ("base_points", "top_points"))
    pivot = data.get("pivot")
    if pivot is not None:
        finite = isinstance(pivot, list) and len(pivot) == 3 and all(_finite_number(v) for v in pivot)
        if not finite:
            _fail(path, "pivot", f"must be 3 finite numbers [x, y, z], got {pivot!r}")
        pivot = [float(v) * _UNITS[units] for v in pivot]
    try:
        g = GSPGeometry(base, top, pivot)
    except ValueError as e:
        key = "base_points" if "base_points" in str(e) else "top_points"
        _fail(path, key, str(e).replace("_mm", ""))
    s = torch.linalg.svdvals(_scaled_home_jacobian(g))
    if float(s[-1]) < 1e-9 * float(s[0]):
        _fail(path, "top_points", "the platform is singular at home (det J = 0): its legs cannot hold it")
    return g


def _scaled_home_jacobian(g: GSPGeometry) -> torch.Tensor:
    z, eye = torch.zeros(3, dtype=g.dtype), torch.eye(3, dtype=g.dtype)
    J = jacobian_from_vectors(leg_vectors(g, z, eye))
    return J * torch.cat([torch.ones(3, dtype=g.dtype), 1 / g.platform_radius_mm.expand(3)])


def _limits(path, data: dict) -> Limits | None:
    kw = {}
    for table, keys in _TABLES.items():
        if table in data:
            if not isinstance(data[table], dict):
                _fail(path, table, f"must be a table [{table}]")
            _check_keys(path, data[table], keys, table + ".")
            for k, v in data[table].items():
                field = next(f for f, fk in FILE_KEYS.items() if fk == f"{table}.{k}")
                kw[field] = v
    for side in ("base", "top"):
        if f"{side}_axes" in kw and f"{side}_max_deg" not in kw:
            _fail(path, f"joints.{side}_axes", f"given without joints.{side}_max_deg (the axes serve that limit only)")
    if not kw:
        return None
    try:
        return Limits(**kw)
    except ValueError as e:
        field, problem = str(e).split(": ", 1)
        _fail(path, FILE_KEYS[field], problem)


def _workspace(path, data: dict) -> WorkspaceBox:
    if "workspace" not in data:
        return TABLE1_BOX
    ws = data["workspace"]
    if not isinstance(ws, dict):
        _fail(path, "workspace", "must be a table [workspace]")
    _check_keys(path, ws, AXES, "workspace.")
    for k in AXES:
        if k not in ws:
            _fail(path, f"workspace.{k}", "missing: [workspace] needs all six bounds [lo, hi]")
    try:
        return WorkspaceBox.from_bounds(ws)
    except ValueError as e:
        axis = re.search(r"bound (\w+) ", str(e))
        _fail(path, f"workspace.{axis.group(1) if axis else ''}", str(e))


def _resolve(path) -> Path:
    p = Path(path)
    if not p.exists() and p.suffix == "" and len(p.parts) == 1 and (SHIPPED_DIR / f"{p}.toml").exists():
        return SHIPPED_DIR / f"{p}.toml"
    return p


def load_platform(path) -> Platform:
    """Read a platform file (the format of this module's docstring), or a shipped one by name
    (``"paper"``, ``"small-hexapod"``: the files of :data:`SHIPPED_DIR`).

    Raises:
        PlatformFileError: a missing or unreadable file, not TOML, or any bad key: one line
            ``FILE: KEY: PROBLEM``.
    """
    path = _resolve(path)
    try:
        data = tomllib.loads(path.read_bytes().decode("utf-8"))
    except FileNotFoundError:
        _fail(
            path,
            "file",
            f"no such platform file (shipped ones: {', '.join(shipped_platforms())})",
        )
    except (OSError, UnicodeDecodeError) as e:
        _fail(path, "file", f"cannot be read ({type(e).__name__}: {' '.join(str(e).split())})")
    except tomllib.TOMLDecodeError as e:
        _fail(path, "file", f"not TOML ({' '.join(str(e).split())})")
    _check_keys(path, data, _TOP, "")
    if data.get("schema") != SCHEMA or isinstance(data.get("schema"), bool):
        got = f"got {data['schema']!r}" if "schema" in data else "missing"
        _fail(path, "schema", f"this gspfk reads schema = {SCHEMA}; {got}")
    geometry, limits, workspace = _geometry(path, data), _limits(path, data), _workspace(path, data)
    try:
        return Platform(data.get("name", path.stem), geometry, workspace, limits)
    except ValueError as e:
        field, problem = str(e).split(": ", 1)
        _fail(path, FILE_KEYS.get(field, field), problem)
