"""Issue 20, item 4: every bundled env behaves alike at its edges.

One shared guard (``r2i_agent.envs._checks``): ``step`` before ``reset`` or after ``terminated``
/ ``truncated`` raises ``ResetNeededError`` (a ``RuntimeError``) with one message, and every
action goes through one check that raises ``InvalidActionError`` (a ``ValueError``) naming the
action, the env and the action space. ``tests/envs/test_fuzz.py`` fuzzes the same edges for
every registered id; here are the exact messages, the issue's hostile-user probes, and the
check's rules one by one.
"""

from __future__ import annotations

import re
from collections import deque
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import r2i_agent  # noqa: F401  (registers the ids)
from r2i_agent.envs import bundled_ids
from r2i_agent.envs._checks import (
    InvalidActionError,
    ResetNeededError,
    check_action,
    env_label,
    reset_needed_message,
)
from r2i_agent.envs.popgym.cartpole import PositionOnlyCartPole
from r2i_agent.envs.popgym.labyrinth import _MOVES, GOAL, WALL
from r2i_agent.envs.registration import registered_ids

IDS = bundled_ids()
BEFORE = re.escape("step() called before the first reset(); call reset() first.")


def _end_message(env_id: str, cls: str, flag: str) -> str:
    return re.escape(
        f"{env_id} ({cls}): step() called after the episode ended ({flag}); call reset() first."
    )


def _a_valid_action(space: spaces.Space) -> Any:
    if isinstance(space, spaces.Discrete):
        return int(space.start)
    return np.asarray(space.start, dtype=np.int64)


# --------------------------------------------------------------------------------------------
# 1. One RuntimeError before reset and after either end
# --------------------------------------------------------------------------------------------


def test_error_types() -> None:
    assert issubclass(ResetNeededError, RuntimeError)
    assert issubclass(ResetNeededError, gym.error.ResetNeeded)
    assert issubclass(InvalidActionError, ValueError)
    assert reset_needed_message("X", "before the first reset()") == (
        "X: step() called before the first reset(); call reset() first."
    )


def test_every_id_is_registered_without_order_enforcing() -> None:
    """So ``gymnasium.make(id)`` raises the env's own error before the first reset."""
    ids = registered_ids()
    assert len(ids) == len(set(ids)) > len(IDS)
    for env_id in ids:
        assert gym.spec(env_id).order_enforce is False, env_id


@pytest.mark.parametrize("env_id", IDS)
def test_step_before_reset_and_after_the_end(env_id: str) -> None:
    env = gym.make(env_id)
    cls = type(env.unwrapped).__name__
    action = _a_valid_action(env.action_space)
    with pytest.raises(ResetNeededError, match=re.escape(f"{env_id} ({cls}): ") + BEFORE):
        env.step(action)
    env.action_space.seed(0)
    env.reset(seed=0)
    for _ in range(20_000):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        if terminated or truncated:
            break
    assert terminated or truncated
    flag = "terminated" if terminated else "truncated"
    for attempt in (action, None):  # the order error comes first, even for a bad action
        with pytest.raises(ResetNeededError, match=_end_message(env_id, cls, flag)):
            env.step(attempt)
    env.reset()
    env.step(action)
    env.close()


def test_direct_construction_names_the_class() -> None:
    env = PositionOnlyCartPole()
    with pytest.raises(RuntimeError, match="^PositionOnlyCartPole: " + BEFORE):
        env.step(0)
    assert env_label(env) == "PositionOnlyCartPole"
    assert env_label(gym.make("r2i/RepeatFirst-Easy-v0")) == "r2i/RepeatFirst-Easy-v0 (RepeatFirst)"


def _escape_path(env: gym.Env) -> list[int]:
    """Breadth-first moves from the start to the exit of a LabyrinthEscape maze."""
    grid, start = env.unwrapped.grid, env.unwrapped.start
    parents: dict[tuple[int, int], tuple[tuple[int, int], int] | None] = {start: None}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        if grid[cell] == GOAL:
            path: list[int] = []
            while parents[cell] is not None:
                cell, move = parents[cell]
                path.append(move)
            return path[::-1]
        for move, (dy, dx) in _MOVES.items():
            nxt = (cell[0] + dy, cell[1] + dx)
            inside = 0 <= nxt[0] < grid.shape[0] and 0 <= nxt[1] < grid.shape[1]
            if inside and grid[nxt] != WALL and nxt not in parents:
                parents[nxt] = (cell, move)
                queue.append(nxt)
    raise AssertionError("no path to the exit")


