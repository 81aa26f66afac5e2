"""Parity of the BSuite ports with bsuite 0.3.6's own dm_env classes."""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest

import r2i_agent.envs  # noqa: F401  (registers the r2i/ ids)
from r2i_agent.envs.bsuite.discounting_chain import DiscountingChain
from r2i_agent.envs.bsuite.memory_chain import MemoryChain
from r2i_agent.envs.registration import DISCOUNTING_DELAYS, MEMORY_LENGTHS, MEMORY_SIZES
from r2i_agent.wrappers import DmEnvToGymnasium

bs_memory = pytest.importorskip("bsuite.environments.memory_chain")
bs_discounting = pytest.importorskip("bsuite.environments.discounting_chain")

# (memory_length, num_bits) cycled over the seeds: memory_len and memory_size settings.
MEMORY_CONFIGS = [
    (1, 1),
    (2, 1),
    (3, 1),
    (5, 1),
    (10, 1),
    (25, 1),
    (2, 3),
    (2, 8),
    (2, 17),
    (2, 40),
]
N_SEEDS = 300
N_EPISODES = 3


def _assert_same_episodes(
    ours: gym.Env, ref: gym.Env, rng: np.random.Generator, n_episodes: int, seed: int | None
) -> None:
    """Roll both envs with the same random actions; every output must be identical."""
    assert ours.observation_space == ref.observation_space
    assert ours.action_space == ref.action_space
    n_actions = int(ours.action_space.n)
    for episode in range(n_episodes):
        reset_seed = seed if episode == 0 else None
        obs, info = ours.reset(seed=reset_seed)
        ref_obs, _ = ref.reset()
        assert obs.dtype == ref_obs.dtype == np.float32
        assert np.array_equal(obs, ref_obs), (episode, obs, ref_obs)
        assert info == {}
        while True:
            action = int(rng.integers(n_actions))
            obs, reward, terminated, truncated, _ = ours.step(action)
            ref_obs, ref_reward, ref_terminated, ref_truncated, _ = ref.step(action)
            assert obs.dtype == np.float32
            assert np.array_equal(obs, ref_obs), (episode, obs, ref_obs)
            assert type(reward) is float
            assert reward == ref_reward
            assert (terminated, truncated) == (ref_terminated, ref_truncated)
            if terminated or truncated:
                assert terminated and not truncated
                break


@pytest.mark.parametrize("path", ["reset_seed", "constructor_seed"])
def test_memory_chain_matches_bsuite(path: str) -> None:
    rng = np.random.default_rng(1234)
    for seed in range(N_SEEDS):
        length, bits = MEMORY_CONFIGS[seed % len(MEMORY_CONFIGS)]
        ref = DmEnvToGymnasium(bs_memory.MemoryChain(length, bits, seed=seed), flatten=True)
        if path == "reset_seed":
            ours, reset_seed = MemoryChain(length, bits, seed=seed + 10_000), seed
        else:
            ours, reset_seed = MemoryChain(length, bits, seed=seed), None
        _assert_same_episodes(ours, ref, rng, N_EPISODES, reset_seed)


def test_memory_chain_reseed_hook_and_midstream_reset() -> None:
    """reset(seed=s) mid-stream restarts bsuite's seed-s stream on both sides."""
    rng = np.random.default_rng(7)

    def reseed(env, seed: int):  # a fresh bsuite env built with the seed
        return bs_memory.MemoryChain(env._memory_length, env._num_bits, seed=seed)

    ours = MemoryChain(4, 3)
    ref = DmEnvToGymnasium(bs_memory.MemoryChain(4, 3, seed=999), flatten=True, reseed=reseed)
    for seed in range(40):
        for episode in range(N_EPISODES):
            obs, _ = ours.reset(seed=seed if episode == 0 else None)
            ref_obs, _ = ref.reset(seed=seed if episode == 0 else None)
            np.testing.assert_array_equal(obs, ref_obs)
            done = False
            while not done:
                action = int(rng.integers(2))
                step, ref_step = ours.step(action), ref.step(action)
                np.testing.assert_array_equal(step[0], ref_step[0])
                assert step[1:4] == ref_step[1:4]
                done = step[2]


