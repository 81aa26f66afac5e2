"""Bounded reading of the zip archives R2I loads (model files and replay ``.npz`` files): what a
member, an array header or a tensor declares is checked against the bytes the file holds before
anything is decompressed or allocated, so a hostile file cannot make a loader allocate much
more than the file's own size (issue 33; docs/model-format.md states the guarantee)."""

from __future__ import annotations

import math
import os
import zipfile
from collections.abc import Mapping
from typing import IO, Any

import numpy as np

__all__ = ["MAX_EXPANSION", "MAX_SLACK", "npz_headers", "oversized_member", "oversized_tensor"]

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


def npz_headers(path: str | os.PathLike[str] | IO[bytes]) -> dict[str, tuple]:
    """``{member: (shape, dtype)}`` of an ``.npz``'s ``.npy`` members, read from each header
    alone after :func:`oversized_member`'s bound.

    :raises ValueError: naming the first member that passes the bound, is no ``.npy`` (or an
        object array), or whose header declares more data than the member holds.
    """
    headers = {}
    with zipfile.ZipFile(path) as archive:
        bomb = oversized_member(archive)
        if bomb is not None:
            raise ValueError(bomb)
        for info in archive.infolist():
            if not info.filename.endswith(".npy"):
                continue
            with archive.open(info) as member:
                try:
                    shape, dtype, header = _header(member)
                except ValueError as error:
                    raise ValueError(
                        f"member {info.filename!r} is not a .npy array ({error})"
                    ) from None
            declared = math.prod(shape) * dtype.itemsize
            if declared > info.file_size - header:
                raise ValueError(
                    f"member {info.filename!r} declares an array {shape} of {dtype} "
                    f"({declared:,} bytes), larger than the {info.file_size:,} bytes it holds"
                )
            headers[info.filename] = (shape, dtype)
    return headers


def oversized_tensor(groups: Mapping[str, Any]) -> str | None:
    """The first tensor of ``{group: {name: tensor}}`` whose shape claims more bytes than its
    storage holds, described for an error message, or None. ``torch.load`` rebuilds a saved
    view (an expanded, strided tensor) over the storage the file holds, so a few bytes can
    claim terabytes that any copy of the tensor would allocate."""
    for group, tensors in groups.items():
        for name, tensor in tensors.items() if isinstance(tensors, Mapping) else ():
            if not hasattr(tensor, "untyped_storage"):
                continue
            claimed = tensor.numel() * tensor.element_size()
            held = tensor.untyped_storage().nbytes()
            if claimed > held:
                return (
                    f"tensor {group}.{name} claims shape {tuple(tensor.shape)} ({claimed:,} "
                    f"bytes) over a storage of {held:,} bytes"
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
    if any(n < 0 for n in shape):
        raise ValueError(f"negative shape {shape}")
    return tuple(int(n) for n in shape), dtype, member.tell()