def test_labyrinth_escape_stops_at_the_goal_and_at_truncation() -> None:
    """The issue: it kept paying the goal reward after ``terminated`` and ran past truncation."""
    env_id = "r2i/LabyrinthEscape-Easy-v0"
    env = gym.make(env_id)
    env.reset(seed=3)
    path = _escape_path(env)
    for i, move in enumerate(path):
        _, reward, terminated, truncated, _ = env.step(move)
        assert terminated == (i == len(path) - 1) and not truncated
    assert reward > 0.9
    with pytest.raises(
        ResetNeededError, match=_end_message(env_id, "LabyrinthEscape", "terminated")
    ):
        env.step(path[-1])
    env.reset(seed=3)
    (y, x), height = env.unwrapped.start, env.unwrapped.grid.shape[0]
    outward = 2 if y == 0 else 3 if y == height - 1 else 0 if x == 0 else 1
    steps, truncated = 0, False
    while not truncated:  # push against the outer wall until the time limit
        _, _, terminated, truncated, _ = env.step(outward)
        assert not terminated
        steps += 1
    assert steps == env.unwrapped.max_episode_steps == 1023
    with pytest.raises(
        ResetNeededError, match=_end_message(env_id, "LabyrinthEscape", "truncated")
    ):
        env.step(0)


def test_minesweeper_stops_after_a_mine_and_at_truncation() -> None:
    """The issue: it continued after a mine, and was truncated only at exactly step L."""
    env_id = "r2i/MineSweeper-Easy-v0"
    env = gym.make(env_id)
    env.reset(seed=0)
    mine = np.argwhere(env.unwrapped._board == 1)[0]
    _, reward, terminated, truncated, _ = env.step(mine)
    assert terminated and not truncated and reward < -0.5
    with pytest.raises(ResetNeededError, match=_end_message(env_id, "MineSweeper", "terminated")):
        env.step(mine)
    env.reset(seed=0)
    safe = np.argwhere(env.unwrapped._board == 0)[0]
    flags = [env.step(safe)[2:4] for _ in range(14)]  # re-clicking one safe cell, L = 14 times
    assert flags == [(False, False)] * 13 + [(False, True)]
    with pytest.raises(ResetNeededError, match=_end_message(env_id, "MineSweeper", "truncated")):
        env.step(safe)


def test_cartpole_truncation_and_fall() -> None:
    env = PositionOnlyCartPole(max_episode_length=3)
    env.reset(seed=0)
    assert [env.step(0)[3] for _ in range(3)] == [False, False, True]
    with pytest.raises(ResetNeededError, match=r"\(truncated\)"):
        env.step(0)
    env = PositionOnlyCartPole()
    env.reset(seed=0)
    while not env.step(1)[2]:
        pass
    with pytest.raises(ResetNeededError, match=r"\(terminated\)"):
        env.step(1)


def test_wrapper_time_limit_is_outside_the_env() -> None:
    """``gym.make(id, max_episode_steps=n)`` truncates in gymnasium's ``TimeLimit``; the env
    itself does not see it, so a further step goes on (gymnasium's behaviour), while the env's
    own end still raises."""
    env = gym.make("r2i/MemoryLength-5-v0", max_episode_steps=2)
    env.reset(seed=0)
    assert [env.step(0)[3] for _ in range(2)] == [False, True]
    _, _, terminated, truncated, _ = env.step(0)  # step 3 of the env's own 6
    assert not terminated and truncated  # TimeLimit keeps reporting truncated
    while not env.step(0)[2]:
        pass
    with pytest.raises(ResetNeededError, match=r"\(terminated\)"):
        env.step(0)


# --------------------------------------------------------------------------------------------
# 2. One action check
# --------------------------------------------------------------------------------------------

BAD_DISCRETE = [1.5, 1.0, np.float32(2), float("nan"), float("inf"), None, "1", b"1", True,
                np.bool_(False), np.array([1]), np.array([[0]]), np.zeros(2, np.int64), [1],
                (1,), {"a": 1}, object(), 1 + 0j, np.array(1.0)]  # fmt: skip
