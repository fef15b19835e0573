"""Copy the Table 6-7 runs of a finished ``gspfk reproduce --preset cpu`` report into the package.

    python -m tools.ship_ablations [DIR]   (default benchmarks/results/reproduce)

Writes ``gspfk/records/ablations-cpu.json`` (:data:`gspfk.report.reproduce.ABLATIONS_RECORD`), which an
installed gspfk carries: lesson 07 reads it through :func:`gspfk.report.reproduce.shipped_ablations`.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from gspfk.data import atomic_write
from gspfk.report.reproduce import ABLATIONS_RECORD, ablation_record


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("dir", nargs="?", default=str(Path(__file__).resolve().parents[1] / "benchmarks/results/reproduce"))
    a = ap.parse_args(argv)
    record = ablation_record(a.dir)
    if record["preset"] != "cpu":
        raise SystemExit(f"{a.dir} holds a {record['preset']!r} run; the shipped record is the cpu preset's")
    ABLATIONS_RECORD.parent.mkdir(exist_ok=True)
    atomic_write(ABLATIONS_RECORD, lambda p: p.write_text(json.dumps(record, indent=1) + "\n"))
    ABLATIONS_RECORD.chmod(0o644)
    print(f"{ABLATIONS_RECORD}: {len(record['runs'])} runs of gspfk {record['gspfk_version']}")


if __name__ == "__main__":
    main()
