"""``gspfk workspace``: a platform's constant-orientation workspace (:func:`gspfk.modes.reach.workspace_map`):
its figures and ``summary.json`` (reachable volume, the largest singularity-free box about home,
the worst condition number, certified mode counts) in a folder."""

from __future__ import annotations

import json

from .common import count, folder, number, out
from .platform_cmds import platform_from, platform_option

__all__ = ["SUMMARY_KEYS", "add"]

#: The summary's entries printed on stdout (``summary.json`` holds them all).
SUMMARY_KEYS = (
    "platform",
    "orientation_deg",
    "reachable_volume_l",
    "singularity_free_box",
    "condition_worst",
    "condition_worst_at_mm",
    "modes",
    "files",
)


def add(sub) -> None:
    s = sub.add_parser(
        "workspace",
        help="map a platform's workspace at one orientation: figures and a summary",
        description="Map the reachable positions of the platform of --platform (the paper's without it) at one "
        "orientation within its stroke and joint limits, its singular surface and its certified mode counts; "
        "write det.png, condition.png and summary.json (volume, the largest singularity-free box about home, the "
        "worst condition number) to --out, and print the main numbers as JSON. "
        "Example: gspfk workspace --platform small-hexapod --out ws",
    )
    platform_option(s)
    s.add_argument("--out", required=True, type=folder, metavar="DIR", help="the folder to write (created)")
    s.add_argument(
        "--orientation",
        type=number(-89.999, max_value=89.999),
        nargs=3,
        metavar=("RX_DEG", "RY_DEG", "RZ_DEG"),
        help="Euler XYZ angles, deg (default 0 0 0)",
    )
    s.add_argument("--resolution", type=count(3, 201), help="grid nodes along the longest axis (31; 15 in fast mode)")
    s.add_argument(
        "--mode-grid", type=count(0, 9), help="mode-count subgrid nodes per axis, 0 skips (5; 3 in fast mode)"
    )
    s.set_defaults(func=_workspace)


def _workspace(args) -> int:
    from ..viz.workspace_plots import write_workspace_report

    platform = platform_from(args)
    summary = write_workspace_report(
        platform, args.out, args.orientation, resolution=args.resolution, mode_grid=args.mode_grid
    )
    out(json.dumps({k: summary[k] for k in SUMMARY_KEYS if k in summary}, indent=2))
    return 0
