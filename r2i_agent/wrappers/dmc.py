"""DeepMind Control Suite for R2I: shimmy's gymnasium envs plus DreamerV3's preprocessing.

Registered ids (lazily: nothing here imports mujoco, dm_control or shimmy until an env is made):

* ``r2i/dmc-<domain>-<task>-v0``: proprioceptive. The dm_control observation dict is flattened
  into one ``float32`` ``Box`` (keys in the Dict space's order, scalars as one entry), so R2I
  uses its ``MlpPolicy``; DreamerV3 concatenates the vectors into one encoder input anyway.
  Pass ``flatten=False`` to ``gym.make`` to keep the Dict (R2I then picks ``MultiInputPolicy``).
* ``r2i/dmc-<domain>-<task>-pixels-v0``: 64x64x3 ``uint8`` frames from camera 0 instead.

Both repeat each action 2 times (``action_repeat=``), summing the rewards and stopping early
at the end of an episode, so the dm_control time limit of 1000 physics-control steps becomes
500 agent steps, still reported as ``truncated=True``. ``reset(seed=...)`` reseeds the task's
random state (shimmy's ``DmControlCompatibilityV0`` only reseeds its own ``np_random``). The
outermost layer is the bundled envs' shared guard (``r2i_agent.envs._checks``): stepping before
``reset`` or after the truncation raises ``ResetNeededError`` (dm_control would silently start
a new episode), and actions must be finite, of the action shape and inside ``[-1, 1]``.

:func:`register_dmc` also registers shimmy's own ``dm_control/<domain>-<task>-v0`` ids for
:data:`DMC_TASKS` as lazy placeholders when shimmy has not been imported yet, so that
``R2I("dm_control/cartpole-swingup-v0")`` resolves without importing mujoco at
``import r2i_agent``. The placeholders build exactly what shimmy's registration builds
(``dm_control.suite.load`` then ``DmControlCompatibilityV0``) and are removed from the registry
before shimmy is imported, so shimmy re-registers its ids without "Overriding" warnings.
"""

from __future__ import annotations

import re
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

NAMESPACE = "r2i"
ENTRY_POINT = "r2i_agent.wrappers.dmc:make_dmc"
SHIMMY_ENTRY_POINT = "r2i_agent.wrappers.dmc:make_shimmy_suite_env"

#: The (domain, task) pairs that get ``r2i/dmc-*`` ids.
DMC_TASKS: tuple[tuple[str, str], ...] = (
    ("cartpole", "swingup"),
    ("cartpole", "balance"),
    ("walker", "walk"),
    ("cheetah", "run"),
    ("reacher", "easy"),
    ("finger", "spin"),
)

_PLACEHOLDER = "r2i_dmc_placeholder"


def dmc_id(domain: str, task: str, pixels: bool = False) -> str:
    """``r2i/dmc-<domain>-<task>[-pixels]-v0``."""
    return f"{NAMESPACE}/dmc-{domain}-{task}{'-pixels' if pixels else ''}-v0"


def preprocessed_id(env_id: str) -> str:
    """``"dm_control/cartpole-swingup-v0"`` -> ``"r2i/dmc-cartpole-swingup-v0"`` (DreamerV3's
    action repeat 2, flat float32 obs) for the tasks above; any other id is returned as is."""
    match = re.fullmatch(r"dm_control/([a-z_]+)-([a-z_]+)-v\d+", env_id)
    if match is None or (match.group(1), match.group(2)) not in DMC_TASKS:
        return env_id
    return dmc_id(match.group(1), match.group(2))


def dmc_ids() -> list[str]:
    """Every registered ``r2i/dmc-*`` id, proprio then pixels for each task."""
    return [dmc_id(d, t, p) for d, t in DMC_TASKS for p in (False, True)]


# --------------------------------------------------------------------------- wrappers


class ActionRepeat(gym.Wrapper):
    """Repeat each action ``repeat`` times, summing rewards; stop at termination or truncation.

    ``info`` is the last inner step's; ``info["action_repeat_steps"]`` counts the inner steps.
    """

    def __init__(self, env: gym.Env, repeat: int = 2):
        if isinstance(repeat, bool) or not isinstance(repeat, int | np.integer) or repeat < 1:
            raise ValueError(f"repeat must be a positive integer, got {repeat!r}.")
        super().__init__(env)
        self.repeat = int(repeat)

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        total = 0.0
        terminated = truncated = False
        obs: Any = None
        info: dict[str, Any] = {}
        steps = 0
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            steps += 1
            if terminated or truncated:
                break
        info = dict(info)
        info["action_repeat_steps"] = steps
        return obs, total, bool(terminated), bool(truncated), info


def _flat_size(space: spaces.Box) -> int:
    return int(np.prod(space.shape)) if space.shape else 1


