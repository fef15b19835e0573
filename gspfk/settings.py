"""Process-wide switches read from the environment, in one place.

``GSPFK_FAST``: fast mode for tests, notebooks under nbval and the book build. ``conftest.py`` sets
it; notebooks read :data:`gspfk.FAST` and take their small and full configurations from the
trainer's presets (``"fast"`` and ``"cpu"``).
"""

from __future__ import annotations

import os

__all__ = ["FAST", "fast_mode"]

_FALSE = ("", "0", "false", "no", "off")


def fast_mode() -> bool:
    """True when the environment variable ``GSPFK_FAST`` holds a true value (anything but empty,
    ``0``, ``false``, ``no`` or ``off``, case-insensitive); read anew on every call."""
    return os.environ.get("GSPFK_FAST", "").strip().lower() not in _FALSE


#: :func:`fast_mode` at import time.
FAST: bool = fast_mode()
