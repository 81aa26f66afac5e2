"""Memory Maze (memory-maze 1.0.3) on gymnasium 1.x, without the old ``gym`` package.

Ids (memory-maze's ``memory_maze/__init__.py``):

* ``r2i/MemoryMaze-{9x9,11x11,13x13,15x15}-v0``: ``Box(0, 255, (64, 64, 3), uint8)`` images with
  the current target colour painted as a border, exactly memory-maze's own ``MemoryMaze-S-v0``
  (``image_only_obs=True``);
* ``r2i/MemoryMaze-S-ExtraObs-v0``: memory-maze's ``MemoryMaze-S-ExtraObs-v0`` dict observation
  (``image`` with the border, ``target_color``, ``agent_pos``, ``agent_dir``, ``targets_vec``,
  ``targets_pos``, ``target_vec``, ``target_pos``, ``maze_layout``) for probing.

Actions are ``Discrete(6)`` (noop, forward, left, right, forward+left, forward+right). Episodes
last 1000/2000/3000/4000 steps and always end by truncation (``truncated=True``; the dm_env
discount stays 1). ``reset(seed=s)`` rebuilds the task with ``seed=s``, so a seed fixes the maze.
Stepping before ``reset`` or after the truncation raises the shared ``ResetNeededError``, and
actions go through the shared check of :mod:`r2i_agent.envs._checks`.

``memory_maze/__init__.py`` imports the old ``gym``. :func:`import_memory_maze_tasks` imports
``memory_maze.tasks`` with a stub ``gym`` placed in ``sys.modules`` for that one import only and
restores ``sys.modules`` afterwards (a real ``gym`` the user has, or imports later, is untouched;
memory-maze's own old-API ids are not registered anywhere).

Headless rendering: a ``MUJOCO_GL`` the user set is kept; otherwise EGL is tried, then OSMesa
(each probed in a subprocess by creating a tiny GL context). Nothing here imports mujoco
until an env is made.
"""

from __future__ import annotations

import os
import subprocess
import sys
import types
from typing import Any

import numpy as np

from r2i_agent.envs._checks import EdgeGuard
from r2i_agent.wrappers.dm_env import DmEnvToGymnasium

NAMESPACE = "r2i"
SIZES: dict[str, int] = {"9x9": 1000, "11x11": 2000, "13x13": 3000, "15x15": 4000}
"""Maze size -> episode length in env steps (time limit x 4 Hz, memory-maze ``tasks.py``)."""

ENTRY_POINT = "r2i_agent.envs.memory_maze:MemoryMazeEnv"
INSTALL_HINT = 'pip install "r2i-agent[maze]"'
_GL_PACKAGES = {"egl": "libegl1", "osmesa": "libosmesa6"}
_PROBE = (
    "from dm_control._render import Renderer\n"
    "ctx = Renderer(max_width=8, max_height=8)\n"
    "ctx.free()\n"
)


def memory_maze_envs() -> list[tuple[str, dict[str, Any], str]]:
    """``(env_id, kwargs, description)`` for every Memory Maze id, in table order."""
    table = []
    for size, steps in SIZES.items():
        table.append(
            (
                f"{NAMESPACE}/MemoryMaze-{size}-v0",
                {"size": size, "extra_obs": False},
                f"Memory Maze {size}: 64x64 image with target-colour border, {steps} steps",
            )
        )
        table.append(
            (
                f"{NAMESPACE}/MemoryMaze-{size}-ExtraObs-v0",
                {"size": size, "extra_obs": True},
                f"Memory Maze {size} with target/agent positions and layout (dict obs)",
            )
        )
    return table


def register_memory_maze() -> None:
    """Register the Memory Maze ids with gymnasium (idempotent, lazy: imports nothing heavy)."""
    import gymnasium as gym

    for env_id, kwargs, _ in memory_maze_envs():
        if env_id not in gym.registry:
            # Our own guard refuses a step before reset (see r2i_agent.envs._checks).
            gym.register(
                id=env_id, entry_point=ENTRY_POINT, kwargs=dict(kwargs), order_enforce=False
            )


def _probe_gl(backend: str) -> bool:
    """Whether a tiny dm_control GL context can be created with ``MUJOCO_GL=backend``."""
    env = dict(os.environ, MUJOCO_GL=backend, PYOPENGL_PLATFORM=backend)
    try:
        proc = subprocess.run(
            [sys.executable, "-c", _PROBE], env=env, capture_output=True, timeout=60
        )
    except (OSError, subprocess.TimeoutExpired):
        return False
    return proc.returncode == 0


def select_gl_backend(purpose: str = "Memory Maze") -> str:
    """Choose the headless MuJoCo backend and export it (``MUJOCO_GL``, ``PYOPENGL_PLATFORM``).

    A ``MUJOCO_GL`` already set (or a MuJoCo renderer already imported) is kept. Otherwise EGL,
    then OSMesa. Raises ``RuntimeError`` naming the system packages when neither works.
    """
    current = os.environ.get("MUJOCO_GL")
    if current:
        return current
    if "dm_control._render" in sys.modules:
        return str(getattr(sys.modules["dm_control._render"], "BACKEND", "") or "")
    for backend in ("egl", "osmesa"):
        if _probe_gl(backend):
            os.environ["MUJOCO_GL"] = backend
            os.environ.setdefault("PYOPENGL_PLATFORM", backend)
            return backend
    raise RuntimeError(
        f"{purpose} needs headless OpenGL, but neither EGL nor OSMesa could create a context. "
        f"Install one: `apt-get install -y {_GL_PACKAGES['osmesa']}` (CPU, then "
        f"MUJOCO_GL=osmesa) or `apt-get install -y {_GL_PACKAGES['egl']}` (GPU/Mesa EGL, then "
        "MUJOCO_GL=egl); or set MUJOCO_GL yourself."
    )


