"""DMC through shimmy: wrappers, registration, env checkers and R2I end to end."""

import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env

pytest.importorskip("shimmy")
pytest.importorskip("dm_control")

from r2i_agent.wrappers.dmc import (  # noqa: E402
    ActionRepeat,
    FlattenDictObservation,
    dmc_ids,
    make_dmc,
)


class _Counter(gym.Env):
    """Reward 1 per step; terminates or truncates at a chosen step."""

    observation_space = spaces.Box(-1, 1, (1,), np.float32)
    action_space = spaces.Box(-1, 1, (1,), np.float32)

    def __init__(self, end_at=5, truncate=False):
        self.end_at, self.truncate, self.t = end_at, truncate, 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.t = 0
        return np.zeros(1, np.float32), {}

    def step(self, action):
        self.t += 1
        end = self.t >= self.end_at
        return np.zeros(1, np.float32), 1.0, end and not self.truncate, end and self.truncate, {}


@pytest.mark.parametrize("truncate", [False, True])
def test_action_repeat_sums_and_stops_at_episode_end(truncate):
    env = ActionRepeat(_Counter(end_at=5, truncate=truncate), repeat=2)
    env.reset(seed=0)
    assert env.step(env.action_space.sample())[1:4] == (2.0, False, False)
    assert env.step(env.action_space.sample())[1:4] == (2.0, False, False)
    _, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert reward == 1.0 and info["action_repeat_steps"] == 1
    assert (terminated, truncated) == (not truncate, truncate)


def test_action_repeat_rejects_bad_repeat():
    with pytest.raises(ValueError):
        ActionRepeat(_Counter(), repeat=0)


def test_registration_is_lazy_and_complete():
    import r2i_agent  # noqa: F401

    for env_id in [*dmc_ids(), "dm_control/cartpole-swingup-v0"]:
        assert env_id in gym.registry
    assert "r2i/dmc-cartpole-swingup-pixels-v0" in dmc_ids()


def test_import_does_not_load_mujoco():
    import subprocess

    code = "import sys, r2i_agent; print('mujoco' in sys.modules or 'shimmy' in sys.modules)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"


def test_proprio_env_spaces_seed_and_truncation():
    env = gym.make("r2i/dmc-cartpole-swingup-v0")
    assert env.observation_space == spaces.Box(-np.inf, np.inf, (5,), np.float32)
    assert isinstance(env.action_space, spaces.Box) and env.action_space.shape == (1,)
    obs, _ = env.reset(seed=3)
    again, _ = gym.make("r2i/dmc-cartpole-swingup-v0").reset(seed=3)
    np.testing.assert_array_equal(obs, again)
    assert obs.dtype == np.float32
    steps, truncated, terminated = 0, False, False
    while not (truncated or terminated):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
    assert (steps, terminated, truncated) == (500, False, True)  # 1000 control steps / 2
    env.close()


def test_walker_flattens_scalar_entries_and_dict_option():
    env = make_dmc("walker", "walk")
    assert env.observation_space.shape == (24,)  # orientations 14 + height 1 + velocity 9
    assert env.reset(seed=0)[0].shape == (24,)
    kept = make_dmc("walker", "walk", flatten=False, action_repeat=1)
    assert isinstance(kept.observation_space, spaces.Dict)
    with pytest.raises(TypeError):
        FlattenDictObservation(_Counter())


def test_pixel_env_obs():
    env = gym.make("r2i/dmc-cartpole-swingup-pixels-v0")
    assert env.observation_space == spaces.Box(0, 255, (64, 64, 3), np.uint8)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (64, 64, 3) and obs.dtype == np.uint8 and obs.std() > 0
    obs, *_ = env.step(env.action_space.sample())
    assert obs.shape == (64, 64, 3)
    env.close()


def test_pixel_env_picks_headless_gl_itself():
    """With no MUJOCO_GL set, a pixel env chooses EGL or OSMesa on its own (as Memory Maze does)."""
    import os
    import subprocess

    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = (
        "import os, gymnasium as gym, r2i_agent\n"
        "e = gym.make('r2i/dmc-cartpole-swingup-pixels-v0')\n"
        "print(e.reset(seed=0)[0].shape, os.environ['MUJOCO_GL'])\n"
        "e.close()\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=300
    )
    assert out.returncode == 0, out.stderr[-2000:]
    shape, backend = out.stdout.strip().rsplit(" ", 1)
    assert shape == "(64, 64, 3)" and backend in ("egl", "osmesa")


def test_env_checkers():
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    gym_check_env(gym.make("r2i/dmc-cartpole-swingup-v0").unwrapped, skip_render_check=True)
    sb3_check_env(make_dmc("cartpole", "swingup"), warn=False)


def test_r2i_routes_shimmy_ids_through_dreamer_preprocessing(smoke_kwargs):
    from r2i_agent import R2I
    from r2i_agent.wrappers.dmc import preprocessed_id

    assert preprocessed_id("dm_control/cartpole-swingup-v0") == "r2i/dmc-cartpole-swingup-v0"
    assert preprocessed_id("dm_control/humanoid-run-v0") == "dm_control/humanoid-run-v0"
    model = R2I("dm_control/cartpole-swingup-v0", **smoke_kwargs)
    assert model.observation_space == spaces.Box(-np.inf, np.inf, (5,), np.float32)
    assert model.get_env().get_attr("spec")[0].id == "r2i/dmc-cartpole-swingup-v0"


def test_r2i_learns_on_shimmy_env_with_dict_obs(smoke_kwargs):
    from r2i_agent import R2I
    from r2i_agent.algorithm import MultiInputPolicy

    # An env instance is used as is.
    model = R2I(gym.make("dm_control/cartpole-swingup-v0"), **smoke_kwargs)
    assert model.policy_class is MultiInputPolicy
    model.learn(160)
    assert model.num_timesteps >= 160
    obs = model.get_env().reset()
    action, _ = model.predict(obs)
    assert action.shape == (1, 1) and np.all(np.abs(action) <= 1)


@pytest.mark.slow
@pytest.mark.learning
def test_r2i_cartpole_swingup_beats_random():
    """Random actions return about 13 (measured). Budget: 7.5k agent steps (15k env steps).

    Measured (benchmarks/README.md, DMC): 75.6 after 2.5k and 155.4 after 5k agent steps;
    this test took 22 minutes on the shared 2-core CPU.
    """
    from stable_baselines3.common.evaluation import evaluate_policy

    from r2i_agent import R2I

    model = R2I("dm_control/cartpole-swingup-v0", preset="cpu", train_ratio=128, seed=0)
    model.learn(7_500)
    mean, _ = evaluate_policy(model, model.get_env(), n_eval_episodes=3)
    assert mean > 100, mean
