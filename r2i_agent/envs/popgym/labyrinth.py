"""Labyrinth tasks: a random maze seen through a 3x3 window, to escape or to explore.

The mazes come from our own implementation of mazelib's HuntAndKill generator (random hunt
order) and its outer-entrance placement, which popgym 1.0.7 uses. mazelib draws from the global
``random`` module and ``numpy.random``; popgym seeds both with the reset seed. We draw the same
numbers from a private ``random.Random`` and ``numpy.random.RandomState`` seeded the same way, so a
seeded reset gives popgym's maze cell for cell, and unseeded resets continue those two streams as
popgym's continue the global ones, without touching global random state (a first reset without a
seed seeds them from ``np_random``; seeds of 2**32 and up, which popgym rejects, are reduced mod
2**32 for the numpy stream). mazelib is not needed.
"""

from __future__ import annotations

import random
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from r2i_agent.envs._checks import EdgeGuard
from r2i_agent.envs.rendering import grid_to_rgb

FREE, WALL, START, GOAL, HIDDEN = 0, 1, 2, 3, 4
LEFT, RIGHT, UP, DOWN, NO_ACTION = 0, 1, 2, 3, 4
_MOVES = {LEFT: (0, -1), RIGHT: (0, 1), UP: (-1, 0), DOWN: (1, 0)}


