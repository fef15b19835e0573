"""Files written whole or not at all: :func:`atomic_write`, the one writer of gspfk's caches,
checkpoints, weights, reports, records and platform files (importable from :mod:`gspfk.data` too);
and :func:`read_json`, which names the file it cannot read."""

from __future__ import annotations

import errno
import json
import os
import tempfile
from pathlib import Path

__all__ = ["atomic_write", "read_json"]


class _TempFile:
    """The binary file :func:`atomic_write` hands its writer; ``write_text`` and ``write_bytes`` too,
    so a writer written for a ``Path`` (``lambda p: p.write_text(s)``) writes through it."""

    def __init__(self, f):
        self._f = f

    def __getattr__(self, name):
        return getattr(self._f, name)

    def write(self, data) -> int:
        return self._f.write(data)

    def write_bytes(self, data: bytes) -> int:
        return self._f.write(data)

    def write_text(self, text: str, encoding: str = "utf-8") -> int:
        return self._f.write(text.encode(encoding))


def atomic_write(path, content) -> None:
    """Write ``path`` atomically: ``content`` (a ``str``, written as UTF-8, ``bytes``, or a function
    ``write(f)`` of a binary file object) goes to a new temporary file beside ``path``, which is
    flushed to disk and then renamed onto ``path``. Readers never see a half-written file, an
    interrupt leaves the previous version intact, and the temporary file is made with ``O_EXCL``
    under an unpredictable name (``tempfile.mkstemp``), so a link planted beside ``path`` is never
    followed. The one writer of gspfk's caches, checkpoints, weights, reports and records.

    Raises:
        OSError: the file cannot be written; a full disk reads "No space left on device: PATH".
    """
    path = Path(os.fspath(path))
    fd, name = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    tmp = Path(name)
    try:
        with os.fdopen(fd, "wb") as f:
            if isinstance(content, str):
                f.write(content.encode("utf-8"))
            elif isinstance(content, (bytes, bytearray, memoryview)):
                f.write(content)
            else:
                content(_TempFile(f))
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0o600 would hide a shared cache from its other users
        os.replace(tmp, path)
    except BaseException as e:  # a failed or interrupted write leaves no temporary file behind
        tmp.unlink(missing_ok=True)
        if _disk_full(e, path):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path)) from None
        raise
    _fsync_folder(path.parent)


def _umask() -> int:
    """The process's umask, read without changing it where Linux says it (``/proc/self/status``)."""
    try:
        with open("/proc/self/status") as f:
            return next(int(ln.split()[1], 8) for ln in f if ln.startswith("Umask:"))
    except (OSError, StopIteration, ValueError, IndexError):
        mask = os.umask(0o022)
        os.umask(mask)
        return mask


def _disk_full(e: BaseException, path: Path) -> bool:
    """Whether a failed write ran out of space: ENOSPC, or torch's "unexpected pos" (its zip writer's
    report of a short write) on a disk that is now full."""
    if isinstance(e, OSError):
        return e.errno in (errno.ENOSPC, errno.EDQUOT)
    if isinstance(e, RuntimeError) and "unexpected pos" in str(e):
        import shutil

        try:
            return shutil.disk_usage(path.parent).free < 1 << 20
        except OSError:
            return False
    return False


def _fsync_folder(folder: Path) -> None:
    """Flush the rename itself (the folder's entry) to disk, where the platform allows it."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def read_json(path, what: str = "file") -> dict:
    """The JSON object in ``path``, or one line naming the file, ``what`` it is, and the problem.

    Raises:
        ValueError: the file is missing or unreadable, not JSON, or not a JSON object.
    """
    path = Path(os.fspath(path))
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, ValueError) as e:
        raise ValueError(f"{path} ({what}) cannot be read: {e}; delete it, or use another folder") from None
    if not isinstance(data, dict):
        raise ValueError(
            f"{path} ({what}) holds {type(data).__name__}, not a JSON object; delete it, or use another folder"
        )
    return data
