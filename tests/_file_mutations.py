"""Mutations of a valid model file or replay file, driven by hypothesis (issue 33, item 3).

Each strategy draws a mutation and returns ``(label, mutated bytes)``: byte flips, truncation,
deleted / duplicated / renamed zip members, changed values, shapes and dtypes in the ``data``
JSON (config, counters, spaces and base64 arrays), in the ``.pth`` tensors and in the
``.npy`` headers, and oversized declared sizes in the zip directory. Used by
``tests/test_fuzz_files.py`` (a modest example count in the default suite) and by its longer
run (``benchmarks/results/fuzz_files/``).
"""

from __future__ import annotations

import io
import json
import struct
import warnings
import zipfile
from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th
from hypothesis import strategies as st

# What a hostile or damaged file might hold in place of a JSON value.
JSON_VALUES: list[Any] = [
    -1, 0, 1, 3, 2**31, 2**62, 10**30, -(2**62), 1.5, -0.5, 1e308, "x", "", "float64", "<f8",
    "object", None, True, False, [], {}, [1, 2], [2**40, 2**40], {"a": 1}, "nan", "inf",
]  # fmt: skip


def rebuild(blob: bytes, edit: Callable[[str, bytes], bytes | None]) -> bytes:
    """The zip ``blob`` with each member's body replaced by ``edit(name, body)`` (None drops
    the member), its other attributes kept."""
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(blob)) as zin, zipfile.ZipFile(out, "w") as zout:
        for item in zin.infolist():
            body = edit(item.filename, zin.read(item.filename))
            if body is not None:
                zout.writestr(item, body)
    return out.getvalue()


def members(blob: bytes) -> list[str]:
    with zipfile.ZipFile(io.BytesIO(blob)) as archive:
        return archive.namelist()


def _json_leaves(value: Any, path: tuple = ()) -> list[tuple]:
    """Paths to every value of a JSON document (containers included), short lists walked."""
    paths = [path] if path else []
    if isinstance(value, dict):
        for key, item in value.items():
            paths += _json_leaves(item, (*path, key))
    elif isinstance(value, list) and len(value) <= 16:
        for index, item in enumerate(value):
            paths += _json_leaves(item, (*path, index))
    return paths


def _set(document: Any, path: tuple, value: Any) -> None:
    for key in path[:-1]:
        document = document[key]
    document[path[-1]] = value


@st.composite
def byte_flips(draw: st.DrawFn, blob: bytes) -> tuple[str, bytes]:
    flips = draw(st.lists(st.tuples(st.integers(0, len(blob) - 1), st.integers(1, 255)),
                          min_size=1, max_size=16))  # fmt: skip
    data = bytearray(blob)
    for offset, mask in flips:
        data[offset] ^= mask
    return f"flip {len(flips)} bytes", bytes(data)


@st.composite
def truncations(draw: st.DrawFn, blob: bytes) -> tuple[str, bytes]:
    end = draw(st.integers(0, len(blob) - 1))
    return f"truncate at {end}", blob[:end]


@st.composite
def member_edits(draw: st.DrawFn, blob: bytes) -> tuple[str, bytes]:
    names = members(blob)
    target = draw(st.sampled_from(names))
    op = draw(st.sampled_from(["delete", "duplicate", "rename", "empty", "swap"]))
    other = draw(st.sampled_from(names))
    with zipfile.ZipFile(io.BytesIO(blob)) as zin:
        bodies = {item.filename: zin.read(item.filename) for item in zin.infolist()}
    out = io.BytesIO()
    with zipfile.ZipFile(out, "w") as zout, warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "Duplicate name"
        for name, body in bodies.items():
            if name == target and op == "delete":
                continue
            if name == target and op == "rename":
                name = name + ".old"
            if name == target and op == "empty":
                body = b""
            if name == target and op == "swap":
                body = bodies[other]
            zout.writestr(name, body)
            if name == target and op == "duplicate":
                zout.writestr(name, bodies[other])
    return f"{op} member {target!r}" + (f" ({other!r})" if op in ("swap", "duplicate") else ""), (
        out.getvalue()
    )


@st.composite
def data_edits(draw: st.DrawFn, blob: bytes) -> tuple[str, bytes]:
    """A value anywhere in the model's ``data`` JSON (config, counters, spaces, arrays)
    replaced, or deleted."""
    with zipfile.ZipFile(io.BytesIO(blob)) as archive:
        document = json.loads(archive.read("data"))
    path = draw(st.sampled_from(_json_leaves(document)))
    if draw(st.booleans()) and isinstance(path[-1], str):
        parent = document
        for key in path[:-1]:
            parent = parent[key]
        del parent[path[-1]]
        label = f"delete data {'.'.join(map(str, path))}"
    else:
        value = draw(st.sampled_from(JSON_VALUES))
        _set(document, path, value)
        label = f"set data {'.'.join(map(str, path))} = {value!r}"
    text = json.dumps(document).encode()
    return label, rebuild(blob, lambda name, body: text if name == "data" else body)


def _tensor_paths(state: Any, path: tuple = ()) -> list[tuple]:
    if isinstance(state, dict):
        return [p for key, item in state.items() for p in _tensor_paths(item, (*path, key))]
    return [path] if isinstance(state, th.Tensor) else []


TENSOR_OPS = ["grow", "drop_dim", "float64", "int32", "bool", "float16", "empty", "scalar",
              "huge_view", "nan"]  # fmt: skip


