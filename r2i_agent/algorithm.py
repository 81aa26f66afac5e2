"""``R2I``: the R2I agent behind Stable-Baselines3's ``BaseAlgorithm`` face.

SB3 owns the env wrapping, callbacks, logger, progress bar and the zip format; the JAX core
(:class:`~r2i_agent.agent.Agent` driven by :class:`~r2i_agent.train.Learner`) owns the
numbers. The face converts between the two:

* construction: an env id, bundled short name, gymnasium env or SB3 ``VecEnv``, a preset and
  any :class:`~r2i_agent.config.R2IConfig` field as a keyword: the policy aliases
  (:mod:`r2i_agent.policies`), the env and its wrapping (:mod:`r2i_agent.environment`), and
  the config, agent and learner (:mod:`r2i_agent.build`);
* ``learn``: the learner's one loop (:meth:`r2i_agent.train.Learner.learn`), with SB3's
  callback protocol, counters and logger keys at its hooks (:mod:`r2i_agent.learn_hooks`);
* ``predict``: recurrent, with the carry returned to the caller as a tuple of numpy arrays;
* ``save`` / ``load``: SB3's zip holding no pickle, every JAX pytree as flat name -> tensor
  dicts (:mod:`r2i_agent.model_file` documents the format and reads it safely).

Everything SB3 tooling reads (``num_timesteps``, ``ep_info_buffer``, ``get_env``,
``replay_buffer``, ``logger``, ``dump_logs``...) behaves as it does for SB3's own algorithms.
"""

from __future__ import annotations

import io
import os
import pathlib
import warnings
from collections.abc import Iterable
from typing import Any, ClassVar, TypeVar

import jax
import jax.numpy as jnp
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.utils import set_random_seed as sb3_set_random_seed

from r2i_agent import acting, budget, build, distributed, model_file, video
from r2i_agent.agent import TrainState, split_key
from r2i_agent.build import cpu_preset_note as cpu_preset_note  # re-exported
from r2i_agent.build import default_preset
from r2i_agent.config import R2IConfig
from r2i_agent.environment import make_venv, wrap_env
from r2i_agent.interrupt import DeferredInterrupt, close_progress_bars
from r2i_agent.learn_hooks import SB3Hooks, dump_logs, record_train
from r2i_agent.model_file import PARAM_GROUPS as PARAM_GROUPS  # re-exported
from r2i_agent.model_file import SAVE_FORMAT, ParameterGroup
from r2i_agent.policies import (
    POLICY_ALIASES,
    CnnPolicy,
    MlpPolicy,
    MultiInputPolicy,
    R2IPolicy,
    resolve_policy,
    split_policy_env,
)
from r2i_agent.replay import SequenceReplay
from r2i_agent.spaces import to_env_action
from r2i_agent.train import Learner
from r2i_agent.workers import resolve_overlap

__all__ = ["R2I", "CnnPolicy", "MlpPolicy", "MultiInputPolicy", "R2IPolicy", "default_preset"]

