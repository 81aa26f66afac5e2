"""``R2I``: the R2I agent behind Stable-Baselines3's ``BaseAlgorithm`` face.

SB3 owns the env wrapping, callbacks, logger, progress bar and the zip format; the JAX core
(:class:`~r2i_agent.agent.Agent` driven by :class:`~r2i_agent.train.Learner`) owns the
numbers. The face converts between the two:

* construction: an env id, bundled short name, gymnasium env or SB3 ``VecEnv``, a preset and
  any :class:`~r2i_agent.config.R2IConfig` field as a keyword;
* ``learn``: SB3's callback protocol and logger keys around ``Learner.env_step`` /
  ``Learner.train``;
* ``predict``: recurrent, with the carry returned to the caller as a tuple of numpy arrays;
* ``save`` / ``load``: SB3's zip, with every JAX pytree (parameters, optimiser states,
  return-normaliser statistics, PRNG key, step counters) stored as flat name -> tensor dicts
  that ``torch.load(member, weights_only=True)`` reads without any JAX code; the ``data``
  member is read by :mod:`r2i_agent.safe_pickle`, so loading runs no code from the file.

Everything SB3 tooling reads (``num_timesteps``, ``ep_info_buffer``, ``get_env``,
``replay_buffer``, ``logger``, ``dump_logs``...) behaves as it does for SB3's own algorithms.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import pathlib
import sys
import time
import warnings
import zipfile
from collections.abc import Iterable, Mapping
from typing import Any, ClassVar, TypeVar

import gymnasium as gym
import jax
import numpy as np
import torch as th
from gymnasium import spaces
from gymnasium.envs.registration import load_env_creator
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.preprocessing import maybe_transpose
from stable_baselines3.common.save_util import load_from_zip_file
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import (
    check_for_correct_spaces,
    get_system_info,
    is_vectorized_observation,
    safe_mean,
)
from stable_baselines3.common.utils import set_random_seed as sb3_set_random_seed
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, is_vecenv_wrapped
from stable_baselines3.common.vec_env import unwrap_vec_normalize as sb3_unwrap_vec_normalize
from stable_baselines3.common.vec_env.patch_gym import _convert_space

from r2i_agent import budget, file_format, safe_pickle
from r2i_agent.agent import Agent, TrainState
from r2i_agent.atomic import atomic_write
from r2i_agent.checks import check_finite_tree, check_observations
from r2i_agent.config import PRESETS, R2IConfig, field_names, get_preset
from r2i_agent.envs import resolve_env_id
from r2i_agent.replay import SequenceReplay
from r2i_agent.runtime import enable_compilation_cache
from r2i_agent.spaces import action_spec, obs_spec, to_env_action
from r2i_agent.train import Learner, obs_to_dict

__all__ = [
    "R2I",
    "CnnPolicy",
    "MlpPolicy",
    "MultiInputPolicy",
    "R2IPolicy",
    "default_preset",
]

SelfR2I = TypeVar("SelfR2I", bound="R2I")

# Version of what ``save`` writes beyond SB3's own layout (the parameter groups below).
SAVE_FORMAT = 2
# The parameter groups, each one ``<name>.pth`` member holding a flat name -> tensor dict.
PARAM_GROUPS = ("world_model", "actor", "critic", "slow_critic", "optimizer", "training_state")
# Where each group lives: TrainState fields, and the Learner's counters (all exact on resume).
_PARAM_FIELDS = {
    "world_model": "wm_params",
    "actor": "actor_params",
    "critic": "critic_params",
    "slow_critic": "slow_critic_params",
}
_OPTIMIZER_FIELDS = {"world_model": "wm_opt", "actor": "actor_opt", "critic": "critic_opt"}
_TRAINING_FIELDS = ("return_norm", "reward_rms", "updates", "skipped")
_LEARNER_COUNTERS = {
    "env_steps": np.int64,
    "train_steps": np.int64,
    "train_credit": np.float64,
    "replay_records_loaded": np.int64,
}
# Keyword arguments of ``R2I.__init__`` itself (everything else must be a config field).
_OWN_KWARGS = (
    "policy",
    "env",
    "preset",
    "n_envs",
    "seed",
    "verbose",
    "tensorboard_log",
    "device",
    "policy_kwargs",
    "stats_window_size",
    "monitor_wrapper",
)

_cpu_note_shown = False
# Measured on this project's 2-core CPU (benchmarks/speed.py records the compile times).
_COMPILE_HINT = "about 40 s for the cpu preset and 1-2 min for the paper presets on 2 CPU cores"


# --------------------------------------------------------------------------- policy aliases


class R2IPolicy:
    """The networks R2I builds: encoders chosen per observation entry, then the world model
    and actor-critic of :class:`~r2i_agent.agent.Agent`.

    R2I has no torch policy module; these classes exist so that SB3's ``R2I("MlpPolicy",
    env)``, rl_zoo3's ``policy=`` hyperparameter and the ``policy_class`` that SB3 stores in
    the zip keep working. The encoders follow the observation space whichever alias is
    chosen: vectors, ``Discrete`` and ``MultiDiscrete`` entries get an MLP (one-hot for the
    discrete ones), uint8 images get a CNN.
    """


class MlpPolicy(R2IPolicy):
    """For vector, ``Discrete`` and ``MultiDiscrete`` observations (no images, no ``Dict``)."""


class CnnPolicy(R2IPolicy):
    """For uint8 image observations, HWC or CHW (not ``Dict``)."""


class MultiInputPolicy(R2IPolicy):
    """For ``Dict`` observations, any mix of vectors, discrete entries and images."""


def default_preset(observation_space: spaces.Space, action_space: spaces.Space) -> str:
    """The paper preset used when no ``preset`` is given.

    * ``"small"`` when the actions are continuous (a ``Box``): continuous control, where the
      paper uses its Small configuration (DMC);
    * otherwise ``"medium-memory"`` when any observation entry is a uint8 image (Memory Maze);
    * otherwise ``"small-memory"`` (vector memory tasks: BSuite, POPGym).

    All three are sized for a GPU; ``preset="cpu"`` is the one to use on a CPU-only machine.

    :param observation_space: the (wrapped) observation space.
    :param action_space: the action space.
    :return: a key of :data:`r2i_agent.config.PRESETS`.
    """
    if isinstance(action_space, spaces.Box):
        return "small"
    if obs_spec(observation_space).image_keys:
        return "medium-memory"
    return "small-memory"


# --------------------------------------------------------------------------- shared agents

# (config, obs space signature, action space signature) -> (Agent, jitted Agent.init).
# An ``Agent`` holds only static things (modules, optimisers, jitted functions), so models
# with the same config and spaces share one and compile each function once per process.
_AGENTS: dict[tuple, tuple[Agent, Any]] = {}
_MAX_AGENTS = 8


def _space_signature(space: spaces.Space) -> tuple:
    if isinstance(space, spaces.Dict):
        return ("Dict", tuple((key, _space_signature(sub)) for key, sub in space.spaces.items()))
    if isinstance(space, spaces.Box):
        return ("Box", space.shape, str(space.dtype), space.low.tobytes(), space.high.tobytes())
    if isinstance(space, spaces.Discrete):
        return ("Discrete", int(space.n), int(space.start))
    if isinstance(space, spaces.MultiDiscrete):
        return ("MultiDiscrete", space.nvec.shape, space.nvec.tobytes(), space.start.tobytes())
    return (type(space).__name__, repr(space))


def _shared_agent(
    config: R2IConfig, observation_space: spaces.Space, action_space: spaces.Space
) -> tuple[Agent, Any]:
    key = (config, _space_signature(observation_space), _space_signature(action_space))
    if key not in _AGENTS:
        if len(_AGENTS) >= _MAX_AGENTS:
            _AGENTS.pop(next(iter(_AGENTS)))
        agent = Agent(config, observation_space, action_space)
        _AGENTS[key] = (agent, agent.init)
    return _AGENTS[key]


# --------------------------------------------------------------------------- pytrees <-> tensors


def _tree_names(tree: Any) -> list[tuple[str, Any]]:
    """``(name, leaf)`` per leaf, named like a torch state_dict (``params.Dense_0.kernel``)."""
    named = [
        (jax.tree_util.keystr(path, simple=True, separator="."), leaf)
        for path, leaf in jax.tree_util.tree_leaves_with_path(tree)
    ]
    if len({name for name, _ in named}) != len(named):
        raise RuntimeError("Two pytree leaves map to the same state_dict name.")
    return named


def to_tensor(value: Any) -> th.Tensor:
    """A private copy of an array as a torch tensor, bit-exact.

    Dtypes torch cannot hold (bfloat16 from ml_dtypes, unsigned ints wider than 8 bits) are
    stored as the signed integer of the same width; :func:`from_tensor` views them back.
    """
    array = np.array(value, copy=True)
    if array.dtype.kind == "u" and array.dtype.itemsize > 1:
        array = array.view(f"int{8 * array.dtype.itemsize}")
    try:
        return th.from_numpy(array)
    except TypeError:
        return th.from_numpy(array.view(f"int{8 * array.dtype.itemsize}"))


def from_tensor(value: Any, like: Any, name: str) -> np.ndarray:
    """``value`` (a tensor or array) as a numpy array with the shape and dtype of ``like``.

    :raises ValueError: on a shape mismatch, or a dtype that cannot be converted exactly.
    """
    array = value.detach().cpu().numpy() if isinstance(value, th.Tensor) else np.asarray(value)
    want_dtype = np.dtype(like.dtype)
    want_shape = tuple(like.shape)
    if tuple(array.shape) != want_shape:
        raise ValueError(f"{name!r} has shape {tuple(array.shape)}, the model needs {want_shape}")
    if array.dtype != want_dtype:
        if (
            array.dtype.kind == "i"
            and want_dtype.kind in "uV"  # stored bit-exactly by ``to_tensor``
            and array.dtype.itemsize == want_dtype.itemsize
        ):
            array = array.view(want_dtype)
        elif array.dtype.kind == want_dtype.kind and array.dtype.kind in "fc":
            array = array.astype(want_dtype)
        else:
            raise ValueError(f"{name!r} has dtype {array.dtype}, the model needs {want_dtype}")
    return np.array(array, copy=True)


def tree_state_dict(tree: Any) -> dict[str, th.Tensor]:
    """A flat name -> tensor dict of a pytree (see :func:`_tree_names` for the names)."""
    return {name: to_tensor(leaf) for name, leaf in _tree_names(tree)}


def tree_from_state_dict(
    template: Any, state_dict: Mapping[str, Any], strict: bool = True, group: str = ""
) -> Any:
    """Rebuild ``template``'s pytree from a flat dict made by :func:`tree_state_dict`.

    :param template: a pytree with the wanted structure, shapes and dtypes (its values are
        kept for names missing from ``state_dict`` when ``strict=False``).
    :param state_dict: name -> tensor or array.
    :param strict: require exactly the template's names, as ``torch.nn.Module`` does.
    :param group: a name for error messages.
    :raises ValueError: naming the missing, unexpected or mismatched entries.
    """
    named = _tree_names(template)
    names = [name for name, _ in named]
    prefix = f"{group}: " if group else ""
    if strict:
        missing = sorted(set(names) - set(state_dict))
        unexpected = sorted(set(state_dict) - set(names))
        if missing or unexpected:
            raise ValueError(
                f"{prefix}parameter names do not match the model: missing {missing[:5]}"
                f"{' ...' if len(missing) > 5 else ''} ({len(missing)}), unexpected "
                f"{unexpected[:5]}{' ...' if len(unexpected) > 5 else ''} ({len(unexpected)})."
                " Was it saved by a model with another config or other spaces?"
            )
    leaves = []
    for name, like in named:
        if name in state_dict:
            try:
                leaves.append(from_tensor(state_dict[name], like, name))
            except ValueError as error:
                raise ValueError(f"{prefix}{error}") from None
        else:
            leaves.append(like)
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(template), leaves)


class ParameterGroup:
    """A torch-module-like view of one parameter group of an :class:`R2I` model.

    SB3's ``get_parameters`` / ``set_parameters`` / ``save`` / ``load`` call ``state_dict()``
    and ``load_state_dict(sd, strict=...)`` on the names from ``_get_torch_save_params``;
    this object answers them from (and into) the model's JAX state.
    """

    def __init__(self, model: R2I, name: str) -> None:
        self._model = model
        self._name = name

    def state_dict(self) -> dict[str, th.Tensor]:
        return tree_state_dict(self._model._group_tree(self._name))

    def load_state_dict(self, state_dict: Mapping[str, Any], strict: bool = True) -> None:
        template = self._model._group_tree(self._name)
        tree = tree_from_state_dict(template, state_dict, strict, self._name)
        self._model._set_group_trees({self._name: tree})

    def __repr__(self) -> str:  # cheap: W&B's callback str()s every attribute
        return f"ParameterGroup({self._name!r})"


# --------------------------------------------------------------------------- env helpers


class _NoEnv:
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


class _FaceLearner(Learner):
    """The core ``Learner`` plus one face concern: a loaded replay buffer counts as prefill."""

    replay_records_loaded = 0

    @property
    def prefilling(self) -> bool:
        return super().prefilling and self.replay_records_loaded < self.config.prefill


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
        return gym.make(env_id, **kwargs)

    return make


def _path_name(path: Any) -> str:
    return os.fspath(path) if isinstance(path, str | os.PathLike) else repr(path)


# --------------------------------------------------------------------------- the algorithm


class R2I(BaseAlgorithm):
    """R2I, "Recall to Imagine" (Samsami et al., "Mastering Memory Tasks with World Models",
    ICLR 2024, https://arxiv.org/abs/2403.04253): DreamerV3 with a world model built on
    S5-style state-space models (S3M), for tasks that need long memory.

    Its acting policy is recurrent: thread ``state`` and ``episode_start`` through
    :meth:`predict`, exactly as with sb3-contrib's ``RecurrentPPO`` (``evaluate_policy`` and
    ``EvalCallback`` already do). Calling ``predict(obs)`` without ``state`` gives an agent
    without memory.

    Construct it in any of these ways::

        R2I("RepeatPrevious-Hard", preset="cpu")          # env first
        R2I("MlpPolicy", env, seed=0)                     # SB3's (policy, env)
        R2I(policy="MlpPolicy", env=env, batch_size=16)   # keywords only, as rl_zoo3 does

    :param policy: ``"MlpPolicy"``, ``"CnnPolicy"``, ``"MultiInputPolicy"``, ``"auto"`` or one
        of the :class:`R2IPolicy` classes. The encoders always follow the observation space
        (see :class:`R2IPolicy`); the alias is checked against it. If the first positional
        argument is not a policy, it is taken as ``env`` and the policy is ``"auto"``.
    :param env: a gymnasium env id (``"r2i/RepeatPrevious-Hard-v0"``, ``"CartPole-v1"``), a
        bundled short name (``"RepeatPrevious-Hard"``, ``"MemoryLength-30"``; ``r2i envs``
        lists them), a ``gymnasium.Env`` or an SB3 ``VecEnv``. ``None`` only when loading.
        Envs are wrapped as SB3 does (``Monitor``, ``DummyVecEnv``, ``VecTransposeImage``);
        a ``VecEnv`` without episode statistics gets a ``VecMonitor``.
    :param preset: a named configuration: ``"small-memory"``, ``"popgym"``, ``"small"``,
        ``"medium-memory"`` (the paper's) or ``"cpu"`` (small enough for a laptop CPU). Default:
        :func:`default_preset` for the env's spaces.
    :param n_envs: copies of the env to run side by side, only for env ids and names.
    :param seed: seed of python, numpy, torch, the action space, the env and the JAX key.
        ``None`` picks a random one.
    :param verbose: 0 silent, 1 info (wrappers, device, the log table), 2 debug.
    :param tensorboard_log: folder for TensorBoard logs (needs the ``tensorboard`` package).
    :param device: ``"auto"`` (JAX's default device), ``"cpu"`` or ``"cuda"``/``"cuda:N"``.
        Without a GPU that JAX can use, ``"cuda"`` falls back to the CPU, as in SB3.
    :param policy_kwargs: config fields for the networks, e.g. ``{"units": 256,
        "state_size": 128}``; merged with ``**config_overrides``.
    :param stats_window_size: episodes averaged for ``rollout/ep_rew_mean`` and
        ``rollout/ep_len_mean``.
    :param monitor_wrapper: wrap envs in ``Monitor`` / ``VecMonitor`` for episode statistics
        (env ids are always ``Monitor``-wrapped, as ``make_vec_env`` does).
    :param _init_setup_model: build the networks now (SB3's ``load`` passes ``False``).
    :param config_overrides: any :class:`~r2i_agent.config.R2IConfig` field by name, e.g.
        ``train_ratio`` (replayed steps per env step), ``batch_size`` (sequences per batch),
        ``batch_length`` (steps per sequence), ``buffer_size`` (total env steps kept, over all
        envs), ``learning_starts`` (random-action env steps before training; 0 means
        ``batch_size * batch_length``), ``policy_features`` (``"output"``, ``"hidden"`` or
        ``"full"``), ``sequence_model`` (``"s3m"`` or ``"gru"``), ``units``, ``state_size``,
        ``model_lr``, ``actor_lr``, ``critic_lr``, ... (``r2i_agent.config.field_names()``).
    :raises TypeError: for an unknown keyword, or an observation / action space R2I cannot
        handle (the message says what is supported).
    :raises ValueError: for an unknown env name or preset, or an invalid value.
    """

    policy_aliases: ClassVar[dict[str, type]] = {  # type: ignore[assignment]
        "MlpPolicy": MlpPolicy,
        "CnnPolicy": CnnPolicy,
        "MultiInputPolicy": MultiInputPolicy,
    }

    config: R2IConfig

    def __init__(
        self,
        policy: str | type[R2IPolicy] | GymEnv | None = None,
        env: GymEnv | str | None = None,
        *,
        preset: str | None = None,
        n_envs: int = 1,
        seed: int | None = None,
        verbose: int = 0,
        tensorboard_log: str | None = None,
        device: th.device | str = "auto",
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        monitor_wrapper: bool = True,
        _init_setup_model: bool = True,
        **config_overrides: Any,
    ) -> None:
        _check_face_arguments(seed, verbose, preset, stats_window_size, tensorboard_log)
        _check_device_request(device)
        policy, env = self._split_policy_env(policy, env)
        venv = self._make_venv(env, n_envs, seed, verbose, monitor_wrapper)
        policy_class = self._resolve_policy(policy, venv)
        config = self._build_config(preset, venv, policy_kwargs, config_overrides)
        super().__init__(
            policy=policy_class,  # type: ignore[arg-type]
            env=venv,
            # SB3 bookkeeping only: R2I has three optimisers, set by model_lr, actor_lr and
            # critic_lr (config fields).
            learning_rate=config.world_model.model_lr,
            policy_kwargs=policy_kwargs,
            stats_window_size=stats_window_size,
            tensorboard_log=tensorboard_log,
            verbose=verbose,
            device=device,
            support_multi_env=True,
            monitor_wrapper=monitor_wrapper,
            seed=seed,
            supported_action_spaces=(spaces.Discrete, spaces.MultiDiscrete, spaces.Box),
        )
        self._r2i_format = SAVE_FORMAT
        self._config_data = config.to_dict()
        self._device_request = str(device)
        self._learner: _FaceLearner | None = None
        if _init_setup_model:
            self._setup_model()

    # ------------------------------------------------------------------ construction helpers
    @classmethod
    def _split_policy_env(cls, policy: Any, env: Any) -> tuple[Any, Any]:
        """Accept ``R2I(env)``, ``R2I(policy, env)`` and keyword-only construction."""
        if policy is None:
            return "auto", env
        if isinstance(policy, str) and (policy in cls.policy_aliases or policy == "auto"):
            return policy, env
        if isinstance(policy, type) and issubclass(policy, R2IPolicy):
            return policy, env
        if isinstance(policy, type):
            raise TypeError(
                f"R2I builds its own networks; policy={policy.__name__} is not supported. Use "
                f"'auto' or one of {sorted(cls.policy_aliases)} (tune the networks with config "
                "fields such as units=, state_size=, or policy_kwargs=)."
            )
        if env is not None:
            raise TypeError(
                f"R2I got two environments ({policy!r} and {env!r}). Call it as R2I(env, ...), "
                f"R2I(policy, env, ...) with policy in {sorted(cls.policy_aliases)} or 'auto', "
                "or with keywords only."
            )
        return "auto", policy

    def _make_venv(
        self, env: Any, n_envs: int, seed: int | None, verbose: int, monitor_wrapper: bool
    ) -> VecEnv | None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, int | np.integer) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}.")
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
            venv = make_vec_env(_make_env_fn(resolve_env_id(env)), n_envs=int(n_envs), seed=seed)
            obs_spec(venv.observation_space)
            action_spec(venv.action_space)
            return self._wrap_env(venv, verbose, monitor_wrapper)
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
        # Check the raw spaces first, so that unsupported ones fail with R2I's message.
        obs_spec(env.observation_space)
        action_spec(env.action_space)
        return self._wrap_env(env, verbose, monitor_wrapper)

    @classmethod
    def _resolve_policy(cls, policy: str | type[R2IPolicy], venv: VecEnv | None) -> type:
        if isinstance(policy, type):
            policy_class = policy
        elif policy == "auto":
            if venv is None:
                return MlpPolicy
            space = venv.observation_space
            if isinstance(space, spaces.Dict):
                return MultiInputPolicy
            return CnnPolicy if obs_spec(space).image_keys else MlpPolicy
        else:
            policy_class = cls.policy_aliases[policy]
        if venv is None:
            return policy_class
        space = venv.observation_space
        name = policy_class.__name__
        if isinstance(space, spaces.Dict):
            if policy_class is not MultiInputPolicy:
                raise ValueError(
                    f"You must use `MultiInputPolicy` (or 'auto') with a Dict observation space, "
                    f"not {name}."
                )
        elif policy_class is MultiInputPolicy:
            raise ValueError(
                f"MultiInputPolicy is for Dict observation spaces; this env observes {space}. "
                "Use 'MlpPolicy', 'CnnPolicy' or 'auto'."
            )
        elif obs_spec(space).image_keys and policy_class is MlpPolicy:
            raise ValueError(
                f"The observations {space} are uint8 images, which R2I encodes with a CNN: use "
                "'CnnPolicy' or 'auto'."
            )
        elif not obs_spec(space).image_keys and policy_class is CnnPolicy:
            raise ValueError(
                f"CnnPolicy needs uint8 image observations (H, W, C) or (C, H, W); this env "
                f"observes {space}. Use 'MlpPolicy' or 'auto'."
            )
        return policy_class

    def _build_config(
        self,
        preset: str | None,
        venv: VecEnv | None,
        policy_kwargs: dict[str, Any] | None,
        config_overrides: dict[str, Any],
    ) -> R2IConfig:
        overrides = dict(policy_kwargs or {})
        twice = sorted(set(overrides) & set(config_overrides))
        if twice:
            raise TypeError(f"{twice} given both as keywords and in policy_kwargs.")
        overrides.update(config_overrides)
        unknown = sorted(set(overrides) - (field_names() - {"preset"}))
        if unknown:
            raise TypeError(
                f"R2I got unexpected keyword argument(s) {unknown}. Valid keywords are R2I's own "
                f"({', '.join(_OWN_KWARGS)}) and any config field: "
                f"{', '.join(sorted(field_names() - {'preset'}))}."
            )
        if preset is None:
            if venv is None:
                preset = "small-memory"
            else:
                preset = default_preset(venv.observation_space, venv.action_space)
        elif preset not in PRESETS:
            raise ValueError(f"Unknown preset {preset!r}. Available presets: {', '.join(PRESETS)}.")
        config = get_preset(preset).override(**overrides)
        if venv is not None and "batch_length" not in overrides:
            # Presets with window_episodes (the cpu preset) replay whole episodes.
            config = config.fit_window(budget.episode_steps(venv))
        return config

    @staticmethod
    def _wrap_env(env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        """SB3's wrapping, plus a ``VecMonitor`` on a ``VecEnv`` without episode statistics,
        and a refusal of normalising ``VecNormalize`` wrappers (see below)."""
        if isinstance(env, gym.vector.VectorEnv):
            raise TypeError(
                "gymnasium.vector.VectorEnv is not supported; pass an SB3 VecEnv instead."
            )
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

    # ------------------------------------------------------------------ model setup
    def _setup_model(self, initialise: bool = True) -> None:
        """Build (or fetch the shared) agent, the train state and the core ``Learner``.

        :param initialise: initialise the parameters; ``load`` passes ``False`` and fills a
            zero template from the file instead.
        """
        config = R2IConfig.from_dict(self._config_data)
        self.config = config
        n_envs = int(self.n_envs)
        if config.buffer_size // n_envs < config.batch_length:
            raise ValueError(
                f"buffer_size={config.buffer_size} keeps {config.buffer_size // n_envs} steps per "
                f"env with n_envs={n_envs}, fewer than batch_length={config.batch_length}; raise "
                "buffer_size or lower batch_length."
            )
        self.set_random_seed(self.seed)
        enable_compilation_cache()
        self._jax_device = _jax_device(self._device_request)
        if self.verbose >= 1:
            print(f"R2I runs JAX on {self._jax_device}.")
            cpu_preset_note(self.preset, self._jax_device)
        agent, init = _shared_agent(config, self.observation_space, self.action_space)
        self._agent = agent
        seed = self.seed if self.seed is not None else int(np.random.SeedSequence().entropy % 2**31)
        # The same key derivation as Learner's, so ``init_key`` is the one it would use.
        _, init_key = jax.random.split(jax.random.key(seed))
        if initialise:
            state = init(init_key)
        else:
            state = jax.tree.map(
                lambda s: np.zeros(s.shape, s.dtype), jax.eval_shape(init, init_key)
            )
        state = jax.device_put(state, self._jax_device)
        venv = self.env
        if venv is None:
            venv = _NoEnv(n_envs, self.observation_space, self.action_space)
        self._learner = _FaceLearner(config, venv, seed=seed, agent=agent, state=state)  # type: ignore[arg-type]
        self._predict_key = jax.random.fold_in(jax.random.key(seed), 1)
        self._deterministic_key = jax.random.key(0)
        self._carry_template = agent.initial_carry(1)
        self._state_keys = tuple(
            k for k in ("hidden", "deter", "stoch", "logit") if k in self._carry_template
        ) + ("action",)

    def _excluded_save_params(self) -> list[str]:
        return [
            *super()._excluded_save_params(),
            "config",
            "_learner",
            "_agent",
            "_jax_device",
            "_device_request",
            "_predict_key",
            "_deterministic_key",
            "_carry_template",
            "_state_keys",
            *file_format.JSON_KEYS,  # written as plain JSON in file_format.JSON_ENTRY instead
        ]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return list(PARAM_GROUPS), []

    # The parameter groups, as SB3 finds them with ``recursive_getattr(model, name)``.
    world_model = property(lambda self: ParameterGroup(self, "world_model"))
    actor = property(lambda self: ParameterGroup(self, "actor"))
    critic = property(lambda self: ParameterGroup(self, "critic"))
    slow_critic = property(lambda self: ParameterGroup(self, "slow_critic"))
    optimizer = property(lambda self: ParameterGroup(self, "optimizer"))
    training_state = property(lambda self: ParameterGroup(self, "training_state"))

    @property
    def preset(self) -> str:
        """The name of the preset the config started from (``"small-memory"``, ``"cpu"``...)."""
        return self._config_data["preset"]

    @property
    def learner(self) -> Learner:
        """The core training loop this face drives (its replay, train state and counters)."""
        if self._learner is None:
            raise RuntimeError(
                "The model is not set up yet (constructed with _init_setup_model=False)."
            )
        return self._learner

    @property
    def train_state(self) -> TrainState:
        """The JAX train state: parameters, optimiser states, return normaliser, counters."""
        return self.learner.state

    @property
    def replay_buffer(self) -> SequenceReplay | None:
        """The sequence replay (per-env streams of step records), as SB3 tooling expects."""
        return None if self._learner is None else self._learner.replay

    @property
    def jax_device(self) -> jax.Device:
        """The JAX device the parameters live on (``device`` mapped to JAX)."""
        return self._jax_device

    def _group_tree(self, name: str) -> Any:
        """The pytree behind one parameter group (see ``PARAM_GROUPS``)."""
        learner = self.learner
        state = learner.state
        if name in _PARAM_FIELDS:
            return getattr(state, _PARAM_FIELDS[name])
        if name == "optimizer":
            return {group: getattr(state, f) for group, f in _OPTIMIZER_FIELDS.items()}
        if name == "training_state":
            return {
                **{f: getattr(state, f) for f in _TRAINING_FIELDS},
                "rng_key": jax.random.key_data(learner.key),
                **{c: dtype(getattr(learner, c)) for c, dtype in _LEARNER_COUNTERS.items()},
            }
        raise ValueError(f"Unknown parameter group {name!r}; R2I has {', '.join(PARAM_GROUPS)}.")

    def _set_group_trees(self, trees: Mapping[str, Any]) -> None:
        """Replace whole parameter groups (numpy pytrees shaped like ``_group_tree``'s)."""
        learner = self.learner
        put = lambda tree: jax.device_put(tree, self._jax_device)  # noqa: E731
        changes: dict[str, Any] = {}
        for name, tree in trees.items():
            if name in _PARAM_FIELDS:
                changes[_PARAM_FIELDS[name]] = put(tree)
            elif name == "optimizer":
                changes.update({f: put(tree[group]) for group, f in _OPTIMIZER_FIELDS.items()})
            elif name == "training_state":
                changes.update({f: put(tree[f]) for f in _TRAINING_FIELDS})
            else:
                raise ValueError(
                    f"Unknown parameter group {name!r}; R2I has {', '.join(PARAM_GROUPS)}."
                )
        learner.state = learner.state._replace(**changes)
        if "training_state" in trees:
            tree = trees["training_state"]
            impl = jax.random.key_impl(learner.key)
            learner.key = jax.random.wrap_key_data(np.asarray(tree["rng_key"]), impl=impl)
            for counter in _LEARNER_COUNTERS:
                setattr(learner, counter, np.asarray(tree[counter]).item())

    # ------------------------------------------------------------------ seeding, env
    def set_random_seed(self, seed: int | None = None) -> None:
        """Seed python, numpy, torch, the action space and the env (SB3), tolerating VecEnvs
        without ``seed`` (SuperSuit's ``ConcatVecEnv``). The JAX key is derived from ``seed``
        when the model is set up.

        :param seed: the seed; ``None`` does nothing.
        """
        if seed is None:
            return
        sb3_set_random_seed(seed, using_cuda=self.device.type == th.device("cuda").type)
        self.action_space.seed(seed)
        if self.env is not None:
            try:
                self.env.seed(seed)
            except AttributeError:
                # SuperSuit's ConcatVecEnv has no seed(); seed the sub-envs when creating them.
                if self.verbose >= 1:
                    print("The VecEnv has no seed(); seeding the action space and JAX only.")

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """Use ``env`` from now on; it must have the same spaces and number of envs.

        :param env: a gymnasium env or SB3 VecEnv (wrapped as in the constructor).
        :param force_reset: reset the env (and the agent's memory) before the next ``learn``.
        :raises AssertionError: if ``env`` has another number of envs (SB3's behaviour; use
            ``R2I.load(path, env=env)`` for that).
        :raises ValueError: if the spaces differ.
        """
        super().set_env(env, force_reset=force_reset)
        learner = self.learner
        learner.venv = self.env
        if force_reset:
            learner.obs = None

    # ------------------------------------------------------------------ learn
    def learn(
        self: SelfR2I,
        total_timesteps: int | None = None,
        callback: MaybeCallback = None,
        log_interval: int | None = 4,
        tb_log_name: str = "R2I",
        reset_num_timesteps: bool = True,
        progress_bar: bool | None = None,
    ) -> SelfR2I:
        """Collect experience and train (paper Algorithm 1), with SB3's callbacks and logger.

        Random actions fill the first ``learning_starts`` env steps of the model's life (not
        of each call); then every vector step acts with the policy and, at ``train_ratio``
        replayed steps per env step, runs gradient steps on ``batch_size`` sequences of
        ``batch_length`` steps. A rollout (``on_rollout_start`` ... ``on_rollout_end``) is the
        run of vector steps between two training phases.

        :param total_timesteps: env steps to collect (a lower bound: collection runs in
            multiples of ``n_envs``). ``None``: :attr:`default_budget`, the budget measured
            for this task and preset or the paper's for the env's suite
            (:func:`r2i_agent.budget.default_budget`), with a progress bar.
        :param callback: an SB3 callback, a list of them, or a function ``(locals, globals)``.
        :param log_interval: dump the logger every this many finished episodes (``None``:
            never; use e.g. ``LogEveryNTimesteps``).
        :param tb_log_name: the TensorBoard run name.
        :param reset_num_timesteps: start ``num_timesteps`` and the env afresh; ``False``
            continues both (e.g. after ``load``).
        :param progress_bar: show SB3's progress bar (tqdm and rich); ``None`` (default): only
            when ``total_timesteps`` is ``None``.
        :return: this model.

        Unless ``verbose=0``, the call prints an estimate of its remaining wall time once its
        first train steps are timed (:class:`r2i_agent.budget.LearnClock`), and announces the
        train step's one-off compile. A paper preset on a CPU whose estimate exceeds an hour
        also warns (``UserWarning``), whatever ``verbose`` is.
        """
        if self.env is None:
            raise ValueError(
                "R2I.learn() needs an environment; this model has none. Pass env= to "
                "R2I.load(path, env=...) or call model.set_env(env)."
            )
        learner = self.learner
        if total_timesteps is None:
            total_timesteps, source = self._default_budget()
            if self.verbose >= 1:
                print(f"R2I: training for {total_timesteps:,} env steps ({source}).")
            if progress_bar is None:
                progress_bar = True
        elif not _is_int(total_timesteps) or total_timesteps < 0:
            raise TypeError(
                f"total_timesteps must be a non-negative int or None, got {total_timesteps!r}."
            )
        progress_bar = bool(progress_bar)
        previous_obs = self._last_obs
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        cfg = self.config
        clock = budget.LearnClock(
            self.n_envs, cfg.train_ratio / (cfg.batch_size * cfg.batch_length)
        )
        estimated = False
        if learner.obs is None or self._last_obs is not previous_obs:
            learner.reset(obs=self._last_obs)  # SB3 just reset the env: start from that obs
        callback.on_training_start(locals(), globals())
        continue_training = True
        while continue_training and self.num_timesteps < total_timesteps:
            callback.on_rollout_start()
            gradient_steps = 0
            while self.num_timesteps < total_timesteps:
                tick = time.perf_counter()
                new_obs, rewards, dones, infos = learner.env_step(random=learner.prefilling)
                clock.acted(time.perf_counter() - tick)
                actions = to_env_action(self._agent.act_spec, learner.carry["action"])
                dones = np.asarray(dones).astype(bool)
                self.num_timesteps += self.n_envs
                callback.update_locals(locals())
                # As SB3: only a False return stops training, None does not.
                if callback.on_step() is False:
                    continue_training = False
                    break
                self._update_info_buffer(infos, dones)
                self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
                for done in dones:
                    if done:
                        self._episode_num += 1
                        if log_interval is not None and self._episode_num % log_interval == 0:
                            self.dump_logs()
                gradient_steps = learner.train_due()
                if gradient_steps:
                    break
            self._last_obs, self._last_episode_starts = learner.obs, learner.episode_start
            callback.on_rollout_end()
            if continue_training and gradient_steps:
                self._timed_train(gradient_steps, clock, progress_bar)
                if not estimated and clock.ready():
                    estimated = True
                    self._report_estimate(clock, total_timesteps - self.num_timesteps)
        callback.on_training_end()
        return self

    @property
    def default_budget(self) -> int:
        """Env steps ``learn()`` runs for without ``total_timesteps``: measured for this task
        and preset where that was done, else the paper's budget for the env's suite
        (:func:`r2i_agent.budget.default_budget`, which documents the sources).

        :raises ValueError: for an env outside the bundled, Atari, DMC and Memory Maze suites.
        """
        return self._default_budget()[0]

    def _default_budget(self) -> tuple[int, str]:
        env_id = None
        if self.env is not None:
            with contextlib.suppress(AttributeError, NotImplementedError, IndexError):
                spec = self.env.get_attr("spec")[0]
                env_id = getattr(spec, "id", None)
        return budget.default_budget(env_id, self.preset)

    def _timed_train(self, gradient_steps: int, clock: budget.LearnClock, announce: bool) -> None:
        """``train``, timed for the estimate; the process's first (compiling) step is not."""
        agent = self._agent
        if not getattr(agent, "train_step_compiled", False):
            loud = self.verbose >= 1 or announce
            if loud:
                print(
                    f"R2I: compiling the train step (once per process and config; "
                    f"{_COMPILE_HINT}; later runs load it from the XLA cache)...",
                    flush=True,
                )
            tick = time.perf_counter()
            self.train(1)
            agent.train_step_compiled = True
            if loud:
                print(f"R2I: train step compiled and run in {time.perf_counter() - tick:.1f} s.")
            gradient_steps -= 1
        if gradient_steps:
            tick = time.perf_counter()
            self.train(gradient_steps)
            clock.trained(time.perf_counter() - tick, gradient_steps)

    def _report_estimate(self, clock: budget.LearnClock, env_steps_left: int) -> None:
        """Print the time left (verbose >= 1); warn when a paper preset on a CPU needs > 1 h."""
        text = clock.summary(env_steps_left)
        if self.verbose >= 1:
            print(f"R2I: {text}.", flush=True)
        if (
            self.preset != "cpu"
            and self._jax_device.platform == "cpu"
            and clock.remaining_s(env_steps_left) > 3600
        ):
            warnings.warn(
                f"R2I preset {self.preset!r} is the paper's, sized for a GPU, and JAX runs on a "
                f"CPU here: {text}. On a CPU use preset='cpu' (R2I(env, preset='cpu')).",
                UserWarning,
                stacklevel=3,
            )

    def train(self, gradient_steps: int) -> None:
        """Run ``gradient_steps`` jitted train steps (world model, then actor and critic) on
        fresh replay batches, and record every loss term under ``train/``.

        :param gradient_steps: number of train steps.
        """
        metrics = self.learner.train(gradient_steps)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, value in metrics.items():
            self.logger.record(train_log_key(key), value)

    def dump_logs(self) -> None:
        """Record the ``time/`` and ``rollout/`` keys and write the logger (as SB3's off-policy
        algorithms do); ``LogEveryNTimesteps`` calls this."""
        assert self.ep_info_buffer is not None and self.ep_success_buffer is not None
        elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / elapsed)
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        if len(self.ep_info_buffer) > 0 and len(self.ep_info_buffer[0]) > 0:
            self.logger.record(
                "rollout/ep_rew_mean", safe_mean([info["r"] for info in self.ep_info_buffer])
            )
            self.logger.record(
                "rollout/ep_len_mean", safe_mean([info["l"] for info in self.ep_info_buffer])
            )
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        if len(self.ep_success_buffer) > 0:
            self.logger.record("rollout/success_rate", safe_mean(self.ep_success_buffer))
        self.logger.dump(step=self.num_timesteps)

    # ------------------------------------------------------------------ predict
    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | bool | None = None,
        deterministic: bool = False,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
        """The policy's action and the next recurrent state, as sb3-contrib's RecurrentPPO.

        Inference loop::

            obs = vec_env.reset()
            state, episode_start = None, np.ones(vec_env.num_envs, bool)
            while True:
                action, state = model.predict(obs, state=state, episode_start=episode_start)
                obs, rewards, dones, infos = vec_env.step(action)
                episode_start = dones

        The state is a tuple of numpy arrays, batch first: for the S3M ``(hidden complex64
        (n, L, P) the SSM states of all layers, deter (n, D) the output state h, stoch (n, S, K)
        and logit (n, S, K) the last posterior latent, action (n,) or (n, A) the previous
        action)``; the GRU has no ``hidden``. Training state is never touched.

        :param observation: one observation, or a batch ``(n_envs, ...)`` (a dict of them for
            ``Dict`` spaces). Images may be HWC or CHW.
        :param state: the state the previous call returned; ``None`` means the initial state
            for every env.
        :param episode_start: where true, env i's state is reset before ``observation[i]`` is
            consumed (i.e. pass the previous step's ``dones``). A bool, a sequence, or a bool /
            uint8 / float array; ``None`` means no reset.
        :param deterministic: take the actor's mode (and a fixed key for the latent sample, so
            that the same inputs give the same action); otherwise sample.
        :return: the actions (un-batched for an un-batched observation) and the next state.
        """
        agent = self._agent
        obs, vectorized, n = self._batch_observation(observation)
        if state is None:
            carry = {
                k: np.zeros((n, *v.shape[1:]), v.dtype) for k, v in self._carry_template.items()
            }
            is_first = np.ones(n, bool)
        else:
            carry = self._carry_from_state(state, n)
            is_first = _episode_starts(episode_start, n)
        if deterministic:
            key = self._deterministic_key
        else:
            self._predict_key, key = jax.random.split(self._predict_key)
        params = (self.train_state.wm_params, self.train_state.actor_params)
        new_carry, action = agent.policy_step(
            params, carry, obs, is_first, key, deterministic=bool(deterministic)
        )
        core_action = np.asarray(action)
        env_action = to_env_action(agent.act_spec, core_action)
        new_state = tuple(
            np.asarray(new_carry[k]).astype(agent.action_dtype)
            if k == "action"
            else np.asarray(new_carry[k])
            for k in self._state_keys
        )
        if not vectorized:
            env_action = env_action.squeeze(axis=0)  # as SB3: a 0-d array for Discrete
        return env_action, new_state

    def _batch_observation(self, observation: Any) -> tuple[dict[str, np.ndarray], bool, int]:
        """Observation(s) -> (the core's obs dict, batched (n, ...), was it vectorized, n)."""
        space = self.observation_space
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
        obs = obs_to_dict(self._agent, batched)
        row = "observation" if vectorized else ""  # outside the space, or non-finite: error
        check_observations(space, obs, "predict", row_name=row)
        dtypes = {k.name: k.dtype for k in self._agent.obs_spec.keys}
        obs = {name: np.asarray(value, dtypes[name]) for name, value in obs.items()}
        return obs, vectorized, len(next(iter(obs.values())))

    def _carry_from_state(self, state: Any, n: int) -> dict[str, np.ndarray]:
        keys = self._state_keys
        if not isinstance(state, tuple | list) or len(state) != len(keys):
            raise ValueError(
                f"state must be the tuple predict() returned, ({', '.join(keys)}); got "
                f"{type(state).__name__}"
                + (f" of length {len(state)}" if isinstance(state, tuple | list) else "")
                + ". Pass state=None to start from the initial state."
            )
        carry = {}
        for key, value in zip(keys, state):
            like = self._carry_template[key]
            value = np.asarray(value)
            want = (n, *like.shape[1:])
            if value.shape != want:
                raise ValueError(
                    f"state entry {key!r} has shape {value.shape}, expected {want} for {n} "
                    "observation(s). Pass the state the previous predict() returned for the "
                    "same number of envs, or state=None."
                )
            carry[key] = value.astype(like.dtype, copy=False)
        return carry

    # ------------------------------------------------------------------ persistence
    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """Save the model in SB3's zip format, atomically.

        Members: ``data`` (JSON of the attributes, with the config), ``<group>.pth`` for each
        of ``world_model``, ``actor``, ``critic``, ``slow_critic``, ``optimizer`` and
        ``training_state`` (flat name -> tensor dicts: ``torch.load(f, weights_only=True)``
        reads them), and SB3's version and system info. The replay buffer is not included
        (see :meth:`save_replay_buffer`). A path is written to a temporary file in the same
        folder and moved into place, so a crash never leaves a half-written model.

        :param path: a path (``.zip`` is appended when it has no suffix) or a writable
            binary file object.
        :param exclude: attribute names to leave out, in addition to the default ones.
        :param include: attribute names to save although excluded by default.
        """
        alias = self.policy_class.__name__
        encoded = file_format.encode_entries(
            self.__dict__, alias if alias in self.policy_aliases else "auto"
        )
        setattr(self, file_format.JSON_ENTRY, encoded)
        try:
            if not isinstance(path, str | os.PathLike):
                super().save(path, exclude=exclude, include=include)
                return
            target = pathlib.Path(path)
            if target.suffix == "":
                target = target.with_name(target.name + ".zip")
            target.parent.mkdir(parents=True, exist_ok=True)
            save = super().save
            atomic_write(target, lambda f: save(f, exclude=exclude, include=include))
        finally:
            delattr(self, file_format.JSON_ENTRY)

    def set_parameters(
        self,
        load_path_or_dict: str | pathlib.Path | io.BufferedIOBase | dict[str, Any],
        exact_match: bool = True,
        device: th.device | str = "auto",
    ) -> None:
        """Load parameter groups from a saved model or a ``get_parameters()``-style dict.

        :param load_path_or_dict: a zip written by :meth:`save`, or ``{group: {name: tensor}}``.
        :param exact_match: require every group and every name (``False`` updates what is given).
        :param device: where torch puts the tensors while reading the zip.
        :raises ValueError: naming the file and the unknown, missing or mismatched entries.
        """
        if isinstance(load_path_or_dict, dict):
            params, source = load_path_or_dict, "the given dict"
        else:
            source = _path_name(load_path_or_dict)
            archive = _check_archive(load_path_or_dict)
            _, params, _, _ = _read_zip(archive, device=device, load_data=False)
        check_finite_tree(params, f"parameters from {source}")
        unknown = sorted(set(params) - set(PARAM_GROUPS))
        if unknown:
            raise ValueError(
                f"Cannot set parameters from {source}: unknown group(s) {unknown}; R2I has "
                f"{', '.join(PARAM_GROUPS)}."
            )
        missing = sorted(set(PARAM_GROUPS) - set(params))
        if exact_match and missing:
            raise ValueError(
                f"Cannot set parameters from {source}: missing group(s) {missing} "
                "(pass exact_match=False to update only some groups)."
            )
        trees = {}
        for name, state_dict in params.items():
            try:
                trees[name] = tree_from_state_dict(
                    self._group_tree(name), state_dict, exact_match, name
                )
            except ValueError as error:
                raise ValueError(f"Cannot set parameters from {source}: {error}") from None
        self._set_group_trees(trees)

    @classmethod
    def load(  # type: ignore[override]
        cls: type[SelfR2I],
        path: str | pathlib.Path | io.BufferedIOBase,
        env: GymEnv | None = None,
        device: th.device | str = "auto",
        custom_objects: dict[str, Any] | None = None,
        print_system_info: bool = False,
        force_reset: bool = True,
        allow_pickle: bool = False,
        **kwargs: Any,
    ) -> SelfR2I:
        """Load a model written by :meth:`save` (SB3's ``load`` semantics, clearer errors).

        To continue training exactly where it stopped::

            model = R2I.load("model.zip", env=env)
            model.load_replay_buffer("replay.pkl")   # optional, see save_replay_buffer
            model.learn(n, reset_num_timesteps=False)

        :param path: the zip (``.zip`` may be left out) or a readable binary file object.
        :param env: the env to continue on; its spaces must match, its number of envs may
            differ. ``None`` gives a model for ``predict`` (and ``set_env`` later).
        :param device: ``"auto"``, ``"cpu"`` or ``"cuda"`` (see the constructor).
        :param custom_objects: values that replace stored attributes without unpickling them.
        :param print_system_info: print the saving and the current system's versions.
        :param force_reset: reset the env before the next ``learn``.
        :param allow_pickle: unpickle the file's ``data`` entries as SB3 does. **This runs any
            code the file holds**: only for trusted files written by other tools. By default
            entries are read by :mod:`r2i_agent.safe_pickle`, which resolves only the spaces,
            arrays, deques and policy aliases R2I writes and refuses anything else unrun
            (ignored with a ``UserWarning``; a refused space is an error).
        :param kwargs: attributes to change (e.g. ``verbose``, ``tensorboard_log``) and config
            fields that do not change the networks (e.g. ``train_ratio``, ``batch_size``).
        :raises ValueError: naming the file, for a missing member, a truncated, corrupt or
            foreign file, or an env whose spaces differ from the model's.
        """
        name = _path_name(path)
        if print_system_info:
            print("== CURRENT SYSTEM INFO ==")
            get_system_info()
        path = _check_archive(path)
        data, params, _, refused = _read_zip(
            path, device=device, custom_objects=custom_objects,
            print_system_info=print_system_info, allow_pickle=allow_pickle,
        )  # fmt: skip
        check_finite_tree(params or {}, f"R2I model from {name}")
        for key in ("observation_space", "action_space"):
            if key in refused:
                raise ValueError(
                    f"Cannot load R2I model from {name}: its {key} was not read: "
                    f"{refused[key]}. R2I.save never writes such a pickle, so the file was "
                    "written by other code or tampered with. Only if you trust it, "
                    "R2I.load(path, allow_pickle=True) unpickles it (running its code)."
                )
        if refused:
            reasons = "; ".join(f"{k}: {v}" for k, v in sorted(refused.items()))
            warnings.warn(
                f"R2I.load ignored data entries of {name} that would run code from the file "
                f"({reasons}). Pass allow_pickle=True only for a file you trust.",
                UserWarning,
                stacklevel=2,
            )
        if data is None or "observation_space" not in data or "action_space" not in data:
            raise ValueError(f"Cannot load R2I model from {name}: its data lacks the spaces.")
        for key in ("observation_space", "action_space"):
            data[key] = _convert_space(data[key])
        if "policy_kwargs" in kwargs and kwargs["policy_kwargs"] != data.get("policy_kwargs"):
            raise ValueError(
                f"The specified policy_kwargs {kwargs['policy_kwargs']} differ from those "
                f"stored in {name}: {data.get('policy_kwargs')}."
            )
        if env is not None:
            env = cls._wrap_env(env, data.get("verbose", 0))
            try:
                check_for_correct_spaces(env, data["observation_space"], data["action_space"])
            except ValueError as error:
                raise ValueError(
                    f"Cannot load R2I model from {name} onto this env: {error}. The model was "
                    f"trained with observation_space={data['observation_space']} and "
                    f"action_space={data['action_space']}."
                ) from None
            if force_reset:
                data["_last_obs"] = None
            data["n_envs"] = env.num_envs
        elif "env" in data:
            env = data["env"]
        policy = data.pop("policy_class", "auto")  # an alias (format 2) or the class
        model = cls(policy=policy, env=env, device=device, _init_setup_model=False)
        model.__dict__.update(data)
        config_fields = field_names()
        config_updates = {k: v for k, v in kwargs.items() if k in config_fields}
        attributes = {k: v for k, v in kwargs.items() if k not in config_fields}
        unknown = sorted(k for k in attributes if k not in model.__dict__)
        if unknown:
            raise TypeError(
                f"R2I.load() got unexpected keyword argument(s) {unknown}: pass saved attributes "
                "(e.g. verbose, tensorboard_log, seed) or config fields (e.g. train_ratio)."
            )
        model.__dict__.update(attributes)
        if config_updates:
            config = R2IConfig.from_dict(model._config_data).override(**config_updates)
            model._config_data = config.to_dict()
        model._setup_model(initialise=False)
        try:
            model.set_parameters(params, exact_match=True)
        except ValueError as error:
            raise ValueError(f"Cannot load R2I model from {name}: {error}") from None
        return model

    def save_replay_buffer(self, path: str | os.PathLike[str]) -> None:
        """Save the replay buffer (``.pkl`` is appended when the path has no suffix).

        The file is ``SequenceReplay``'s own ``.npz`` archive (no pickle), written atomically;
        it holds the streams, their flags and the sampling RNG state.

        :param path: where to write.
        """
        self.learner.replay.save(_with_suffix(path, ".pkl"))

    def load_replay_buffer(self, path: str | os.PathLike[str]) -> None:
        """Load a replay buffer written by :meth:`save_replay_buffer`.

        A buffer holding at least the prefill (``learning_starts``) counts as the prefill, so
        training starts at once. The env is reset before the next ``learn`` so that the
        buffer's streams continue with a fresh episode.

        :param path: the file (``.pkl`` may be left out).
        :raises ValueError: if the file is not a replay buffer, or was recorded with another
            number of envs or other spaces.
        """
        file = _with_suffix(path, ".pkl")
        if not os.path.exists(file) and os.path.exists(path):
            file = os.fspath(path)
        replay = SequenceReplay.load(file)
        learner = self.learner
        if replay.n_envs != self.n_envs:
            raise ValueError(
                f"The replay buffer {file!r} holds {replay.n_envs} env streams but the model runs "
                f"{self.n_envs} envs; load it into a model with n_envs={replay.n_envs}."
            )
        expected = self._agent.dummy_batch(1, 1)
        if replay.keys:
            # SequenceReplay has no public per-key layout; state_dict() would copy every array.
            stored = replay._state(copy=False)["data"]
            layout = {k: (v.shape[2:], v.dtype) for k, v in stored.items()}
            want = {k: (v.shape[2:], v.dtype) for k, v in expected.items()}
            if layout != want:
                raise ValueError(
                    f"The replay buffer {file!r} was recorded with other spaces: its records "
                    f"are {layout}, this model's are {want}."
                )
        learner.replay = replay
        learner.replay_records_loaded = len(replay)
        self._last_obs = None
        learner.obs = None

    def __repr__(self) -> str:
        preset, n_envs = getattr(self, "preset", "?"), getattr(self, "n_envs", "?")
        return f"R2I(preset={preset!r}, n_envs={n_envs})"


# --------------------------------------------------------------------------- module helpers


def train_log_key(metric: str) -> str:
    """A core metric name -> its SB3 logger key: ``loss/actor`` -> ``train/actor_loss``,
    ``loss/dec/obs`` -> ``train/dec_obs_loss``, ``actor/entropy`` -> ``train/actor_entropy``."""
    if metric.startswith("train/"):
        return metric
    if metric.startswith("loss/"):
        return f"train/{metric[len('loss/') :].replace('/', '_')}_loss"
    return f"train/{metric.replace('/', '_')}"


def cpu_preset_note(preset: str, device: jax.Device) -> bool:
    """Print, once per process, that ``preset="cpu"`` suits a CPU-only machine better than a
    paper preset. Returns whether it printed."""
    global _cpu_note_shown
    if _cpu_note_shown or preset == "cpu" or device.platform != "cpu":
        return False
    _cpu_note_shown = True
    print(
        f'Note: preset "{preset}" is the paper\'s configuration, sized for a GPU. JAX has only a '
        'CPU here; preset="cpu" learns the bundled memory tasks on a laptop CPU in minutes: '
        'R2I(env, preset="cpu").'
    )
    return True


def _episode_starts(episode_start: Any, n: int) -> np.ndarray:
    if episode_start is None:
        return np.zeros(n, bool)
    starts = np.asarray(episode_start).astype(bool).reshape(-1)
    if starts.size == 1:
        return np.full(n, bool(starts[0]))
    if starts.size != n:
        raise ValueError(f"episode_start has {starts.size} entries for {n} observation(s).")
    return starts


def _check_device_request(device: Any) -> str:
    """``device`` as text, or ``ValueError`` unless it is 'auto', 'cpu', 'cuda' or 'cuda:N'
    (strings or ``torch.device``), checked before torch or JAX parse it."""
    if not isinstance(device, str | th.device):
        raise TypeError(f"device must be a string or torch.device, got {type(device).__name__}.")
    kind, colon, index = str(device).lower().partition(":")
    if kind not in ("auto", "cpu", "cuda", "gpu") or (colon and not index.isdigit()):
        raise ValueError(f"Unknown device {device!r}: R2I runs on 'auto', 'cpu' or 'cuda[:N]'.")
    return str(device)


def _check_face_arguments(
    seed: Any, verbose: Any, preset: Any, stats_window_size: Any, tensorboard_log: Any
) -> None:
    """``TypeError`` naming the argument, for the constructor's own (non-config) arguments."""
    checks = {
        "seed": (seed, seed is None or _is_int(seed), "None or an int"),
        "verbose": (verbose, _is_int(verbose), "an int (0, 1 or 2)"),
        "preset": (preset, preset is None or isinstance(preset, str), "None or a preset name"),
        "stats_window_size": (stats_window_size, _is_int(stats_window_size), "an int"),
        "tensorboard_log": (
            tensorboard_log,
            tensorboard_log is None or isinstance(tensorboard_log, str | os.PathLike),
            "None or a folder path",
        ),
    }
    for name, (value, ok, kind) in checks.items():
        if not ok:
            raise TypeError(f"{name} must be {kind}, got {value!r} ({type(value).__name__}).")


def _is_int(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def _jax_device(request: str) -> jax.Device:
    text = _check_device_request(request).lower()
    kind, _, index = text.partition(":")
    if kind == "auto":
        return jax.devices()[0]
    if kind == "cpu":
        return jax.devices("cpu")[0]
    if kind in ("cuda", "gpu"):
        try:
            gpus = jax.devices("gpu")
        except RuntimeError:
            gpus = []
        if not gpus:
            return jax.devices("cpu")[0]  # as SB3's get_device: no GPU, so the CPU
        i = int(index or 0)
        if i >= len(gpus):
            raise ValueError(f"device={request!r}: JAX sees {len(gpus)} GPU(s).")
        return gpus[i]
    raise ValueError(f"Unknown device {request!r}: R2I runs on 'auto', 'cpu' or 'cuda[:N]'.")


def _with_suffix(path: str | os.PathLike[str], suffix: str) -> str:
    if not isinstance(path, str | os.PathLike):
        raise TypeError(f"Expected a file path, got {type(path).__name__}.")
    text = os.fspath(path)
    return text if pathlib.Path(text).suffix else text + suffix


def _check_archive(path: Any) -> Any:
    """Check that ``path`` is an intact zip written by ``R2I.save``; return what to read.

    :raises FileNotFoundError: if there is no such file.
    :raises ValueError: naming the file and the problem.
    """
    name = _path_name(path)
    source = path
    if isinstance(path, str | os.PathLike):
        source = pathlib.Path(path)
        if not source.exists() and source.with_name(source.name + ".zip").exists():
            source = source.with_name(source.name + ".zip")
            name = str(source)
        if not source.exists():
            raise FileNotFoundError(f"No R2I model at {name}.")
        if source.is_dir():
            raise ValueError(f"Cannot load R2I model from {name}: it is a folder.")
    position = None if isinstance(source, pathlib.Path) else source.tell()
    problem = f"Cannot load R2I model from {name}"
    try:
        with zipfile.ZipFile(source) as archive:
            members = archive.namelist()
            corrupt = archive.testzip()
            data_text = archive.read("data") if "data" in members else None
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as error:
        raise ValueError(
            f"{problem}: it is not a zip archive, or it is truncated ({error})."
        ) from None
    finally:
        if position is not None:
            source.seek(position)
    if corrupt is not None:
        raise ValueError(f"{problem}: member {corrupt!r} is corrupt (its CRC check fails).")
    if data_text is None:
        raise ValueError(
            f"{problem}: it has no 'data' member, so it was not written by R2I.save "
            f"(members: {members[:8]})."
        )
    try:
        data = json.loads(data_text)
    except ValueError:
        raise ValueError(f"{problem}: its 'data' member is not JSON.") from None
    if not isinstance(data, dict) or "_r2i_format" not in data:
        policy = data.get("policy_class", {}) if isinstance(data, dict) else {}
        module = policy.get("__module__") if isinstance(policy, dict) else None
        origin = f" (its policy comes from {module})" if module else ""
        raise ValueError(
            f"{problem}: it is not an R2I model{origin}; it has no R2I format marker. "
            "Load it with the algorithm that saved it."
        )
    if not isinstance(data["_r2i_format"], int) or data["_r2i_format"] > SAVE_FORMAT:
        raise ValueError(
            f"{problem}: it has format {data['_r2i_format']!r}, newer than this r2i-agent "
            f"reads ({SAVE_FORMAT}); upgrade r2i-agent."
        )
    absent = [f"{group}.pth" for group in PARAM_GROUPS if f"{group}.pth" not in members]
    if absent:
        raise ValueError(f"{problem}: members {absent} are missing (the file is incomplete).")
    return source


def _read_zip(
    path: Any,
    load_data: bool = True,
    custom_objects: dict[str, Any] | None = None,
    allow_pickle: bool = False,
    **kwargs: Any,
) -> tuple[dict[str, Any] | None, dict[str, Any], Any, dict[str, str]]:
    """The ``data`` attributes (read by :func:`r2i_agent.safe_pickle.read_data`: no code from
    the file runs unless ``allow_pickle``), the parameter groups (SB3's
    ``load_from_zip_file``, ``torch.load(weights_only=True)``), the torch variables and the
    data entries refused; errors while reading members become ``ValueError``."""
    try:
        data, refused = None, {}
        if load_data:
            position = None if isinstance(path, str | os.PathLike) else path.tell()
            with zipfile.ZipFile(path) as archive:
                text = archive.read("data")
            if position is not None:
                path.seek(position)
            data, refused = safe_pickle.read_data(text, custom_objects, allow_pickle)
            data = file_format.decode_entries(data)  # format 2: the plain-JSON attributes
            data.update(custom_objects or {})  # which still replace what the file holds
        _, params, variables = load_from_zip_file(path, load_data=False, **kwargs)
        return data, params, variables, refused
    except Exception as error:  # torch/pickle errors from a damaged .pth, zip errors...
        raise ValueError(
            f"Cannot load R2I model from {_path_name(path)}: a member could not be read "
            f"({type(error).__name__}: {error})."
        ) from None