def test_discounting_chain_matches_bsuite() -> None:
    rng = np.random.default_rng(99)
    for seed in range(200):
        mapping_seed = [seed % 20, 37, -3][seed % 3] if seed >= 180 else seed % 20
        ours = DiscountingChain(mapping_seed=mapping_seed)
        ref = DmEnvToGymnasium(bs_discounting.DiscountingChain(mapping_seed), flatten=True)
        _assert_same_episodes(ours, ref, rng, 2, seed)


def test_memory_chain_trace_length_3() -> None:
    """bsuite's MemoryChain: reset [1,0,1], s1 [1,0,1], s2 [.667,0,0], s3 [.333,0,0], s4 LAST."""
    env = MemoryChain(3, seed=0)
    obs, _ = env.reset(seed=0)
    np.testing.assert_allclose(obs, [1, 0, 1])
    expected = [[1, 0, 1], [2 / 3, 0, 0], [1 / 3, 0, 0]]
    for row in expected:
        obs, reward, terminated, truncated, _ = env.step(0)
        np.testing.assert_allclose(obs, row, rtol=1e-6)
        assert (reward, terminated, truncated) == (0.0, False, False)
    obs, reward, terminated, truncated, _ = env.step(1)  # context bit 1 → correct
    np.testing.assert_array_equal(obs, [0, 0, 0])
    assert (reward, terminated, truncated) == (1.0, True, False)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)


def _episode_task(env: MemoryChain, seed: int | None) -> tuple[list[int], int]:
    """(context bits, query) of the next episode, read from the observations only."""
    obs, _ = env.reset(seed=seed)
    context = [int(v > 0) for v in obs[2:]]
    for _ in range(env.memory_length):  # step memory_length returns the query observation
        obs, *_ = env.step(0)
    return context, int(obs[1])


def test_golden_memory_len_0() -> None:
    env = MemoryChain(1, 1)
    contexts = [_episode_task(env, 0 if k == 0 else None)[0][0] for k in range(8)]
    assert contexts == [1, 1, 1, 0, 1, 0, 1, 1]


def test_golden_memory_size_2() -> None:
    env = MemoryChain(2, 3, seed=0)
    tasks = [_episode_task(env, None) for _ in range(8)]
    assert [c for c, _ in tasks] == [
        [1, 0, 0],
        [1, 0, 1],
        [1, 1, 0],
        [1, 0, 1],
        [1, 1, 0],
        [1, 1, 1],
        [1, 0, 0],
        [0, 1, 0],
    ]
    assert [q for _, q in tasks] == [0, 2, 1, 0, 2, 0, 2, 1]


def test_shimmy_style_reset_seed_is_one_episode_ahead() -> None:
    """Documents the seeding choice against shimmy 2.0.1's ``reset(seed=s)`` (bsuite through
    shimmy).

    shimmy swaps in ``RandomState(s)`` and resets, skipping bsuite's ``__init__`` draw, so its
    episode k + 1 is our episode k. Emulated here so that no dm_control import is needed.
    """
    ref = bs_memory.MemoryChain(2, 5, seed=123)
    ref._rng = np.random.RandomState(3)  # what shimmy's reset(seed=3) does
    ref.reset()
    ours = MemoryChain(2, 5)
    for k in range(5):
        ours_obs, _ = ours.reset(seed=3 if k == 0 else None)
        ref_obs = ref.reset().observation
        np.testing.assert_array_equal(ours_obs, ref_obs.reshape(-1))


