"""Process-wide switches read from the environment, in one place.

``GSPFK_FAST``: fast mode for tests, notebooks under nbval and the book build. ``conftest.py`` sets
it; notebooks read :data:`gspfk.FAST` and take their small and full configurations from the
trainer's presets (``"fast"`` and ``"cpu"``).
"""

from __future__ import annotations

import os
import platform

__all__ = ["FAST", "fast_mode", "intra_op_threads", "machine"]

_FALSE = ("", "0", "false", "no", "off")


def fast_mode() -> bool:
    """True when the environment variable ``GSPFK_FAST`` holds a true value (anything but empty,
    ``0``, ``false``, ``no`` or ``off``, case-insensitive); read anew on every call."""
    return os.environ.get("GSPFK_FAST", "").strip().lower() not in _FALSE


#: :func:`fast_mode` at import time.
FAST: bool = fast_mode()


def machine() -> dict:
    """The machine a result was measured on: CPU model, cores, torch threads and version, GPU."""
    import torch

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            cpu = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), cpu)
    except OSError:
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "torch_threads": torch.get_num_threads(),
        "torch": torch.__version__,
        "cuda": torch.cuda.get_device_name(0) if torch.cuda.is_available() else None,
        "python": platform.python_version(),
    }


class intra_op_threads:
    """``with intra_op_threads(n):`` torch's intra-op thread count is ``n`` inside (a process-wide
    setting, restored on exit; ``None`` leaves it alone). On a machine whose cores are busy, fewer
    threads than cores avoid OpenMP's spin-waiting: measured on 2 cores beside a busy process, a
    tiny training epoch took 28 s with 2 threads and 0.54 s with 1.
    A class, not a generator context manager: it sits on the ~200 us single-pose path."""

    __slots__ = ("n", "old")

    def __init__(self, n: int | None):
        if n is not None and not (isinstance(n, int) and n >= 1):
            raise ValueError(f"threads must be an integer >= 1 or None, got {n!r}")
        self.n = n

    def __enter__(self):
        import torch

        self.old = torch.get_num_threads()
        if self.n is None:
            self.n = self.old
        if self.n != self.old:
            torch.set_num_threads(self.n)

    def __exit__(self, *exc):
        import torch

        if self.n != self.old:
            torch.set_num_threads(self.old)
