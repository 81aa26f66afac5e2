"""From what a user passes as ``env`` to the wrapped SB3 ``VecEnv`` the face trains on.

:func:`make_venv` takes an env id or bundled name (made with ``make_vec_env``, Atari and DMC
ids preprocessed as DreamerV3 does), a ``gymnasium.Env`` or a ``VecEnv``; :func:`wrap_env`
wraps as SB3 does, adds a ``VecMonitor`` where episode statistics are missing, and refuses a
normalising ``VecNormalize``. :class:`NoEnv` stands in for the env of a model loaded without
one.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.envs.registration import load_env_creator
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, is_vecenv_wrapped
from stable_baselines3.common.vec_env import unwrap_vec_normalize as sb3_unwrap_vec_normalize

from r2i_agent.envs import register_envs, resolve_env_id
from r2i_agent.spaces import action_spec, obs_spec
from r2i_agent.workers import resolve_vec_env_cls

__all__ = ["NoEnv", "declared_suite", "make_venv", "wrap_env"]


class NoEnv:
    """The spaces of a model loaded without an env; it refuses to reset or step."""

    def __init__(
        self, num_envs: int, observation_space: spaces.Space, action_space: spaces.Space
    ) -> None:
        self.num_envs = num_envs
        self.observation_space = observation_space
        self.action_space = action_space

    def reset(self) -> Any:
        raise RuntimeError(
            "This R2I model has no environment. Pass env= to R2I.load(...) or call "
            "model.set_env(env) before learn()."
        )

    def step(self, actions: np.ndarray) -> Any:
        return self.reset()


def make_venv(
    env: Any,
    n_envs: int,
    seed: int | None,
    verbose: int,
    monitor_wrapper: bool,
    vec_env_cls: Any = None,
) -> VecEnv | None:
    """The constructor's ``env`` as a wrapped ``VecEnv`` (``None`` stays ``None``), its spaces
    checked first so that unsupported ones fail with R2I's message."""
    if isinstance(n_envs, bool) or not isinstance(n_envs, int | np.integer) or n_envs < 1:
        raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}.")
    vec_env_cls = resolve_vec_env_cls(vec_env_cls)
    if env is None:
        return None
    if isinstance(env, str):
        if env.startswith("ALE/"):
            # ale-py's raw frames get DreamerV3's Atari preprocessing (64x64, repeat 4).
            from r2i_agent.wrappers.atari import atari_id

            env = atari_id(env)
        elif env.startswith("dm_control/"):
            # shimmy's raw DMC tasks get DreamerV3's preprocessing (repeat 2, flat obs).
            from r2i_agent.wrappers.dmc import preprocessed_id

            env = preprocessed_id(env)
        # make_vec_env wraps every copy in a Monitor.
        venv = make_vec_env(_make_env_fn(resolve_env_id(env)), n_envs=int(n_envs), seed=seed,
                            vec_env_cls=vec_env_cls)  # fmt: skip
        obs_spec(venv.observation_space)
        action_spec(venv.action_space)
        return wrap_env(venv, verbose, monitor_wrapper)
    if vec_env_cls is not None:
        raise ValueError(
            "vec_env_cls only applies to env ids and names; for your own env pass the "
            "VecEnv itself, e.g. make_vec_env(make_env, n_envs=..., vec_env_cls=...)."
        )
    if n_envs != 1:
        raise ValueError(
            f"n_envs={n_envs} only applies to env ids and names; for several copies of your "
            "own env pass an SB3 VecEnv, e.g. make_vec_env(make_env, n_envs=...)."
        )
    if isinstance(env, gym.vector.VectorEnv):
        raise TypeError(
            "gymnasium.vector.VectorEnv is not supported (SB3 VecEnvs reset differently). "
            "Pass an env id with n_envs=..., a gymnasium.Env, or an SB3 VecEnv "
            "(stable_baselines3.common.env_util.make_vec_env)."
        )
    if not isinstance(env, gym.Env | VecEnv):
        raise TypeError(
            f"env must be a gymnasium env id or name, a gymnasium.Env or an SB3 VecEnv, "
            f"got {type(env).__name__}."
        )
    obs_spec(env.observation_space)
    action_spec(env.action_space)
    return wrap_env(env, verbose, monitor_wrapper)


def wrap_env(env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
    """SB3's wrapping, plus a ``VecMonitor`` on a ``VecEnv`` without episode statistics,
    and a refusal of normalising ``VecNormalize`` wrappers: R2I's replay must hold the raw
    observations and rewards."""
    if isinstance(env, gym.vector.VectorEnv):
        raise TypeError("gymnasium.vector.VectorEnv is not supported; pass an SB3 VecEnv instead.")
    venv = BaseAlgorithm._wrap_env(env, verbose, monitor_wrapper)
    if monitor_wrapper and not _is_monitored(venv):
        if verbose >= 1:
            print("Wrapping the VecEnv in a VecMonitor for episode statistics.")
        venv = VecMonitor(venv)
    normalize = sb3_unwrap_vec_normalize(venv)
    if normalize is not None and (normalize.norm_obs or normalize.norm_reward):
        raise ValueError(
            "R2I does not train on VecNormalize-d observations or rewards: its replay must "
            "hold the raw ones, and it normalises inputs itself (symlog, return "
            "percentiles). Remove VecNormalize, or use norm_obs=False, norm_reward=False."
        )
    return venv


def declared_suite(venv: VecEnv) -> str | None:
    """The first env's ``metadata["r2i_suite"]`` (the bundled BSuite ports declare one)."""
    try:
        metadata = venv.get_attr("metadata", [0])[0]
    except Exception:  # an env without metadata, or a VecEnv that cannot reach it
        return None
    suite = metadata.get("r2i_suite") if isinstance(metadata, dict) else None
    return suite if isinstance(suite, str) else None


def _is_monitored(venv: VecEnv) -> bool:
    if is_vecenv_wrapped(venv, VecMonitor):
        return True
    try:
        return all(venv.env_is_wrapped(Monitor))
    except (AttributeError, NotImplementedError):  # SuperSuit's ConcatVecEnv, Procgen...
        return False


def _declared_render_modes(env_id: str) -> list[str]:
    """``metadata["render_modes"]`` of the registered env's class, without making it."""
    try:
        entry_point = gym.spec(env_id).entry_point
        creator = entry_point if callable(entry_point) else load_env_creator(entry_point)
        return list(getattr(creator, "metadata", {}).get("render_modes", []))
    except Exception:  # an entry point we cannot inspect: make the env without render_mode
        return []


def _make_env_fn(env_id: str) -> Any:
    # As SB3's ``maybe_make_env``, render to rgb_array (for video recorders), but only when
    # the env declares that mode: gymnasium warns otherwise.
    kwargs = {"render_mode": "rgb_array"} if "rgb_array" in _declared_render_modes(env_id) else {}

    def make() -> gym.Env:
        register_envs()  # in a SubprocVecEnv worker, which has not imported r2i_agent
        return gym.make(env_id, **kwargs)

    return make
