"""Atari through ale-py with DreamerV3's preprocessing: wrapper, registration, R2I smoke."""

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

pytest.importorskip("ale_py")

from r2i_agent.wrappers.atari import (  # noqa: E402
    ATARI_100K,
    DreamerAtari,
    atari_id,
    resize_area,
    to_grayscale,
)


class _Frames(gym.Env):
    """210x160 RGB frames whose value is the step count; reward 1 per step; ends at ``end_at``."""

    observation_space = spaces.Box(0, 255, (210, 160, 3), np.uint8)
    action_space = spaces.Discrete(3)

    def __init__(self, end_at=10, truncate=False):
        self.end_at, self.truncate, self.t = end_at, truncate, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros((210, 160, 3), np.uint8), {}

    def step(self, action):
        self.t += 1
        end = self.t >= self.end_at
        frame = np.full((210, 160, 3), 10 * self.t if self.t % 2 else 0, np.uint8)
        return frame, 1.0, end and not self.truncate, end and self.truncate, {}


def test_repeat_maxpool_resize():
    env = DreamerAtari(_Frames(), repeat=4)
    assert env.observation_space == spaces.Box(0, 255, (64, 64, 3), np.uint8)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (64, 64, 3) and obs.dtype == np.uint8
    obs, reward, terminated, truncated, _ = env.step(0)
    assert reward == 4.0 and not (terminated or truncated)
    assert np.all(obs == 30)  # max over frames 3 (value 30) and 4 (value 0)


@pytest.mark.parametrize("truncate", [False, True])
def test_repeat_stops_at_episode_end(truncate):
    env = DreamerAtari(_Frames(end_at=6, truncate=truncate), repeat=4)
    env.reset(seed=0)
    env.step(0)
    _, reward, terminated, truncated, _ = env.step(0)
    assert reward == 2.0 and (terminated, truncated) == (not truncate, truncate)


def test_grayscale_keeps_channel():
    env = DreamerAtari(_Frames(), grayscale=True)
    assert env.observation_space.shape == (64, 64, 1)
    assert env.reset(seed=0)[0].shape == (64, 64, 1)
    white = np.full((4, 4, 3), 255, np.uint8)
    assert np.all(to_grayscale(white) == 255)
    assert resize_area(np.zeros((210, 160, 3), np.uint8), (64, 64)).shape == (64, 64, 3)


def test_registration_lazy_and_ids():
    import subprocess
    import sys

    import r2i_agent  # noqa: F401

    assert all(f"r2i/atari-{g}-v0" in gym.registry for g in ATARI_100K)
    assert atari_id("ALE/Pong-v5") == atari_id("Pong") == "r2i/atari-Pong-v0"
    assert atari_id("Tetris") in gym.registry
    code = "import sys, r2i_agent; print('ale_py' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_pong_env_and_sticky_default():
    env = gym.make("r2i/atari-Pong-v0")
    assert env.observation_space == spaces.Box(0, 255, (64, 64, 3), np.uint8)
    assert env.action_space == spaces.Discrete(6)
    ale_env = env.unwrapped
    assert ale_env._frameskip == 1
    assert ale_env.ale.getFloat("repeat_action_probability") == pytest.approx(0.25)
    obs, _ = env.reset(seed=0)
    assert obs.dtype == np.uint8 and obs.shape == (64, 64, 3)
    gray = gym.make("r2i/atari-Pong-v0", grayscale=True, noops=5)
    assert gray.reset(seed=0)[0].shape == (64, 64, 1)


def test_env_checkers():
    from gymnasium.utils.env_checker import check_env as gym_check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make("r2i/atari-Breakout-v0")
    gym_check_env(env.unwrapped, skip_render_check=True)
    sb3_check_env(env, warn=False)


def test_r2i_smoke_on_pong(smoke_kwargs):
    from r2i_agent import R2I
    from r2i_agent.algorithm import CnnPolicy

    # ale-py's own id is routed through DreamerV3's preprocessing (r2i/atari-Pong-v0).
    model = R2I("ALE/Pong-v5", **smoke_kwargs)
    assert model.policy_class is CnnPolicy
    assert model.observation_space.shape in ((64, 64, 3), (3, 64, 64))
    model.learn(160)
    assert model.num_timesteps >= 160
