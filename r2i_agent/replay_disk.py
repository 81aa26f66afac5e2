"""The on-disk storage behind ``SequenceReplay(..., directory=PATH)``.

Layout of ``PATH``::

    meta.json                 capacity, n_envs, chunk_size, the key layout, pos / count /
                              num_added of the streams, the sampling RNG state, "clean"
    lock                      flock-ed by the one process that has the directory open
    chunks/k{K}_c{C}.npy      key number K, chunk C: a .npy array (n_envs, chunk_size, ...)

Each env stream's ``capacity // n_envs`` slots are cut into chunks of ``chunk_size`` slots
(the last one may be shorter); slot ``s`` of env ``e`` lives at row ``(e, s % chunk_size)`` of
chunk ``s // chunk_size``. The files are ordinary ``.npy`` files (``np.load(f, mmap_mode="r")``
reads them), created sparse, and written and read with ``os.pwrite`` / ``os.preadv`` at the
row's offset, never memory-mapped: mapped pages would count in the process's RSS, while the
page cache the reads go through does not, so the process stays small whatever the capacity.

Crash safety. ``meta.json`` is replaced atomically (:func:`r2i_agent.atomic.atomic_write`)
whenever a stream crosses a chunk border, after the chunk files written since the last such
flush are ``fdatasync``-ed. A "dirty" meta (written before more records follow) says that the
records past each stream's ``pos`` up to its next chunk border may have been overwritten
since, so opening it drops those slots; a "clean" one (``flush()``, ``close()``) is exact. A
process killed outright therefore loses at most the last, unflushed chunk of each stream, and
what it keeps is consistent. The ``lock`` file's ``flock`` (released by the kernel when the
process dies) keeps two runs from writing into the same directory.
"""

from __future__ import annotations

import collections
import contextlib
import json
import os
import pathlib
import weakref
from collections.abc import Mapping
from typing import Any

import numpy as np

from r2i_agent.atomic import atomic_write

try:  # POSIX
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None  # type: ignore[assignment]

__all__ = ["DEFAULT_CHUNK_SIZE", "DiskStore", "ReplayDirectoryLocked", "read_meta_file"]

FORMAT = "r2i_agent.SequenceReplay.directory"
VERSION = 1
DEFAULT_CHUNK_SIZE = 1024
"""Slots per stream per chunk file; a SIGKILL loses at most this many records per stream."""
MAX_OPEN_FILES = 256


class ReplayDirectoryLocked(RuntimeError):
    """Another live ``SequenceReplay`` (this process or another) has the directory open."""


def read_meta_file(directory: str | os.PathLike[str]) -> dict[str, Any]:
    """The ``meta.json`` of a replay directory; ``FileNotFoundError`` / ``ValueError`` else."""
    path = pathlib.Path(directory) / "meta.json"
    if not path.exists():
        raise FileNotFoundError(f"no replay in {str(directory)!r}: {str(path)!r} is missing")
    try:
        meta = json.loads(path.read_text())
        ok = isinstance(meta, dict) and meta.get("format") == FORMAT
    except (OSError, ValueError) as e:
        raise ValueError(f"replay directory {str(directory)!r}: meta.json: {e}") from e
    if not ok or meta.get("version") != VERSION:
        raise ValueError(
            f"replay directory {str(directory)!r} holds no SequenceReplay of format "
            f"{FORMAT!r} version {VERSION}; pass an empty or a replay directory"
        )
    return meta


def _lock(directory: pathlib.Path) -> int:
    """Take the directory's exclusive ``flock``; return its fd. Raise if another holds it."""
    path = directory / "lock"
    fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
    if fcntl is None:  # pragma: no cover - Windows: no lock, but still one writer by contract
        return fd
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
        os.close(fd)
        raise ReplayDirectoryLocked(
            f"replay directory {str(directory)!r} is in use by another run (pid {holder}); two "
            "runs must never write into the same replay directory. Stop the other run, call "
            "close() on its replay (model.replay_buffer.close()), or pass another directory."
        ) from None
    os.ftruncate(fd, 0)
    os.pwrite(fd, str(os.getpid()).encode(), 0)
    return fd