class FlattenDictObservation(gym.ObservationWrapper):
    """Concatenate a ``Dict`` of ``Box`` vectors into one ``float32`` ``Box``."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        space = env.observation_space
        if not isinstance(space, spaces.Dict) or not all(
            isinstance(s, spaces.Box) for s in space.spaces.values()
        ):
            raise TypeError(f"FlattenDictObservation needs a Dict of Box spaces, got {space!r}.")
        self.keys = tuple(space.spaces)
        low = np.concatenate(
            [np.broadcast_to(space[k].low, space[k].shape).reshape(-1) for k in self.keys]
        ).astype(np.float32)
        high = np.concatenate(
            [np.broadcast_to(space[k].high, space[k].shape).reshape(-1) for k in self.keys]
        ).astype(np.float32)
        self.observation_space = spaces.Box(low, high, (int(low.size),), np.float32)

    def observation(self, observation: dict[str, Any]) -> np.ndarray:
        return np.concatenate(
            [np.asarray(observation[k], np.float32).reshape(-1) for k in self.keys]
        )


class SeedDmcTask(gym.Wrapper):
    """Make ``reset(seed=s)`` reseed the dm_control task (initial states), not only shimmy's."""

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        if seed is not None:
            inner = getattr(self.env.unwrapped, "_env", None)
            task = getattr(inner, "task", None)
            if task is not None and hasattr(task, "_random"):
                task._random = np.random.RandomState(seed)
        return self.env.reset(seed=seed, options=options)


# --------------------------------------------------------------------------- constructors


def _shimmy_suite_env(
    domain: str,
    task: str,
    render_mode: str | None = None,
    render_kwargs: dict[str, Any] | None = None,
    task_kwargs: dict[str, Any] | None = None,
    environment_kwargs: dict[str, Any] | None = None,
) -> gym.Env:
    _drop_placeholders()
    from dm_control import suite
    from shimmy.dm_control_compatibility import DmControlCompatibilityV0

    env = suite.load(
        domain_name=domain,
        task_name=task,
        task_kwargs=task_kwargs,
        environment_kwargs=environment_kwargs,
    )
    return DmControlCompatibilityV0(env, render_mode=render_mode, render_kwargs=render_kwargs)


def make_shimmy_suite_env(
    domain_name: str,
    task_name: str,
    task_kwargs: dict[str, Any] | None = None,
    environment_kwargs: dict[str, Any] | None = None,
    render_mode: str | None = None,
    render_kwargs: dict[str, Any] | None = None,
    **marks: Any,
) -> gym.Env:
    """What shimmy's ``dm_control/<domain>-<task>-v0`` entry point builds (placeholder ids)."""
    marks.pop(_PLACEHOLDER, None)
    if marks:
        raise TypeError(f"Unexpected keyword arguments {sorted(marks)}.")
    return _shimmy_suite_env(
        domain_name, task_name, render_mode, render_kwargs, task_kwargs, environment_kwargs
    )


def make_dmc(
    domain: str,
    task: str,
    *,
    pixels: bool = False,
    action_repeat: int = 2,
    size: int = 64,
    camera_id: int = 0,
    flatten: bool = True,
    render_mode: str | None = None,
    task_kwargs: dict[str, Any] | None = None,
) -> gym.Env:
    """A dm_control suite task with DreamerV3's preprocessing (see the module docstring).

    :param pixels: observe ``(size, size, 3)`` uint8 frames from ``camera_id`` instead of the
        proprioceptive state. The headless GL backend is chosen as for Memory Maze: a
        ``MUJOCO_GL`` you set is kept, else EGL, else OSMesa.
    :param flatten: for proprio obs, one float32 Box (default) or shimmy's Dict of Boxes.
    :param render_mode: ``"rgb_array"`` renders ``size`` x ``size`` frames; pixel envs always
        render to ``rgb_array``.
    """
    if size % 16:
        raise ValueError(f"size must be divisible by 16 for R2I's CNN, got {size}.")
    render_kwargs = {"width": int(size), "height": int(size), "camera_id": int(camera_id)}
    if pixels or render_mode is not None:
        from r2i_agent.envs.memory_maze import select_gl_backend

        select_gl_backend("Rendering DMC")  # MUJOCO_GL if set, else EGL, else OSMesa
    if pixels:
        if render_mode not in (None, "rgb_array"):
            raise ValueError(f"Pixel DMC envs render to 'rgb_array', got {render_mode!r}.")
        render_mode = "rgb_array"
    from r2i_agent.envs._checks import EdgeGuardWrapper

    env: gym.Env = _shimmy_suite_env(domain, task, render_mode, render_kwargs, task_kwargs)
    env = SeedDmcTask(env)
    if pixels:
        env = gym.wrappers.AddRenderObservation(env, render_only=True)
    elif flatten:
        env = FlattenDictObservation(env)
    return EdgeGuardWrapper(ActionRepeat(env, action_repeat))


# --------------------------------------------------------------------------- registration


def _drop_placeholders() -> None:
    """Remove our lazy ``dm_control/*`` placeholders before shimmy registers the real ids."""
    for env_id, spec in list(gym.registry.items()):
        if spec.kwargs.get(_PLACEHOLDER):
            del gym.registry[env_id]


def register_dmc() -> None:
    """Register the ``r2i/dmc-*`` ids and shimmy-id placeholders (idempotent, imports nothing)."""
    for domain, task in DMC_TASKS:
        for pixels in (False, True):
            env_id = dmc_id(domain, task, pixels)
            if env_id not in gym.registry:
                gym.register(
                    id=env_id,
                    entry_point=ENTRY_POINT,
                    kwargs={"domain": domain, "task": task, "pixels": pixels},
                    order_enforce=False,  # make_dmc's EdgeGuardWrapper refuses it instead
                )
        shimmy_id = f"dm_control/{domain}-{task}-v0"
        if shimmy_id not in gym.registry:
            gym.register(
                id=shimmy_id,
                entry_point=SHIMMY_ENTRY_POINT,
                kwargs={"domain_name": domain, "task_name": task, _PLACEHOLDER: True},
            )
