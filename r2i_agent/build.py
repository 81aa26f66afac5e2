"""The builder: plain functions from the constructor's arguments to a config, an agent and
the core :class:`~r2i_agent.train.Learner`.

* :func:`check_arguments` and :func:`check_device_request`: the face's own arguments;
* :func:`build_config`: the preset (:func:`default_preset`, or ``"cpu"`` where JAX sees no
  accelerator), the overrides, and the memory and window sizing for the env;
* :func:`build_core`: the JAX device, the agent (one per config and spaces, shared between
  models: :func:`shared_agent`), data parallelism, the initial train state, the replay and
  the learner.

:mod:`r2i_agent.algorithm` re-exports ``default_preset`` and ``cpu_preset_note``: that is
their documented home.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import os
import warnings
from collections.abc import Iterator
from typing import Any, NamedTuple

import jax
import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from r2i_agent import budget, distributed
from r2i_agent.agent import Agent
from r2i_agent.config import PRESETS, R2IConfig, field_names, get_preset
from r2i_agent.environment import NoEnv, declared_suite
from r2i_agent.replay import SequenceReplay
from r2i_agent.runtime import enable_compilation_cache
from r2i_agent.spaces import obs_spec
from r2i_agent.train import Learner

__all__ = [
    "OWN_KWARGS",
    "Core",
    "build_config",
    "build_core",
    "check_arguments",
    "check_device_request",
    "cpu_preset_note",
    "default_preset",
    "has_accelerator",
    "is_int",
    "jax_device",
    "loading",
    "shared_agent",
]

# Keyword arguments of ``R2I.__init__`` itself (everything else must be a config field).
OWN_KWARGS = (
    "policy", "env", "preset", "n_envs", "seed", "verbose", "tensorboard_log", "device",
    "policy_kwargs", "stats_window_size", "monitor_wrapper", "devices", "replay_dir",
)  # fmt: skip


# --------------------------------------------------------------------------- arguments


def is_int(value: Any) -> bool:
    """An int (Python or numpy), not a bool."""
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def check_arguments(
    seed: Any, verbose: Any, preset: Any, stats_window_size: Any, tensorboard_log: Any
) -> None:
    """``TypeError`` naming the argument, for the constructor's own (non-config) arguments."""
    checks = {
        "seed": (seed, seed is None or is_int(seed), "None or an int"),
        "verbose": (verbose, is_int(verbose), "an int (0, 1 or 2)"),
        "preset": (preset, preset is None or isinstance(preset, str), "None or a preset name"),
        "stats_window_size": (stats_window_size, is_int(stats_window_size), "an int"),
        "tensorboard_log": (
            tensorboard_log,
            tensorboard_log is None or isinstance(tensorboard_log, str | os.PathLike),
            "None or a folder path",
        ),
    }
    for name, (value, ok, kind) in checks.items():
        if not ok:
            raise TypeError(f"{name} must be {kind}, got {value!r} ({type(value).__name__}).")


def check_device_request(device: Any) -> str:
    """``device`` as text, or ``ValueError`` unless it is 'auto', 'cpu', 'cuda' or 'cuda:N'
    (strings or ``torch.device``), checked before torch or JAX parse it."""
    if not isinstance(device, str | th.device):
        raise TypeError(f"device must be a string or torch.device, got {type(device).__name__}.")
    kind, colon, index = str(device).lower().partition(":")
    if kind not in ("auto", "cpu", "cuda", "gpu") or (colon and not index.isdigit()):
        raise ValueError(f"Unknown device {device!r}: R2I runs on 'auto', 'cpu' or 'cuda[:N]'.")
    return str(device)


def jax_device(request: str) -> jax.Device:
    """The JAX device for a checked ``device`` request (no GPU: the CPU, as SB3 falls back)."""
    text = check_device_request(request).lower()
    kind, _, index = text.partition(":")
    if kind == "auto":
        return jax.devices()[0]
    if kind == "cpu":
        return jax.devices("cpu")[0]
    try:
        gpus = jax.devices("gpu")
    except RuntimeError:
        gpus = []
    if not gpus:
        return jax.devices("cpu")[0]
    i = int(index or 0)
    if i >= len(gpus):
        raise ValueError(f"device={request!r}: JAX sees {len(gpus)} GPU(s).")
    return gpus[i]


# --------------------------------------------------------------------------- the config


