"""What every command shares: printing its output, the argparse types of sizes and numbers, the
``--threads`` and ``--platform`` options."""

from __future__ import annotations

import argparse
import math
import os
import sys

__all__ = ["count", "number", "out", "silence_stdout", "threads_option"]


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


def count(min_value: int):
    """argparse type: an integer >= ``min_value`` (a bad size is a usage error, exit 2)."""

    def parse(text: str) -> int:
        try:
            v = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if v < min_value:
            raise argparse.ArgumentTypeError(f"must be >= {min_value}, got {v}")
        return v

    return parse


def number(min_value: float = -math.inf, *, strict: bool = False):
    """argparse type: a finite float >= ``min_value`` (> with ``strict``); NaN and inf are usage errors."""

    def parse(text: str) -> float:
        try:
            v = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
        if not math.isfinite(v) or v < min_value or (strict and v == min_value):
            bound = f"{'>' if strict else '>='} {min_value:g}"
            raise argparse.ArgumentTypeError(f"must be a finite number {bound}, got {text}")
        return v

    return parse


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
