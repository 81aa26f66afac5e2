"""In-memory FIFO sequence replay for R2I / DreamerV3.

Every env has its own ring-buffer *stream* of step records. ``sample`` returns fixed-length
windows of ``batch_length`` consecutive records of one stream, shaped ``(B, T, ...)``. A window
may cross episode boundaries: its ``is_first`` / ``is_last`` / ``is_terminal`` flags go with it.

This mirrors the official replay (``embodied/replay/generic_lfs.py``): uniformly offset windows
that ignore episode boundaries, evicted FIFO. By default it keeps everything in preallocated
NumPy arrays; with ``directory=PATH`` the streams live in chunked ``.npy`` files under
``PATH`` (:mod:`r2i_agent.replay_disk`: bounded memory, crash-safe, resumable), sampled alike.
``state_dict`` / ``save`` / ``load`` make the buffer resumable (``R2I.save_replay_buffer``).

Step record convention (DreamerV3's; :mod:`r2i_agent.episodes`): record ``t`` holds obs
``o_t``, the reward received on arrival at ``o_t``, the flags, and the action chosen at ``o_t``.
"""

from __future__ import annotations

import json
import os
from collections.abc import Mapping
from typing import Any

import numpy as np

from r2i_agent.atomic import atomic_write
from r2i_agent.limits import npz_headers
from r2i_agent.replay_disk import DEFAULT_CHUNK_SIZE, DiskStore, read_meta_file

__all__ = ["SequenceReplay"]

_FORMAT = "r2i_agent.SequenceReplay"
_VERSION = 1
_META_KEY = "__meta__"


def _check_int(name: str, value: Any, minimum: int) -> int:
    """Return ``value`` as an ``int`` if it is an integer ``>= minimum``; else raise."""
    if isinstance(value, bool) or not isinstance(value, int | np.integer):
        raise ValueError(f"{name} must be an int, got {value!r} ({type(value).__name__})")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


