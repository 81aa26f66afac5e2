"""Parity of our MineSweeper, Battleship, bandit, CartPole and Labyrinth ports with popgym 1.0.7.

Every family is checked draw-for-draw against popgym on Easy/Medium/Hard (the kwargs come from
``POPGYM_FAMILIES``): the same seed and the same random actions must give the same observations,
rewards (to 1e-12), terminated/truncated flags and episode lengths, for a seeded episode and
for the unseeded episode that follows it. Oracles that know the hidden state check the best
returns, in both implementations.
"""

from __future__ import annotations

import importlib
import random
import warnings
from collections import deque
from collections.abc import Callable, Iterator
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from r2i_agent.envs.popgym.cartpole import VelocityOnlyCartPole
from r2i_agent.envs.registration import POPGYM_FAMILIES

LEVELS = ("Easy", "Medium", "Hard")

# family -> (popgym module, popgym class prefix, seeds per level for the random-action parity)
POPGYM_CLASSES: dict[str, tuple[str, str, int]] = {
    "MineSweeper": ("minesweeper", "MineSweeper", 100),
    "Battleship": ("battleship", "Battleship", 70),
    "MultiarmedBandit": ("multiarmed_bandit", "MultiarmedBandit", 70),
    "PositionOnlyCartPole": ("position_only_cartpole", "PositionOnlyCartPole", 70),
    "VelocityOnlyCartPole": ("velocity_only_cartpole", "VelocityOnlyCartPole", 70),
    "NoisyPositionOnlyCartPole": ("noisy_position_only_cartpole", "NoisyPositionOnlyCartPole", 70),
    "LabyrinthEscape": ("labyrinth_escape", "LabyrinthEscape", 4),
    "LabyrinthExplore": ("labyrinth_explore", "LabyrinthExplore", 4),
}
FAMILIES = tuple(POPGYM_CLASSES)
LABYRINTHS = ("LabyrinthEscape", "LabyrinthExplore")
CARTPOLES = ("PositionOnlyCartPole", "VelocityOnlyCartPole", "NoisyPositionOnlyCartPole")
# Labyrinth mazes are also compared at reset only, for many more seeds than full episodes.
MAZE_SEEDS_PER_LEVEL = 70


def _load(entry_point: str) -> Callable[..., gym.Env]:
    module, attr = entry_point.split(":")
    return getattr(importlib.import_module(module), attr)


def make_ours(family: str, level: int, **extra: Any) -> gym.Env:
    """Our env for ``family`` at level 0/1/2, built from the registration table."""
    entry, _, levels = POPGYM_FAMILIES[family]
    return _load(entry)(**levels[level], **extra)


def make_theirs(family: str, level: int) -> gym.Env:
    """popgym 1.0.7's own Easy/Medium/Hard class for ``family``."""
    module, prefix, _ = POPGYM_CLASSES[family]
    pytest.importorskip("popgym")
    if family in LABYRINTHS:
        pytest.importorskip("mazelib")
    cls = getattr(importlib.import_module(f"popgym.envs.{module}"), prefix + LEVELS[level])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DeprecationWarning)
        return cls()


@pytest.fixture(autouse=True)
def _restore_global_rngs() -> Iterator[None]:
    """popgym's mazes reseed the global ``random``/``numpy.random``; undo that after each test."""
    py_state, np_state = random.getstate(), np.random.get_state()  # noqa: NPY002
    yield
    random.setstate(py_state)
    np.random.set_state(np_state)  # noqa: NPY002


def _sample(space: gym.Space, rng: np.random.Generator) -> Any:
    if isinstance(space, gym.spaces.MultiDiscrete):
        return rng.integers(space.nvec)
    assert isinstance(space, gym.spaces.Discrete)
    return int(rng.integers(space.n))


def _assert_same_obs(ours: Any, theirs: Any, where: str) -> None:
    if isinstance(theirs, int):  # a Discrete observation: both must be the same Python int
        assert type(ours) is int and ours == theirs, (where, ours, theirs)
        return
    np.testing.assert_array_equal(np.asarray(ours), np.asarray(theirs), err_msg=where)
    assert np.asarray(ours).dtype == np.asarray(theirs).dtype, where


def _assert_same_info(ours: dict[str, Any], theirs: dict[str, Any], where: str) -> None:
    assert isinstance(ours, dict) and ours.keys() == theirs.keys(), where
    for key, value in theirs.items():
        assert np.array_equal(ours[key], value), (where, key)


