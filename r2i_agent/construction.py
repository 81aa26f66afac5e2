"""Building an ``R2I``: env resolution and wrapping, the policy aliases, the preset and the
device, and the agents shared between models.

``R2I`` inherits :class:`ConstructionMixin` (``_split_policy_env``, ``_make_venv``,
``_resolve_policy``, ``_build_config``, ``_wrap_env``, and ``_setup_model``, which builds the
agent, the train state and the core ``Learner``). The module functions check the
constructor's own arguments, pick the default preset for the env's spaces, map ``device`` to a
JAX device and keep one :class:`~r2i_agent.agent.Agent` per config and spaces.
:mod:`r2i_agent.algorithm` re-exports the public names (``MlpPolicy``, ``default_preset``,
``cpu_preset_note``...): that is their documented home.
"""

from __future__ import annotations

import contextlib
import contextvars
import os
import warnings
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import jax
import numpy as np
import torch as th
from gymnasium import spaces
from gymnasium.envs.registration import load_env_creator
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.type_aliases import GymEnv
from stable_baselines3.common.vec_env import VecEnv, VecMonitor, is_vecenv_wrapped
from stable_baselines3.common.vec_env import unwrap_vec_normalize as sb3_unwrap_vec_normalize

from r2i_agent import budget, distributed
from r2i_agent.agent import Agent
from r2i_agent.config import PRESETS, R2IConfig, field_names, get_preset
from r2i_agent.envs import register_envs, resolve_env_id
from r2i_agent.replay import SequenceReplay
from r2i_agent.runtime import enable_compilation_cache
from r2i_agent.spaces import action_spec, obs_spec
from r2i_agent.train import Learner
from r2i_agent.workers import resolve_vec_env_cls

__all__ = [
    "CnnPolicy",
    "ConstructionMixin",
    "MlpPolicy",
    "MultiInputPolicy",
    "R2IPolicy",
    "cpu_preset_note",
    "default_preset",
]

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
    "devices",
    "replay_dir",
)

_cpu_note_shown = False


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


# The aliases' public home, and the path format-1 model files pickle them under (listed in
# ``safe_pickle.ALLOWED``), is ``r2i_agent.algorithm``, which re-exports them.
for _alias in (R2IPolicy, MlpPolicy, CnnPolicy, MultiInputPolicy):
    _alias.__module__ = "r2i_agent.algorithm"
del _alias


def default_preset(
    observation_space: spaces.Space, action_space: spaces.Space, suite: str | None = None
) -> str:
    """The paper preset used when no ``preset`` is given.

    * ``"bsuite"`` for an env whose metadata declares ``"r2i_suite": "bsuite"`` (the bundled
      BSuite ports; pass it as ``suite``): Small Memory sizes with the output-state policy;
    * ``"small"`` when the actions are continuous (a ``Box``): continuous control, where the
      paper uses its Small configuration (DMC);
    * otherwise ``"medium-memory"`` when any observation entry is a uint8 image (Memory Maze);
    * otherwise ``"small-memory"`` (vector memory tasks: BSuite, POPGym).

    All three are sized for a GPU; ``preset="cpu"`` is the one to use on a CPU-only machine.

    :param observation_space: the (wrapped) observation space.
    :param action_space: the action space.
    :param suite: the env's ``metadata["r2i_suite"]``, if any.
    :return: a key of :data:`r2i_agent.config.PRESETS`.
    """
    if suite in PRESETS:
        return suite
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


def _declared_suite(venv: VecEnv) -> str | None:
    """The first env's ``metadata["r2i_suite"]`` (the bundled BSuite ports declare one)."""
    try:
        metadata = venv.get_attr("metadata", [0])[0]
    except Exception:  # an env without metadata, or a VecEnv that cannot reach it
        return None
    suite = metadata.get("r2i_suite") if isinstance(metadata, dict) else None
    return suite if isinstance(suite, str) else None


def _make_env_fn(env_id: str) -> Any:
    # As SB3's ``maybe_make_env``, render to rgb_array (for video recorders), but only when
    # the env declares that mode: gymnasium warns otherwise.
    kwargs = {"render_mode": "rgb_array"} if "rgb_array" in _declared_render_modes(env_id) else {}

    def make() -> gym.Env:
        register_envs()  # in a SubprocVecEnv worker, which has not imported r2i_agent
        return gym.make(env_id, **kwargs)

    return make


_LOADING: contextvars.ContextVar[bool] = contextvars.ContextVar("r2i_loading", default=False)


@contextlib.contextmanager
def loading() -> Iterator[None]:
    """``R2I.load`` builds the model from the file's config: inside this, the construction
    announces no default preset or memory sizing (the built config is replaced anyway)."""
    token = _LOADING.set(True)
    try:
        yield
    finally:
        _LOADING.reset(token)


def has_accelerator() -> bool:
    """Whether JAX sees a GPU or TPU (its default backend is not the CPU)."""
    return jax.default_backend() != "cpu"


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