@st.composite
def tensor_edits(draw: st.DrawFn, blob: bytes) -> tuple[str, bytes]:
    """One tensor of one ``.pth`` member with another shape, dtype or value."""
    group = draw(st.sampled_from([n for n in members(blob) if n.endswith(".pth")]))
    with zipfile.ZipFile(io.BytesIO(blob)) as archive:
        state = th.load(io.BytesIO(archive.read(group)), weights_only=True)
    paths = _tensor_paths(state)
    if not paths:
        return f"{group}: no tensors", blob
    path = draw(st.sampled_from(paths))
    op = draw(st.sampled_from(TENSOR_OPS))
    parent = state
    for key in path[:-1]:
        parent = parent[key]
    tensor = parent[path[-1]]
    changed = {
        "grow": lambda t: th.zeros(*t.shape, 2),
        "drop_dim": lambda t: t.reshape(-1)[:1].reshape(()) if t.dim() else th.zeros(2),
        "float64": lambda t: t.to(th.float64),
        "int32": lambda t: t.to(th.int32),
        "bool": lambda t: t.to(th.bool),
        "float16": lambda t: t.to(th.float16),
        "empty": lambda t: th.zeros(0),
        "scalar": lambda t: th.tensor(1.0),
        # a tensor whose storage is small but whose view claims a huge shape
        "huge_view": lambda t: th.zeros(1).expand(2**20, 2**20),
        "nan": lambda t: th.full(t.shape, float("nan")) if t.is_floating_point() else t,
    }[op](tensor)
    parent[path[-1]] = changed
    out = io.BytesIO()
    th.save(state, out)
    body = out.getvalue()
    label = f"{group} {'.'.join(map(str, path))}: {op}"
    return label, rebuild(blob, lambda name, old: body if name == group else old)


NPY_OPS = ["grow", "shrink", "float64", "int16", "bool", "complex", "unicode", "void",
           "fortran", "huge", "negative", "object", "garbage"]  # fmt: skip


def _npy_header(shape: Any, dtype_descr: Any, fortran: bool) -> bytes:
    """A ``.npy`` v1 header written by hand (numpy refuses to write some hostile ones)."""
    text = repr({"descr": dtype_descr, "fortran_order": fortran, "shape": shape}).encode()
    text += b" " * (63 - (len(text) + 10) % 64) + b"\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text


@st.composite
def npy_edits(draw: st.DrawFn, blob: bytes) -> tuple[str, bytes]:
    """One ``.npy`` member of an ``.npz`` with another header: shape, dtype or order."""
    name = draw(st.sampled_from([n for n in members(blob) if n.endswith(".npy")]))
    op = draw(st.sampled_from(NPY_OPS))
    with zipfile.ZipFile(io.BytesIO(blob)) as archive:
        body = archive.read(name)
    stream = io.BytesIO(body)
    version = np.lib.format.read_magic(stream)
    read = np.lib.format.read_array_header_1_0 if version == (1, 0) else (
        np.lib.format.read_array_header_2_0)  # fmt: skip
    shape, fortran, dtype = read(stream)
    payload = body[stream.tell() :]
    descr: Any = np.lib.format.dtype_to_descr(dtype)
    shape = tuple(shape)
    if op == "grow":
        shape = (*shape, 2)
    elif op == "shrink":
        shape = shape[:-1]
    elif op in ("float64", "int16", "bool", "complex", "unicode", "void"):
        descr = {"float64": "<f8", "int16": "<i2", "bool": "|b1", "complex": "<c8",
                 "unicode": "<U3", "void": "|V4"}[op]  # fmt: skip
    elif op == "fortran":
        fortran = not fortran
    elif op == "huge":
        shape = (10**12, *shape[1:])
    elif op == "negative":
        shape = (-1, *shape[1:])
    elif op == "object":
        descr = "|O"
    header = b"\x93NUMPY\x01\x00\x08\x00garbage\n" if op == "garbage" else (
        _npy_header(shape, descr, fortran))  # fmt: skip
    new = header + payload
    return f"{name}: {op}", rebuild(blob, lambda n, old: new if n == name else old)


@st.composite
def declared_sizes(draw: st.DrawFn, blob: bytes) -> tuple[str, bytes]:
    """A member's declared uncompressed size (local header and central directory) set to a
    huge value, its bytes unchanged."""
    names = members(blob)
    index = draw(st.integers(0, len(names) - 1))
    size = draw(st.sampled_from([2**31, 0xFFFFFFF0, 10**9, 0]))
    data = bytearray(blob)
    with zipfile.ZipFile(io.BytesIO(blob)) as archive:
        info = archive.infolist()[index]
    local = info.header_offset
    struct.pack_into("<I", data, local + 22, size)  # local file header: uncompressed size
    position = 0
    while True:  # the central directory entry whose local header offset is ``local``
        central = data.find(b"PK\x01\x02", position)
        if central < 0:
            break
        if struct.unpack_from("<I", data, central + 42)[0] == local:
            struct.pack_into("<I", data, central + 24, size)
            break
        position = central + 4
    return f"declare {names[index]!r} as {size:,} bytes", bytes(data)


MODEL_STRATEGIES = {
    "byte_flips": byte_flips,
    "truncation": truncations,
    "members": member_edits,
    "data_json": data_edits,
    "tensors": tensor_edits,
    "declared_sizes": declared_sizes,
}
REPLAY_STRATEGIES = {
    "byte_flips": byte_flips,
    "truncation": truncations,
    "members": member_edits,
    "npy_headers": npy_edits,
    "declared_sizes": declared_sizes,
}