GOOD_DISCRETE = [1, np.int64(1), np.int32(1), np.uint8(1), np.array(1), np.array(1, np.int16)]
BAD_MULTI = [[1.7, 2.9], ["1", "2"], [1, 2, 3], [1], [[1, 2]], None, 1, np.array([True, False]),
             np.array([1.0, 2.0]), [[1], [1, 2]], [None, 1], "12", [1, 10**30]]  # fmt: skip
GOOD_MULTI = [
    [1, 2],
    (1, 2),
    np.array([1, 2]),
    np.array([1, 2], np.int32),
    np.array([1, 2], np.uint8),
]


def _message_names(err: pytest.ExceptionInfo, env: gym.Env) -> None:
    text = str(err.value)
    assert text.startswith("Invalid action ") and f" for {env_label(env)}: " in text, text
    assert text.endswith(f"The action space is {env.action_space}."), text


def _assert_same_state(env: gym.Env, twin: gym.Env, action: Any) -> None:
    """A refused action changed nothing: the next valid step equals the twin's."""
    out, twin_out = env.step(action), twin.step(action)
    np.testing.assert_array_equal(np.asarray(out[0]), np.asarray(twin_out[0]))
    assert out[1:4] == twin_out[1:4]


@pytest.mark.parametrize("env_id", [i for i in IDS if i.endswith("-Medium-v0") or "-1-" in i])
def test_invalid_actions_raise_one_clear_error(env_id: str) -> None:
    env, twin = gym.make(env_id), gym.make(env_id)
    env.reset(seed=7)
    twin.reset(seed=7)
    space = env.action_space
    if isinstance(space, spaces.Discrete):
        bad = [*BAD_DISCRETE, int(space.start + space.n), int(space.start) - 1, 2**70]
        good = [g for g in GOOD_DISCRETE if space.contains(int(g))]
    else:
        assert isinstance(space, spaces.MultiDiscrete) and space.shape == (2,)
        bad = [*BAD_MULTI, np.asarray(space.nvec), [-1, 0]]
        good = GOOD_MULTI
    for action in bad:
        with pytest.raises(InvalidActionError) as err:
            env.step(action)
        _message_names(err, env)
    for action in [_a_valid_action(space), *good]:
        if env.unwrapped._guard_phase != "running":  # e.g. a mine: the episode is over
            break
        _assert_same_state(env, twin, action)


def test_issue_probes() -> None:
    labyrinth = gym.make("r2i/LabyrinthEscape-Easy-v0")
    labyrinth.reset(seed=0)
    for action in (1.5, np.array([1, 2]), None, float("nan")):
        with pytest.raises(InvalidActionError, match="Discrete\\(4\\)"):
            labyrinth.step(action)
    mines = gym.make("r2i/MineSweeper-Easy-v0")
    mines.reset(seed=0)
    for action in ([1.7, 2.9], ["1", "2"]):
        with pytest.raises(InvalidActionError, match="not an integer array"):
            mines.step(action)


def test_messages_spell_out_the_reason() -> None:
    d, md = spaces.Discrete(3, start=1), spaces.MultiDiscrete([[2, 3], [4, 5]])
    cases = [
        (d, 1.5, "not a scalar integer (got float)"),
        (d, None, "None is not an action"),
        (d, 4, "4 is outside [1, 3]"),
        (d, 0, "0 is outside [1, 3]"),
        (md, [[1.0, 2.0], [3.0, 4.0]], "not an integer array (got list of float64)"),
        (md, [1, 2], "expected shape (2, 2), got (2,)"),
        (md, [[1, 2], [3, 5]], "an entry is outside its range"),
        (md, [[1], [1, 2]], "not an array"),
    ]
    for space, action, reason in cases:
        with pytest.raises(InvalidActionError) as err:
            check_action(space, action, "Env")
        assert f"Invalid action {action!r} for Env: {reason}" in str(err.value)
    assert check_action(d, np.int8(3), "Env") == 3 and check_action(d, np.array(1), "Env") == 1
    out = check_action(md, [[1, 2], [3, 4]], "Env")
    assert out.dtype == md.dtype and out.shape == (2, 2)
    long = np.zeros(1000)
    with pytest.raises(InvalidActionError) as err:
        check_action(d, long, "Env")
    assert len(str(err.value)) < 250  # long actions are abbreviated