def default_preset(
    observation_space: spaces.Space, action_space: spaces.Space, suite: str | None = None
) -> str:
    """The paper preset for an env's spaces (used when no ``preset`` is given and JAX sees a
    GPU or TPU; with a CPU alone the face picks ``"cpu"`` and names this one).

    * ``"bsuite"`` for an env whose metadata declares ``"r2i_suite": "bsuite"`` (the bundled
      BSuite ports; pass it as ``suite``): Small Memory sizes with the output-state policy;
    * ``"small"`` when the actions are continuous (a ``Box``): continuous control, where the
      paper uses its Small configuration (DMC);
    * otherwise ``"medium-memory"`` when any observation entry is a uint8 image (Memory Maze);
    * otherwise ``"small-memory"`` (vector memory tasks: BSuite, POPGym).

    All of them are sized for a GPU; ``preset="cpu"`` is the one for a CPU-only machine.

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


def has_accelerator() -> bool:
    """Whether JAX sees a GPU or TPU (its default backend is not the CPU)."""
    return jax.default_backend() != "cpu"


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


def build_config(
    preset: str | None,
    venv: VecEnv | None,
    policy_kwargs: dict[str, Any] | None,
    config_overrides: dict[str, Any],
) -> R2IConfig:
    """The preset with the overrides (``policy_kwargs`` and keywords), sized for the env:
    the cpu preset's S3M for its memory demand (``fit_memory``) and its replay windows for its
    episodes (``fit_window``). Prints one line when it chose the cpu preset or sized it."""
    overrides = dict(policy_kwargs or {})
    twice = sorted(set(overrides) & set(config_overrides))
    if twice:
        raise TypeError(f"{twice} given both as keywords and in policy_kwargs.")
    overrides.update(config_overrides)
    unknown = sorted(set(overrides) - (field_names() - {"preset"}))
    if unknown:
        raise TypeError(
            f"R2I got unexpected keyword argument(s) {unknown}. Valid keywords are R2I's own "
            f"({', '.join(OWN_KWARGS)}) and any config field: "
            f"{', '.join(sorted(field_names() - {'preset'}))}."
        )
    cpu_default = None
    if preset is None:
        if venv is None:
            preset = "small-memory"
        else:
            preset = default_preset(venv.observation_space, venv.action_space, declared_suite(venv))
            if not has_accelerator():  # the paper presets stay one argument away
                preset, cpu_default = "cpu", preset
    elif preset not in PRESETS:
        raise ValueError(f"Unknown preset {preset!r}. Available presets: {', '.join(PRESETS)}.")
    config = get_preset(preset).override(**overrides)
    sized = None
    if venv is not None:
        # settings measured for this very task, then the sizing rule
        config, sized = budget.fit_task(
            config, budget.env_id(venv), budget.memory_steps(venv), keep=set(overrides)
        )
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


_cpu_note_shown = False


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


# --------------------------------------------------------------------------- the core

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


def shared_agent(
    config: R2IConfig, observation_space: spaces.Space, action_space: spaces.Space
) -> tuple[Agent, Any]:
    """The agent for this config and spaces, and its ``init``: built once per process."""
    key = (config, _space_signature(observation_space), _space_signature(action_space))
    if key not in _AGENTS:
        if len(_AGENTS) >= _MAX_AGENTS:
            _AGENTS.pop(next(iter(_AGENTS)))
        agent = Agent(config, observation_space, action_space)
        _AGENTS[key] = (agent, agent.init)
    return _AGENTS[key]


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


def warn_if_replay_too_big(buffer_size: int, record_bytes: int) -> bool:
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


class Core(NamedTuple):
    """What :func:`build_core` builds for the face."""

    device: jax.Device
    agent: Agent  # or a distributed.ShardedAgent
    parallel: distributed.DataParallel | None
    learner: Learner
    seed: int  # the JAX seed (drawn when the face's seed is None)


def put_state(tree: Any, parallel: distributed.DataParallel | None, device: jax.Device) -> Any:
    """A train-state (sub)tree placed as the model trains: on its device, or replicated."""
    return parallel.replicate(tree) if parallel is not None else jax.device_put(tree, device)


def build_core(
    config: R2IConfig,
    venv: VecEnv | None,
    observation_space: spaces.Space,
    action_space: spaces.Space,
    *,
    n_envs: int,
    seed: int | None,
    device: str,
    devices: int | str | None,
    replay_dir: str | None,
    initialise: bool = True,
    verbose: int = 0,
) -> Core:
    """The agent, the train state and the learner for ``config`` on these spaces.

    :param initialise: initialise the parameters; ``R2I.load`` passes ``False`` and fills a
        zero template from the file instead.
    """
    if config.buffer_size // n_envs < config.batch_length:
        raise ValueError(
            f"buffer_size={config.buffer_size} keeps {config.buffer_size // n_envs} steps per "
            f"env with n_envs={n_envs}, fewer than batch_length={config.batch_length}; raise "
            "buffer_size or lower batch_length."
        )
    enable_compilation_cache()
    placed = jax_device(device)
    if verbose >= 1:
        print(f"R2I runs JAX on {placed}.")
        cpu_preset_note(config.preset, placed)
    agent, init = shared_agent(config, observation_space, action_space)
    resolved = distributed.resolve_devices(devices)
    parallel = None if resolved is None else distributed.DataParallel(resolved)
    if parallel is not None:
        parallel.check_batch_size(config.batch_size)
        if jax.process_count() > 1 and seed is None:
            raise ValueError(
                "R2I on several processes needs the same seed=<int> in each, so that all "
                "of them start from the same parameters."
            )
        agent = distributed.ShardedAgent(agent, parallel)
        if verbose >= 1:
            print(f"R2I trains data parallel over {parallel.size} devices.")
    if seed is None:
        seed = int(np.random.SeedSequence().entropy % 2**31)
    # The same key derivation as Learner's, so ``init_key`` is the one it would use.
    _, init_key = jax.random.split(jax.random.key(seed))
    if initialise:
        state = init(init_key)
    else:
        state = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), jax.eval_shape(init, init_key))
    state = put_state(state, parallel, placed)
    if venv is None:
        venv = NoEnv(n_envs, observation_space, action_space)  # type: ignore[assignment]
    if replay_dir is None:
        record = sum(int(v.nbytes) for v in agent.dummy_batch(1, 1).values())
        warn_if_replay_too_big(config.buffer_size, record)
    # The replay may live on disk (replay_dir), and is seeded per process.
    replay = SequenceReplay(
        config.buffer_size, venv.num_envs, seed=distributed.process_seed(seed),
        directory=replay_dir,
    )  # fmt: skip
    learner = Learner(config, venv, seed=seed, agent=agent, state=state, replay=replay)
    learner.place = functools.partial(put_state, parallel=parallel, device=placed)
    return Core(placed, agent, parallel, learner, seed)
