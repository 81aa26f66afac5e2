"""Tests for r2i_agent.replay.SequenceReplay (in-memory FIFO sequence replay)."""

from __future__ import annotations

import collections
import os

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from r2i_agent.replay import SequenceReplay


def vec_step(n_envs: int, t: int, obs_shape: tuple[int, ...] = (3,)) -> dict[str, np.ndarray]:
    """Vector step ``t`` for all envs; ``counter`` counts records per env, ``env_id`` names it."""
    counter = np.full(n_envs, t, dtype=np.int64)
    env_id = np.arange(n_envs, dtype=np.int32)
    return {
        "obs": np.broadcast_to(
            (counter * 10 + env_id).astype(np.float32).reshape(n_envs, *[1] * len(obs_shape)),
            (n_envs, *obs_shape),
        ).copy(),
        "action": np.zeros((n_envs, 2), dtype=np.float32),
        "reward": np.full(n_envs, 0.5, dtype=np.float32),
        "counter": counter,
        "env_id": env_id,
        "is_first": (counter % 7 == 0),
        "is_last": (counter % 7 == 6),
        "is_terminal": (counter % 14 == 6),
    }


def env_record(env: int, t: int) -> dict[str, np.ndarray]:
    """Record ``t`` of one env (no n_envs dim), same layout as ``vec_step``."""
    step = vec_step(1, t)
    out = {k: v[0] for k, v in step.items()}
    out["env_id"] = np.int32(env)
    out["obs"] = np.full(3, t * 10 + env, dtype=np.float32)
    return out


def assert_windows_consecutive(batch: dict[str, np.ndarray]) -> None:
    counter, env_id = batch["counter"], batch["env_id"]
    np.testing.assert_array_equal(np.diff(counter, axis=1), 1)
    assert (env_id == env_id[:, :1]).all()
    np.testing.assert_array_equal(batch["obs"][..., 0], counter * 10 + env_id)


# --------------------------------------------------------------------------- windows / FIFO


def test_windows_consecutive_before_and_after_wraparound():
    n_envs, per_env = 3, 50
    rb = SequenceReplay(capacity=n_envs * per_env, n_envs=n_envs, seed=1)
    for t in range(30):
        rb.add(vec_step(n_envs, t))
    assert len(rb) == 90 and rb.num_added == 90
    b = rb.sample(64, 16)
    assert b["counter"].shape == (64, 16) and b["obs"].shape == (64, 16, 3)
    assert_windows_consecutive(b)
    nbytes_before = rb.nbytes
    assert nbytes_before == n_envs * per_env * rb.bytes_per_step()

    for t in range(30, 137):  # wraps the ring buffer twice-ish
        rb.add(vec_step(n_envs, t))
    assert len(rb) == n_envs * per_env  # memory stays at capacity
    assert rb.num_added == 137 * n_envs
    assert rb.nbytes == nbytes_before
    np.testing.assert_array_equal(rb.stream_lengths(), [per_env] * n_envs)
    b = rb.sample(512, 20)
    assert_windows_consecutive(b)
    assert b["counter"].min() >= 137 - per_env  # the oldest records are gone
    assert b["counter"].max() <= 136
    # windows that cross the physical end of the ring exist and are still consecutive
    assert set(np.unique(b["env_id"])) == {0, 1, 2}
    full = rb.sample(64, per_env)  # the whole stream, wrapped
    for row in full["counter"]:
        np.testing.assert_array_equal(row, np.arange(137 - per_env, 137))


def test_capacity_not_divisible_by_n_envs():
    rb = SequenceReplay(capacity=10, n_envs=3)
    assert rb.capacity_per_env == 3
    for t in range(5):
        rb.add(vec_step(3, t))
    assert len(rb) == 9
    assert_windows_consecutive(rb.sample(8, 3))