def test_box_actions() -> None:
    box = spaces.Box(-1.0, np.array([1.0, 2.0]), (2,), np.float64)
    for action, reason in [
        ([0.0, np.nan], "not finite"),
        ([0.0, np.inf], "not finite"),
        ([0.0, 2.5], "outside [low, high] (actions are not clipped)"),
        ([-1.5, 0.0], "outside [low, high]"),
        ([0.0], "expected shape (2,), got (1,)"),
        (np.zeros((1, 2)), "expected shape (2,), got (1, 2)"),
        (["a", "b"], "not a real-valued array"),
        ([True, False], "not a real-valued array"),
        ([1j, 0], "not a real-valued array"),
        (None, "None is not an action"),
    ]:
        with pytest.raises(InvalidActionError, match=re.escape(reason)):
            check_action(box, action, "Env")
    out = check_action(box, np.array([0.5, 2.0], np.float32), "Env")
    assert out.dtype == np.float64 and out.tolist() == [0.5, 2.0]
    assert check_action(box, [1, -1], "Env").tolist() == [1.0, -1.0]  # ints are real numbers


def test_other_spaces_fall_back_to_contains() -> None:
    space = spaces.Dict({"a": spaces.Discrete(2)})
    assert check_action(space, {"a": 1}, "Env") == {"a": 1}
    for bad in ({"a": 5}, None, 3):
        with pytest.raises(InvalidActionError, match="not an element of the space"):
            check_action(space, bad, "Env")


def test_dmc_box_actions_are_checked() -> None:
    pytest.importorskip("dm_control")
    env_id = "r2i/dmc-cartpole-balance-v0"
    env = gym.make(env_id)
    with pytest.raises(ResetNeededError, match=re.escape(env_id) + ".*" + BEFORE):
        env.step(np.zeros(1))
    env.reset(seed=0)
    for bad in (np.array([np.nan]), np.array([1.5]), np.zeros(2), None, 0.5, "0"):
        with pytest.raises(InvalidActionError, match=re.escape(f"{env_id} (")):
            env.step(bad)
    obs, reward, terminated, truncated, _ = env.step(np.array([0.5], np.float32))
    assert env.observation_space.contains(obs) and isinstance(reward, float)
    assert terminated is False and truncated is False
    env.close()


# --------------------------------------------------------------------------------------------
# The PettingZoo env, in PettingZoo's parallel convention
# --------------------------------------------------------------------------------------------


def test_two_agent_memory_edges() -> None:
    pytest.importorskip("pettingzoo")
    from r2i_agent.envs.two_agent_memory import TwoAgentMemory

    env = TwoAgentMemory(delay=1, max_steps=5)
    with pytest.raises(ResetNeededError, match="^TwoAgentMemory: " + BEFORE):
        env.step({})
    env.reset(seed=0)
    for bad, match in [
        ({"agent_0": 0}, r"missing \['agent_1'\]"),
        ({"agent_0": 0, "agent_1": 0, "x": 0}, r"not live \['x'\]"),
        ({"agent_0": 1.5, "agent_1": 0}, "agent 'agent_0': not a scalar integer"),
        ({"agent_0": 0, "agent_1": None}, "None is not an action"),
        ([0, 1], "expected a dict"),
    ]:
        with pytest.raises(InvalidActionError, match=match):
            env.step(bad)
    assert env.agents == ["agent_0", "agent_1"] and env._t == 0  # nothing changed
    env.step({"agent_0": np.int64(0), "agent_1": np.array(1)})
    _, _, terms, _, _ = env.step({"agent_0": 0, "agent_1": 0})  # agent_0's query step
    assert terms == {"agent_0": True, "agent_1": False} and env.agents == ["agent_1"]
    with pytest.raises(InvalidActionError, match=r"not live \['agent_0'\]"):
        env.step({"agent_0": 0, "agent_1": 0})
    env.step({"agent_1": 0})
    assert env.agents == []
    with pytest.raises(ResetNeededError, match="after every agent's episode ended"):
        env.step({})
    env.reset()
    assert env.agents == ["agent_0", "agent_1"]
