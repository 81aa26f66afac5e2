"""Tests for r2i_agent.wrappers: one-hot, action flattening, dm_env conversion, episode records."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.wrappers import TimeLimit
from hypothesis import given, settings
from hypothesis import strategies as st

from r2i_agent.envs.bsuite.discounting_chain import DiscountingChain
from r2i_agent.envs.bsuite.memory_chain import MemoryChain
from r2i_agent.episodes import EpisodeTracker, StepRecord, VecEpisodeTracker
from r2i_agent.wrappers import (
    DmEnvToGymnasium,
    FlattenMultiDiscreteAction,
    OneHotObservation,
    one_hot_encode,
    one_hot_size,
)


class ToyEnv(gym.Env):
    """Counts steps. obs = [env_id, episode, t]; the reward on arriving at step t is t + 0.5.

    Terminates after ``length`` steps (``length=None``: never; use ``TimeLimit``).
    ``obs_space``/``action_space`` may be overridden; the last action is kept in ``last_action``.
    """

    metadata = {"render_modes": []}

    def __init__(
        self,
        length: int | None = 3,
        env_id: int = 0,
        obs_space: spaces.Space | None = None,
        action_space: spaces.Space | None = None,
        dict_obs: bool = False,
    ) -> None:
        self.length, self.env_id, self.dict_obs = length, env_id, dict_obs
        box = spaces.Box(-np.inf, np.inf, (3,), np.float32)
        if dict_obs:
            box = spaces.Dict({"state": box, "t": spaces.Box(0, 1000, (1,), np.int64)})
        self.observation_space = box if obs_space is None else obs_space
        self.action_space = spaces.Discrete(2) if action_space is None else action_space
        self.episode, self.t, self.last_action = -1, 0, None

    def _obs(self) -> Any:
        if isinstance(self.observation_space, spaces.Discrete | spaces.MultiDiscrete):
            return self.observation_space.sample()
        state = np.array([self.env_id, self.episode, self.t], dtype=np.float32)
        if self.dict_obs:
            return {"state": state, "t": np.array([self.t], dtype=np.int64)}
        return state

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.episode, self.t = self.episode + 1, 0
        return self._obs(), {}

    def step(self, action):
        self.last_action = action
        self.t += 1
        terminated = self.length is not None and self.t >= self.length
        return self._obs(), self.t + 0.5, terminated, False, {}


def toy_obs(env_id: int, episode: int, t: int) -> np.ndarray:
    return np.array([env_id, episode, t], dtype=np.float32)


# ----------------------------------------------------------------------------- one-hot
def test_one_hot_discrete_values_and_batch() -> None:
    space = spaces.Discrete(4)
    np.testing.assert_array_equal(one_hot_encode(space, 2), [0, 0, 1, 0])
    batch = one_hot_encode(space, np.array([0, 3, 1]))
    np.testing.assert_array_equal(batch, np.eye(4)[[0, 3, 1]])
    assert batch.dtype == np.float32
    shifted = spaces.Discrete(3, start=-1)
    np.testing.assert_array_equal(one_hot_encode(shifted, -1), [1, 0, 0])
    assert one_hot_size(space) == 4
    with pytest.raises(ValueError, match="outside"):
        one_hot_encode(space, 4)


def test_one_hot_multi_discrete_values() -> None:
    space = spaces.MultiDiscrete([3, 2, 4])
    assert one_hot_size(space) == 9
    expected = np.array([0, 1, 0, 1, 0, 0, 0, 0, 1], dtype=np.float32)
    np.testing.assert_array_equal(one_hot_encode(space, np.array([1, 0, 3])), expected)
    batch = one_hot_encode(space, np.array([[1, 0, 3], [2, 1, 0]]))
    np.testing.assert_array_equal(batch[1], [0, 0, 1, 0, 1, 1, 0, 0, 0])
    grid = spaces.MultiDiscrete(np.array([[2, 3], [2, 2]]))
    encoded = one_hot_encode(grid, np.array([[1, 2], [0, 1]]))
    np.testing.assert_array_equal(encoded, [0, 1, 0, 0, 1, 1, 0, 0, 1])
    with pytest.raises(ValueError, match="component shape"):
        one_hot_encode(space, np.array([1, 0]))


def test_one_hot_wrapper_and_errors() -> None:
    env = OneHotObservation(ToyEnv(obs_space=spaces.MultiDiscrete([2, 3])))
    assert env.observation_space == spaces.Box(0, 1, (5,), np.float32)
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs) and obs.sum() == 2
    for bad in (spaces.Box(0, 1, (2,)), spaces.Dict({"a": spaces.Discrete(2)})):
        with pytest.raises(TypeError, match=r"Discrete or MultiDiscrete.*got (Box|Dict)"):
            OneHotObservation(ToyEnv(obs_space=bad))
    with pytest.raises(TypeError, match="Box"):
        one_hot_size(spaces.Box(0, 1, (2,)))


# ----------------------------------------------------------------------------- actions
@pytest.mark.parametrize(
    "space",
    [
        spaces.MultiDiscrete([3, 4, 2]),
        spaces.MultiDiscrete([5, 1, 3], start=[-2, 0, 10]),
        spaces.MultiDiscrete(np.array([[2, 3], [3, 2]])),
    ],
)
def test_flatten_multi_discrete_index_mapping(space: spaces.MultiDiscrete) -> None:
    inner = ToyEnv(action_space=space)
    env = FlattenMultiDiscreteAction(inner)
    dims = np.asarray(space.nvec).reshape(-1)
    start = np.asarray(space.start).reshape(-1)
    assert env.action_space == spaces.Discrete(int(np.prod(dims)))
    seen = set()
    for index in range(env.action_space.n):
        action = env.action(index)
        assert space.contains(action) and action.dtype == space.dtype
        parts = tuple(int(v) for v in action.reshape(-1) - start)
        assert np.ravel_multi_index(parts, dims) == index
        assert env.reverse_action(action) == index
        seen.add(tuple(action.reshape(-1).tolist()))
    assert len(seen) == env.action_space.n
    env.reset(seed=0)
    env.step(np.int64(env.action_space.n - 1))
    np.testing.assert_array_equal(inner.last_action.reshape(-1), dims - 1 + start)
    with pytest.raises(ValueError, match="outside"):
        env.action(env.action_space.n)


def test_flatten_multi_discrete_rejects_other_spaces() -> None:
    for space in (spaces.Discrete(3), spaces.Box(0, 1, (2,))):
        with pytest.raises(TypeError, match="MultiDiscrete"):
            FlattenMultiDiscreteAction(ToyEnv(action_space=space))


# ----------------------------------------------------------------------------- dm_env
try:
    import dm_env
except ImportError:  # pragma: no cover - dm-env comes with bsuite
    dm_env = None
needs_dm_env = pytest.mark.skipif(dm_env is None, reason="dm-env is not installed")


class ScriptedDmEnv(dm_env.Environment if dm_env is not None else object):
    """Episode 0: 3 steps, truncated (discount 1). Episode 1: 2 steps, terminated. Repeats."""

    LENGTHS = (3, 2)

    def __init__(self, seed: int = 0) -> None:
        self.seed, self.episode, self.t, self.actions = seed, -1, 0, []

    def _obs(self) -> dict[str, np.ndarray]:
        return {
            "pos": np.array([self.t / 10, -self.t / 10]),
            "count": np.int32(self.t + 100 * self.seed),
            "flag": np.int32(self.episode % 3),
        }

    def reset(self):
        self.episode, self.t = self.episode + 1, 0
        return dm_env.restart(self._obs())

    def step(self, action):
        self.actions.append(action)
        self.t += 1
        reward = None if self.t == 1 else float(self.t)
        if self.t == self.LENGTHS[self.episode % 2]:
            if self.episode % 2 == 0:
                return dm_env.truncation(reward, self._obs())
            return dm_env.termination(reward, self._obs())
        return dm_env.transition(reward, self._obs())

    def observation_spec(self):
        specs = dm_env.specs
        return {
            "pos": specs.BoundedArray((2,), np.float64, -1.0, 1.0, "pos"),
            "count": specs.Array((), np.int32, "count"),
            "flag": specs.DiscreteArray(3, name="flag"),
        }

    def action_spec(self):
        return dm_env.specs.DiscreteArray(3, name="action")


@needs_dm_env
def test_dm_env_dict_spaces_and_episode_ends() -> None:
    env = DmEnvToGymnasium(ScriptedDmEnv())
    space = env.observation_space
    assert isinstance(space, spaces.Dict) and env.action_space == spaces.Discrete(3)
    assert space["flag"] == spaces.Discrete(3)
    np.testing.assert_array_equal(space["pos"].low, [-1, -1])
    assert space["count"].dtype == np.int32
    with pytest.raises(RuntimeError, match="before reset"):
        env.step(0)
    obs, info = env.reset()
    assert space.contains(obs) and info == {}
    results = [env.step(1) for _ in range(3)]
    rewards = [r for _, r, *_ in results]
    assert rewards == [0.0, 2.0, 3.0] and all(type(r) is float for r in rewards)
    assert [(term, trunc) for _, _, term, trunc, _ in results] == [(False, False)] * 2 + [
        (False, True)
    ]
    assert results[-1][4]["discount"] == 1.0
    assert all(space.contains(o) for o, *_ in results)
    with pytest.raises(RuntimeError, match="after the episode ended"):
        env.step(0)
    env.reset()
    env.step(2)
    obs, reward, terminated, truncated, info = env.step(2)
    assert (reward, terminated, truncated, info["discount"]) == (2.0, True, False, 0.0)
    assert [int(a) for a in env.dm_env.actions] == [1, 1, 1, 2, 2]
    env.reset()
    with pytest.raises(ValueError, match="outside"):
        env.step(3)


@needs_dm_env
def test_dm_env_flatten_sorted_keys() -> None:
    env = DmEnvToGymnasium(ScriptedDmEnv(seed=1), flatten=True)
    box = env.observation_space
    assert box.shape == (4,) and box.dtype == np.float32
    # sorted keys: count (int32 range), flag (0..2), pos (-1..1, -1..1)
    np.testing.assert_array_equal(box.low[1:], [0, -1, -1])
    np.testing.assert_array_equal(box.high[1:], [2, 1, 1])
    assert box.low[0] == np.float32(np.iinfo(np.int32).min)
    obs, _ = env.reset()
    np.testing.assert_array_equal(obs, np.array([100, 0, 0, 0], dtype=np.float32))
    obs, *_ = env.step(0)
    np.testing.assert_array_equal(obs, np.array([101, 0, 0.1, -0.1], dtype=np.float32))
    assert box.contains(obs)


@needs_dm_env
def test_dm_env_seeding_hooks_and_render() -> None:
    calls: list[int] = []
    in_place = DmEnvToGymnasium(ScriptedDmEnv(), reseed=lambda env, s: calls.append(s))
    in_place.reset(seed=7)
    assert calls == [7]
    swapped = DmEnvToGymnasium(ScriptedDmEnv(), reseed=lambda env, s: ScriptedDmEnv(seed=s))
    obs, _ = swapped.reset(seed=4)
    assert int(obs["count"]) == 400 and swapped.dm_env.seed == 4
    plain = DmEnvToGymnasium(ScriptedDmEnv())
    with pytest.warns(UserWarning, match="reseed"):
        plain.reset(seed=1)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plain.reset(seed=2)  # warned once per instance
    with pytest.raises(ValueError, match="render_fn"):
        DmEnvToGymnasium(ScriptedDmEnv(), render_mode="rgb_array")
    image = np.zeros((4, 4, 3), dtype=np.uint8)
    rendered = DmEnvToGymnasium(ScriptedDmEnv(), "rgb_array", render_fn=lambda env: image)
    assert rendered.render().shape == (4, 4, 3)
    with pytest.raises(TypeError, match="dm_env.Environment"):
        DmEnvToGymnasium(ToyEnv())  # type: ignore[arg-type]


# ----------------------------------------------------------------------------- episodes
def _single_env_records(env: gym.Env, n_steps: int) -> list[StepRecord]:
    tracker = EpisodeTracker()
    obs, _ = env.reset(seed=0)
    tracker.reset(obs)
    records: list[StepRecord] = []
    for _ in range(n_steps):
        obs, reward, terminated, truncated, _ = env.step(0)
        records += tracker.step(obs, reward, terminated, truncated)
        if tracker.needs_reset:
            obs, _ = env.reset()
            tracker.reset(obs)
    return records


def _expected_stream(env_id: int, length: int, terminal: bool, n_steps: int) -> list[tuple]:
    """The first (n_steps + episode ends) records of the ideal per-env replay stream."""
    stream: list[tuple] = []
    episode = 0
    while len(stream) < n_steps + n_steps // length:
        stream.append((toy_obs(env_id, episode, 0), 0.0, True, False, False))
        for t in range(1, length):
            stream.append((toy_obs(env_id, episode, t), t + 0.5, False, False, False))
        stream.append((toy_obs(env_id, episode, length), length + 0.5, False, True, terminal))
        episode += 1
    return stream[: n_steps + n_steps // length]


def _assert_stream(records: list[StepRecord], expected: list[tuple]) -> None:
    assert len(records) == len(expected)
    for record, (obs, reward, is_first, is_last, is_terminal) in zip(records, expected):
        np.testing.assert_array_equal(record.obs, obs)
        assert (record.reward, record.is_first, record.is_last, record.is_terminal) == (
            reward,
            is_first,
            is_last,
            is_terminal,
        )
        assert all(type(flag) is bool for flag in record[2:])


def test_episode_tracker_time_limit_is_not_terminal() -> None:
    env = TimeLimit(ToyEnv(length=None), max_episode_steps=3)
    _assert_stream(_single_env_records(env, 7), _expected_stream(0, 3, False, 7))


def test_episode_tracker_termination_is_terminal() -> None:
    _assert_stream(_single_env_records(ToyEnv(length=2), 5), _expected_stream(0, 2, True, 5))
    tracker = EpisodeTracker()
    with pytest.raises(RuntimeError, match="reset"):
        tracker.step(np.zeros(3), 0.0, False, False)


def _make_vec_env(dict_obs: bool = False):
    from stable_baselines3.common.vec_env import DummyVecEnv

    # env 0 terminates after 2 steps, env 1 is truncated by TimeLimit at 3, env 2 terminates at 4
    return DummyVecEnv(
        [
            lambda: ToyEnv(length=2, env_id=0, dict_obs=dict_obs),
            lambda: TimeLimit(ToyEnv(length=None, env_id=1, dict_obs=dict_obs), 3),
            lambda: ToyEnv(length=4, env_id=2, dict_obs=dict_obs),
        ]
    )


@pytest.mark.parametrize("dones_dtype", [bool, np.uint8])
def test_vec_episode_tracker_dummy_vec_env(dones_dtype: type) -> None:
    venv = _make_vec_env()
    tracker = VecEpisodeTracker(venv.num_envs)
    out = tracker.reset(venv.reset())
    assert out.episode_start.tolist() == [True] * 3 and out.records == [[], [], []]
    streams: list[list[StepRecord]] = [[], [], []]
    n_steps = 12
    for k in range(1, n_steps + 1):
        new_obs, rewards, dones, infos = venv.step(np.zeros(3, dtype=np.int64))
        out = tracker.step(new_obs, rewards, dones.astype(dones_dtype), infos)
        assert out.obs is new_obs
        assert out.episode_start.dtype == bool
        assert out.episode_start.tolist() == [k % 2 == 0, k % 3 == 0, k % 4 == 0]
        for i, length in enumerate((2, 3, 4)):
            assert len(out.records[i]) == (2 if k % length == 0 else 1)
            assert not out.records[i][0].is_last
            streams[i] += out.records[i]
        new_obs[:] = -1.0  # records hold private copies
    for i, (length, terminal) in enumerate(((2, True), (3, False), (4, True))):
        _assert_stream(streams[i], _expected_stream(i, length, terminal, n_steps))


def test_vec_episode_tracker_dict_obs_and_errors() -> None:
    venv = _make_vec_env(dict_obs=True)
    tracker = VecEpisodeTracker(3)
    with pytest.raises(RuntimeError, match="before reset"):
        tracker.step(np.zeros((3, 3)), np.zeros(3), np.zeros(3), [{}] * 3)
    tracker.reset(venv.reset())
    for _ in range(2):
        out = tracker.step(*venv.step(np.zeros(3, dtype=np.int64)))
    last = out.records[0][1]
    assert last.is_last and last.is_terminal and set(last.obs) == {"state", "t"}
    np.testing.assert_array_equal(last.obs["state"], toy_obs(0, 0, 2))
    first_of_next = tracker.step(*venv.step(np.zeros(3, dtype=np.int64))).records[0][0]
    assert first_of_next.is_first and first_of_next.reward == 0.0
    np.testing.assert_array_equal(first_of_next.obs["state"], toy_obs(0, 1, 0))
    with pytest.raises(ValueError, match="batch of 3"):
        tracker.reset(np.zeros((2, 3)))
    with pytest.raises(KeyError, match="terminal_observation"):
        tracker.step(np.zeros((3, 3)), np.zeros(3), np.ones(3), [{}] * 3)
    with pytest.raises(ValueError, match="n_envs"):
        VecEpisodeTracker(0)


# ----------------------------------------------------------------------------- fuzzing
@settings(max_examples=60, deadline=None)
@given(
    memory_length=st.integers(1, 12),
    num_bits=st.integers(1, 6),
    seed=st.integers(0, 2**31 - 1),
    actions=st.lists(st.integers(0, 1), max_size=60),
)
def test_fuzz_memory_chain_obs_in_space(
    memory_length: int, num_bits: int, seed: int, actions: list[int]
) -> None:
    env = MemoryChain(memory_length, num_bits)
    obs, _ = env.reset(seed=seed)
    assert env.observation_space.contains(obs)
    steps = 0
    for action in actions:
        obs, reward, terminated, truncated, _ = env.step(action)
        steps += 1
        assert env.observation_space.contains(obs) and not truncated
        assert reward in ((1.0, -1.0) if terminated else (0.0,))
        assert terminated == (steps == memory_length + 1)
        if terminated:
            obs, _ = env.reset()
            steps = 0
            assert env.observation_space.contains(obs)


@settings(max_examples=40, deadline=None)
@given(
    mapping_seed=st.integers(-50, 50),
    actions=st.lists(st.integers(0, 4), max_size=250),
)
def test_fuzz_discounting_chain_obs_in_space(mapping_seed: int, actions: list[int]) -> None:
    env = DiscountingChain(mapping_seed=mapping_seed)
    obs, _ = env.reset(seed=0)
    episode_return, steps = 0.0, 0
    for action in actions:
        obs, reward, terminated, _, _ = env.step(action)
        steps += 1
        episode_return += reward
        assert env.observation_space.contains(obs)
        assert terminated == (steps == 100)
        if terminated:
            assert episode_return in (1.0, 1.1)
            obs, _ = env.reset()
            episode_return, steps = 0.0, 0