def test_add_env_streams_advance_independently():
    rb = SequenceReplay(capacity=2 * 40, n_envs=2, seed=0)
    for t in range(30):
        rb.add_env(0, env_record(0, t))
    for t in range(10):
        rb.add_env(1, env_record(1, t))
    np.testing.assert_array_equal(rb.stream_lengths(), [30, 10])
    assert len(rb) == 40 and rb.num_added == 40
    b = rb.sample(128, 12)  # only stream 0 is long enough
    assert_windows_consecutive(b)
    assert (b["env_id"] == 0).all()
    # mix: vector adds plus an extra record for env 1 (an episode end)
    for t in range(10, 60):
        rb.add({k: np.stack([a, c]) for k, a, c in _pairs(env_record(0, t + 20), env_record(1, t))})
        if t % 5 == 0:
            rb.add_env(1, env_record(1, 1000 + t))  # breaks env 1's counter chain
    np.testing.assert_array_equal(rb.stream_lengths(), [40, 40])
    b = rb.sample(256, 4)
    on0 = b["env_id"][:, 0] == 0
    assert on0.any() and (~on0).any()
    np.testing.assert_array_equal(np.diff(b["counter"][on0], axis=1), 1)
    assert b["counter"][on0].min() >= 80 - 40  # env 0 wrapped: its oldest are gone


def _pairs(a: dict, c: dict):
    for k in a:
        yield k, a[k], c[k]


# --------------------------------------------------------------------------- flags


def test_is_first_forced_and_other_flags_preserved():
    rb = SequenceReplay(capacity=2 * 64, n_envs=2, seed=3)
    for t in range(100):
        rb.add(vec_step(2, t))
    b = rb.sample(400, 10)
    c = b["counter"]
    assert b["is_first"].dtype == np.bool_
    assert b["is_first"][:, 0].all()
    np.testing.assert_array_equal(b["is_first"][:, 1:], c[:, 1:] % 7 == 0)
    np.testing.assert_array_equal(b["is_last"], c % 7 == 6)
    np.testing.assert_array_equal(b["is_terminal"], c % 14 == 6)
    # the forcing happens on the copy only: storage still has is_first False mid-episode
    b2 = rb.sample(400, 10)
    np.testing.assert_array_equal(b2["is_first"][:, 1:], b2["counter"][:, 1:] % 7 == 0)
    b["obs"][:] = -1  # samples are fresh arrays
    assert (rb.sample(8, 2)["obs"] >= 0).all()


def test_no_is_first_key_is_fine():
    rb = SequenceReplay(capacity=20, n_envs=1)
    for t in range(10):
        rb.add({"counter": np.array([t])})
    assert set(rb.sample(4, 5)) == {"counter"}


# --------------------------------------------------------------------------- distribution


def test_sampling_uniform_over_valid_windows():
    rb = SequenceReplay(capacity=2 * 40, n_envs=2, seed=123)
    for t in range(40):
        rb.add_env(0, env_record(0, t))
    for t in range(20):
        rb.add_env(1, env_record(1, t))
    T = 10
    n_windows = (40 - T + 1) + (20 - T + 1)  # 31 + 11
    per_window = 200
    b = rb.sample(n_windows * per_window, T)
    assert_windows_consecutive(b)
    key = b["env_id"][:, 0] * 1000 + b["counter"][:, 0]
    valid = {e * 1000 + s for e, n in ((0, 40), (1, 20)) for s in range(n - T + 1)}
    counts = collections.Counter(key.tolist())
    assert set(counts) == valid  # every valid window appears, nothing else
    obs = np.array([counts[k] for k in sorted(valid)], dtype=np.float64)
    chi2 = ((obs - per_window) ** 2 / per_window).sum()
    dof = n_windows - 1
    assert chi2 < dof + 5 * np.sqrt(2 * dof), chi2
    frac0 = (b["env_id"][:, 0] == 0).mean()
    assert abs(frac0 - 31 / 42) < 0.03  # longer stream sampled proportionally more


# --------------------------------------------------------------------------- determinism / state


