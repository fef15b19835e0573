"""What every command shares: printing its output, the argparse types of sizes and numbers, the
``--threads`` and ``--platform`` options."""

from __future__ import annotations

import argparse
import math
import os
import sys

__all__ = ["count", "folder", "number", "out", "seed", "silence_stdout", "threads_option"]


def out(text: str) -> None:
    """Print a line of the command's output. A reader that left (``| head -1``) does not stop the
    command: stdout goes to /dev/null from then on and the command still ends with its own status."""
    try:
        print(text, flush=True)
    except BrokenPipeError:
        silence_stdout()
    except OSError as e:  # a full disk, /dev/full: the output is lost, which is this command's error
        silence_stdout()
        raise OSError(e.errno, f"{e.strerror or e} (writing the output)") from None


def _integer(text: str) -> int | None:
    """``text`` as an integer: digits, or a float that is one (``1e5``); None otherwise."""
    try:
        return int(text)
    except ValueError:
        pass
    try:
        v = float(text)
    except ValueError:
        return None
    return int(v) if math.isfinite(v) and v == int(v) else None


def count(min_value: int, max_value: int | None = None, cap: str = ""):
    """argparse type: an integer in ``[min_value, max_value]`` (``1e5`` reads as 100000); a bad size is
    a usage error (exit 2), checked before anything is allocated. ``cap`` names ``max_value``'s home."""

    def parse(text: str) -> int:
        v = _integer(text)
        if v is None:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer")
        if v < min_value or (max_value is not None and v > max_value):
            bound = f">= {min_value}" if max_value is None else f"in [{min_value}, {max_value:,}]{cap}"
            raise argparse.ArgumentTypeError(f"must be an integer {bound}, got {text}")
        return v

    return parse


def number(min_value: float = -math.inf, *, strict: bool = False, max_value: float = math.inf, cap: str = ""):
    """argparse type: a finite float >= ``min_value`` (> with ``strict``) and <= ``max_value``; NaN
    and inf are usage errors. ``cap`` names ``max_value``'s home."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(v) or v < min_value or (strict and v == min_value) or v > max_value:
            bound = f"{'>' if strict else '>='} {min_value:g}"
            bound += f" and <= {max_value:g}{cap}" if max_value < math.inf else ""
            raise argparse.ArgumentTypeError(f"must be a finite number {bound}, got {text}")
        return v

    return parse


def seed(text: str) -> int:
    """argparse type: a seed, an integer in ``[0, gspfk.data.MAX_SEED]``."""
    from ..data import MAX_SEED

    v = _integer(text)
    if v is None or not 0 <= v <= MAX_SEED:
        raise argparse.ArgumentTypeError(f"must be an integer in [0, {MAX_SEED}] (2**32 - 1), got {text}")
    return v


def folder(text: str) -> str:
    """argparse type: a folder name, not empty (``--out ''`` would write into the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("must name a folder, got an empty string (use --out . for this folder)")
    return text


def threads_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--threads", type=count(1), help="torch threads (default: one per core; 1 on a busy machine avoids stalls)"
    )


def silence_stdout() -> None:
    """Point stdout at /dev/null so that the interpreter's last flush of an unwritable stdout
    (a closed pipe, a full disk) neither fails nor prints a traceback."""
    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
    except (OSError, ValueError, AttributeError):
        pass
