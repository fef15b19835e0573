"""``gspfk calibrate``: a platform file's hinge points from a CSV file of measured poses.

With a rotation in the file (``qw, qx, qy, qz``), the leg residual of
:func:`~gspfk.calibration.fit.calibrate` is fitted (inverse kinematics of the measured poses against the
measured legs); with positions only, the pose residual of :func:`~gspfk.calibration.fit.calibrate_from_fk`
(forward kinematics of the measured legs against the measured positions). The fit is robust by
default (``--loss huber``), so that one measurement off by 100 mm does not move the hinge points.
The report (JSON on stdout, and ``--report FILE``) gives the redundancy, the implied noise, the
identifiability, the outliers by their line in the CSV file and how far each hinge point moved; the
calibrated platform (same name with ``-calibrated``, same workspace and limits) is written to
``--out`` only when the calibration converged and is identifiable. Exit status 0 then, 1 when the
measurements do not determine the platform (nothing is written), 2 for a bad file or argument.
"""

from __future__ import annotations

import json
import math
import sys
import warnings
from pathlib import Path

from .common import count, number, out
from .platform_cmds import platform_from, platform_option

__all__ = ["add", "calibration_report"]


def add(sub) -> None:
    s = sub.add_parser(
        "calibrate",
        help="calibrate a platform's hinge points from a CSV file of measured poses",
        description="Fit the 36 hinge coordinates (and with --leg-offsets six leg-length offsets) of a platform "
        "to measured poses. The CSV has a header l1_mm..l6_mm,x_mm,y_mm,z_mm and optionally qw,qx,qy,qz (the "
        "measured rotation; without it positions only, through forward kinematics). Prints a JSON report "
        "(redundancy, noise, identifiability, outliers by CSV line, hinge moves); writes the calibrated platform "
        "file to --out if the fit converged and the measurements determine it (exit 0), else exit 1. "
        "Example: gspfk calibrate --platform my.toml --measurements meas.csv --out calibrated.toml",
    )
    platform_option(s)
    s.add_argument("--measurements", required=True, metavar="CSV", help="the measured poses (CSV file)")
    s.add_argument("--out", required=True, metavar="TOML", help="the calibrated platform file to write")
    s.add_argument("--report", metavar="JSON", help="also write the report to this file")
    s.add_argument("--loss", default="huber", choices=["huber", "cauchy", "l2"], help="robust loss (huber)")
    s.add_argument("--leg-offsets", action="store_true", help="also estimate six leg-length offsets (mm)")
    s.add_argument("--max-iter", type=count(1, 1000), default=50, help="Levenberg-Marquardt iterations (50)")
    s.add_argument(
        "--rotation-scale-mm",
        type=number(0, strict=True),
        help="positions only: weight of 1 rad of rotation error in mm (default: the platform's radius)",
    )
    s.set_defaults(func=_calibrate)


def _finite(v):
    return v if not isinstance(v, float) or math.isfinite(v) else None


def calibration_report(cal, nominal, lines, measurements_path, residual: str) -> dict:
    """The JSON report of a :class:`~gspfk.calibration.Calibration` against the nominal geometry;
    ``lines`` maps a measurement's index to its line in the CSV file."""
    import torch

    from ..calibration import hinge_error_mm

    moved = hinge_error_mm(cal.geometry.to(dtype=torch.float64), nominal.to(dtype=torch.float64))
    report = {
        "measurements": str(measurements_path),
        "n_measurements": len(lines),
        "residual": residual,
        "loss": cal.loss,
        "converged": bool(cal.converged),
        "iterations": cal.iterations,
        "rms_mm": _finite(float(cal.rms)),
        "n_residuals": cal.n_residuals,
        "n_unknowns": cal.n_unknowns,
        "rank": cal.rank,
        "gauge": cal.gauge,
        "redundancy": cal.redundancy,
        "noise_mm": _finite(float(cal.noise_mm)),
        "robust_scale_mm": _finite(float(cal.scale_mm)),
        "identifiable": not cal.unidentifiable,
        "unidentifiable": list(cal.unidentifiable),
        "outliers": [
            {
                "line": lines[o.index],
                "index": o.index,
                "component": o.component,
                "residual_mm": o.residual_mm,
                "sigmas": o.sigmas,
            }  # fmt: skip
            for o in cal.outliers
        ],
        "hinge_moved_mm": {
            "base": [float(v) for v in moved[:6]],
            "top": [float(v) for v in moved[6:]],
            "max": float(moved.max()),
        },
    }
    if cal.n_unknowns == 42:
        report["leg_offsets_mm"] = [float(v) for v in cal.leg_offsets_mm]
    return report


def _fit(platform, meas, args):
    """``(Calibration, residual name, warnings' texts)`` of the measurements."""
    import torch

    from ..calibration import calibrate, calibrate_from_fk

    kw = {"leg_offsets": args.leg_offsets, "max_iter": args.max_iter, "loss": args.loss}
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", RuntimeWarning)
        if meas.rotation is not None:
            cal = calibrate(platform, meas.position_mm, meas.rotation, meas.leg_lengths_mm, **kw)
            residual = "legs"
        else:
            scale = args.rotation_scale_mm or float(platform.geometry.platform_radius_mm)
            geom = platform.geometry.to(dtype=torch.float64)
            cal = calibrate_from_fk(geom, meas.leg_lengths_mm, meas.position_mm, None, rotation_scale_mm=scale, **kw)
            residual = "pose"
    texts = [" ".join(str(w.message).split()) for w in caught if issubclass(w.category, RuntimeWarning)]
    return cal, residual, texts


def _calibrate(args) -> int:
    from ..calibration import read_measurements
    from ..files import atomic_write
    from ..platform import Platform

    out_path = Path(args.out)
    if out_path.is_dir():
        raise IsADirectoryError(21, "Is a directory (--out names the calibrated platform file)", str(out_path))
    platform = platform_from(args)
    meas = read_measurements(args.measurements)
    cal, residual, texts = _fit(platform, meas, args)
    # the outliers are named below by their line in the CSV file, not by the solver's index
    texts = [t for t in texts if "stand out" not in t]
    report = calibration_report(cal, platform.geometry, meas.lines, args.measurements, residual)
    written = None
    if cal.converged:
        name = platform.name if platform.name.endswith("-calibrated") else f"{platform.name}-calibrated"
        calibrated = Platform(name, cal.geometry.to(dtype=platform.geometry.dtype), platform.workspace, platform.limits)
        written = str(calibrated.save(out_path))
    report["written"] = written
    text = json.dumps(report, indent=2)
    if args.report:
        atomic_write(Path(args.report), text + "\n")
    out(text)
    for t in texts:
        print(f"gspfk calibrate: warning: {t}", file=sys.stderr)
    if report["outliers"]:
        shown = ", ".join(
            f"line {o['line']} ({o['component']} {o['residual_mm']:+.3g} mm)" for o in report["outliers"][:5]
        )
        print(f"gspfk calibrate: outliers in {args.measurements}: {shown}", file=sys.stderr)
    if written is None:
        print(
            f"gspfk calibrate: error: the calibration did not converge or the measurements do not determine the "
            f"platform (rank {cal.rank} of {cal.n_unknowns} unknowns, gauge {cal.gauge}, redundancy "
            f"{cal.redundancy}); {out_path} was not written",
            file=sys.stderr,
        )
        return 1
    return 0
