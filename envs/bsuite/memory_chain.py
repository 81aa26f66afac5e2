"""BSuite ``MemoryChain`` (``memory_len`` / ``memory_size``) as a ``gymnasium.Env``.

A port of ``bsuite/environments/memory_chain.py`` (bsuite 0.3.6) with the same dynamics, RNG
stream and rewards; see ``shared/reference/env_specs.md`` §2.2. Differences from the dm_env
original are the gymnasium surface only: the ``(1, num_bits + 2)`` observation is flattened to
``(num_bits + 2,)``, the last step is reported as ``terminated=True`` (bsuite's discount 0), and
stepping after the end raises instead of auto-resetting.

This module also holds :class:`BsuiteChainEnv`, the gymnasium scaffolding shared with
:mod:`r2i_agent.envs.bsuite.discounting_chain`.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from r2i_agent.envs.rendering import grid_to_rgb


class BsuiteChainEnv(gym.Env[np.ndarray, int]):
    """Shared scaffolding of the BSuite chain ports: checks, reset/step plumbing, rendering.

    Subclasses set ``observation_space`` / ``action_space`` and implement
    :meth:`_reseed`, :meth:`_start_episode`, :meth:`_advance` and :meth:`_render_grid`.
    Every ``reset``/``step`` returns a freshly built observation array and a fresh, empty
    ``info`` dict. Episodes end only by termination; these envs never truncate.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 4}
    action_space: spaces.Discrete
    observation_space: spaces.Box
    _render_cell = 8

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"{type(self).__name__} supports render_mode in "
                f"{self.metadata['render_modes']} or None, got {render_mode!r}."
            )
        self.render_mode = render_mode
        self._in_episode = False
        self._ever_reset = False

    # -- hooks for subclasses ---------------------------------------------------------------
    def _reseed(self, seed: int) -> None:
        """React to ``reset(seed=seed)`` (re-create any task RNG)."""
        raise NotImplementedError

    def _start_episode(self) -> np.ndarray:
        """Begin a new episode and return its first observation."""
        raise NotImplementedError

    def _advance(self, action: int) -> tuple[np.ndarray, float, bool]:
        """Apply a valid action; return ``(observation, reward, terminated)``."""
        raise NotImplementedError

    def _render_grid(self) -> np.ndarray:
        """A 2-D grid of palette indices picturing the current state."""
        raise NotImplementedError

    # -- gymnasium API ----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self._reseed(int(seed))
        obs = self._start_episode()
        self._in_episode = True
        self._ever_reset = True
        return obs, {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        if not self._in_episode:
            when = "the episode has terminated" if self._ever_reset else "before the first reset"
            raise RuntimeError(
                f"{type(self).__name__}.step() called {when}; call reset() first "
                "(bsuite auto-resets here, this port does not)."
            )
        obs, reward, terminated = self._advance(self._check_action(action))
        if terminated:
            self._in_episode = False
        return obs, float(reward), terminated, False, {}

    def render(self) -> np.ndarray | None:
        """An ``(H, W, 3)`` uint8 picture of the state when ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn(
                f"{type(self).__name__}.render() called without a render_mode; pass "
                'render_mode="rgb_array" at construction.'
            )
            return None
        return grid_to_rgb(self._render_grid(), cell=self._render_cell)

    def _check_action(self, action: Any) -> int:
        """Return ``action`` as an int, or raise ``ValueError`` if it is not in the space."""
        arr = np.asarray(action)
        if arr.shape != () or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(
                f"{type(self).__name__} expects a scalar integer action in "
                f"{self.action_space}, got {action!r}."
            )
        value = int(arr)
        if not self.action_space.contains(value):
            raise ValueError(
                f"Action {value} is outside {self.action_space} for {type(self).__name__}."
            )
        return value


def _check_positive_int(name: str, value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int | np.integer) or value < 1:
        raise ValueError(f"{name} must be a positive integer, got {value!r}.")
    return int(value)


class MemoryChain(BsuiteChainEnv):
    """Remember ``num_bits`` context bits shown at the start; answer one queried bit at the end.

    Observation (float32, shape ``(num_bits + 2,)``), built *before* the step counter ``t``
    advances, so the reset observation and the one returned by step 1 are both the ``t == 0``
    observation (the context is shown twice):

    * ``[0]``: time remaining, ``1 - t / memory_length``;
    * ``[1]``: the query index (not normalised), only at ``t == memory_length - 1``, else 0;
    * ``[2:]``: the context as ``±1`` at ``t == 0``, else 0.

    An episode has ``memory_length + 1`` steps: steps ``1 … memory_length`` pay 0, step
    ``memory_length + 1`` terminates with reward ``+1`` if the action equals
    ``context[query]`` and ``-1`` otherwise. Only that last action matters.

    Seeding (bsuite 0.3.6 draws ``binomial(1, .5, num_bits)`` then ``randint(num_bits)`` from a
    ``np.random.RandomState`` once in ``__init__`` and once per reset):

    * ``MemoryChain(L, b, seed=s)`` followed by ``reset()`` calls reproduces bsuite's
      ``MemoryChain(L, b, seed=s)`` episode for episode (the ``__init__`` draw included).
    * ``reset(seed=s)`` re-creates the ``RandomState(s)``, repeats the discarded ``__init__``
      draw, then draws the episode, so it equals the first episode of bsuite's env built with
      ``seed=s``; later ``reset()`` calls continue that stream. Note that shimmy's
      ``reset(seed=s)`` skips the ``__init__`` draw and is therefore one episode ahead.
    * With no seed at all the stream comes from OS entropy, like bsuite's class with
      ``seed=None``. bsuite's experiment loaders ``memory_len.load`` / ``memory_size.load``
      always use ``seed=0``: pass ``seed=0`` (or ``reset(seed=0)``) to replay those runs
      exactly. Entropy is the default so that the envs of a vectorised batch differ.
    """

    def __init__(
        self,
        memory_length: int,
        num_bits: int = 1,
        seed: int | None = None,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(render_mode=render_mode)
        self.memory_length = _check_positive_int("memory_length", memory_length)
        self.num_bits = _check_positive_int("num_bits", num_bits)
        self.observation_space = spaces.Box(-np.inf, np.inf, (self.num_bits + 2,), np.float32)
        self.action_space = spaces.Discrete(2)
        self._t = 0
        self._context = np.zeros(self.num_bits, dtype=np.int64)
        self._query = 0
        self._reseed(seed)

    def _reseed(self, seed: int | None) -> None:
        # The legacy RandomState is required for parity with bsuite's stream.
        self._rng = np.random.RandomState(seed)
        self._draw_task()  # bsuite's __init__ draw, overwritten by the first reset

    def _draw_task(self) -> None:
        self._context = self._rng.binomial(1, 0.5, self.num_bits)
        self._query = int(self._rng.randint(self.num_bits))

    def _observation(self) -> np.ndarray:
        obs = np.zeros(self.num_bits + 2, dtype=np.float32)
        obs[0] = 1 - self._t / self.memory_length
        if self._t == self.memory_length - 1:
            obs[1] = self._query
        if self._t == 0:
            obs[2:] = 2 * self._context - 1
        return obs

    def _start_episode(self) -> np.ndarray:
        self._t = 0
        self._draw_task()
        return self._observation()

    def _advance(self, action: int) -> tuple[np.ndarray, float, bool]:
        obs = self._observation()  # before t advances, as in bsuite
        self._t += 1
        if self._t <= self.memory_length:
            return obs, 0.0, False
        reward = 1.0 if action == self._context[self._query] else -1.0
        return obs, reward, True

    def _render_grid(self) -> np.ndarray:
        """Row 0: the timeline (past 1, now 2, future 0). Row 1: context bits, query in yellow."""
        width = max(self.memory_length + 1, self.num_bits)
        grid = np.zeros((2, width), dtype=np.int64)
        now = min(self._t, self.memory_length)
        grid[0, :now] = 1
        grid[0, now] = 2
        grid[1, : self.num_bits] = np.where(self._context == 1, 3, 4)
        grid[1, self._query] = 5
        return grid
