"""Tests for SequenceReplay(directory=...): the on-disk FIFO of r2i_agent.replay_disk."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from r2i_agent.replay import SequenceReplay
from r2i_agent.replay_disk import ReplayDirectoryLocked
from tests.test_replay import assert_windows_consecutive, vec_step

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _image_step(n_envs: int, t: int) -> dict[str, np.ndarray]:
    step = vec_step(n_envs, t)
    step["image"] = (np.arange(n_envs * 4 * 4 * 3).reshape(n_envs, 4, 4, 3) + t).astype(np.uint8)
    return step


def _feed(replays: list[SequenceReplay], steps: int, n_envs: int, seed: int) -> None:
    """The same vector adds, plus extra single-env records at random moments, into each."""
    rng = np.random.default_rng(seed)
    for t in range(steps):
        step = _image_step(n_envs, t)
        for rb in replays:
            rb.add(step)
        if rng.random() < 0.3:
            env = int(rng.integers(n_envs))
            extra = {k: v[env] for k, v in _image_step(n_envs, 10_000 + t).items()}
            for rb in replays:
                rb.add_env(env, extra)


def _assert_same(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> None:
    assert a.keys() == b.keys()
    for key in a:
        assert a[key].dtype == b[key].dtype, key
        np.testing.assert_array_equal(a[key], b[key], err_msg=key)


@pytest.mark.parametrize(
    ("capacity", "n_envs", "chunk_size", "steps"),
    [(30, 2, 4, 47), (3 * 50, 3, 7, 140), (64, 1, 64, 300), (40, 4, 3, 9), (26, 2, 5, 200)],
)
def test_disk_samples_equal_ram_across_chunk_borders_and_the_wrap(
    tmp_path, capacity, n_envs, chunk_size, steps
):
    ram = SequenceReplay(capacity, n_envs, seed=5)
    disk = SequenceReplay(capacity, n_envs, seed=5, directory=tmp_path, chunk_size=chunk_size)
    _feed([ram, disk], steps, n_envs, seed=1)
    assert len(disk) == len(ram) and disk.num_added == ram.num_added
    assert disk.nbytes == ram.nbytes and disk.layout() == ram.layout()
    np.testing.assert_array_equal(disk.stream_lengths(), ram.stream_lengths())
    per_env = capacity // n_envs
    for length in sorted({1, chunk_size + 1, per_env // 2 + 1, per_env}):
        if ram.can_sample(length):
            for _ in range(3):
                _assert_same(ram.sample(64, length), disk.sample(64, length))
    # a clean close and reopen continues with the same windows and the same adds
    disk.close()
    again = SequenceReplay.open(tmp_path)
    assert again.capacity == capacity and again.n_envs == n_envs
    _assert_same(ram.sample(32, 2), again.sample(32, 2))
    _feed([ram, again], 13, n_envs, seed=2)
    _assert_same(ram.sample(64, min(per_env, 5)), again.sample(64, min(per_env, 5)))
    again.close()


def test_disk_windows_are_consecutive_after_many_wraps(tmp_path):
    rb = SequenceReplay(3 * 20, 3, seed=0, directory=tmp_path, chunk_size=6)
    for t in range(137):
        rb.add(vec_step(3, t))
    b = rb.sample(256, 20)  # whole streams, wrapped and cut in four chunks
    assert_windows_consecutive(b)
    assert b["counter"].min() == 137 - 20 and b["counter"].max() == 136
    rb.close()


def test_memory_stays_on_disk_and_files_are_npy(tmp_path):
    rb = SequenceReplay(2 * 100, 2, directory=tmp_path / "r", chunk_size=32)
    for t in range(150):
        rb.add(_image_step(2, t))
    assert not hasattr(rb, "_data") or not rb._data  # nothing held in RAM
    chunks = sorted((tmp_path / "r" / "chunks").iterdir())
    assert len(chunks) == len(rb.keys) * 4  # ceil(100 / 32) chunks per key
    rb.flush()
    image_key = rb.keys.index("image")
    first = np.load(tmp_path / "r" / "chunks" / f"k{image_key:02d}_c00000.npy")
    assert first.shape == (2, 32, 4, 4, 3) and first.dtype == np.uint8
    np.testing.assert_array_equal(first[1, 5], _image_step(2, 105)["image"][1])  # wrapped slot
    rb.close()


def test_directory_lock_refuses_a_second_writer(tmp_path):
    rb = SequenceReplay(20, 1, directory=tmp_path)
    rb.add({"x": np.zeros((1, 2))})
    with pytest.raises(ReplayDirectoryLocked, match="in use by another run.*pid"):
        SequenceReplay(20, 1, directory=tmp_path)
    # another process is refused too
    code = (
        "import sys; from r2i_agent.replay import SequenceReplay\n"
        "try:\n    SequenceReplay(20, 1, directory=sys.argv[1])\n"
        "except RuntimeError as e:\n    print(type(e).__name__); sys.exit(3)\n"
    )
    out = subprocess.run([sys.executable, "-c", code, str(tmp_path)], capture_output=True,
                         text=True, cwd=ROOT)  # fmt: skip
    assert out.returncode == 3 and "ReplayDirectoryLocked" in out.stdout, out.stderr
    rb.close()
    rb.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        rb.add({"x": np.zeros((1, 2))})
    with SequenceReplay(20, 1, directory=tmp_path) as reopened:  # free again
        assert len(reopened) == 1


def test_resume_refuses_another_capacity_or_a_foreign_directory(tmp_path):
    SequenceReplay(20, 2, directory=tmp_path / "a").close()
    with pytest.raises(ValueError, match="capacity=20, n_envs=2.*same buffer_size"):
        SequenceReplay(40, 2, directory=tmp_path / "a")
    with pytest.raises(ValueError, match="chunk_size"):
        SequenceReplay(20, 2, directory=tmp_path / "a", chunk_size=3)
    (tmp_path / "b").mkdir()
    (tmp_path / "b" / "meta.json").write_text(json.dumps({"format": "something else"}))
    with pytest.raises(ValueError, match="holds no SequenceReplay"):
        SequenceReplay(20, 2, directory=tmp_path / "b")
    with pytest.raises(FileNotFoundError, match="no replay in"):
        SequenceReplay.open(tmp_path / "c")
    with SequenceReplay(20, 2, directory=tmp_path / "a") as rb:
        rb.add(vec_step(2, 0))
        with pytest.raises(ValueError, match="persistent copy.*flush"):
            rb.state_dict()
        with pytest.raises(ValueError, match="persistent copy"):
            rb.save(tmp_path / "x.npz")


_WRITER = textwrap.dedent(
    """
    import sys, time
    import numpy as np
    from r2i_agent.replay import SequenceReplay
    from tests.test_replay import vec_step

    directory, stop_at = sys.argv[1], int(sys.argv[2])
    rb = SequenceReplay(2 * 40, 2, seed=0, directory=directory, chunk_size=8)
    t = 0
    while stop_at < 0 or t < stop_at:
        rb.add(vec_step(2, t))
        t += 1
    print("written", t, flush=True)
    time.sleep(600)
    """
)


def _writer(directory: pathlib.Path, stop_at: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", _WRITER, str(directory), str(stop_at)],
                            cwd=ROOT, stdout=subprocess.PIPE, text=True)  # fmt: skip


@pytest.mark.parametrize("stop_at", [29, 93])  # before and after the streams wrap (40 slots)
def test_sigkill_loses_at_most_the_last_chunk(tmp_path, stop_at):
    proc = _writer(tmp_path, stop_at)
    try:
        assert proc.stdout.readline().split() == ["written", str(stop_at)]
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        proc.kill()
    rb = SequenceReplay.open(tmp_path)  # the dead writer's lock is gone
    kept = stop_at // 8 * 8  # the meta written at the last chunk border
    newest = kept - 1
    lengths = rb.stream_lengths()
    assert (lengths >= min(kept, 40) - 8).all() and (lengths <= 40).all()
    b = rb.sample(400, int(lengths.min()))
    assert_windows_consecutive(b)
    assert b["counter"].max() == newest
    assert b["counter"].min() == newest - lengths.min() + 1
    rb.close()


def test_sigkill_at_a_random_moment_leaves_a_consistent_replay(tmp_path):
    proc = _writer(tmp_path, -1)
    try:
        deadline = time.time() + 60
        while time.time() < deadline:  # kill once it has written past a few wraps
            meta = tmp_path / "meta.json"
            if meta.exists() and json.loads(meta.read_text())["num_added"] > 1000:
                break
            time.sleep(0.05)
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        proc.kill()
    rb = SequenceReplay.open(tmp_path)
    assert (rb.stream_lengths() >= 40 - 8).all()
    assert_windows_consecutive(rb.sample(500, int(rb.stream_lengths().min())))
    np.testing.assert_array_equal(rb.sample(4, 1)["env_id"][:, 0] < 2, True)
    rb.add(vec_step(2, 10**6))  # and it goes on
    rb.close()


def test_disk_replay_benchmark_quick(tmp_path):
    # in a fresh interpreter: the peak RSS it reports is its process's peak (VmHWM), which
    # inside pytest would count every earlier test's memory
    cmd = [sys.executable, "-m", "benchmarks.disk_replay", "--quick",
           "--out", str(tmp_path), "--steps", "600", "--seconds", "0.2"]  # fmt: skip
    subprocess.run(cmd, check=True, timeout=600, cwd=ROOT)
    result = json.loads((tmp_path / "disk_replay.json").read_text())
    assert (tmp_path / "disk_replay.png").exists()
    assert result["verdict"]["disk_within_1.1x_raw"] and result["verdict"]["peak_rss_under_2GB"]
    assert result["disk_sample"]["windows_per_s"] > 0 and result["ram_sample"]["batches"] > 0
    assert sorted(os.listdir(tmp_path)) == ["disk_replay.json", "disk_replay.png"]


# --------------------------------------------------------------------------- the R2I face

TINY = dict(
    units=16, encoder_units=16, head_units=16, actor_units=16, state_size=8, n_layers=1, deter=16
)


def test_r2i_replay_dir_is_resumed_by_load(tmp_path):
    import jax
    from stable_baselines3.common.env_util import make_vec_env

    from r2i_agent import R2I

    kw = dict(preset="cpu", seed=0, batch_size=4, batch_length=16, train_ratio=16,
              learning_starts=128, **TINY)  # fmt: skip
    model = R2I("MemoryLength-10", replay_dir=tmp_path / "replay", **kw)
    assert model.replay_buffer.directory == str(tmp_path / "replay")
    model.learn(200)
    stored = len(model.replay_buffer)
    assert stored >= 200 and model.train_state.updates > 0
    model.save(tmp_path / "model")  # flushes the replay: the folder matches the model
    expected = model.replay_buffer.sample(8, 16, rng=np.random.default_rng(0))
    with pytest.warns(UserWarning, match="lives on disk"):
        model.save_replay_buffer(tmp_path / "copy")
    assert not (tmp_path / "copy.pkl").exists()
    env = make_vec_env("r2i/MemoryLength-10-v0", n_envs=1)
    with pytest.raises(ReplayDirectoryLocked, match="in use"):
        R2I.load(tmp_path / "model", env=env, replay_dir=tmp_path / "replay")
    model.replay_buffer.close()
    loaded = R2I.load(tmp_path / "model", env=env, replay_dir=tmp_path / "replay")
    replay = loaded.replay_buffer
    assert len(replay) == stored and loaded.learner.replay_records_loaded == stored
    assert not loaded.learner.prefilling
    _assert_same(expected, replay.sample(8, 16, rng=np.random.default_rng(0)))
    snapshot = loaded.train_state  # a copy: the train steps below donate the live state
    before = jax.tree.map(np.array, snapshot)
    loaded.learn(50, reset_num_timesteps=False)
    assert len(replay) > stored and loaded.train_state.updates > snapshot.updates
    jax.tree.map(np.testing.assert_array_equal, jax.tree.map(np.asarray, snapshot), before)
    replay.close()


def test_a_replay_too_big_for_memory_warns(monkeypatch):
    from r2i_agent import build

    monkeypatch.setattr(build, "_available_memory", lambda: 2**30)
    with pytest.warns(UserWarning, match=r"needs 11\.5 GiB.*replay_dir=PATH"):
        assert build.warn_if_replay_too_big(1_000_000, 12_345)
    assert not build.warn_if_replay_too_big(1000, 12_345)