def hunt_and_kill(
    rows: int, cols: int, py_rng: random.Random, np_rng: np.random.RandomState
) -> np.ndarray:
    """A ``(2*rows+1, 2*cols+1)`` int8 maze, 1 = wall, drawn as mazelib's random-hunt HuntAndKill.

    Hallway cells sit at odd coordinates. A random walk carves from a random cell until it is
    boxed in; then ``H*W`` random cells are tried in turn and each one already carved restarts the
    walk. Positions come from ``py_rng.randrange``, walk steps from ``py_rng.choice`` over the
    uncarved neighbours, listed up/down/left/right and shuffled by ``np_rng.shuffle``.
    """
    height, width = 2 * rows + 1, 2 * cols + 1
    grid = np.ones((height, width), dtype=np.int8)

    def uncarved_neighbours(r: int, c: int) -> list[tuple[int, int]]:
        found = [
            (nr, nc)
            for nr, nc, inside in (
                (r - 2, c, r > 1),
                (r + 2, c, r < height - 2),
                (r, c - 2, c > 1),
                (r, c + 2, c < width - 2),
            )
            if inside and grid[nr, nc] == WALL
        ]
        np_rng.shuffle(found)
        return found

    def walk(r: int, c: int) -> None:
        if grid[r, c] != FREE:
            return
        options = uncarved_neighbours(r, c)
        while options:
            nr, nc = py_rng.choice(options)
            grid[nr, nc] = FREE
            grid[(nr + r) // 2, (nc + c) // 2] = FREE
            r, c = nr, nc
            options = uncarved_neighbours(r, c)

    r, c = py_rng.randrange(1, height, 2), py_rng.randrange(1, width, 2)
    grid[r, c] = FREE
    trials = height * width
    for trial in range(trials + 1):
        walk(r, c)
        if trial < trials:
            r, c = py_rng.randrange(1, height, 2), py_rng.randrange(1, width, 2)
    return grid


def outer_entrances(
    height: int, width: int, py_rng: random.Random
) -> tuple[tuple[int, int], tuple[int, int]]:
    """Start and exit on opposite outer walls, drawn as mazelib's ``generate_entrances``."""
    while True:
        side = py_rng.randrange(4)
        if side == 0:  # north -> south
            start = (0, py_rng.randrange(1, width, 2))
            end = (height - 1, py_rng.randrange(1, width, 2))
        elif side == 1:  # south -> north
            start = (height - 1, py_rng.randrange(1, width, 2))
            end = (0, py_rng.randrange(1, width, 2))
        elif side == 2:  # west -> east
            start = (py_rng.randrange(1, height, 2), 0)
            end = (py_rng.randrange(1, height, 2), width - 1)
        else:  # east -> west
            start = (py_rng.randrange(1, height, 2), width - 1)
            end = (py_rng.randrange(1, height, 2), 0)
        if abs(start[0] - end[0]) + abs(start[1] - end[1]) >= 2:
            return start, end


class _Labyrinth(EdgeGuard, gym.Env):
    """Shared maze logic: generation, movement, the 3x3 view and rendering.

    The observation is ``MultiDiscrete([5]*10)`` int32: the grid codes (0 free, 1 wall, 2 start,
    3 goal) of the 3x3 window around the agent, row-major, then the last action (4 at reset).
    As in popgym the window is cut at the top/left grid edge and padded with walls at the
    bottom/right, so at the top or left edge it is shifted rather than centred. Unlike popgym
    (which keeps paying and stepping past the end), stepping before ``reset`` or after
    ``terminated``/``truncated`` raises, and actions go through the shared check (``1.5`` or
    ``None`` is an error, not a move).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(
        self,
        maze_dims: tuple[int, int] = (10, 10),
        episode_length: int = 1024,
        render_mode: str | None = None,
    ) -> None:
        dims = tuple(int(d) for d in maze_dims)
        if len(dims) != 2 or any(d % 2 or d < 6 for d in dims):
            raise ValueError(f"maze_dims must be two even numbers >= 6, got {maze_dims}.")
        if episode_length < 2:
            raise ValueError(f"episode_length must be at least 2, got {episode_length}.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Unsupported render_mode {render_mode!r}.")
        self.render_mode = render_mode
        self.maze_dims = dims
        self.max_episode_length = int(episode_length)
        self.max_episode_steps = self.max_episode_length - 1  # truncated at step L - 1
        self.neg_reward = -1.0 / self.max_episode_length
        self.observation_space = gym.spaces.MultiDiscrete(np.full(10, 5, dtype=np.int32))
        self.action_space = gym.spaces.Discrete(4)
        self.grid = np.ones((dims[0] + 1, dims[1] + 1), dtype=np.int8)
        self.explored = np.zeros_like(self.grid)
        self.position = (0, 0)
        self.start = (0, 0)
        self.end = (0, 0)
        self._step_count = 0
        self._py_rng: random.Random | None = None
        self._np_rng: np.random.RandomState | None = None

    def _generate(self, seed: int | None) -> None:
        """Draw a maze and entrances from the private streams (reseeded when ``seed`` is set)."""
        if seed is not None:
            self._py_rng = random.Random(seed)
            self._np_rng = np.random.RandomState(seed % 2**32)
        elif self._py_rng is None or self._np_rng is None:
            derived = int(self.np_random.integers(2**32))
            self._py_rng = random.Random(derived)
            self._np_rng = np.random.RandomState(derived)
        rows, cols = self.maze_dims[0] // 2, self.maze_dims[1] // 2
        self.grid = hunt_and_kill(rows, cols, self._py_rng, self._np_rng)
        self.start, self.end = outer_entrances(*self.grid.shape, self._py_rng)
        self.grid[self.start] = START
        self.position = self.start
        self.explored = np.zeros_like(self.grid)
        self.explored[self.start] = 1
        self._step_count = 0

    def _target(self, action: int) -> tuple[int, int]:
        """Where a checked ``action`` leads: one cell over, clamped to the grid, unless a wall."""
        move = _MOVES[action]
        y = min(max(self.position[0] + move[0], 0), self.grid.shape[0] - 1)
        x = min(max(self.position[1] + move[1], 0), self.grid.shape[1] - 1)
        return self.position if self.grid[y, x] == WALL else (y, x)

    def _move(self, action: int) -> None:
        self.position = self._target(action)
        self.explored[self.position] = 1
        self._step_count += 1

    def _observe(self, action: int) -> np.ndarray:
        y, x = self.position
        view = self.grid[max(y - 1, 0) : y + 2, max(x - 1, 0) : x + 2]
        window = np.ones((3, 3), dtype=np.int32)
        window[: view.shape[0], : view.shape[1]] = view
        return np.append(window.reshape(9), np.int32(action)).astype(np.int32)

    def _reset_info(self) -> dict[str, Any]:
        return {"maze": str(self.grid)}

    def _step_info(self) -> dict[str, Any]:
        y, x = self.position
        return {"position": (x, y)}

    def render(self) -> np.ndarray | None:
        """White: free, dark: wall, green: start, red: exit, cyan: visited, yellow: agent."""
        if self.render_mode != "rgb_array":
            return None
        palette = np.array([1, 0, 3, 2], dtype=np.int64)
        picture = palette[self.grid]
        picture[(self.explored == 1) & (self.grid == FREE)] = 7
        picture[self.position] = 5
        return grid_to_rgb(picture, cell=8)


class LabyrinthEscape(_Labyrinth):
    """Find the exit of a random maze, seen through a 3x3 window.

    Observation ``MultiDiscrete([5]*10)`` (3x3 view plus last action), actions ``Discrete(4)``
    (left, right, up, down). Mazes are ``(maze_dims + 1)`` grids (11/15/19 wide) with start and exit
    on opposite outer walls. Each step pays ``-1/episode_length``; reaching the exit adds +1 and
    terminates; the episode is truncated after ``episode_length - 1`` (1023) steps. Parity with
    popgym 1.0.7 is draw-for-draw: the same seed gives the same maze and identical steps.
    """

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw a new maze and drop the agent at its entrance."""
        super().reset(seed=seed)
        self._generate(seed)
        self.grid[self.end] = GOAL
        self._guard_reset()
        return self._observe(NO_ACTION), self._reset_info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move one cell (walls block)."""
        action = self._guard_step(action)
        self._move(action)
        reward = self.neg_reward
        terminated = bool(self.grid[self.position] == GOAL)
        if terminated:
            reward += 1.0
        truncated = self._step_count == self.max_episode_length - 1
        obs = self._observe(action)
        return self._guard_result(obs, reward, terminated, truncated, self._step_info())


class LabyrinthExplore(_Labyrinth):
    """Visit every free cell of a random maze, seen through a 3x3 window.

    Observation ``MultiDiscrete([5]*10)`` (3x3 view plus last action), actions ``Discrete(4)``.
    Mazes are ``(maze_dims + 1)`` grids (11/15/19 wide); the exit stays a wall. Entering an
    unvisited cell pays ``1/n`` (``n`` = free cells besides the start), any other step
    ``-1/episode_length``; visiting every cell terminates (return at most 1) and the episode is
    truncated after ``episode_length - 1`` (1023) steps. Parity with popgym 1.0.7 is
    draw-for-draw: the same seed gives the same maze and identical steps.
    """

    def __init__(
        self,
        maze_dims: tuple[int, int] = (10, 10),
        episode_length: int = 1024,
        render_mode: str | None = None,
    ) -> None:
        super().__init__(maze_dims, episode_length, render_mode)
        self.pos_reward = 0.0
        self._unvisited = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw a new maze and drop the agent at its entrance."""
        super().reset(seed=seed)
        self._generate(seed)
        free_cells = int(np.count_nonzero(self.grid == FREE))
        self.pos_reward = 1.0 / free_cells
        self._unvisited = free_cells
        self._guard_reset()
        return self._observe(NO_ACTION), self._reset_info()

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move one cell (walls block)."""
        action = self._guard_step(action)
        new_cell = not self.explored[self._target(action)]
        self._move(action)
        reward = self.pos_reward if new_cell else self.neg_reward
        self._unvisited -= int(new_cell)
        terminated = self._unvisited == 0
        truncated = self._step_count == self.max_episode_length - 1
        obs = self._observe(action)
        return self._guard_result(obs, reward, terminated, truncated, self._step_info())