SelfR2I = TypeVar("SelfR2I", bound="R2I")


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

    policy_aliases: ClassVar[dict[str, type]] = POLICY_ALIASES  # type: ignore[assignment]
    # SB3's wrapping plus a VecMonitor where statistics are missing; no normalising VecNormalize.
    _wrap_env = staticmethod(wrap_env)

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
        build.check_arguments(seed, verbose, preset, stats_window_size, tensorboard_log)
        build.check_device_request(device)
        distributed.initialize_from_env()  # several hosts: R2I_COORDINATOR_ADDRESS etc.
        policy, env = split_policy_env(policy, env)
        # Each process of a multi-host run steps its own envs.
        env_seed = None if seed is None else distributed.process_seed(seed)
        venv = make_venv(env, n_envs, env_seed, verbose, monitor_wrapper, vec_env_cls)
        policy_class = resolve_policy(policy, venv)
        config = build.build_config(preset, venv, policy_kwargs, config_overrides)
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
        self._learner: Learner | None = None
        if _init_setup_model:
            self._setup_model()

    def _setup_model(self, initialise: bool = True) -> None:
        """Build (or fetch the shared) agent, the train state and the core ``Learner``
        (:func:`r2i_agent.build.build_core`); resume a ``replay_dir`` that holds a replay.

        :param initialise: initialise the parameters; ``load`` passes ``False`` and fills a
            zero template from the file instead.
        """
        config = R2IConfig.from_dict(self._config_data)
        self.config = config
        self.set_random_seed(self.seed)
        core = build.build_core(
            config, self.env, self.observation_space, self.action_space, n_envs=int(self.n_envs),
            seed=self.seed, device=self._device_request, devices=self._devices_request,
            replay_dir=self._replay_dir, initialise=initialise, verbose=self.verbose,
        )  # fmt: skip
        self._jax_device, self._agent, self._parallel = core.device, core.agent, core.parallel
        self._learner = core.learner
        if len(core.learner.replay):  # a replay_dir that holds a replay: resume it
            self._adopt_replay(core.learner.replay, repr(core.learner.replay.directory))
        self._predict_key = jax.random.fold_in(jax.random.key(core.seed), 1)
        self._deterministic_key = jax.random.key(0)
        self._carry_template = core.agent.initial_carry(1)
        self._state_keys = acting.state_keys(self._carry_template)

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
            total_timesteps, source = budget.default_budget(budget.env_id(self.env), self.preset)
            if self.verbose >= 1:
                print(f"R2I: training for {total_timesteps:,} env steps ({source}).")
            if progress_bar is None:
                progress_bar = True
        elif not build.is_int(total_timesteps) or total_timesteps < 0:
            raise TypeError(
                f"total_timesteps must be a non-negative int or None, got {total_timesteps!r}."
            )
        progress_bar = bool(progress_bar)
        previous_obs = self._last_obs
        total_timesteps, callback = self._setup_learn(
            total_timesteps, callback, reset_num_timesteps, tb_log_name, progress_bar
        )
        clock = budget.LearnClock(self.n_envs, learner.train_steps_per_env_step)
        if learner.obs is None or self._last_obs is not previous_obs:
            learner.reset(obs=self._last_obs)  # SB3 just reset the env: start from that obs
        overlap = resolve_overlap(self.overlap, self.env)
        callback.on_training_start(locals(), globals())
        with DeferredInterrupt() as interrupt:
            learner.stop_requested = interrupt.stop_requested
            hooks = SB3Hooks(
                self, callback, log_interval, clock, progress_bar, total_timesteps, interrupt
            )
            try:
                learner.learn(total_timesteps - self.num_timesteps, hooks, overlap)
            except BaseException:  # Ctrl-C at a boundary (the model is whole), or an error
                close_progress_bars(callback)
                raise
            finally:
                learner.stop_requested = Learner.never_stop  # train() outside learn
        callback.on_training_end()
        return self

    def train(self, gradient_steps: int, batches: list | None = None) -> None:
        """Run ``gradient_steps`` jitted train steps (world model, then actor and critic) on
        fresh replay batches, and record every loss term under ``train/``.

        :param gradient_steps: number of train steps.
        :param batches: ``(batch, key)`` pairs drawn before (``Learner.draw_batches``).
        """
        record_train(self, gradient_steps, self.learner.train(gradient_steps, batches))

    def dump_logs(self) -> None:
        """Record the ``time/`` and ``rollout/`` keys and write the logger (as SB3's off-policy
        algorithms do); ``LogEveryNTimesteps`` calls this."""
        dump_logs(self)

    @property
    def default_budget(self) -> int:
        """Env steps ``learn()`` runs for without ``total_timesteps``: measured for this task
        and preset where that was done, else the paper's budget for the env's suite
        (:func:`r2i_agent.budget.default_budget`, which documents the sources).

        :raises ValueError: for an env outside the bundled, Atari, DMC and Memory Maze suites.
        """
        return budget.default_budget(budget.env_id(self.env), self.preset)[0]

    # ------------------------------------------------------------------ model files
    def _excluded_save_params(self) -> list[str]:
        return [*super()._excluded_save_params(), *model_file.EXCLUDED]

    def _get_torch_save_params(self) -> tuple[list[str], list[str]]:
        return list(PARAM_GROUPS), []

    # The parameter groups, as SB3 finds them with ``recursive_getattr(model, name)``.
    world_model = property(lambda self: ParameterGroup(self, "world_model"))
    actor = property(lambda self: ParameterGroup(self, "actor"))
    critic = property(lambda self: ParameterGroup(self, "critic"))
    slow_critic = property(lambda self: ParameterGroup(self, "slow_critic"))
    optimizer = property(lambda self: ParameterGroup(self, "optimizer"))
    training_state = property(lambda self: ParameterGroup(self, "training_state"))

    def save(
        self,
        path: str | pathlib.Path | io.BufferedIOBase,
        exclude: Iterable[str] | None = None,
        include: Iterable[str] | None = None,
    ) -> None:
        """Save the model in SB3's zip format, atomically (:mod:`r2i_agent.model_file`).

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
        model_file.write(self, path, exclude, include)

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
        model_file.set_parameters(self, load_path_or_dict, exact_match, device)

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
        devices: int | str | None = None,
        replay_dir: str | os.PathLike[str] | None = None,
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
        :param devices: train data parallel over this many devices (see the constructor).
        :param replay_dir: keep the replay on disk in this folder; a folder that holds the
            replay of an earlier run (``R2I(..., replay_dir=...)``) is resumed, and counts as
            the prefill, as :meth:`load_replay_buffer` does.
        :param kwargs: attributes to change (e.g. ``verbose``, ``tensorboard_log``) and config
            fields that do not change the networks (e.g. ``train_ratio``, ``batch_size``).
        :raises ValueError: naming the file, for a missing member, a truncated, corrupt or
            foreign file, or an env whose spaces differ from the model's.
        """
        saved = model_file.read(path, device, custom_objects, print_system_info, allow_pickle)
        return model_file.restore(cls, saved, env, device, force_reset, devices, replay_dir, kwargs)

    def save_replay_buffer(self, path: str | os.PathLike[str]) -> None:
        """Save the replay buffer (``.pkl`` is appended when the path has no suffix).

        The file is ``SequenceReplay``'s own ``.npz`` archive (no pickle), written atomically;
        it holds the streams, their flags and the sampling RNG state. A replay kept on disk
        (``replay_dir``) is not copied: it is flushed in place (with a ``UserWarning`` naming
        its folder), and ``R2I.load(..., replay_dir=...)`` resumes it.

        :param path: where to write.
        """
        replay = self.learner.replay
        if replay.directory is not None:
            replay.flush()
            warnings.warn(
                f"This model's replay lives on disk in {replay.directory!r}; save_replay_buffer "
                "flushes it there instead of copying it (the same message each time, so it "
                f"shows once). Resume it with R2I.load(..., replay_dir={replay.directory!r}).",
                UserWarning,
                stacklevel=2,
            )
            return
        replay.save(model_file.with_suffix(path, ".pkl"))

    def load_replay_buffer(self, path: str | os.PathLike[str]) -> None:
        """Load a replay buffer written by :meth:`save_replay_buffer`.

        A buffer holding at least the prefill (``learning_starts``) counts as the prefill, so
        training starts at once. The env is reset before the next ``learn`` so that the
        buffer's streams continue with a fresh episode.

        :param path: the file (``.pkl`` may be left out).
        :raises ValueError: if the file is not a replay buffer, or was recorded with another
            number of envs or other spaces.
        """
        file = model_file.with_suffix(path, ".pkl")
        if not os.path.exists(file) and os.path.exists(path):
            file = os.fspath(path)
        self._adopt_replay(SequenceReplay.load(file), repr(file))

    def _adopt_replay(self, replay: SequenceReplay, source: str) -> None:
        """Train on ``replay`` from now on (``Learner.adopt_replay``); it counts as prefill."""
        self.learner.adopt_replay(replay, source)
        self._last_obs = None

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
        obs, vectorized, n = acting.batch_observation(self.observation_space, agent, observation)
        carry, is_first = acting.carry_in(
            state, episode_start, self._carry_template, self._state_keys, n
        )
        if deterministic:
            key = self._deterministic_key
        else:
            self._predict_key, key = split_key(self._predict_key)
        new_carry, action = agent.policy_step(
            self.learner.acting_params(), carry, obs, is_first, key,
            deterministic=bool(deterministic),
        )  # fmt: skip
        env_action = to_env_action(agent.act_spec, np.asarray(action))
        if not vectorized:
            env_action = env_action.squeeze(axis=0)  # as SB3: a 0-d array for Discrete
        return env_action, acting.state_out(agent, new_carry, self._state_keys)

    def record_video(self, folder: str | os.PathLike[str], env_id: str | None = None,
                     episodes: int = 1, **kwargs: Any) -> list[pathlib.Path]:  # fmt: skip
        """``episodes`` evaluation episodes to MP4 files in ``folder`` (``r2i_agent.video``)."""
        return video.record_video(self, folder, env_id, episodes, **kwargs)

    def __repr__(self) -> str:
        preset, n_envs = getattr(self, "preset", "?"), getattr(self, "n_envs", "?")
        return f"R2I(preset={preset!r}, n_envs={n_envs})"