def _available_memory() -> int | None:
    """Bytes of memory available to a new allocation (``MemAvailable``), where known."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    try:
        return os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError, AttributeError):  # pragma: no cover - no sysconf
        return None


def _warn_if_replay_too_big(buffer_size: int, record_bytes: int) -> bool:
    """Warn when an in-RAM replay of ``buffer_size`` records would not fit in memory."""
    need, have = buffer_size * record_bytes, _available_memory()
    if have is None or need <= have:
        return False
    warnings.warn(
        f"The in-RAM replay of buffer_size={buffer_size:,} records of {record_bytes:,} bytes "
        f"needs {need / 2**30:.1f} GiB once full, more than the {have / 2**30:.1f} GiB of memory "
        "available. Keep it on disk with R2I(..., replay_dir=PATH), or lower buffer_size.",
        UserWarning,
        stacklevel=4,
    )
    return True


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


# --------------------------------------------------------------------------- R2I methods


class ConstructionMixin:
    """``R2I``'s construction helpers: from the constructor's arguments to a wrapped
    ``VecEnv``, a policy alias and a config."""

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
        self,
        env: Any,
        n_envs: int,
        seed: int | None,
        verbose: int,
        monitor_wrapper: bool,
        vec_env_cls: Any = None,
    ) -> VecEnv | None:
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
            return self._wrap_env(venv, verbose, monitor_wrapper)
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
        cpu_default = None
        if preset is None:
            if venv is None:
                preset = "small-memory"
            else:
                preset = default_preset(
                    venv.observation_space, venv.action_space, _declared_suite(venv)
                )
                if not has_accelerator():  # the paper presets stay one argument away
                    preset, cpu_default = "cpu", preset
        elif preset not in PRESETS:
            raise ValueError(f"Unknown preset {preset!r}. Available presets: {', '.join(PRESETS)}.")
        config = get_preset(preset).override(**overrides)
        sized = None
        if venv is not None:
            # The cpu preset sizes its S3M for the env's memory demand (fit_memory).
            config, sized = config.fit_memory_steps(budget.memory_steps(venv), keep=overrides)
        if venv is not None and "batch_length" not in overrides:
            # Presets with window_episodes (the cpu preset) replay whole episodes.
            config = config.fit_window(budget.episode_steps(venv))
        if _LOADING.get():
            return config
        if cpu_default is not None:  # one line: the preset, its sizes, the paper's preset
            sizes = "" if sized is None else f", {sized}"
            print(f'R2I: no GPU or TPU found: preset "cpu"{sizes} (preset="{cpu_default}" '
                  "gives the paper's GPU sizes).")  # fmt: skip
        elif sized is not None:
            print(f'R2I: preset "{preset}", {sized}.')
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

    def _put_state(self, tree: Any) -> Any:
        """A train-state (sub)tree placed as the model trains: on its device, or replicated."""
        if self._parallel is not None:
            return self._parallel.replicate(tree)
        return jax.device_put(tree, self._jax_device)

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
        devices = distributed.resolve_devices(self._devices_request)
        self._parallel = None if devices is None else distributed.DataParallel(devices)
        if self._parallel is not None:
            self._parallel.check_batch_size(config.batch_size)
            if jax.process_count() > 1 and self.seed is None:
                raise ValueError(
                    "R2I on several processes needs the same seed=<int> in each, so that all "
                    "of them start from the same parameters."
                )
            agent = distributed.ShardedAgent(agent, self._parallel)
            if self.verbose >= 1:
                print(f"R2I trains data parallel over {self._parallel.size} devices.")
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
        state = self._put_state(state)
        venv = self.env
        if venv is None:
            venv = _NoEnv(n_envs, self.observation_space, self.action_space)
        replay_dir = self._replay_dir
        if replay_dir is None:
            record = sum(int(v.nbytes) for v in agent.dummy_batch(1, 1).values())
            _warn_if_replay_too_big(config.buffer_size, record)
        # The replay may live on disk (replay_dir), and is seeded per process.
        seed_here = distributed.process_seed(seed)
        replay = SequenceReplay(
            config.buffer_size, venv.num_envs, seed=seed_here, directory=replay_dir
        )
        self._learner = _FaceLearner(
            config, venv, seed=seed, agent=agent, state=state,  # type: ignore[arg-type]
            replay=replay,
        )  # fmt: skip
        if len(self._learner.replay):  # a replay_dir that holds a replay: resume it
            self._adopt_replay(self._learner.replay, repr(self._learner.replay.directory))
        self._predict_key = jax.random.fold_in(jax.random.key(seed), 1)
        self._deterministic_key = jax.random.key(0)
        self._carry_template = agent.initial_carry(1)
        self._state_keys = tuple(
            k for k in ("hidden", "deter", "stoch", "logit") if k in self._carry_template
        ) + ("action",)
