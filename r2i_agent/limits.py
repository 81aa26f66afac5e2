"""Bounded reading of the zip archives R2I loads (model files and replay ``.npz`` files): what a
member or an array header declares is checked against the bytes the file holds before anything
is decompressed or allocated, so a hostile file cannot make a loader allocate much more than
the file's own size (issue 33; docs/model-format.md states the guarantee)."""

from __future__ import annotations

import math
import os
import zipfile
from typing import IO, Any

import numpy as np

__all__ = ["MAX_EXPANSION", "MAX_SLACK", "oversized_member", "oversized_array"]

# A member may expand to this many times its compressed size plus MAX_SLACK bytes. R2I writes
# model members stored (1x) and replay arrays stored or deflated (a few x); a zip bomb reaches
# 1000x and more.
MAX_EXPANSION = 100
MAX_SLACK = 1 << 20


def oversized_member(archive: zipfile.ZipFile) -> str | None:
    """The first member whose declared uncompressed size passes the bound, described for an
    error message, or None. Reads only the central directory: nothing is decompressed."""
    for info in archive.infolist():
        if info.file_size > MAX_EXPANSION * info.compress_size + MAX_SLACK:
            return (
                f"member {info.filename!r} declares {info.file_size:,} bytes uncompressed from "
                f"{info.compress_size:,} compressed, more than R2I reads ({MAX_EXPANSION}x its "
                f"compressed size plus {MAX_SLACK:,} bytes): a zip bomb, or a damaged file"
            )
    return None


def oversized_array(path: str | os.PathLike[str] | IO[bytes]) -> str | None:
    """The first ``.npy`` member of an ``.npz`` whose header declares more data than the
    member holds (or that is no ``.npy``), described for an error message, or None. Reads
    each member's header only."""
    with zipfile.ZipFile(path) as archive:
        bomb = oversized_member(archive)
        if bomb is not None:
            return bomb
        for info in archive.infolist():
            if not info.filename.endswith(".npy"):
                continue
            with archive.open(info) as member:
                try:
                    shape, dtype, header = _header(member)
                except ValueError as error:
                    return f"member {info.filename!r} is not a .npy array ({error})"
            declared = math.prod(shape) * dtype.itemsize
            if declared > info.file_size - header:
                return (
                    f"member {info.filename!r} declares an array {shape} of {dtype} "
                    f"({declared:,} bytes), larger than the {info.file_size:,} bytes it holds"
                )
    return None


def _header(member: IO[bytes]) -> tuple[tuple[int, ...], np.dtype, int]:
    """``(shape, dtype, header bytes)`` of a ``.npy`` stream, its header read alone."""
    fmt = np.lib.format
    version = fmt.read_magic(member)
    read: Any = {(1, 0): fmt.read_array_header_1_0, (2, 0): fmt.read_array_header_2_0}.get(version)
    if read is None:
        raise ValueError(f"unknown .npy version {version}")
    shape, _, dtype = read(member, max_header_size=10_000)
    if dtype.hasobject:
        raise ValueError("object arrays are refused")
    return tuple(int(n) for n in shape), dtype, member.tell()
