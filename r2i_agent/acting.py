"""The face's recurrent ``predict`` around ``Agent.policy_step``: observations (one, or a
batch; HWC or CHW images; dict entries) to the core's batch, and the recurrent state between
the caller's tuple of numpy arrays and the core's carry."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.preprocessing import maybe_transpose
from stable_baselines3.common.utils import is_vectorized_observation

from r2i_agent.agent import Agent
from r2i_agent.checks import carry_from_state, check_observations, episode_starts
from r2i_agent.train import obs_to_dict

__all__ = ["batch_observation", "carry_in", "state_keys", "state_out"]


def batch_observation(
    space: spaces.Space, agent: Agent, observation: Any
) -> tuple[dict[str, np.ndarray], bool, int]:
    """Observation(s) -> (the core's obs dict, batched (n, ...), was it vectorized, n);
    ``ValueError`` for one outside the space or non-finite."""
    if isinstance(space, spaces.Dict):
        if not isinstance(observation, Mapping):
            raise ValueError(
                f"The observation space is a Dict with keys {list(space.spaces)}; pass a "
                f"dict of arrays, not {type(observation).__name__}."
            )
        observation = {
            key: maybe_transpose(np.asarray(observation[key]), sub)
            for key, sub in space.spaces.items()
        }
    else:
        observation = maybe_transpose(np.asarray(observation), space)
    vectorized = is_vectorized_observation(observation, space)
    if isinstance(space, spaces.Dict):
        batched = {
            key: np.asarray(value).reshape((-1, *space.spaces[key].shape))
            for key, value in observation.items()
        }
    else:
        batched = np.asarray(observation).reshape((-1, *space.shape))
    obs = obs_to_dict(agent, batched)
    row = "observation" if vectorized else ""  # outside the space, or non-finite: error
    check_observations(space, obs, "predict", row_name=row)
    dtypes = {k.name: k.dtype for k in agent.obs_spec.keys}
    obs = {name: np.asarray(value, dtypes[name]) for name, value in obs.items()}
    return obs, vectorized, len(next(iter(obs.values())))


def state_keys(template: dict[str, np.ndarray]) -> tuple[str, ...]:
    """The carry's entries in the order ``predict`` returns them (the GRU has no hidden)."""
    return tuple(k for k in ("hidden", "deter", "stoch", "logit") if k in template) + ("action",)


def carry_in(
    state: tuple[np.ndarray, ...] | None,
    episode_start: Any,
    template: dict[str, np.ndarray],
    state_keys: Sequence[str],
    n: int,
) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The core carry and ``is_first`` for ``n`` envs: the initial state for all of them
    when ``state`` is None, else the caller's state, checked, reset where ``episode_start``."""
    if state is None:
        carry = {k: np.zeros((n, *v.shape[1:]), v.dtype) for k, v in template.items()}
        return carry, np.ones(n, bool)
    return carry_from_state(state, state_keys, template, n), episode_starts(episode_start, n)


def state_out(
    agent: Agent, carry: dict[str, Any], state_keys: Sequence[str]
) -> tuple[np.ndarray, ...]:
    """The caller's state: the carry's arrays in ``state_keys`` order (actions in the env's
    action dtype)."""
    return tuple(
        np.asarray(carry[k]).astype(agent.action_dtype) if k == "action" else np.asarray(carry[k])
        for k in state_keys
    )
