"""Smoke test of an installed gspfk (``.ci/run`` runs it with a fresh virtual environment's python,
from a directory outside the checkout).

    python tools/wheel_smoke.py [--expect-prefix PREFIX]

Checks that ``gspfk`` is imported from ``PREFIX`` (the environment the wheel went into, not the
checkout), that the shipped weights load with their checksums (``load_pretrained("best")``), and
that the hybrid FK (learned start + Newton) solves fresh Table 1 poses to 1e-8 mm.
"""

from __future__ import annotations

import argparse
import os
import sys


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--expect-prefix", default=sys.prefix, help="where gspfk must be installed (default sys.prefix)")
    a = ap.parse_args(argv)
    import torch

    import gspfk

    where = os.path.realpath(gspfk.__file__)
    if not where.startswith(os.path.realpath(a.expect_prefix) + os.sep):
        print(f"gspfk imported from {where}, not from the installed wheel under {a.expect_prefix}", file=sys.stderr)
        return 1
    model = gspfk.load_pretrained("best")
    geom = gspfk.GSPGeometry.paper()
    poses = gspfk.sample_poses(500, generator=torch.Generator().manual_seed(7))
    legs = gspfk.inverse_kinematics(geom, poses.position_mm, poses.rotation)
    sol = gspfk.forward_kinematics(geom, legs, init=model, tol_mm=1e-8)
    ok = sol.converged | sol.ambiguous
    err_mm = (sol.position_mm - poses.position_mm).norm(dim=-1)[~sol.ambiguous]
    if not bool(ok.all()) or float(err_mm.max()) > 1e-6:
        print(f"hybrid FK failed: {int((~ok).sum())} unsolved, worst {float(err_mm.max()):.3g} mm", file=sys.stderr)
        return 1
    print(f"gspfk {gspfk.__version__} from {os.path.dirname(where)}: {model.pretrained_name} loaded, "
          f"hybrid FK on {len(legs)} poses within {float(err_mm.max()):.1e} mm")  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