def _paired_episode(
    ours: gym.Env,
    theirs: gym.Env,
    seed: int | None,
    rng: np.random.Generator,
    where: str,
    policy: Callable[[], Any] | None = None,
) -> tuple[int, float, bool]:
    """Run one episode in both envs with the same actions; return (length, return, terminated).

    Observations (values and dtype), rewards, flags and info contents must agree at every step.
    """
    obs, info = ours.reset(seed=seed)
    their_obs, their_info = theirs.reset(seed=seed)
    assert obs in ours.observation_space, where
    _assert_same_info(info, their_info, where)
    if isinstance(ours.unwrapped, VelocityOnlyCartPole):
        # popgym's reset returns [x, theta] by mistake; ours must return the velocities.
        expected = np.asarray(theirs.unwrapped.state, dtype=np.float32)[[1, 3]]
        np.testing.assert_array_equal(obs, expected, err_msg=where)
        assert obs.dtype == np.float32
    else:
        _assert_same_obs(obs, their_obs, f"{where} reset")
    limit = ours.unwrapped.max_episode_length
    total, steps = 0.0, 0
    while True:
        action = policy() if policy is not None else _sample(ours.action_space, rng)
        obs, reward, terminated, truncated, info = ours.step(action)
        their_obs, their_reward, their_term, their_trunc, their_info = theirs.step(action)
        steps += 1
        at = f"{where} step {steps}"
        assert obs in ours.observation_space, at
        _assert_same_obs(obs, their_obs, at)
        assert isinstance(reward, float), at
        assert abs(reward - their_reward) <= 1e-12, at
        assert (terminated, truncated) == (bool(their_term), bool(their_trunc)), at
        assert isinstance(terminated, bool) and isinstance(truncated, bool), at
        _assert_same_info(info, their_info, at)
        total += reward
        if terminated or truncated:
            assert steps <= limit, at
            return steps, total, terminated


@pytest.mark.parametrize("family", FAMILIES)
def test_spaces_match_popgym(family: str) -> None:
    for level in range(3):
        ours, theirs = make_ours(family, level), make_theirs(family, level)
        assert ours.action_space == theirs.action_space
        assert ours.observation_space == theirs.observation_space
        assert ours.unwrapped.max_episode_length == theirs.unwrapped.max_episode_length


@pytest.mark.parametrize("family", FAMILIES)
def test_random_action_parity(family: str) -> None:
    """Seeded episode, then an unseeded one, per seed: every step must match popgym."""
    seeds_per_level = POPGYM_CLASSES[family][2]
    episodes = 0
    for level in range(3):
        ours, theirs = make_ours(family, level), make_theirs(family, level)
        limit = ours.unwrapped.max_episode_length
        for seed in range(1000 * level, 1000 * level + seeds_per_level):
            rng = np.random.default_rng(seed + 17)
            for reseed in (seed, None):
                where = f"{family} {LEVELS[level]} seed {seed} reseed={reseed is not None}"
                steps, _, terminated = _paired_episode(ours, theirs, reseed, rng, where)
                episodes += 1
                if family == "MultiarmedBandit":
                    assert steps == limit and not terminated
                if family in LABYRINTHS:
                    assert steps <= limit - 1
    assert episodes == 2 * 3 * seeds_per_level


@pytest.mark.parametrize("family", LABYRINTHS)
def test_labyrinth_mazes_match_popgym(family: str) -> None:
    """The maze, start and exit after a seeded reset and two unseeded ones, for many seeds."""
    for level in range(3):
        ours, theirs = make_ours(family, level), make_theirs(family, level)
        for seed in range(1000 * level, 1000 * level + MAZE_SEEDS_PER_LEVEL):
            for reseed in (seed, None, None):
                obs, info = ours.reset(seed=reseed)
                their_obs, their_info = theirs.reset(seed=reseed)
                _assert_same_obs(obs, their_obs, f"{family} seed {seed}")
                assert info == their_info
                np.testing.assert_array_equal(ours.unwrapped.grid, theirs.unwrapped.maze.grid)
                assert ours.unwrapped.start == theirs.unwrapped.maze.start
                assert ours.unwrapped.end == theirs.unwrapped.maze.end


def test_labyrinth_leaves_global_random_alone() -> None:
    py_state, np_state = random.getstate(), np.random.get_state()  # noqa: NPY002
    for family in LABYRINTHS:
        env = make_ours(family, 0)
        env.reset(seed=3)
        env.reset()
        for _ in range(20):
            env.step(env.action_space.sample())
    assert random.getstate() == py_state
    np_after = np.random.get_state()  # noqa: NPY002
    assert all(np.array_equal(a, b) for a, b in zip(np_after, np_state, strict=True))


def test_labyrinth_unseeded_first_reset_is_reproducible_from_np_random() -> None:
    first = make_ours("LabyrinthEscape", 0)
    second = make_ours("LabyrinthEscape", 0)
    first.unwrapped._np_random, _ = gym.utils.seeding.np_random(5)
    second.unwrapped._np_random, _ = gym.utils.seeding.np_random(5)
    assert first.reset()[1] == second.reset()[1]


