"""The image path end to end on Memory Maze 9x9 (issue 5 item 2).

``R2I("MemoryMaze-9x9", preset="cpu")`` with a tiny batch learns a few hundred env steps
(CNN encoder and decoder, Discrete(6) actions), then ``predict`` on a frame and a
``save``/``load`` round trip must give the same deterministic actions, and the replay must hold
the frames as uint8. Without a preset, the image env picks the paper's ``medium-memory``.
"""

import numpy as np
import pytest
from gymnasium import spaces

from r2i_agent import R2I
from r2i_agent.algorithm import default_preset

pytest.importorskip("dm_control")
if __import__("importlib.util").util.find_spec("memory_maze") is None:
    pytest.skip("memory-maze is not installed", allow_module_level=True)

STEPS = 208  # learning_starts=96 random steps, then 112 policy steps with training
# SB3 may hand the model channel-first frames (VecTransposeImage); either layout is an image.
IMAGE_SHAPES = ((64, 64, 3), (3, 64, 64))


@pytest.fixture(scope="module")
def trained(smoke_kwargs):
    model = R2I("MemoryMaze-9x9", **{**smoke_kwargs, "learning_starts": 96})
    model.learn(STEPS)
    yield model
    model.env.close()


def test_learns_on_images(trained):
    model = trained
    assert model.preset == "cpu"
    assert model.num_timesteps >= STEPS
    assert isinstance(model.action_space, spaces.Discrete) and model.action_space.n == 6
    space = model.observation_space
    assert space.shape in IMAGE_SHAPES and space.dtype == np.uint8
    # The image path: the world model has a CNN encoder and a transposed-CNN decoder.
    names = " ".join(name for name, _ in model.world_model.state_dict().items()).lower()
    assert "conv" in names, names[:500]


def test_replay_stores_uint8_frames(trained):
    replay = trained.replay_buffer
    assert replay is not None and len(replay) >= STEPS
    frames = replay.sample(2, 16)["obs"]
    assert frames.dtype == np.uint8 and frames.shape == (2, 16, *trained.observation_space.shape)
    assert frames.max() > 0  # real rendered frames, not zeros
    per_step = replay.bytes_per_step()
    assert per_step >= 64 * 64 * 3  # the frame itself, one byte a pixel
    assert per_step < 2 * 64 * 64 * 3  # ... and not stored as float


def test_predict_and_save_load_round_trip(trained, tmp_path):
    model = trained
    frames = np.stack([model.observation_space.sample() for _ in range(3)])
    frames[0] = model.replay_buffer.sample(1, 1)["obs"][0, 0]
    action, state = model.predict(frames[0], deterministic=True)
    assert model.action_space.contains(int(action))
    batch, _ = model.predict(frames, deterministic=True)
    assert batch.shape == (3,)
    path = tmp_path / "maze_model"
    model.save(path)
    loaded = R2I.load(path)
    assert loaded.preset == "cpu"
    again, _ = loaded.predict(frames[0], deterministic=True)
    assert int(again) == int(action)
    batch_again, _ = loaded.predict(frames, deterministic=True)
    np.testing.assert_array_equal(batch_again, batch)
    # With the returned recurrent state too: the next step agrees.
    next_a, _ = model.predict(frames[1], state=state, deterministic=True)
    _, loaded_state = loaded.predict(frames[0], deterministic=True)
    next_b, _ = loaded.predict(frames[1], state=loaded_state, deterministic=True)
    assert int(next_a) == int(next_b)


def test_default_preset_for_memory_maze():
    import gymnasium as gym

    from r2i_agent.envs.registration import resolve_env_id

    env = gym.make(resolve_env_id("MemoryMaze-9x9"))
    try:
        assert default_preset(env.observation_space, env.action_space) == "medium-memory"
    finally:
        env.close()
    unbuilt = R2I("MemoryMaze-9x9", _init_setup_model=False)
    try:
        assert unbuilt.preset == "medium-memory"
        assert unbuilt._config_data["world_model"]["cnn_depth"] > 16
    finally:
        unbuilt.env.close()
