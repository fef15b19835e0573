"""Add the digest of each shipped model's geometry to its JSON (issue 31: the weights' sha256 does not
cover the geometry, so a hinge point edited in the JSON went unnoticed).

    python -m tools.stamp_geometry_digest [--check]

For every ``gspfk/pretrained/NAME.json`` it writes ``geometry_sha256``
(:func:`gspfk.learning.integrity.geometry_sha256` of the ``geometry`` it holds) right after
``geometry``, and changes nothing else (same key order, same indentation). A file that already holds
the right digest is left alone; one that holds a wrong digest is refused (restore it from git).
``--check`` only reports which files lack the digest (exit 1 where any does).
"""

from __future__ import annotations

import argparse
import json

from gspfk.files import atomic_write
from gspfk.learning.integrity import GEOMETRY_KEY, geometry_sha256
from gspfk.learning.weights import PRETRAINED_DIR


def stamped(info: dict) -> dict:
    """``info`` with ``GEOMETRY_KEY`` right after ``geometry``."""
    out = {}
    for key, value in info.items():
        if key != GEOMETRY_KEY:
            out[key] = value
        if key == "geometry":
            out[GEOMETRY_KEY] = geometry_sha256(value)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--check", action="store_true", help="report files without the digest; write nothing")
    a = ap.parse_args(argv)
    missing = 0
    for path in sorted(PRETRAINED_DIR.glob("*.json")):
        info = json.loads(path.read_text())
        digest = geometry_sha256(info["geometry"])
        if info.get(GEOMETRY_KEY) == digest:
            print(f"{path.name}: ok")
            continue
        if GEOMETRY_KEY in info:
            raise SystemExit(f"{path}: its {GEOMETRY_KEY} does not match its geometry; restore the file from git")
        missing += 1
        if a.check:
            print(f"{path.name}: no {GEOMETRY_KEY}")
            continue
        atomic_write(path, json.dumps(stamped(info), indent=1) + "\n")
        path.chmod(0o644)
        print(f"{path.name}: {GEOMETRY_KEY} {digest[:16]}...")
    return 1 if a.check and missing else 0


if __name__ == "__main__":
    raise SystemExit(main())