def test_cartpole_steps_after_termination_raise_where_popgym_pays_minus_one() -> None:
    """Up to the fall both agree; past it popgym steps on paying -1, ours raises (issue 20)."""
    for family in ("PositionOnlyCartPole", "NoisyPositionOnlyCartPole"):
        ours, theirs = make_ours(family, 0), make_theirs(family, 0)
        ours.reset(seed=4)
        theirs.reset(seed=4)
        terminated = False
        while not terminated:
            out, their_out = ours.step(1), theirs.step(1)
            assert out[1] == their_out[1] and out[2] == their_out[2]
            np.testing.assert_array_equal(out[0], their_out[0])
            terminated = out[2]
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # gymnasium warns about stepping a finished episode
            assert theirs.step(1)[1] == -1.0
        with pytest.raises(RuntimeError, match=r"after the episode ended \(terminated\)"):
            ours.step(1)


# ----------------------------------------------------------------------------------- oracles


@pytest.mark.parametrize("impl", ["ours", "popgym"])
def test_minesweeper_oracle_clears_the_board(impl: str) -> None:
    for level in range(3):
        env = (make_ours if impl == "ours" else make_theirs)("MineSweeper", level)
        for seed in range(10):
            env.reset(seed=seed)
            board = env.unwrapped._board if impl == "ours" else env.unwrapped.hidden_grid
            safe = np.argwhere(board == 0)
            total = 0.0
            for i, cell in enumerate(safe):
                _, reward, terminated, truncated, _ = env.step(cell)
                total += reward
                assert terminated == (i == len(safe) - 1) and not truncated
            assert len(safe) == env.unwrapped.max_episode_length
            assert total == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("impl", ["ours", "popgym"])
def test_battleship_oracle_sinks_everything(impl: str) -> None:
    for level in range(3):
        env = (make_ours if impl == "ours" else make_theirs)("Battleship", level)
        for seed in range(10):
            env.reset(seed=seed)
            ships = env.unwrapped._ships if impl == "ours" else env.unwrapped.board
            cells = np.argwhere(ships == 1)
            assert len(cells) == 12
            total = 0.0
            for i, cell in enumerate(cells):
                obs, reward, terminated, truncated, _ = env.step(cell)
                assert obs == 1 and terminated == (i == 11) and not truncated
                total += reward
            assert total == pytest.approx(1.0, abs=1e-12)


def test_bandit_oracle_return_matches_theory() -> None:
    """Always pulling the best arm earns 2*E[max p] - 1 = 2n/(n+1) - 1 on average."""
    for level in range(3):
        ours, theirs = make_ours("MultiarmedBandit", level), make_theirs("MultiarmedBandit", level)
        n = ours.unwrapped.num_bandits
        returns = []
        for seed in range(30):
            best = int(np.argmax(ours.reset(seed=seed)[1]["bandits"]))
            steps, total, _ = _paired_episode(
                ours, theirs, seed, np.random.default_rng(0), "bandit", policy=lambda b=best: b
            )
            returns.append(total)
        assert np.mean(returns) == pytest.approx(2 * n / (n + 1) - 1, abs=0.1)


@pytest.mark.parametrize("family", CARTPOLES)
def test_cartpole_oracle_survives_to_truncation(family: str) -> None:
    """A controller that sees the full state balances for L steps: return 1.0, truncated."""
    for level in range(3):
        ours, theirs = make_ours(family, level), make_theirs(family, level)

        def policy(env: gym.Env = ours) -> int:
            x, x_dot, theta, theta_dot = env.unwrapped.state
            return int(theta + 0.5 * theta_dot + 0.05 * x + 0.2 * x_dot > 0)

        for seed in range(2):
            steps, total, terminated = _paired_episode(
                ours, theirs, seed, np.random.default_rng(0), family, policy=policy
            )
            assert steps == ours.unwrapped.max_episode_length and not terminated
            assert total == pytest.approx(1.0, abs=1e-9)


_STEPS = {0: (0, -1), 1: (0, 1), 2: (-1, 0), 3: (1, 0)}


def _passable(grid: np.ndarray, y: int, x: int) -> bool:
    return 0 <= y < grid.shape[0] and 0 <= x < grid.shape[1] and grid[y, x] != 1


def _bfs_path(grid: np.ndarray, start: tuple[int, int], goal: tuple[int, int]) -> list[int]:
    """The shortest action sequence from ``start`` to ``goal``."""
    parent: dict[tuple[int, int], tuple[tuple[int, int], int] | None] = {start: None}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        if cell == goal:
            break
        for action, (dy, dx) in _STEPS.items():
            nxt = (cell[0] + dy, cell[1] + dx)
            if nxt not in parent and _passable(grid, *nxt):
                parent[nxt] = (cell, action)
                queue.append(nxt)
    actions: list[int] = []
    cell = goal
    while parent[cell] is not None:
        cell, action = parent[cell]  # type: ignore[misc]
        actions.append(action)
    return actions[::-1]


