"""One writer per output folder: the advisory lock that trainers and ``gspfk reproduce`` take on it.

Two runs into the same folder would overwrite each other's checkpoint every epoch and both report
success, with the folder holding one of them. :func:`folder_lock` takes an exclusive
``fcntl.flock`` on ``FOLDER/.lock`` for the whole run and refuses a second writer with
:class:`FolderLockedError`. The lock belongs to the open file, so the kernel releases it when the
process ends, however it ends: a killed run leaves no stale lock (the ``.lock`` file that stays
behind is just a file, locked by nobody). Where ``fcntl`` is missing (Windows) no lock is taken.
Under ``torchrun`` only rank 0, the one writer, takes it.
"""

from __future__ import annotations

import contextlib
import errno
import os
from pathlib import Path

from ..settings import env_int

__all__ = ["LOCK_NAME", "FolderLockedError", "folder_lock"]

#: The lock file inside the folder.
LOCK_NAME = ".lock"


class FolderLockedError(OSError):
    """Another process writes into the folder (it holds ``FOLDER/.lock``)."""


@contextlib.contextmanager
def folder_lock(folder, what: str = "gspfk run"):
    """``with folder_lock(out):`` the calling process is the only writer of ``out`` (created if
    missing) inside; ``folder=None`` takes no lock.

    Raises:
        FolderLockedError: another process holds the lock (its pid in the message, where it wrote one).
    """
    try:
        import fcntl
    except ImportError:  # pragma: no cover - Windows: no advisory locks
        fcntl = None
    if folder is None or fcntl is None or env_int("RANK", 0) != 0:
        yield
        return
    folder = Path(os.fspath(folder))
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / LOCK_NAME
    try:  # (O_NOFOLLOW: a link planted at the lock's name is refused, never followed)
        fd = os.open(path, os.O_RDWR | os.O_CREAT | getattr(os, "O_NOFOLLOW", 0), 0o644)
    except OSError as e:
        if path.is_symlink() or e.errno == errno.ELOOP:
            raise FolderLockedError(
                f"{path} is a symbolic link, not gspfk's lock file: remove it or choose another output folder"
            ) from None
        raise
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 32, 0).decode(errors="replace").strip()
            pid = f" (pid {holder})" if holder.isdigit() else ""
            raise FolderLockedError(
                f"{folder} is in use by another {what}{pid}, which holds {path}: wait for it to end or "
                "choose another output folder"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, str(os.getpid()).encode(), 0)
        yield
    finally:
        os.close(fd)  # (releases the lock)
