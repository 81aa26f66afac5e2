"""The core loop without the SB3 face (``r2i_agent.train.Learner``, paper Algorithm 1)."""

from __future__ import annotations

import gymnasium as gym
import jax
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import r2i_agent  # noqa: F401  (registers the envs)
from r2i_agent.train import Learner
from tests.test_agent import tiny_config

ENV_ID = "r2i/RepeatPrevious-Easy-v0"
N_ENVS = 2


def _learner(seed: int, **overrides: int) -> Learner:
    venv = DummyVecEnv([lambda: gym.make(ENV_ID) for _ in range(N_ENVS)])
    venv.seed(0)
    return Learner(tiny_config("s3m").override(**overrides), venv, seed=seed)


def _actions(learner: Learner) -> np.ndarray:
    return learner.replay.sample(8, 8)["action"]


@pytest.fixture(scope="module")
def prefilled() -> dict[str, tuple[Learner, object]]:
    """Three learners after 40 env steps of prefill: seeds 0, 0, 1 with the venv's own action
    space seeded 1, 2, 1 (and its RNG state recorded before the learner ran)."""
    runs = {}
    for name, seed, space_seed in (("a", 0, 1), ("b", 0, 2), ("c", 1, 1)):
        learner = _learner(seed, learning_starts=40, train_ratio=16)
        learner.venv.action_space.seed(space_seed)
        before = learner.venv.action_space.np_random.bit_generator.state
        learner.learn(40)
        runs[name] = (learner, before)
    return runs


def test_prefill_is_reproducible_from_the_seed(prefilled) -> None:
    """The random prefill draws from the learner's own seeded copy of the action space: the
    same seed gives the same actions whatever the venv's space was seeded with, and the venv's
    space is left untouched."""
    for learner, before in prefilled.values():
        assert learner.train_steps == 0 and len(learner.replay) >= 40
        assert learner.venv.action_space.np_random.bit_generator.state == before
    actions = {name: _actions(learner) for name, (learner, _) in prefilled.items()}
    np.testing.assert_array_equal(actions["a"], actions["b"])
    assert not np.array_equal(actions["a"], actions["c"])


def test_train_steps_follow_the_train_ratio(prefilled) -> None:
    """After the prefill, each vector step earns n_envs * train_ratio / (B * T) train steps:
    here 2 * 16 / (4 * 16) = 1/2, so 20 vector steps past the 40-step prefill give 10."""
    learner, _ = prefilled["a"]
    assert learner.env_steps == 40 and learner.train_steps == 0
    learner.learn(40)
    assert learner.env_steps == 80 and learner.train_steps == 10
    assert all(np.isfinite(v) for v in learner.last_metrics.values())


def test_acting_params_follow_the_train_state(prefilled) -> None:
    """The policy acts with the current parameters' step kernels: computed once per train
    state, and again after a train step replaces it."""
    learner, _ = prefilled["c"]
    first = learner.acting_params()
    assert learner.acting_params() is first and "kernels" in first[0]
    learner.learn(learner.env_steps + 2 * N_ENVS)  # past the prefill: train steps run
    assert learner.train_steps > 0
    after = learner.acting_params()
    assert after is not first
    state = learner.state
    expected = learner.agent.acting_params(state.wm_params, state.actor_params)
    for a, b in zip(jax.tree.leaves(after), jax.tree.leaves(expected)):
        np.testing.assert_array_equal(a, b)
