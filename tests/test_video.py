"""Evaluation videos (issue 32, item 2): a tiny run records MP4s, read back frame by frame;
every bundled env renders an RGB frame; bad requests. The CLI's ``--video`` is tested with
its train and eval commands (tests/test_cli.py)."""

from __future__ import annotations

import pathlib

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("moviepy")
imageio = pytest.importorskip("imageio")

from r2i_agent import R2I  # noqa: E402
from r2i_agent.envs import bundled_ids  # noqa: E402

TINY = {"batch_size": 2, "batch_length": 8, "learning_starts": 16, "train_ratio": 16}


@pytest.fixture(scope="module")
def model() -> R2I:
    model = R2I("MemoryLength-10", preset="cpu", seed=0, **TINY)
    return model  # untrained: what is recorded is the play loop, not what it learned


def _frames(path: pathlib.Path) -> tuple[int, tuple[int, ...]]:
    reader = imageio.get_reader(path)
    try:
        return reader.count_frames(), reader.get_data(0).shape
    finally:
        reader.close()


def test_record_video_writes_one_mp4_per_episode_with_every_frame(
    model: R2I, tmp_path: pathlib.Path
) -> None:
    files = model.record_video(tmp_path / "videos", episodes=2, seed=3)
    assert files == [tmp_path / "videos" / f"r2i-episode-{i}.mp4" for i in range(2)]
    env = gym.make("r2i/MemoryLength-10-v0", render_mode="rgb_array")
    env.reset(seed=3)
    frame = env.render()
    length = env.spec.max_episode_steps or 11  # MemoryLength-10: 11 steps, then the answer
    for path in files:
        count, shape = _frames(path)
        assert count == length + 1  # the reset frame, then one per step
        assert shape == frame.shape  # the env's own frame size


def test_a_video_request_that_cannot_be_met_names_the_problem(model: R2I) -> None:
    with pytest.raises(ValueError, match="episodes must be at least 1"):
        model.record_video("unused", episodes=0)
    with pytest.raises(ValueError, match="not a bundled|Unknown|unknown"):
        model.record_video("unused", env_id="NoSuchEnv-v9")


@pytest.mark.parametrize("env_id", [i for i in bundled_ids() if i.endswith("Easy-v0")
                                    or i.endswith("-10-v0")])  # fmt: skip
def test_bundled_envs_render_rgb_frames(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert isinstance(frame, np.ndarray) and frame.dtype == np.uint8
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.shape[0] >= 8