def _filled(seed: int, steps: int = 60, n_envs: int = 3) -> SequenceReplay:
    rb = SequenceReplay(capacity=n_envs * 32, n_envs=n_envs, seed=seed)
    for t in range(steps):
        rb.add(vec_step(n_envs, t))
        if t % 9 == 0:
            rb.add_env(t % n_envs, env_record(t % n_envs, 500 + t))
    return rb


def _assert_batches_equal(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert a[k].dtype == b[k].dtype
        np.testing.assert_array_equal(a[k], b[k])


def test_deterministic_under_seed():
    a, b, c = _filled(7), _filled(7), _filled(8)
    for _ in range(3):
        _assert_batches_equal(a.sample(16, 8), b.sample(16, 8))
    assert not np.array_equal(_filled(7).sample(16, 8)["counter"], c.sample(16, 8)["counter"])


def test_external_rng_leaves_the_buffers_own_draws_unchanged():
    a, b = _filled(7), _filled(7)
    side = a.sample(16, 8, rng=np.random.default_rng(3))
    _assert_batches_equal(side, b.sample(16, 8, rng=np.random.default_rng(3)))
    for _ in range(2):  # a's own stream continues as if the side draw never happened
        _assert_batches_equal(a.sample(16, 8), b.sample(16, 8))


def test_state_dict_round_trip_same_next_batches():
    rb = _filled(5)
    rb.sample(4, 8)
    sd = rb.state_dict()
    for k, v in sd.items():
        assert isinstance(v, np.ndarray | int | str | dict), (k, type(v))
    assert all(isinstance(v, np.ndarray) for v in sd["data"].values())
    restored = SequenceReplay.from_state_dict(sd)
    assert len(restored) == len(rb) and restored.num_added == rb.num_added
    for _ in range(3):
        _assert_batches_equal(rb.sample(16, 8), restored.sample(16, 8))
    # both keep going identically after more adds
    for t in range(60, 75):
        rb.add(vec_step(3, t))
        restored.add(vec_step(3, t))
    _assert_batches_equal(rb.sample(32, 12), restored.sample(32, 12))
    # the state dict is a snapshot, and load_state_dict restores in place
    other = SequenceReplay(capacity=3 * 32, n_envs=3, seed=99)
    other.load_state_dict(sd)
    again = SequenceReplay.from_state_dict(sd)
    _assert_batches_equal(other.sample(16, 8), again.sample(16, 8))
    with pytest.raises(ValueError, match="capacity"):
        SequenceReplay(capacity=64, n_envs=2).load_state_dict(sd)


def test_save_load_file_round_trip(tmp_path):
    rb = SequenceReplay(capacity=2 * 16, n_envs=2, seed=11)
    for t in range(25):
        step = vec_step(2, t)
        step["image"] = np.full((2, 4, 4, 3), t % 256, dtype=np.uint8)
        rb.add(step)
    path = tmp_path / "replay.npz"
    rb.save(path)
    rb.save(path)  # overwriting works
    loaded = SequenceReplay.load(path)
    assert loaded.keys == rb.keys
    assert loaded.nbytes == rb.nbytes and len(loaded) == len(rb)
    for _ in range(3):
        a, b = rb.sample(8, 6), loaded.sample(8, 6)
        _assert_batches_equal(a, b)
    assert b["image"].dtype == np.uint8 and b["is_last"].dtype == np.bool_
    assert sorted(os.listdir(tmp_path)) == ["replay.npz"]  # no temp files left
    # exact path is used (no ".npz" appended), and an empty buffer round-trips too
    empty_path = tmp_path / "empty.bin"
    SequenceReplay(capacity=8, n_envs=2, seed=4).save(str(empty_path))
    empty = SequenceReplay.load(str(empty_path))
    assert len(empty) == 0 and not empty.can_sample(1)
    empty.add(vec_step(2, 0))
    assert len(empty) == 2


def test_load_corrupt_or_foreign_file_raises_clear_error(tmp_path):
    rb = _filled(1)
    good = tmp_path / "good.npz"
    rb.save(good)
    raw = good.read_bytes()

    truncated = tmp_path / "truncated.npz"
    truncated.write_bytes(raw[: len(raw) // 2])
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"this is not a zip file at all" * 10)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, a=np.arange(3))
    npy = tmp_path / "plain.npy"
    np.save(npy, np.arange(3))
    flipped = tmp_path / "flipped.npz"
    bad = bytearray(raw)
    mid = len(bad) // 3
    bad[mid : mid + 64] = bytes(64)
    flipped.write_bytes(bytes(bad))

    for p in (truncated, garbage, foreign, npy, flipped):
        with pytest.raises(ValueError, match="cannot load SequenceReplay") as info:
            SequenceReplay.load(p)
        assert str(p) in str(info.value)
    with pytest.raises(FileNotFoundError, match="missing.npz"):
        SequenceReplay.load(tmp_path / "missing.npz")


def test_atomic_save_keeps_previous_file_when_write_fails(tmp_path, monkeypatch):
    rb = _filled(2)
    path = tmp_path / "replay.npz"
    rb.save(path)
    before = path.read_bytes()
    expected = SequenceReplay.load(path).sample(16, 8)
    for t in range(60, 70):
        rb.add(vec_step(3, t))

    def failing_savez(file, *args, **kwargs):
        file.write(b"PK\x03\x04 partial archive")  # a write that dies midway
        raise OSError("disk full (simulated)")

    monkeypatch.setattr(np, "savez", failing_savez)
    with pytest.raises(OSError, match="disk full"):
        rb.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["replay.npz"]  # temp file cleaned up
    _assert_batches_equal(SequenceReplay.load(path).sample(16, 8), expected)


# --------------------------------------------------------------------------- dtypes / errors


def test_dtypes_preserved():
    rb = SequenceReplay(capacity=20, n_envs=2)
    for t in range(6):
        rb.add(
            {
                "image": np.full((2, 8, 8, 3), 200 + t, dtype=np.uint8),
                "vec": np.zeros((2, 4), dtype=np.float16),
                "is_first": np.array([t == 0, t == 0]),
                "action": np.array([1, 2], dtype=np.int64),
            }
        )
    assert rb.bytes_per_step() == 8 * 8 * 3 + 4 * 2 + 1 + 8
    assert rb.nbytes == 20 * rb.bytes_per_step()
    b = rb.sample(5, 3)
    assert b["image"].dtype == np.uint8 and b["image"].shape == (5, 3, 8, 8, 3)
    assert b["vec"].dtype == np.float16
    assert b["is_first"].dtype == np.bool_
    assert b["action"].dtype == np.int64
    assert b["image"].min() >= 200


def test_bad_inputs_raise_clear_errors():
    for kwargs, match in (
        ({"capacity": 0, "n_envs": 1}, "capacity"),
        ({"capacity": 2, "n_envs": 3}, "capacity // n_envs"),
        ({"capacity": 10, "n_envs": 0}, "n_envs"),
        ({"capacity": 10.0, "n_envs": 1}, "capacity must be an int"),
        ({"capacity": 10, "n_envs": True}, "n_envs must be an int"),
        ({"capacity": 10, "n_envs": 1, "seed": -1}, "seed"),
    ):
        with pytest.raises(ValueError, match=match):
            SequenceReplay(**kwargs)

    rb = SequenceReplay(capacity=3 * 10, n_envs=3)
    with pytest.raises(ValueError, match="not enough data"):
        rb.sample(2, 4)
    with pytest.raises(ValueError, match="leading dim n_envs=3"):
        rb.add({"obs": np.zeros((2, 3))})
    rb.add(vec_step(3, 0))

    with pytest.raises(ValueError, match=r"missing \['reward'\]"):
        step = vec_step(3, 1)
        del step["reward"]
        rb.add(step)
    with pytest.raises(ValueError, match=r"extra \['bonus'\]"):
        rb.add({**vec_step(3, 1), "bonus": np.zeros(3)})
    with pytest.raises(ValueError, match=r"'obs': expected shape \(3, 3\), got \(3, 4\)"):
        rb.add(vec_step(3, 1, obs_shape=(4,)))
    with pytest.raises(ValueError, match=r"'obs': expected shape \(3, 3\), got \(2, 3\)"):
        rb.add({k: v[:2] for k, v in vec_step(3, 1).items()})
    with pytest.raises(ValueError, match=r"'counter': expected dtype int64, got float64"):
        rb.add({**vec_step(3, 1), "counter": np.zeros(3)})
    with pytest.raises(ValueError, match=r"'obs': expected shape \(3,\), got \(3, 3\)"):
        rb.add_env(0, {k: v for k, v in vec_step(3, 1).items()})
    with pytest.raises(ValueError, match="env_index must be < n_envs=3"):
        rb.add_env(3, env_record(0, 1))
    with pytest.raises(ValueError, match="mapping"):
        rb.add([1, 2, 3])  # type: ignore[arg-type]
    # failed adds wrote nothing
    assert len(rb) == 3 and rb.num_added == 3

    with pytest.raises(ValueError, match="not enough data.*longest stream holds 1"):
        rb.sample(2, 4)
    assert not rb.can_sample(2) and rb.can_sample(1)
    with pytest.raises(ValueError, match="exceeds the per-env stream capacity"):
        rb.sample(2, 11)
    with pytest.raises(ValueError, match="batch_size"):
        rb.sample(0, 1)
    with pytest.raises(ValueError, match="batch_length"):
        rb.sample(1, 0)
    with pytest.raises(ValueError, match="bytes_per_step"):
        SequenceReplay(capacity=4, n_envs=1).bytes_per_step()
    with pytest.raises(ValueError, match="unsupported dtype"):
        SequenceReplay(capacity=4, n_envs=1).add({"x": np.array([object()])})


def test_bytes_per_step_from_example_before_adding():
    rb = SequenceReplay(capacity=100, n_envs=2)
    example = env_record(0, 0)
    assert rb.nbytes == 0
    per_step = rb.bytes_per_step(example)
    rb.add_env(1, example)
    assert rb.bytes_per_step() == per_step
    assert rb.nbytes == 100 * per_step


# --------------------------------------------------------------------------- model-based check


@settings(max_examples=40, deadline=None)
@given(
    n_envs=st.integers(1, 3),
    per_env=st.integers(1, 9),
    ops=st.lists(st.integers(-1, 2), min_size=1, max_size=60),
    batch_length=st.integers(1, 9),
)
def test_matches_reference_deques(n_envs, per_env, ops, batch_length):
    """Random add/add_env sequences behave like one bounded deque per env."""
    rb = SequenceReplay(capacity=n_envs * per_env, n_envs=n_envs, seed=0)
    ref = [collections.deque(maxlen=per_env) for _ in range(n_envs)]
    serial = 0
    for op in ops:
        if op < 0 or op >= n_envs:  # a vector step for all envs
            ids = np.arange(serial, serial + n_envs)
            rb.add({"id": ids, "env": np.arange(n_envs)})
            for e in range(n_envs):
                ref[e].append(int(ids[e]))
            serial += n_envs
        else:
            rb.add_env(op, {"id": np.int64(serial), "env": np.int64(op)})
            ref[op].append(serial)
            serial += 1
    assert len(rb) == sum(len(d) for d in ref)
    assert rb.num_added == serial
    np.testing.assert_array_equal(rb.stream_lengths(), [len(d) for d in ref])
    assert rb.can_sample(batch_length) == any(len(d) >= batch_length for d in ref)
    if batch_length > per_env or not rb.can_sample(batch_length):
        with pytest.raises(ValueError):
            rb.sample(4, batch_length)
        return
    b = rb.sample(32, batch_length)
    windows = {
        (e, tuple(list(d)[s : s + batch_length]))
        for e, d in enumerate(ref)
        for s in range(len(d) - batch_length + 1)
    }
    for env_row, id_row in zip(b["env"], b["id"]):
        assert (env_row == env_row[0]).all()
        assert (int(env_row[0]), tuple(id_row.tolist())) in windows
