"""``gspfk export``: a platform as a URDF (open U-C-U chains, :mod:`gspfk.urdf`) or an MJCF
(MuJoCo: six U-P-S legs closed by equality constraints, position servos on the slides,
:mod:`gspfk.mjcf`) file for simulation."""

from __future__ import annotations

from pathlib import Path

from .common import out
from .platform_cmds import platform_from, platform_option

__all__ = ["FORMATS", "add"]

#: The formats ``--format`` takes, and the suffix each file is usually given.
FORMATS = {"urdf": ".urdf", "mjcf": ".xml"}


def add(sub) -> None:
    s = sub.add_parser(
        "export",
        help="write a platform as a URDF or MJCF (MuJoCo) file",
        description="Write the platform of --platform (the paper's without it) as a URDF (six open U-C-U chains; "
        "its stroke and joint limits become joint limits) or an MJCF for MuJoCo (six U-P-S legs closed by "
        "equality constraints, position actuators on the prismatic joints, lengths in metres; load it with "
        "mujoco.MjModel.from_xml_path). Example: gspfk export --platform small-hexapod --format mjcf --out hex.xml",
    )
    platform_option(s)
    s.add_argument("--format", required=True, choices=sorted(FORMATS), help="urdf or mjcf")
    s.add_argument("--out", required=True, metavar="FILE", help="the file to write")
    s.add_argument("--name", help="the model's name (default: the platform's)")
    s.set_defaults(func=_export)


def _export(args) -> int:
    from ..files import atomic_write

    path = Path(args.out)
    if path.is_dir():
        raise IsADirectoryError(21, "Is a directory (--out names the file to write)", str(path))
    platform = platform_from(args)
    if args.format == "urdf":
        from ..urdf import make_urdf

        text = make_urdf(platform, name=args.name)
    else:
        from ..mjcf import make_mjcf

        text = make_mjcf(platform, name=args.name)
    atomic_write(path, text)
    out(f"wrote {path} ({args.format}, platform {platform.name})")
    return 0