def _release(lock_fd: int, files: Mapping[Any, int]) -> None:
    """Close the open chunk files and the lock (the finalizer of a ``DiskStore``)."""
    for fd in list(files.values()):
        with contextlib.suppress(OSError):
            os.close(fd)
    with contextlib.suppress(OSError):
        os.close(lock_fd)


class DiskStore:
    """Chunked ``.npy`` storage of the streams of one ``SequenceReplay`` (see the module doc).

    It knows the layout and moves bytes; the FIFO bookkeeping (``pos``, ``count``, the RNG)
    stays in ``SequenceReplay``, which hands it over on every :meth:`write_meta`.
    """

    def __init__(self, directory: str | os.PathLike[str], cap: int, n_envs: int, chunk_size: int):
        self.directory = pathlib.Path(directory)
        self.cap, self.n_envs, self.chunk_size = cap, n_envs, chunk_size
        self.n_chunks = -(-cap // chunk_size)
        self.directory.mkdir(parents=True, exist_ok=True)
        (self.directory / "chunks").mkdir(exist_ok=True)
        self._lock_fd = _lock(self.directory)
        self._files: collections.OrderedDict[tuple[int, int], int] = collections.OrderedDict()
        self._dirty_files: set[tuple[int, int]] = set()
        self._finalizer = weakref.finalize(self, _release, self._lock_fd, self._files)
        self.layout: dict[str, tuple[tuple[int, ...], np.dtype]] = {}
        self._row_bytes: list[int] = []
        self._offsets: list[list[int]] = []  # key number -> chunk -> header length
        self.clean = True

    # ------------------------------------------------------------------ meta
    @property
    def meta_path(self) -> pathlib.Path:
        return self.directory / "meta.json"

    def read_meta(self) -> dict[str, Any] | None:
        """The stored meta, or ``None`` for a fresh directory. Raises on a foreign one."""
        return read_meta_file(self.directory) if self.meta_path.exists() else None

    def surviving_counts(self, pos: np.ndarray, count: np.ndarray) -> np.ndarray:
        """Records per stream that a dirty meta's ``pos`` / ``count`` still vouch for.

        After a dirty meta, the slots from each stream's ``pos`` up to its next chunk border
        may have been overwritten by records the meta does not count: they no longer count.
        """
        border = np.minimum((pos // self.chunk_size + 1) * self.chunk_size, self.cap)
        return np.minimum(count, self.cap - (border - pos))

    def write_meta(self, state: Mapping[str, Any], clean: bool) -> None:
        """Make the chunks durable, then replace ``meta.json`` by ``state`` atomically."""
        for key in sorted(self._dirty_files):
            if key in self._files:
                os.fdatasync(self._files[key])
        self._dirty_files.clear()
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "chunk_size": self.chunk_size,
            "clean": clean,
            "layout": [[k, list(s), np.dtype(d).str] for k, (s, d) in self.layout.items()],
            **state,
        }
        text = json.dumps(meta).encode()
        atomic_write(self.meta_path, lambda f: f.write(text))
        self.clean = clean

    # ------------------------------------------------------------------ files
    def allocate(self, layout: Mapping[str, tuple[tuple[int, ...], np.dtype]]) -> None:
        """Fix the key layout and create (or, when resuming, check) the chunk files."""
        self.layout = {k: (tuple(int(n) for n in s), np.dtype(d)) for k, (s, d) in layout.items()}
        self._row_bytes, self._offsets = [], []
        for k, (shape, dtype) in enumerate(self.layout.values()):
            self._row_bytes.append(int(dtype.itemsize * np.prod(shape, dtype=np.int64)))
            offsets = []
            for c in range(self.n_chunks):
                rows = min(self.chunk_size, self.cap - c * self.chunk_size)
                path = self.chunk_path(k, c)
                want = (self.n_envs, rows, *shape)
                if path.exists():
                    mm = np.load(path, mmap_mode="r")
                    if mm.shape != want or mm.dtype != dtype:
                        raise ValueError(
                            f"replay chunk {str(path)!r} is {mm.dtype} {mm.shape}, expected "
                            f"{dtype} {want}; the directory is damaged or from another layout"
                        )
                else:  # sparse: disk blocks are used only as records arrive
                    mm = np.lib.format.open_memmap(path, mode="w+", dtype=dtype, shape=want)
                offsets.append(int(mm.offset))
                del mm
            self._offsets.append(offsets)

    def chunk_path(self, key_index: int, chunk: int) -> pathlib.Path:
        return self.directory / "chunks" / f"k{key_index:02d}_c{chunk:05d}.npy"

    def _fd(self, k: int, c: int) -> int:
        fd = self._files.get((k, c))
        if fd is not None:
            self._files.move_to_end((k, c))
            return fd
        if len(self._files) >= MAX_OPEN_FILES:
            (old, old_fd) = self._files.popitem(last=False)
            if old in self._dirty_files:
                os.fdatasync(old_fd)
                self._dirty_files.discard(old)
            os.close(old_fd)
        fd = os.open(self.chunk_path(k, c), os.O_RDWR)
        self._files[(k, c)] = fd
        return fd

    def _where(self, k: int, env: int, slot: int) -> tuple[int, int]:
        """(chunk, byte offset in its file) of slot ``slot`` of env ``env`` for key ``k``."""
        c, row = divmod(slot, self.chunk_size)
        rows = min(self.chunk_size, self.cap - c * self.chunk_size)
        return c, self._offsets[k][c] + (env * rows + row) * self._row_bytes[k]

    # ------------------------------------------------------------------ data
    def write(self, env: int, slot: int, values: Mapping[str, np.ndarray]) -> None:
        """Write one record (``values`` in layout order) into slot ``slot`` of ``env``."""
        for k, (key, (_, dtype)) in enumerate(self.layout.items()):
            c, offset = self._where(k, env, slot)
            data = np.ascontiguousarray(values[key], dtype=dtype)
            os.pwrite(self._fd(k, c), memoryview(data).cast("B"), offset)
            self._dirty_files.add((k, c))

    def windows(self, env: np.ndarray, first: np.ndarray, length: int) -> dict[str, np.ndarray]:
        """``length`` consecutive slots (mod capacity) from slot ``first[b]`` of ``env[b]``.

        Returns ``key -> (B, length, ...)``; each window is read as at most a few contiguous
        runs (split at chunk borders and at the ring's end), straight into the output.
        """
        runs = []  # (b, t0, slot, n): window b's rows t0..t0+n come from slots slot..slot+n
        for b, (e, s) in enumerate(zip(env.tolist(), first.tolist())):
            t = 0
            while t < length:
                slot = (s + t) % self.cap
                border = min((slot // self.chunk_size + 1) * self.chunk_size, self.cap)
                n = min(length - t, border - slot)
                runs.append((b, t, e, slot, n))
                t += n
        out = {}
        for k, (key, (shape, dtype)) in enumerate(self.layout.items()):
            batch = np.empty((len(env), length, *shape), dtype)
            row = self._row_bytes[k]
            for b, t0, e, slot, n in runs:
                c, offset = self._where(k, e, slot)
                view = memoryview(batch[b, t0 : t0 + n]).cast("B")
                got = os.preadv(self._fd(k, c), [view], offset)
                if got != n * row:
                    raise OSError(
                        f"replay chunk {str(self.chunk_path(k, c))!r} is truncated: read {got} "
                        f"of {n * row} bytes at offset {offset}"
                    )
            out[key] = batch
        return out

    def nbytes(self) -> int:
        """Bytes of all chunk files' data (what they hold once every slot is written)."""
        return self.n_envs * self.cap * sum(self._row_bytes)

    def close(self) -> None:
        """Release the open files and the directory lock (idempotent)."""
        self._finalizer()

    @property
    def closed(self) -> bool:
        return not self._finalizer.alive