class SequenceReplay:
    """FIFO replay of per-env step streams, sampled as fixed-length windows ``(B, T, ...)``.

    Args:
        capacity: total number of step records kept, summed over all envs. Each env gets its
            own stream of ``capacity // n_envs`` records; when a stream is full its oldest
            record is overwritten (FIFO).
        n_envs: number of env streams.
        seed: seed of the sampling RNG. The same seed and the same sequence of adds give the
            same samples.
        directory: keep the streams in chunked files under this folder instead of RAM
            (:mod:`r2i_agent.replay_disk`). A folder that already holds a replay is resumed
            (its capacity and ``n_envs`` must match; its RNG state replaces ``seed``'s); one
            that another live replay has open is refused (``ReplayDirectoryLocked``). Call
            :meth:`flush` to make everything added so far durable and :meth:`close` when done;
            a process killed outright loses at most the last ``chunk_size`` records per stream.
        chunk_size: slots per stream in one chunk file (``directory`` only).

    Storage is allocated on the first ``add`` / ``add_env``, whose keys, per-key shapes and
    dtypes then stay fixed; each key gets one array of shape ``(n_envs, capacity // n_envs,
    ...)``, so memory is bounded by ``capacity`` from the start (see ``nbytes``).
    """

    def __init__(
        self,
        capacity: int,
        n_envs: int,
        seed: int = 0,
        directory: str | os.PathLike[str] | None = None,
        chunk_size: int = DEFAULT_CHUNK_SIZE,
    ) -> None:
        capacity = _check_int("capacity", capacity, 1)
        n_envs = _check_int("n_envs", n_envs, 1)
        seed = _check_int("seed", seed, 0)
        chunk_size = _check_int("chunk_size", chunk_size, 1)
        if capacity // n_envs < 1:
            raise ValueError(
                f"capacity={capacity} is smaller than n_envs={n_envs}: each env stream would "
                f"hold capacity // n_envs = {capacity // n_envs} steps; need at least 1"
            )
        self.capacity = capacity
        self.n_envs = n_envs
        self.seed = seed
        self._cap = capacity // n_envs
        self._rng = np.random.default_rng(seed)
        self._data: dict[str, np.ndarray] = {}  # key -> (n_envs, cap, ...) once allocated
        self._pos = np.zeros(n_envs, dtype=np.int64)  # next write slot of each stream
        self._count = np.zeros(n_envs, dtype=np.int64)  # records stored in each stream
        self._num_added = 0
        self._env_ids = np.arange(n_envs)
        self._layout: dict[str, tuple[tuple[int, ...], np.dtype]] = {}  # fixed by the first add
        self._disk: DiskStore | None = None
        if directory is not None:
            self._disk = DiskStore(directory, self._cap, n_envs, chunk_size)
            try:
                self._resume(self._disk.read_meta())
            except BaseException:
                self._disk.close()
                raise

    @classmethod
    def open(cls, directory: str | os.PathLike[str]) -> SequenceReplay:
        """Reopen the replay kept in ``directory`` (its capacity, ``n_envs``, chunk size)."""
        meta = read_meta_file(directory)
        args = (meta["capacity"], meta["n_envs"], meta["seed"])
        return cls(*args, directory=directory, chunk_size=meta["chunk_size"])

    # ------------------------------------------------------------------ disk

    @property
    def directory(self) -> str | None:
        """The folder holding the streams, or ``None`` for an in-RAM replay."""
        return None if self._disk is None else str(self._disk.directory)

    def _disk_state(self) -> dict[str, Any]:
        return {
            "capacity": self.capacity,
            "n_envs": self.n_envs,
            "seed": self.seed,
            "num_added": self._num_added,
            "pos": self._pos.tolist(),
            "count": self._count.tolist(),
            "rng_state": self._rng.bit_generator.state,
        }

    def _resume(self, meta: dict[str, Any] | None) -> None:
        """Take over the state of an existing replay directory (see ``replay_disk``)."""
        disk = self._disk
        assert disk is not None
        if meta is None:
            disk.write_meta(self._disk_state(), clean=True)
            return
        where = f"replay directory {str(disk.directory)!r}"
        if (meta["capacity"], meta["n_envs"]) != (self.capacity, self.n_envs):
            raise ValueError(
                f"{where} holds a replay with capacity={meta['capacity']}, n_envs="
                f"{meta['n_envs']}; this one has capacity={self.capacity}, n_envs={self.n_envs}. "
                "Use the same buffer_size and n_envs, or another directory."
            )
        if meta["chunk_size"] != disk.chunk_size:
            raise ValueError(
                f"{where} uses chunk_size={meta['chunk_size']}, not {disk.chunk_size}; pass "
                f"chunk_size={meta['chunk_size']} (or use SequenceReplay.open)."
            )
        layout = {k: (tuple(s), np.dtype(d)) for k, s, d in meta["layout"]}
        pos = np.asarray(meta["pos"], np.int64)
        count = np.asarray(meta["count"], np.int64)
        if not meta["clean"]:
            count = disk.surviving_counts(pos, count)
        if layout:
            disk.allocate(layout)
        self._layout = layout
        self.seed = int(meta["seed"])
        self._pos, self._count = pos, count
        self._num_added = int(meta["num_added"])
        self._rng.bit_generator.state = meta["rng_state"]
        disk.write_meta(self._disk_state(), clean=True)

    def flush(self) -> None:
        """Make every record added so far durable on disk (a no-op for an in-RAM replay)."""
        if self._disk is not None:
            self._check_open()
            self._disk.write_meta(self._disk_state(), clean=True)

    def close(self) -> None:
        """Flush and release the directory (its lock and files); in RAM, a no-op. Idempotent."""
        if self._disk is not None and not self._disk.closed:
            self.flush()
            self._disk.close()

    def _check_open(self) -> None:
        if self._disk is not None and self._disk.closed:
            raise ValueError(
                f"this replay's directory {self.directory!r} was closed; reopen it with "
                "SequenceReplay.open(directory)"
            )

    def __enter__(self) -> SequenceReplay:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ sizes

    @property
    def capacity_per_env(self) -> int:
        """Records one env stream holds before FIFO eviction starts (``capacity // n_envs``)."""
        return self._cap

    @property
    def num_added(self) -> int:
        """Total number of records ever added (evicted ones included)."""
        return self._num_added

    @property
    def nbytes(self) -> int:
        """Bytes of the preallocated storage, in RAM or on disk (0 before the first add)."""
        return self.n_envs * self._cap * self._record_bytes() if self._layout else 0

    @property
    def keys(self) -> tuple[str, ...]:
        """Keys fixed by the first add (empty before it)."""
        return tuple(self._layout)

    def layout(self) -> dict[str, tuple[tuple[int, ...], np.dtype]]:
        """``key -> (shape of one record's value, dtype)``, fixed by the first add."""
        return dict(self._layout)

    def _record_bytes(self) -> int:
        return sum(int(d.itemsize * np.prod(s, dtype=np.int64)) for s, d in self._layout.values())

    def __len__(self) -> int:
        """Total number of records stored now, over all streams."""
        return int(self._count.sum())

    def stream_lengths(self) -> np.ndarray:
        """Records stored in each env stream now, shape ``(n_envs,)`` (a copy)."""
        return self._count.copy()

    def bytes_per_step(self, step: Mapping[str, Any] | None = None) -> int:
        """Bytes one record takes in storage.

        With ``step`` (one env's record, values without the ``n_envs`` dim) it is computed from
        that example, e.g. to size ``capacity`` before anything is added; without it, from the
        layout fixed by the first add.
        """
        if step is not None:
            return sum(int(np.asarray(v).nbytes) for v in step.values())
        if not self._layout:
            raise ValueError("bytes_per_step(): nothing added yet; pass an example step")
        return self._record_bytes()

    def can_sample(self, batch_length: int) -> bool:
        """Whether some stream holds at least ``batch_length`` records."""
        batch_length = _check_int("batch_length", batch_length, 1)
        return bool((self._count >= batch_length).any())

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(capacity={self.capacity}, n_envs={self.n_envs}, "
            f"seed={self.seed}, len={len(self)}, num_added={self._num_added})"
        )

    # ------------------------------------------------------------------ adding

    def add(self, step: Mapping[str, Any]) -> None:
        """Append one vector step (values with leading dim ``n_envs``); each stream grows by 1."""
        values = self._validate(step, lead=(self.n_envs,), where="add")
        if not self._layout:
            self._allocate({k: (v.shape[1:], v.dtype) for k, v in values.items()})
        pos = self._pos
        if self._disk is None:
            for key, value in values.items():
                self._data[key][self._env_ids, pos] = value
        else:
            self._mark_dirty()
            for i in range(self.n_envs):
                self._disk.write(i, int(pos[i]), {k: v[i] for k, v in values.items()})
        self._pos = (pos + 1) % self._cap
        self._count = np.minimum(self._count + 1, self._cap)
        self._num_added += self.n_envs
        self._flush_at_chunk_border(self._pos)

    def add_env(self, env_index: int, step: Mapping[str, Any]) -> None:
        """Append one record (values without the ``n_envs`` dim) to the stream of ``env_index``.

        Streams advance independently, e.g. when an episode end stores an extra record for one
        env in a vector step.
        """
        i = _check_int("env_index", env_index, 0)
        if i >= self.n_envs:
            raise ValueError(f"env_index must be < n_envs={self.n_envs}, got {i}")
        values = self._validate(step, lead=(), where="add_env")
        if not self._layout:
            self._allocate({k: (v.shape, v.dtype) for k, v in values.items()})
        pos = int(self._pos[i])
        if self._disk is None:
            for key, value in values.items():
                self._data[key][i, pos] = value
        else:
            self._mark_dirty()
            self._disk.write(i, pos, values)
        self._pos[i] = (pos + 1) % self._cap
        self._count[i] = min(int(self._count[i]) + 1, self._cap)
        self._num_added += 1
        self._flush_at_chunk_border(self._pos[i : i + 1])

    def _mark_dirty(self) -> None:
        """Before the first write after a clean flush, say on disk that writes may follow."""
        disk = self._disk
        assert disk is not None
        self._check_open()
        if disk.clean:
            disk.write_meta(self._disk_state(), clean=False)

    def _flush_at_chunk_border(self, new_pos: np.ndarray) -> None:
        """On disk, write the meta once a stream has filled its chunk (see ``replay_disk``)."""
        disk = self._disk
        if disk is not None and ((new_pos % disk.chunk_size == 0) | (new_pos == 0)).any():
            disk.write_meta(self._disk_state(), clean=False)

    def _validate(
        self, step: Mapping[str, Any], lead: tuple[int, ...], where: str
    ) -> dict[str, np.ndarray]:
        """Check ``step`` against the fixed layout (all before any write) and return arrays."""
        if not isinstance(step, Mapping):
            raise ValueError(f"{where}(): step must be a mapping of key -> array, got {type(step)}")
        if not step:
            raise ValueError(f"{where}(): step has no keys")
        for key in step:
            if not isinstance(key, str):
                raise ValueError(f"{where}(): keys must be str, got {key!r}")
        values = {k: np.asarray(v) for k, v in step.items()}
        if not self._layout:
            for key, value in values.items():
                if value.dtype.hasobject or value.dtype.fields is not None:
                    raise ValueError(
                        f"{where}(): key {key!r} has unsupported dtype {value.dtype}; "
                        "use plain numeric or bool arrays"
                    )
                if value.shape[: len(lead)] != lead:
                    raise ValueError(
                        f"{where}(): key {key!r}: expected leading dim n_envs={self.n_envs}, "
                        f"got shape {value.shape}"
                    )
            return values
        missing = sorted(set(self._layout) - set(values))
        extra = sorted(set(values) - set(self._layout))
        if missing or extra:
            raise ValueError(
                f"{where}(): keys differ from the first add: missing {missing}, extra {extra} "
                f"(expected {sorted(self._layout)}, got {sorted(values)})"
            )
        for key, value in values.items():
            shape, dtype = self._layout[key]
            expected = lead + shape
            if value.shape != expected:
                raise ValueError(
                    f"{where}(): key {key!r}: expected shape {expected}, got {value.shape}"
                )
            if value.dtype != dtype and not np.can_cast(value.dtype, dtype, casting="same_kind"):
                raise ValueError(
                    f"{where}(): key {key!r}: expected dtype {dtype}, got {value.dtype} "
                    "(only same-kind casts are accepted)"
                )
        return values

    def _allocate(self, spec: Mapping[str, tuple[tuple[int, ...], np.dtype]]) -> None:
        self._layout = {k: (tuple(s), np.dtype(d)) for k, (s, d) in spec.items()}
        if self._disk is not None:
            self._check_open()
            self._disk.allocate(self._layout)
            return
        # np.zeros lets the OS commit pages lazily, but the size is fixed by capacity up front.
        self._data = {
            key: np.zeros((self.n_envs, self._cap, *shape), dtype=dtype)
            for key, (shape, dtype) in spec.items()
        }

    # ------------------------------------------------------------------ sampling

    def sample(
        self, batch_size: int, batch_length: int, rng: np.random.Generator | None = None
    ) -> dict[str, np.ndarray]:
        """Sample ``batch_size`` windows of ``batch_length`` consecutive records.

        Returns a dict ``key -> array (B, T, ...)`` (fresh arrays, stored dtypes). Each window
        comes from one env stream; windows are drawn uniformly over all valid (stream, start)
        pairs, so a longer stream is drawn proportionally more often. Windows may cross episode
        boundaries and keep the stored flags, except that ``is_first[:, 0]`` is set to True (if
        the key exists): training sequences start from the initial latent state, and the carried
        train state is discarded every batch (official ``train.py``), so the first step must
        reset the model.

        ``rng`` draws the windows instead of the buffer's own seeded generator (which it then
        leaves untouched), e.g. for diagnostics that must not change what training samples.

        Raises ``ValueError`` if no stream holds ``batch_length`` records yet (see
        ``can_sample``) or if ``batch_length`` exceeds ``capacity_per_env``.
        """
        batch_size = _check_int("batch_size", batch_size, 1)
        batch_length = _check_int("batch_length", batch_length, 1)
        if batch_length > self._cap:
            raise ValueError(
                f"batch_length={batch_length} exceeds the per-env stream capacity "
                f"capacity // n_envs = {self._cap}; such windows can never be sampled"
            )
        starts = np.maximum(self._count - batch_length + 1, 0)  # valid starts per stream
        total = int(starts.sum())
        if total == 0:
            raise ValueError(
                f"not enough data to sample batch_length={batch_length}: the longest stream "
                f"holds {int(self._count.max())} records (stream lengths {self._count.tolist()}); "
                "check can_sample(batch_length) first"
            )
        flat = (self._rng if rng is None else rng).integers(0, total, size=batch_size)
        ends = np.cumsum(starts)
        env = np.searchsorted(ends, flat, side="right")  # (B,)
        offset = flat - (ends[env] - starts[env])  # start, counted from the oldest record
        oldest = (self._pos[env] - self._count[env]) % self._cap
        if self._disk is not None:
            self._check_open()
            batch = self._disk.windows(env, (oldest + offset) % self._cap, batch_length)
        else:
            t = np.arange(batch_length)
            idx = (oldest[:, None] + offset[:, None] + t[None, :]) % self._cap  # (B, T)
            env_idx = env[:, None]
            batch = {key: store[env_idx, idx] for key, store in self._data.items()}
        if "is_first" in batch:
            batch["is_first"][:, 0] = True
        return batch

    # ------------------------------------------------------------------ persistence

    def state_dict(self) -> dict[str, Any]:
        """Snapshot of the full state: NumPy arrays (copied), Python scalars and plain dicts.

        Holds ``capacity``, ``n_envs``, ``seed``, ``num_added``, ``pos`` / ``count`` ``(n_envs,)``,
        ``data`` (key -> ``(n_envs, capacity // n_envs, ...)``) and ``rng_state`` (the
        generator's ``bit_generator.state``), so a restored buffer draws the same next batches.
        """
        return self._state(copy=True)

    def _state(self, copy: bool) -> dict[str, Any]:
        self._refuse_on_disk("state_dict() / save()")
        return {
            "format": _FORMAT,
            "version": _VERSION,
            "capacity": self.capacity,
            "n_envs": self.n_envs,
            "seed": self.seed,
            "num_added": self._num_added,
            "pos": self._pos.copy(),
            "count": self._count.copy(),
            "data": {k: (v.copy() if copy else v) for k, v in self._data.items()},
            "rng_state": self._rng.bit_generator.state,
        }

    @classmethod
    def from_state_dict(cls, state: Mapping[str, Any]) -> SequenceReplay:
        """Build a buffer from ``state_dict()`` output."""
        try:
            capacity, n_envs, seed = state["capacity"], state["n_envs"], state["seed"]
        except (KeyError, TypeError) as e:
            raise ValueError(f"not a SequenceReplay state dict: missing {e}") from e
        replay = cls(capacity, n_envs, seed)
        replay.load_state_dict(state)
        return replay

    def load_state_dict(self, state: Mapping[str, Any]) -> None:
        """Restore ``state_dict()`` output into this buffer (same capacity and n_envs).

        The state is validated completely before anything is changed; arrays are copied.
        """
        self._refuse_on_disk("load_state_dict()")
        if not isinstance(state, Mapping):
            raise ValueError(f"state must be a mapping, got {type(state).__name__}")
        need = ("format", "version", "capacity", "n_envs", "seed", "num_added", "pos", "count")
        missing = [k for k in (*need, "data", "rng_state") if k not in state]
        if missing:
            raise ValueError(f"not a SequenceReplay state dict: missing keys {missing}")
        if state["format"] != _FORMAT or state["version"] != _VERSION:
            raise ValueError(
                f"not a SequenceReplay state dict: format {state['format']!r} version "
                f"{state['version']!r} (expected {_FORMAT!r} version {_VERSION})"
            )
        if (state["capacity"], state["n_envs"]) != (self.capacity, self.n_envs):
            raise ValueError(
                f"state has capacity={state['capacity']}, n_envs={state['n_envs']}; this buffer "
                f"has capacity={self.capacity}, n_envs={self.n_envs}"
            )
        seed = _check_int("seed", state["seed"], 0)
        num_added = _check_int("num_added", state["num_added"], 0)
        pos, count = np.asarray(state["pos"]), np.asarray(state["count"])
        cap = self._cap
        for name, arr in (("pos", pos), ("count", count)):
            if arr.shape != (self.n_envs,) or arr.dtype.kind not in "iu":
                raise ValueError(
                    f"state {name!r}: expected an integer array of shape ({self.n_envs},), "
                    f"got {arr.dtype} {arr.shape}"
                )
        if (count < 0).any() or (count > cap).any() or (pos < 0).any() or (pos >= cap).any():
            raise ValueError(f"state pos/count out of range for capacity_per_env={cap}")
        if ((count < cap) & (pos != count)).any():
            raise ValueError(
                "state pos/count inconsistent: a stream that is not full has pos != count"
            )
        if num_added < int(count.sum()):
            raise ValueError(f"state num_added={num_added} < stored records {int(count.sum())}")
        data = state["data"]
        if not isinstance(data, Mapping):
            raise ValueError(f"state 'data' must be a mapping, got {type(data).__name__}")
        arrays: dict[str, np.ndarray] = {}
        for key, arr in data.items():
            arr = np.asarray(arr)
            if (
                not isinstance(key, str)
                or arr.dtype.hasobject
                or arr.shape[:2] != (self.n_envs, cap)
            ):
                raise ValueError(
                    f"state data key {key!r}: expected a numeric array of shape "
                    f"({self.n_envs}, {cap}, ...), got {arr.dtype} {arr.shape}"
                )
            arrays[key] = np.array(arr, copy=True)
        if not arrays and (count > 0).any():
            raise ValueError("state has stored records but no data arrays")
        rng = np.random.default_rng()
        try:
            rng.bit_generator.state = state["rng_state"]
        except (TypeError, ValueError, KeyError) as e:
            raise ValueError(
                f"state 'rng_state' is not a valid {type(rng.bit_generator).__name__} state: {e}"
            ) from e
        self.seed = seed
        self._num_added = num_added
        self._pos = pos.astype(np.int64, copy=True)
        self._count = count.astype(np.int64, copy=True)
        self._data = arrays
        self._layout = {k: (a.shape[2:], a.dtype) for k, a in arrays.items()}
        self._rng = rng

    def _refuse_on_disk(self, what: str) -> None:
        if self._disk is not None:
            raise ValueError(
                f"{what} copies a replay into RAM; this one lives in {self.directory!r}, which "
                "is its own persistent copy: call flush(), then SequenceReplay.open(directory) "
                "(or R2I.load(..., replay_dir=directory)) to resume it"
            )

    def save(self, path: str | os.PathLike[str]) -> None:
        """Write the buffer to ``path`` (exactly that name) as an ``.npz`` archive, atomically.

        :func:`r2i_agent.atomic.atomic_write`: a temp file in the same directory, fsynced, moved
        over ``path`` with ``os.replace``, the folder fsynced; if writing fails, an existing file
        at ``path`` is untouched and no temp file is left. No pickle is used.
        """
        path = os.fspath(path)
        state = self._state(copy=False)
        keys = list(state["data"])
        scalars = ("format", "version", "capacity", "n_envs", "seed", "num_added", "rng_state")
        meta = {**{k: state[k] for k in scalars}, "keys": keys}
        arrays: dict[str, np.ndarray] = {
            _META_KEY: np.array(json.dumps(meta)),
            "pos": state["pos"],
            "count": state["count"],
        }
        for i, key in enumerate(keys):
            arrays[f"data_{i:04d}"] = state["data"][key]
        atomic_write(path, lambda f: np.savez(f, **arrays))

    @classmethod
    def load(cls, path: str | os.PathLike[str]) -> SequenceReplay:
        """Read a buffer written by ``save``.

        Raises ``FileNotFoundError`` if ``path`` does not exist and ``ValueError`` naming
        ``path`` if it is truncated, corrupt or not a ``SequenceReplay`` file.
        """
        path = os.fspath(path)
        if not os.path.exists(path):
            raise FileNotFoundError(f"replay file not found: {path!r}")
        try:
            headers = npz_headers(path)  # read alone, bounded: nothing allocated yet
            with np.load(path, allow_pickle=False) as npz:
                if not isinstance(npz, np.lib.npyio.NpzFile):
                    raise ValueError("not an .npz archive")
                if _META_KEY not in npz.files:
                    raise ValueError(f"no {_META_KEY!r} entry (not written by SequenceReplay.save)")
                meta = json.loads(str(npz[_META_KEY][()]))
                if not isinstance(meta, dict) or meta.get("format") != _FORMAT:
                    raise ValueError(f"format is {meta.get('format')!r}, expected {_FORMAT!r}")
                streams = (meta["n_envs"], meta["capacity"] // max(1, meta["n_envs"]))
                for i in range(len(meta["keys"])):  # declared shapes first, then the data
                    shape = headers.get(f"data_{i:04d}.npy", ((),))[0]
                    if tuple(shape[:2]) != streams:
                        raise ValueError(f"data_{i:04d} declares shape {shape}, not "
                                         f"(streams, steps) = {streams} first")  # fmt: skip
                data = {key: npz[f"data_{i:04d}"] for i, key in enumerate(meta["keys"])}
                state = {
                    **{k: meta[k] for k in ("format", "version", "capacity", "n_envs", "seed")},
                    "num_added": meta["num_added"],
                    "rng_state": meta["rng_state"],
                    "pos": npz["pos"],
                    "count": npz["count"],
                    "data": data,
                }
            return cls.from_state_dict(state)
        except MemoryError:
            raise
        except Exception as e:
            raise ValueError(
                f"cannot load SequenceReplay from {path!r}: the file is truncated, corrupt or "
                f"not a replay file ({type(e).__name__}: {e})"
            ) from e
