"""Calibration measurements from a CSV file: one measured pose per line.

The first line that is neither blank nor a ``#`` comment is the header; the columns are named, in
any order::

    l1_mm,l2_mm,l3_mm,l4_mm,l5_mm,l6_mm,x_mm,y_mm,z_mm[,qw,qx,qy,qz]

``l1_mm`` .. ``l6_mm`` are the measured leg lengths, ``x_mm, y_mm, z_mm`` the measured position
(eq. (4), the platform's pivot in the base frame) and ``qw, qx, qy, qz`` the measured rotation as a
unit quaternion (optional: all four or none; without them the positions alone calibrate, through
:func:`~gspfk.calibration.fit.calibrate_from_fk`). Every problem is one line naming the file, the line
and the column: ``meas.csv:7: column x_mm: 'abc' is not a number``.
"""

from __future__ import annotations

import csv
import io
import math
import os
import stat
from pathlib import Path
from typing import NamedTuple

import torch

from ..data import MAX_POSES
from ..files import atomic_write
from ..rotations import matrix_to_quaternion, quaternion_to_matrix

__all__ = [
    "LEG_COLUMNS",
    "POSITION_COLUMNS",
    "QUATERNION_COLUMNS",
    "Measurements",
    "MeasurementsFileError",
    "read_measurements",
    "write_measurements",
]

LEG_COLUMNS = tuple(f"l{i}_mm" for i in range(1, 7))
POSITION_COLUMNS = ("x_mm", "y_mm", "z_mm")
QUATERNION_COLUMNS = ("qw", "qx", "qy", "qz")
#: A quaternion whose norm is further than this from 1 is refused (a misread number, not rounding).
QUATERNION_NORM_TOL = 1e-3
#: Files larger than this are refused before they are read (about 1e7 lines of 13 numbers).
MAX_BYTES = 1 << 30


class Measurements(NamedTuple):
    """The measured poses of a CSV file.

    Attributes:
        leg_lengths_mm: ``(N, 6)`` float64, mm.
        position_mm: ``(N, 3)`` float64, mm.
        rotation: ``(N, 3, 3)`` float64 (from the normalised quaternions), or None without them.
        lines: the file's line number of each pose (1-based), to name a measurement in a report.
    """

    leg_lengths_mm: torch.Tensor
    position_mm: torch.Tensor
    rotation: torch.Tensor | None
    lines: tuple[int, ...]


class MeasurementsFileError(ValueError):
    """A bad measurements file: one line naming the file, the line and the column."""


def _header(path, row: list[str], line: int) -> dict[str, int]:
    names = [c.strip() for c in row]
    known = set(LEG_COLUMNS + POSITION_COLUMNS + QUATERNION_COLUMNS)
    for k, name in enumerate(names):
        if name not in known:
            raise MeasurementsFileError(
                f"{path}:{line}: column {k + 1}: unknown column {name!r}; the header names "
                f"{','.join(LEG_COLUMNS + POSITION_COLUMNS)}, then optionally {','.join(QUATERNION_COLUMNS)}"
            )
        if names.index(name) != k:
            raise MeasurementsFileError(f"{path}:{line}: column {k + 1}: {name!r} appears twice in the header")
    missing = [c for c in LEG_COLUMNS + POSITION_COLUMNS if c not in names]
    quats = [c for c in QUATERNION_COLUMNS if c in names]
    if missing:
        raise MeasurementsFileError(f"{path}:{line}: the header lacks the column(s) {', '.join(missing)}")
    if quats and len(quats) != 4:
        lacking = ", ".join(c for c in QUATERNION_COLUMNS if c not in names)
        raise MeasurementsFileError(f"{path}:{line}: a rotation needs all of qw, qx, qy, qz; lacking {lacking}")
    return {name: k for k, name in enumerate(names)}


