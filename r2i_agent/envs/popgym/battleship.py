"""Battleship with the board hidden: each shot only reports hit or miss."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from r2i_agent.envs._checks import EdgeGuard
from r2i_agent.envs.rendering import grid_to_rgb


class Battleship(EdgeGuard, gym.Env):
    """Sink every ship on a hidden square board, remembering where you have already fired.

    Actions are ``MultiDiscrete([B, B])`` (row, column); the observation is ``Discrete(2)``, 1 if
    the shot hit a ship cell not hit before, else 0 (0 at reset). With ``n = sum(ship_sizes)``
    (12 by default): a new hit pays ``1/n``, anything else (a miss or re-shooting a hit cell)
    ``-1/(B*B - n)``. Sinking everything terminates (return 1.0 at best); the episode is
    truncated after ``B*B`` shots. Parity with popgym 1.0.7 is draw-for-draw: ships are placed
    with the same ``np_random.integers`` rejection sampling, so the same seed gives the same board
    and identical steps. Unlike popgym, stepping before ``reset`` or after the end raises, and
    actions go through the shared check (an integer ``(row, col)`` array or pair, on the board).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        board_size: int = 10,
        ship_sizes: Sequence[int] = (2, 3, 3, 4),
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Unsupported render_mode {render_mode!r}.")
        if not ship_sizes or min(ship_sizes) < 1 or max(ship_sizes) > board_size:
            raise ValueError(f"Ships {ship_sizes} do not fit a {board_size}x{board_size} board.")
        self.render_mode = render_mode
        self.board_size = int(board_size)
        self.ship_sizes = tuple(int(s) for s in ship_sizes)
        self.needed_hits = sum(self.ship_sizes)
        self.max_episode_length = self.board_size**2
        self.max_episode_steps = self.max_episode_length  # the longest an episode runs
        if self.needed_hits >= self.max_episode_length:
            raise ValueError("The ships must leave at least one empty cell.")
        self.hit_reward = 1.0 / self.needed_hits
        self.miss_reward = -1.0 / (self.max_episode_length - self.needed_hits)
        self.observation_space = gym.spaces.Discrete(2)
        self.action_space = gym.spaces.MultiDiscrete([self.board_size, self.board_size])
        shape = (self.board_size, self.board_size)
        self._ships = np.zeros(shape, dtype=np.int8)
        self._shots = np.zeros(shape, dtype=np.int8)
        self._hits = 0
        self._steps = 0

    def _place(self, length: int) -> None:
        """Rejection-sample a straight ship of ``length`` cells that overlaps no other ship."""
        size = self.board_size
        while True:
            bow = self.np_random.integers(size, size=2)
            axis, sign = self.np_random.integers(2, size=2)
            stern = bow.copy()
            stern[axis] += (length - 1) * (-1 if sign else 1)
            if stern[axis] < 0 or stern[axis] >= size:
                continue
            lo, hi = np.minimum(bow, stern), np.maximum(bow, stern) + 1
            region = self._ships[lo[0] : hi[0], lo[1] : hi[1]]
            if not region.any():
                region[...] = 1
                return

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[int, dict[str, Any]]:
        """Place the ships in order; the first observation is 0."""
        super().reset(seed=seed)
        shape = (self.board_size, self.board_size)
        self._ships = np.zeros(shape, dtype=np.int8)
        for length in self.ship_sizes:
            self._place(length)
        self._shots = np.zeros(shape, dtype=np.int8)
        self._hits = 0
        self._steps = 0
        self._guard_reset()
        return 0, {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Fire at ``action = (row, col)``."""
        row, col = (int(x) for x in self._guard_step(action))
        hit = bool(self._ships[row, col]) and not self._shots[row, col]
        self._shots[row, col] = 1
        self._hits += int(hit)
        self._steps += 1
        terminated = self._hits == self.needed_hits
        truncated = self._steps >= self.max_episode_length
        reward = self.hit_reward if hit else self.miss_reward
        return self._guard_result(int(hit), reward, terminated, truncated, {})

    def render(self) -> np.ndarray | None:
        """Dark: unknown water, grey: unhit ship, white: miss, red: hit."""
        if self.render_mode != "rgb_array":
            return None
        grid = np.where(self._ships == 1, 9, 0)
        grid[(self._shots == 1) & (self._ships == 0)] = 1
        grid[(self._shots == 1) & (self._ships == 1)] = 2
        return grid_to_rgb(grid, cell=8)
