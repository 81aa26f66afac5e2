"""Atomic file writes that leave nothing behind (model saves and replay saves).

``atomic_write(target, write)`` writes into a temp sibling ``.<name>.<random>.tmp``, fsyncs
it, renames it over ``target`` and fsyncs the folder, so a crash at any point leaves either
the old file or the new one. The temp file is removed on any exception; a save killed outright
(SIGKILL, power loss) cannot clean up after itself, so every save first removes the temp
siblings of earlier, dead saves of the same target. A live save holds an exclusive
``flock`` on its temp file, which is how a dead one is told apart (the kernel drops the lock
when its process dies); where ``fcntl`` is missing (Windows), temp files older than an hour
count as dead.
"""

from __future__ import annotations

import contextlib
import os
import pathlib
import tempfile
import time
from collections.abc import Callable
from typing import IO, Any

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["atomic_write", "remove_stale_temps", "temp_prefix"]

STALE_AFTER_S = 3600.0
"""Without ``fcntl``, a temp sibling untouched for this long is a dead save's."""


def temp_prefix(target: pathlib.Path) -> str:
    """The name prefix of ``target``'s temp siblings (they end in ``.tmp``)."""
    return f".{target.name}."


def _is_dead(path: pathlib.Path) -> bool:
    """True when no live save holds ``path`` (its writer died)."""
    if fcntl is None:  # pragma: no cover - Windows
        return time.time() - path.stat().st_mtime > STALE_AFTER_S
    fd = os.open(path, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return False  # locked: a save in progress (this process's or another's)
    else:
        fcntl.flock(fd, fcntl.LOCK_UN)
        return True
    finally:
        os.close(fd)


def remove_stale_temps(target: pathlib.Path) -> list[pathlib.Path]:
    """Remove the temp siblings that dead saves of ``target`` left; return what was removed."""
    removed = []
    prefix = temp_prefix(target)
    with contextlib.suppress(OSError):
        for path in target.parent.iterdir():
            if not (path.name.startswith(prefix) and path.name.endswith(".tmp")):
                continue
            with contextlib.suppress(OSError):  # vanished meanwhile, or not ours to remove
                if path.is_file() and _is_dead(path):
                    path.unlink()
                    removed.append(path)
    return removed


def fsync_directory(directory: pathlib.Path) -> None:
    """Make a rename in ``directory`` durable (POSIX; a no-op where folders cannot be opened)."""
    with contextlib.suppress(OSError):
        fd = os.open(directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def atomic_write(
    target: str | os.PathLike[str], write: Callable[[IO[bytes]], Any], mode: int | None = None
) -> None:
    """Call ``write(file)`` on a locked temp sibling of ``target``, then move it over ``target``
    and fsync the folder. Stale temp siblings of dead saves are removed first.

    :param target: the final path; its folder must exist.
    :param write: writes the whole content to the binary file it is given.
    :param mode: the file mode; ``None``: what a plain ``open()`` would give (0666 & ~umask),
        rather than ``mkstemp``'s 0600.
    """
    target = pathlib.Path(target)
    remove_stale_temps(target)
    fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=temp_prefix(target), suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as file:
            if fcntl is not None:
                fcntl.flock(file.fileno(), fcntl.LOCK_EX)  # released when the file closes
            write(file)
            file.flush()
            os.fsync(file.fileno())
            if mode is None:
                umask = os.umask(0)
                os.umask(umask)
                mode = 0o666 & ~umask
            os.chmod(tmp, mode)
            # Renamed while still open and locked, so no other save takes it for a dead one's.
            os.replace(tmp, target)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_directory(target.parent)