def _dfs_tour(grid: np.ndarray, start: tuple[int, int]) -> list[int]:
    """A depth-first walk that visits every reachable cell (backtracking along the way)."""
    back = {0: 1, 1: 0, 2: 3, 3: 2}
    seen = {start}
    actions: list[int] = []

    def visit(cell: tuple[int, int]) -> None:
        for action, (dy, dx) in _STEPS.items():
            nxt = (cell[0] + dy, cell[1] + dx)
            if nxt not in seen and _passable(grid, *nxt):
                seen.add(nxt)
                actions.append(action)
                visit(nxt)
                actions.append(back[action])

    visit(start)
    return actions


def _maze(env: gym.Env, impl: str) -> tuple[np.ndarray, tuple[int, int], tuple[int, int]]:
    if impl == "ours":
        return env.unwrapped.grid, env.unwrapped.start, env.unwrapped.end
    maze = env.unwrapped.maze
    return maze.grid, maze.start, maze.end


@pytest.mark.parametrize("impl", ["ours", "popgym"])
def test_labyrinth_escape_bfs_oracle_scores_the_maximum(impl: str) -> None:
    """The shortest path is the best possible return, 1 - d/1024; it must terminate at step d."""
    returns = []
    for level in range(3):
        env = (make_ours if impl == "ours" else make_theirs)("LabyrinthEscape", level)
        for seed in range(8):
            env.reset(seed=seed)
            grid, start, goal = _maze(env, impl)
            path = _bfs_path(grid, start, goal)
            total = 0.0
            for i, action in enumerate(path):
                _, reward, terminated, truncated, _ = env.step(action)
                total += reward
                assert terminated == (i == len(path) - 1) and not truncated
            assert total == pytest.approx(1.0 - len(path) / 1024, abs=1e-12)
            returns.append(total)
    assert min(returns) > 0.8


@pytest.mark.parametrize("level", range(3))
def test_labyrinth_oracles_score_the_same_in_both(level: int) -> None:
    """BFS escape and DFS exploration give identical trajectories in ours and popgym's."""
    for family in LABYRINTHS:
        ours, theirs = make_ours(family, level), make_theirs(family, level)
        for seed in range(4):
            ours.reset(seed=seed)
            grid, start, goal = _maze(ours, "ours")
            if family == "LabyrinthEscape":
                plan = iter(_bfs_path(grid, start, goal))
            else:
                plan = iter(_dfs_tour(grid, start))
            steps, total, terminated = _paired_episode(
                ours, theirs, seed, np.random.default_rng(0), family, policy=lambda p=plan: next(p)
            )
            assert terminated
            if family == "LabyrinthExplore":
                free = int(np.count_nonzero(grid == 0))
                revisits = steps - free
                assert total == pytest.approx(1.0 - revisits / 1024, abs=1e-9)


# ------------------------------------------------------------------------ env-level hygiene


@pytest.mark.parametrize("family", FAMILIES)
def test_info_is_never_shared(family: str) -> None:
    env = make_ours(family, 0)
    rng = np.random.default_rng(0)
    _, reset_info = env.reset(seed=0)
    infos = [reset_info]
    for _ in range(5):
        *_, info = env.step(_sample(env.action_space, rng))
        infos.append(info)
    assert len({id(info) for info in infos}) == len(infos)
    arrays = [v for info in infos for v in info.values() if isinstance(v, np.ndarray)]
    for i, a in enumerate(arrays):
        for b in arrays[i + 1 :]:
            assert not np.shares_memory(a, b)
    if family == "MultiarmedBandit":
        reset_info["bandits"][:] = -1.0
        *_, info = env.step(0)
        assert np.all(info["bandits"] >= 0.0)
        np.testing.assert_array_equal(info["bandits"], infos[1]["bandits"])


@pytest.mark.parametrize("family", FAMILIES)
def test_check_env_and_render(family: str) -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_env(make_ours(family, 0, render_mode="rgb_array"))
        check_env(make_ours(family, 0))
    env = make_ours(family, 0, render_mode="rgb_array")
    assert env.metadata["render_modes"] == ["rgb_array"]
    env.reset(seed=1)
    for _ in range(2):
        image = env.render()
        assert isinstance(image, np.ndarray) and image.dtype == np.uint8
        assert image.ndim == 3 and image.shape[2] == 3 and image.size > 0
        env.step(_sample(env.action_space, np.random.default_rng(1)))
    plain = make_ours(family, 0)
    plain.reset(seed=1)
    assert plain.render() is None
    with pytest.raises(ValueError):
        make_ours(family, 0, render_mode="human")
