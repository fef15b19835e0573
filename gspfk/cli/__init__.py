"""Command line: ``gspfk reproduce``, ``train``, ``evaluate``, ``solve``, ``modes``, ``platform``,
``workspace``, ``calibrate``, ``export`` and ``warmup`` (also ``python -m gspfk``).

Every failure is one line on stderr, ``gspfk COMMAND: error: ...``, never a traceback: exit status 2
for a bad argument, file or model, 1 for a solve that found no pose, a calibration
that the measurements do not determine, or an unexpected error, 130 after
Ctrl-C, 141 when the reader of stdout left before the command was done.
"""

from __future__ import annotations

import argparse
import sys

from ..version import __version__
from . import (
    calibrate_cmd,
    export_cmd,
    learning_cmds,
    platform_cmds,
    reproduce_cmd,
    solve_cmd,
    warmup_cmd,
    workspace_cmd,
)
from .common import silence_stdout

#: The command modules, in the order ``gspfk --help`` lists them; each has ``add(subparsers)``,
#: which adds its commands and sets ``func`` to the function that runs one.
COMMANDS = (reproduce_cmd, learning_cmds, solve_cmd, platform_cmds, workspace_cmd, calibrate_cmd, export_cmd,
            warmup_cmd)  # fmt: skip

DESCRIPTION = (
    "gspfk: exact and learned forward kinematics of the 6-UCU Gough-Stewart platform, and the "
    "reproduction of GCT-FKP. Commands: reproduce (the paper's tables and figures beside ours), train, "
    "evaluate (a checkpoint, weights file or shipped name), solve (FK of six leg lengths), modes (every "
    "assembly mode), platform (check a platform file), workspace (map it), calibrate (hinge points from "
    "measurements) and export (URDF or MJCF); each of these takes --platform FILE (a platform file; "
    "the paper's platform without it). warmup compiles the kernels of exact FK once, ahead of first use. "
    "'gspfk COMMAND --help' describes each."
)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gspfk", description=DESCRIPTION)
    p.add_argument("--version", action="version", version=f"gspfk {__version__}")
    sub = p.add_subparsers(dest="command", required=True)
    for module in COMMANDS:
        module.add(sub)
    return p


def _message(e: BaseException) -> str:
    """One line: a KeyError's text without its quotes, an OSError's with its file name."""
    text = e.args[0] if isinstance(e, KeyError) and e.args else str(e)
    if isinstance(e, OSError) and e.strerror:
        text = f"{e.strerror}: {e.filename}" if e.filename else e.strerror
    return " ".join(str(text).split()) or type(e).__name__


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    rc = None
    try:
        rc = args.func(args)
        sys.stdout.flush()  # inside the try: a failed write of the output is this command's error
        return rc
    except BrokenPipeError:  # the reader left (outside _out: a progress bar, a library's print)
        silence_stdout()
        return 141 if rc is None else rc  # the command's own status where it had finished
    except KeyboardInterrupt:
        print(f"gspfk {args.command}: interrupted", file=sys.stderr)
        return 130
    except (ValueError, TypeError, KeyError, OSError) as e:  # includes CheckpointMismatchError
        if isinstance(e, OSError) and rc is not None:
            silence_stdout()  # stdout itself could not be written (/dev/full)
        print(f"gspfk {args.command}: error: {_message(e)}", file=sys.stderr)
        return 2
    except Exception as e:  # noqa: BLE001 - a one-line report, never a traceback
        print(f"gspfk {args.command}: unexpected error: {type(e).__name__}: {_message(e)}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