def _number(path, line: int, column: str, text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        raise MeasurementsFileError(f"{path}:{line}: column {column}: {text.strip()!r} is not a number") from None
    if not math.isfinite(v):
        raise MeasurementsFileError(f"{path}:{line}: column {column}: {text.strip()} is not a finite number")
    if column in LEG_COLUMNS and v <= 0:
        raise MeasurementsFileError(f"{path}:{line}: column {column}: a leg length must be positive, got {v:g}")
    return v


def _text(path: Path) -> str:
    try:
        st = os.stat(path)
    except OSError as e:
        raise MeasurementsFileError(f"{path}: cannot read the measurements: {e.strerror}") from None
    if not stat.S_ISREG(st.st_mode):
        raise MeasurementsFileError(f"{path}: not a regular file (a CSV file of measurements is expected)")
    if st.st_size > MAX_BYTES:
        raise MeasurementsFileError(f"{path}: {st.st_size:,} bytes, more than the {MAX_BYTES:,} read at most")
    try:
        return path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise MeasurementsFileError(f"{path}: not UTF-8 text (a CSV file of measurements is expected)") from None
    except OSError as e:
        raise MeasurementsFileError(f"{path}: cannot read the measurements: {e.strerror}") from None


def read_measurements(path) -> Measurements:
    """The measured poses of the CSV file ``path`` (format in the module's docstring).

    Raises:
        MeasurementsFileError: (a ``ValueError``) a missing or unreadable file, a bad header, a line
            with too few or too many fields, a value that is not a finite number, a leg length <= 0,
            a quaternion not of unit norm, or no measurement at all.
    """
    path = Path(path)
    columns, rows, lines = None, [], []
    for k, row in enumerate(csv.reader(io.StringIO(_text(path))), start=1):
        if not row or not "".join(row).strip() or row[0].lstrip().startswith("#"):
            continue
        if columns is None:
            columns = _header(path, row, k)
            continue
        if len(row) != len(columns):
            raise MeasurementsFileError(f"{path}:{k}: {len(row)} fields, the header has {len(columns)}")
        rows.append([_number(path, k, name, row[j]) for name, j in columns.items()])
        lines.append(k)
        if len(rows) > MAX_POSES:
            raise MeasurementsFileError(f"{path}:{k}: more than {MAX_POSES:,} measurements (gspfk.data.MAX_POSES)")
    if columns is None or not rows:
        raise MeasurementsFileError(f"{path}: no measurements (a header line, then one line per measured pose)")
    names = list(columns)
    t = torch.tensor(rows, dtype=torch.float64)
    legs = t[:, [names.index(c) for c in LEG_COLUMNS]]
    x = t[:, [names.index(c) for c in POSITION_COLUMNS]]
    R = None
    if "qw" in columns:
        q = t[:, [names.index(c) for c in QUATERNION_COLUMNS]]
        norm = q.norm(dim=-1)
        bad = ((norm - 1).abs() > QUATERNION_NORM_TOL).nonzero().flatten().tolist()
        if bad:
            raise MeasurementsFileError(
                f"{path}:{lines[bad[0]]}: columns qw..qz: not a unit quaternion (norm {float(norm[bad[0]]):.6g}; "
                f"within {QUATERNION_NORM_TOL:g} of 1 is accepted)"
            )
        R = quaternion_to_matrix(q / norm[:, None])
    return Measurements(legs, x, R, tuple(lines))


def write_measurements(path, leg_lengths_mm, position_mm, rotation=None) -> Path:
    """Write ``(N, 6)`` leg lengths, ``(N, 3)`` positions and optionally ``(N, 3, 3)`` rotations (or
    ``(N, 4)`` wxyz quaternions) as a measurements CSV that :func:`read_measurements` reads back
    exactly (floats as ``repr``); atomically. Returns the path."""
    legs = torch.as_tensor(leg_lengths_mm, dtype=torch.float64).reshape(-1, 6)
    x = torch.as_tensor(position_mm, dtype=torch.float64).reshape(-1, 3)
    cols = [legs, x]
    if rotation is not None:
        r = torch.as_tensor(rotation, dtype=torch.float64)
        cols.append(r.reshape(-1, 4) if r.shape[-1] == 4 else matrix_to_quaternion(r.reshape(-1, 3, 3)))
    header = LEG_COLUMNS + POSITION_COLUMNS + (QUATERNION_COLUMNS if rotation is not None else ())
    body = [",".join(header)] + [",".join(repr(float(v)) for v in row) for row in torch.cat(cols, dim=1).tolist()]
    path = Path(path)
    atomic_write(path, "\n".join(body) + "\n")
    return path