def _memory_oracle_return(env: gym.Env, seed: int) -> float:
    obs, _ = env.reset(seed=seed)
    context = (obs[2:] > 0).astype(int)
    total, done = 0.0, False
    while not done:
        obs_query = int(round(float(obs[1])))
        obs, reward, terminated, truncated, _ = env.step(int(context[obs_query]))
        total += reward
        done = terminated or truncated
    return total


@pytest.mark.parametrize(
    "env_id",
    ["r2i/MemoryLength-v0"]
    + [f"r2i/MemoryLength-{n}-v0" for n in MEMORY_LENGTHS]
    + [f"r2i/MemorySize-{n}-v0" for n in MEMORY_SIZES],
)
def test_memory_oracle_scores_one(env_id: str) -> None:
    env = gym.make(env_id)
    assert [_memory_oracle_return(env, seed) for seed in range(5)] == [1.0] * 5


@pytest.mark.parametrize("chain, delay", list(enumerate(DISCOUNTING_DELAYS)))
def test_discounting_oracle_and_reward_timing(chain: int, delay: int) -> None:
    env = gym.make(f"r2i/DiscountingChain-{delay}-v0")
    assert env.unwrapped.bonus_chain == chain
    for action in range(5):
        env.reset(seed=0)
        paid, steps, done = [], 0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(action if steps == 0 else 0)
            steps += 1
            done = terminated or truncated
            if reward:
                paid.append((steps, reward))
        assert (steps, terminated, truncated) == (100, True, False)
        assert paid == [(DISCOUNTING_DELAYS[action], 1.1 if action == chain else 1.0)]
    assert env.unwrapped.optimal_return == 1.1


def test_discounting_observation_layout() -> None:
    env = DiscountingChain(mapping_seed=2)
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs, np.array([-1.0, 0.0], dtype=np.float32))
    obs, *_ = env.step(3)
    np.testing.assert_array_equal(obs, np.array([3.0, 0.01], dtype=np.float32))
    obs, *_ = env.step(1)  # later actions do not change the chain
    np.testing.assert_array_equal(obs, np.array([3.0, 0.02], dtype=np.float32))


@pytest.mark.parametrize(
    "env_id", ["r2i/MemoryLength-3-v0", "r2i/MemorySize-5-v0", "r2i/DiscountingChain-30-v0"]
)
def test_env_checkers_and_render(env_id: str) -> None:
    from gymnasium.utils.env_checker import check_env
    from stable_baselines3.common.env_checker import check_env as sb3_check_env

    env = gym.make(env_id, render_mode="rgb_array")
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", message=".*infinity.*")
        check_env(env.unwrapped)
        sb3_check_env(env.unwrapped)
    env.reset(seed=0)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
    assert env.metadata["render_modes"] == ["rgb_array"]


def test_argument_and_action_errors() -> None:
    with pytest.raises(ValueError, match="memory_length"):
        MemoryChain(0)
    with pytest.raises(ValueError, match="num_bits"):
        MemoryChain(3, num_bits=0)
    with pytest.raises(ValueError, match="render_mode"):
        MemoryChain(3, render_mode="human")
    with pytest.raises(ValueError, match="mapping_seed"):
        DiscountingChain(mapping_seed=1.5)  # type: ignore[arg-type]
    env = DiscountingChain(mapping_seed=0)
    with pytest.raises(RuntimeError, match="first reset"):
        env.step(0)
    env.reset()
    with pytest.raises(ValueError, match="outside"):
        env.step(5)
    with pytest.raises(ValueError, match="scalar integer"):
        env.step(0.5)
    assert DiscountingChain().bonus_chain in range(5)


def test_reset_seed_is_deterministic_and_unseeded_streams_differ() -> None:
    env = MemoryChain(2, 20)
    first, _ = env.reset(seed=5)
    env.reset()
    again, _ = env.reset(seed=5)
    np.testing.assert_array_equal(first, again)
    unseeded = [MemoryChain(2, 20).reset()[0] for _ in range(4)]
    assert len({obs.tobytes() for obs in unseeded}) > 1
