"""MineSweeper with the board hidden: only the mine count around the clicked cell is shown."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from r2i_agent.envs._checks import EdgeGuard
from r2i_agent.envs.rendering import grid_to_rgb

_CLEAR, _MINE, _VIEWED = 0, 1, 2


class MineSweeper(EdgeGuard, gym.Env):
    """Click every safe cell of a hidden minesweeper board, remembering what was clicked.

    Actions are ``MultiDiscrete([H, W])`` (row, column); the observation is ``Discrete(min(m+1,
    10))``, the number of mines in the 3x3 block around the clicked cell (the cell included),
    0 at reset. With ``L = H*W - num_mines``: a new safe cell pays ``1/L``, re-clicking a viewed
    cell ``-0.5/(L-2)``, and a mine ``-0.5 - 1/L`` and terminates; clearing every safe cell
    terminates, and the episode is truncated after ``L`` steps, so returns lie in ``[-1, 1]``.
    Parity with popgym 1.0.7 is draw-for-draw: the same seed places the same mines (one
    ``np_random.choice`` without replacement) and gives identical steps. Unlike popgym, stepping
    before ``reset`` or after the episode ended (a mine, a cleared board, step ``L``) raises, and
    actions go through the shared check (an integer ``(row, col)`` array or pair, on the board).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 4}

    def __init__(
        self,
        dims: tuple[int, int] = (4, 4),
        num_mines: int = 2,
        render_mode: str | None = None,
    ) -> None:
        rows, cols = (int(d) for d in dims)
        if rows < 1 or cols < 1 or not 0 < num_mines < rows * cols:
            raise ValueError(f"Need a non-empty board with 0 < num_mines < cells, got {dims}.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Unsupported render_mode {render_mode!r}.")
        self.render_mode = render_mode
        self.dims = (rows, cols)
        self.num_mines = int(num_mines)
        self.max_episode_length = rows * cols - self.num_mines
        self.max_episode_steps = self.max_episode_length  # the longest an episode runs
        self.success_reward = 1.0 / self.max_episode_length
        self.fail_reward = -0.5 - self.success_reward
        self.repeat_reward = -0.5 / (self.max_episode_length - 2)
        self.observation_space = gym.spaces.Discrete(min(self.num_mines + 1, 10))
        self.action_space = gym.spaces.MultiDiscrete(np.array(self.dims, dtype=np.int64))
        self._board = np.zeros(self.dims, dtype=np.int8)
        self._counts = np.zeros(self.dims, dtype=np.int8)
        self._timestep = 0
        self._exploded: tuple[int, int] | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[int, dict[str, Any]]:
        """Hide ``num_mines`` mines uniformly at random; the first observation is 0."""
        super().reset(seed=seed)
        rows, cols = self.dims
        mines = self.np_random.choice(rows * cols, size=self.num_mines, replace=False)
        self._board = np.zeros(self.dims, dtype=np.int8)
        self._board.flat[mines] = _MINE
        # Mines in each cell's 3x3 neighbourhood (the cell included), zero-padded at the border.
        padded = np.pad(self._board, 1)
        self._counts = sum(
            padded[dr : dr + rows, dc : dc + cols] for dr in range(3) for dc in range(3)
        ).astype(np.int8)
        self._timestep = 0
        self._exploded = None
        self._guard_reset()
        return 0, {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Click cell ``action = (row, col)``."""
        row, col = (int(x) for x in self._guard_step(action))
        cell = self._board[row, col]
        terminated = False
        if cell == _MINE:
            terminated = True
            reward = self.fail_reward
            self._exploded = (row, col)
        elif cell == _VIEWED:
            reward = self.repeat_reward
        else:
            self._board[row, col] = _VIEWED
            reward = self.success_reward
        self._timestep += 1
        terminated = terminated or not np.any(self._board == _CLEAR)
        truncated = self._timestep == self.max_episode_length and not terminated
        return self._guard_result(int(self._counts[row, col]), reward, terminated, truncated, {})

    def render(self) -> np.ndarray | None:
        """Grey: unclicked, white: viewed safe cell, red: the mine that ended the episode."""
        if self.render_mode != "rgb_array":
            return None
        grid = np.full(self.dims, 9, dtype=np.int64)
        grid[self._board == _VIEWED] = 1
        if self._exploded is not None:
            grid[self._exploded] = 2
        return grid_to_rgb(grid, cell=16)
