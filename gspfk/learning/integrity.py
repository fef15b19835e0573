"""What makes a model file on disk trustworthy before it is used: its kind and size, checked before a
byte is read, and the digests of its contents (learning layer; the formats are
:mod:`gspfk.learning.checkpoint`'s).

A weights JSON must be a regular file of at most :data:`MAX_METADATA_BYTES` (a link to
``/dev/zero`` is refused unread), a ``.safetensors`` file one of at most :data:`MAX_WEIGHTS_BYTES`
whose size matches its own header (a 3 GB file is refused before it is hashed), and the geometry
in the JSON, which the weights' sha256 does not cover, has a digest of its own
(:func:`geometry_sha256`, stored under :data:`GEOMETRY_KEY`).
"""

from __future__ import annotations

import hashlib
import json
import stat
from pathlib import Path

__all__ = [
    "GEOMETRY_KEY",
    "MAX_METADATA_BYTES",
    "MAX_WEIGHTS_BYTES",
    "check_safetensors_size",
    "file_sha256",
    "geometry_sha256",
    "regular_file",
]

#: The most bytes a weights JSON may hold (the shipped ones hold at most 34 kB, their training
#: histories included); a larger file, or one that is not a regular file, is refused unread.
MAX_METADATA_BYTES = 16 << 20
#: The most bytes a ``.safetensors`` file may hold (the shipped ones: at most 2.2 MB); its size is
#: checked against this and against its own header before a byte of it is hashed.
MAX_WEIGHTS_BYTES = 1 << 30

#: The digest of the geometry (:func:`geometry_sha256`), which the weights' checksum does not cover:
#: checked where present; a file without it (written by an older gspfk) loads with a warning.
GEOMETRY_KEY = "geometry_sha256"


def file_sha256(path) -> str:
    """The sha256 hex digest of a file's bytes."""
    h = hashlib.sha256()
    with Path(path).open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def geometry_sha256(geometry: dict) -> str:
    """The sha256 of a geometry dict's canonical form: sorted keys, every number as a float (``1`` and
    ``1.0`` alike), compact JSON. A hinge point moved by any amount changes it."""

    def canonical(v):
        if isinstance(v, dict):
            return {k: canonical(x) for k, x in v.items()}
        if isinstance(v, (list, tuple)):
            return [canonical(x) for x in v]
        return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else v

    text = json.dumps(canonical(geometry), sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode()).hexdigest()


def regular_file(path: Path, limit: int, what: str, error=ValueError) -> int:
    """The size of ``path``, which must be a regular file (a link to one is fine) of at most ``limit`` bytes."""
    st = path.stat()
    if not stat.S_ISREG(st.st_mode):
        raise error(f"{path}: the {what} must be a regular file, not a device, folder or pipe")
    if st.st_size > limit:
        raise error(f"{path}: the {what} holds {st.st_size:,} bytes, more than the {limit:,} allowed")
    return st.st_size


def check_safetensors_size(weights: Path, error=ValueError) -> None:
    """A ``.safetensors`` file's size against the cap and against its own header (8-byte length, JSON
    of every tensor's offsets), before anything reads the whole file."""
    size = regular_file(weights, MAX_WEIGHTS_BYTES, "weights file", error)
    with weights.open("rb") as f:
        head = f.read(8)
        n = int.from_bytes(head, "little") if len(head) == 8 else -1
        try:
            header = json.loads(f.read(n)) if 0 < n <= min(size - 8, 100 << 20) else None
            end = max((int(v["data_offsets"][1]) for k, v in header.items() if k != "__metadata__"), default=0)
        except (ValueError, TypeError, KeyError, IndexError, AttributeError):
            header = None
    if header is None:
        raise error(f"{weights} cannot be read as safetensors (no valid header)")
    if size != 8 + n + end:
        raise error(f"{weights}: {size:,} bytes, but its header describes {8 + n + end:,}: damaged")