def _gym_stub() -> dict[str, types.ModuleType]:
    """A minimal stand-in for the old ``gym`` that memory-maze's ``__init__`` imports.

    ``register`` is a no-op, so memory-maze's old-API ids land in no registry; every other
    attribute (``Env``, ``Space``, ``spaces``) comes from gymnasium (its unused ``GymWrapper``).
    """
    import gymnasium

    gym = types.ModuleType("gym")
    envs = types.ModuleType("gym.envs")
    registration = types.ModuleType("gym.envs.registration")
    registration.register = lambda *args, **kwargs: None  # type: ignore[attr-defined]
    gym.__getattr__ = lambda name: getattr(gymnasium, name)  # type: ignore[method-assign]
    gym.spaces = gymnasium.spaces  # type: ignore[attr-defined]
    gym.envs = envs  # type: ignore[attr-defined]
    envs.registration = registration  # type: ignore[attr-defined]
    return {
        "gym": gym,
        "gym.spaces": gymnasium.spaces,  # type: ignore[dict-item]
        "gym.envs": envs,
        "gym.envs.registration": registration,
    }


def import_memory_maze_tasks() -> Any:
    """Import ``memory_maze.tasks`` with the old-``gym`` alias scoped to this one import.

    Every ``sys.modules`` entry for ``gym``/``gym.*`` is put back as it was (a real ``gym`` is
    left untouched; an absent one stays absent). Raises ``ImportError`` with the install
    command when memory-maze is missing.
    """
    if "memory_maze.tasks" in sys.modules:
        return sys.modules["memory_maze.tasks"]
    select_gl_backend()
    names = ("gym", "gym.spaces", "gym.envs", "gym.envs.registration")
    saved = {name: sys.modules[name] for name in names if name in sys.modules}
    if "gym" not in saved:
        sys.modules.update(_gym_stub())
    try:
        from memory_maze import tasks
    except ImportError as err:
        for name in [n for n in sys.modules if n == "memory_maze" or n.startswith("memory_maze.")]:
            del sys.modules[name]
        raise ImportError(
            f"Memory Maze needs the memory-maze package: `{INSTALL_HINT}` "
            f"(or `pip install memory-maze`). Import failed with: {err}"
        ) from err
    finally:
        for name in names:
            if name in saved:
                sys.modules[name] = saved[name]
            else:
                sys.modules.pop(name, None)
    return tasks


def make_memory_maze_task(size: str, *, extra_obs: bool = False, seed: int | None = None) -> Any:
    """memory-maze's dm_env task, with the kwargs of its ``MemoryMaze-S[-ExtraObs]-v0`` gym id."""
    if size not in SIZES:
        raise ValueError(f"Unknown Memory Maze size {size!r}; expected one of {list(SIZES)}.")
    tasks = import_memory_maze_tasks()
    factory = getattr(tasks, f"memory_maze_{size}")
    if extra_obs:
        return factory(global_observables=True, seed=seed)
    return factory(image_only_obs=True, seed=seed)


class MemoryMazeEnv(EdgeGuard, DmEnvToGymnasium):
    """A Memory Maze task as a ``gymnasium.Env`` (see the module docstring).

    :param size: ``"9x9"``, ``"11x11"``, ``"13x13"`` or ``"15x15"``.
    :param extra_obs: expose memory-maze's ``ExtraObs`` dict observation.
    :param seed: the task seed used until ``reset(seed=...)`` picks another.
    :param render_mode: ``None`` or ``"rgb_array"`` (the 64x64 observation image).
    """

    def __init__(
        self,
        size: str = "9x9",
        extra_obs: bool = False,
        seed: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        self.size = size
        self.extra_obs = extra_obs
        self.max_episode_steps = SIZES.get(size, 0)
        self._last_image: np.ndarray | None = None
        super().__init__(
            make_memory_maze_task(size, extra_obs=extra_obs, seed=seed),
            render_mode=render_mode,
            reseed=self._rebuild,
            render_fn=self._render_image,
        )

    def _rebuild(self, env: Any, seed: int) -> Any:
        env.close()
        return make_memory_maze_task(self.size, extra_obs=self.extra_obs, seed=seed)

    def _render_image(self, env: Any) -> np.ndarray:
        if self._last_image is None:
            raise RuntimeError("MemoryMazeEnv.render() called before reset().")
        return self._last_image.copy()

    def _remember(self, obs: Any) -> Any:
        self._last_image = obs["image"] if isinstance(obs, dict) else obs
        return obs

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        obs, info = super().reset(seed=seed, options=options)
        self._guard_reset()
        return self._remember(obs), info

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = super().step(self._guard_step(action))
        return self._guard_result(self._remember(obs), reward, terminated, truncated, info)
