"""``R2I``: the R2I agent behind Stable-Baselines3's ``BaseAlgorithm`` face.

SB3 owns the env wrapping, callbacks, logger, progress bar and the zip format; the JAX core
(:class:`~r2i_agent.agent.Agent` driven by :class:`~r2i_agent.train.Learner`) owns the
numbers. The face converts between the two:

* construction: an env id, bundled short name, gymnasium env or SB3 ``VecEnv``, a preset and
  any :class:`~r2i_agent.config.R2IConfig` field as a keyword (env resolution and wrapping,
  the policy aliases, the preset and the device: :mod:`r2i_agent.construction`);
* ``learn``: SB3's callback protocol and logger keys around ``Learner.env_step`` /
  ``Learner.train``;
* ``predict``: recurrent, with the carry returned to the caller as a tuple of numpy arrays;
* ``save`` / ``load``: SB3's zip, with every JAX pytree (parameters, optimiser states,
  return-normaliser statistics, PRNG key, step counters) stored as flat name -> tensor dicts
  that ``torch.load(member, weights_only=True)`` reads without any JAX code; the ``data``
  member is read by :mod:`r2i_agent.safe_pickle`, so loading runs no code from the file
  (:mod:`r2i_agent.persistence`, which documents the file format).

Everything SB3 tooling reads (``num_timesteps``, ``ep_info_buffer``, ``get_env``,
``replay_buffer``, ``logger``, ``dump_logs``...) behaves as it does for SB3's own algorithms.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Mapping
from typing import Any, ClassVar, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.preprocessing import maybe_transpose
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import is_vectorized_observation
from stable_baselines3.common.utils import set_random_seed as sb3_set_random_seed

from r2i_agent import budget, distributed
from r2i_agent.agent import TrainState, split_key
from r2i_agent.checks import carry_from_state, check_observations, episode_starts
from r2i_agent.config import R2IConfig
from r2i_agent.construction import (
    CnnPolicy,
    ConstructionMixin,
    MlpPolicy,
    MultiInputPolicy,
    R2IPolicy,
    _check_device_request,
    _check_face_arguments,
    _FaceLearner,
    _is_int,
    default_preset,
)
from r2i_agent.construction import cpu_preset_note as cpu_preset_note  # re-exported
from r2i_agent.file_format import from_tensor as from_tensor  # re-exported
from r2i_agent.file_format import to_tensor as to_tensor  # re-exported
from r2i_agent.file_format import tree_from_state_dict as tree_from_state_dict  # re-exported
from r2i_agent.file_format import tree_state_dict as tree_state_dict  # re-exported
from r2i_agent.interrupt import DeferredInterrupt, close_progress_bars
from r2i_agent.loops import LoopMixin
from r2i_agent.loops import train_log_key as train_log_key  # re-exported
from r2i_agent.persistence import PARAM_GROUPS as PARAM_GROUPS  # re-exported
from r2i_agent.persistence import SAVE_FORMAT, PersistenceMixin
from r2i_agent.replay import SequenceReplay
from r2i_agent.spaces import to_env_action
from r2i_agent.train import Learner, obs_to_dict
from r2i_agent.workers import resolve_overlap

__all__ = [
    "R2I",
    "CnnPolicy",
    "MlpPolicy",
    "MultiInputPolicy",
    "R2IPolicy",
    "default_preset",
]

SelfR2I = TypeVar("SelfR2I", bound="R2I")

# --------------------------------------------------------------------------- the algorithm


class R2I(ConstructionMixin, PersistenceMixin, LoopMixin, BaseAlgorithm):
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
    :param vec_env_cls: how env ids and names are vectorised, as in ``make_vec_env``:
        ``"dummy"`` (default, in this process), ``"subproc"`` (one worker process per env,
        SB3's ``SubprocVecEnv``) or a ``VecEnv`` class.
    :param overlap: step the envs while training: each train phase runs on batches drawn
        before it while a thread collects the next rollout with the parameters from before
        the phase (:mod:`r2i_agent.workers`; callbacks see those steps after the phase).
        ``None`` (default): on exactly when the envs step in worker processes (a
        ``SubprocVecEnv``).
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
    :param devices: data parallel over ``N`` local devices or ``"all"`` (of every process):
        batches sharded, parameters replicated (:mod:`r2i_agent.distributed`).
    :param replay_dir: keep the replay in chunked files there, not in RAM (locked, crash safe;
        ``R2I.load(..., replay_dir=...)`` resumes it; :mod:`r2i_agent.replay_disk`).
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
        vec_env_cls: str | type | None = None,
        overlap: bool | None = None,
        seed: int | None = None,
        verbose: int = 0,
        tensorboard_log: str | None = None,
        device: th.device | str = "auto",
        policy_kwargs: dict[str, Any] | None = None,
        stats_window_size: int = 100,
        monitor_wrapper: bool = True,
        devices: int | str | None = None,
        replay_dir: str | os.PathLike[str] | None = None,
        _init_setup_model: bool = True,
        **config_overrides: Any,
    ) -> None:
        _check_face_arguments(seed, verbose, preset, stats_window_size, tensorboard_log)
        _check_device_request(device)
        distributed.initialize_from_env()  # several hosts: R2I_COORDINATOR_ADDRESS etc.
        policy, env = self._split_policy_env(policy, env)
        # Each process of a multi-host run steps its own envs.
        env_seed = None if seed is None else distributed.process_seed(seed)
        venv = self._make_venv(env, n_envs, env_seed, verbose, monitor_wrapper, vec_env_cls)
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
        self._devices_request = devices
        self._replay_dir = None if replay_dir is None else os.fspath(replay_dir)
        resolve_overlap(overlap, None)  # a clear error now for a bad value
        self.overlap = overlap
        self._parallel: distributed.DataParallel | None = None
        self._learner: _FaceLearner | None = None
        if _init_setup_model:
            self._setup_model()

    @property
    def preset(self) -> str:
        """The name of the preset the config started from (``"small-memory"``, ``"cpu"``...)."""
        return self._config_data["preset"]

    @property
    def learner(self) -> Learner:
        """The core training loop this face drives (its replay, train state and counters).

        Its ``state`` is the live train state, which the next train step donates (deletes):
        keep :attr:`train_state`, a copy, rather than ``learner.state``."""
        if self._learner is None:
            raise RuntimeError(
                "The model is not set up yet (constructed with _init_setup_model=False)."
            )
        return self._learner

    @property
    def train_state(self) -> TrainState:
        """A copy of the JAX train state: parameters, optimiser states, return normaliser,
        counters. A copy, because each train step donates (deletes) the live one."""
        return jax.tree.map(jnp.copy, self.learner.state)

    @property
    def replay_buffer(self) -> SequenceReplay | None:
        """The sequence replay (per-env streams of step records), as SB3 tooling expects."""
        return None if self._learner is None else self._learner.replay

    @property
    def jax_device(self) -> jax.Device:
        """The JAX device the parameters live on (``device`` mapped to JAX)."""
        return self._jax_device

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
                self.env.seed(distributed.process_seed(seed))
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

        Ctrl-C stops it at the next env step or update boundary (within one train step) and
        raises ``KeyboardInterrupt`` with the model whole: it can ``predict``, ``save`` and
        ``learn`` on with ``reset_num_timesteps=False``. A second Ctrl-C stops at once.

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
        if learner.obs is None or self._last_obs is not previous_obs:
            learner.reset(obs=self._last_obs)  # SB3 just reset the env: start from that obs
        overlap = resolve_overlap(self.overlap, self.env)
        callback.on_training_start(locals(), globals())
        loop = self._overlapped_loop if overlap else self._loop
        with DeferredInterrupt() as self._interrupt:
            learner.stop_requested = self._interrupt.stop_requested
            try:
                loop(total_timesteps, callback, log_interval, progress_bar, clock)
            except BaseException:  # Ctrl-C at a boundary (the model is whole), or an error
                close_progress_bars(callback)
                raise
            finally:
                self._interrupt = DeferredInterrupt()  # train() outside learn: never stops
                learner.stop_requested = self._interrupt.stop_requested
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
            carry = carry_from_state(state, self._state_keys, self._carry_template, n)
            is_first = episode_starts(episode_start, n)
        if deterministic:
            key = self._deterministic_key
        else:
            self._predict_key, key = split_key(self._predict_key)
        new_carry, action = agent.policy_step(
            self.learner.acting_params(),
            carry,
            obs,
            is_first,
            key,
            deterministic=bool(deterministic),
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

    def __repr__(self) -> str:
        preset, n_envs = getattr(self, "preset", "?"), getattr(self, "n_envs", "?")
        return f"R2I(preset={preset!r}, n_envs={n_envs})"
