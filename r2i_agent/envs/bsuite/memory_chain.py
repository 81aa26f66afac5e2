"""BSuite ``MemoryChain`` (``memory_len`` / ``memory_size``) as a ``gymnasium.Env``.

A port of ``bsuite/environments/memory_chain.py`` (bsuite 0.3.6) with the same dynamics, RNG
stream and rewards. Differences from the dm_env
original are the gymnasium surface only: the ``(1, num_bits + 2)`` observation is flattened to
``(num_bits + 2,)``, the last step is reported as ``terminated=True`` (bsuite's discount 0), and
stepping after the end raises instead of auto-resetting.

The gymnasium scaffolding shared with :mod:`r2i_agent.envs.bsuite.discounting_chain` lives in
:class:`r2i_agent.envs.bsuite._base.BsuiteChainEnv`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium import spaces

from r2i_agent.envs.bsuite._base import BsuiteChainEnv

__all__ = ["BsuiteChainEnv", "MemoryChain"]  # BsuiteChainEnv re-exported for old imports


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
        self.max_episode_steps = self.memory_length + 1  # every episode: L + 1 steps
        self.memory_steps = self.num_bits  # past observations needed at once: the context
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

    def _final_info(self, reward: float) -> dict[str, Any]:
        """The query answered right (reward +1) is a success."""
        return {"is_success": reward > 0}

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
