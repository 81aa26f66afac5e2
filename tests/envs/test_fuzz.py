"""Hypothesis fuzzing of every registered id at its edges (issues 2 and 20).

Each example makes the env (heavy envs: once per id) and runs a drawn program of valid
actions in the forms users and SB3 pass them, long random runs, invalid actions, seeded and
unseeded resets. The model of the shared guard (``r2i_agent.envs._checks``) decides what each
step must give: before the first reset and after ``terminated``/``truncated`` a
``ResetNeededError`` with the shared message; an invalid action while running an
``InvalidActionError`` naming the action, the env and the space (the episode goes on as if it
never happened); anything else a valid transition (obs in the space, finite ``float`` reward,
``bool`` flags, a dict info). A program that needs a reset after a refused step resets (seeded
or not, drawn) and goes on.

The ids come from ``registered_ids()``. Memory Maze, DMC and Atari are slow to build and to
reset, so they get one or two examples with short programs, and shorter episodes so that their
ends are reached: DMC ``task_kwargs={"time_limit": 0.2}``, Atari
``max_num_frames_per_episode=40`` and a few-step time limit set on Memory Maze's composer env.
"""

from __future__ import annotations

import importlib.util
import re
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import r2i_agent  # noqa: F401  (registers the ids)
from r2i_agent.envs._checks import InvalidActionError, ResetNeededError, env_label
from r2i_agent.envs.registration import registered_ids

IDS = registered_ids()
MAZE, DMC, ATARI = "r2i/MemoryMaze-", "r2i/dmc-", "r2i/atari-"
HEAVY = (MAZE, DMC, ATARI)


class _Plan:
    """How to fuzz one id: examples, program size, episode shortening, resets allowed."""

    def __init__(self, env_id: str) -> None:
        self.heavy = env_id.startswith(HEAVY)
        self.kwargs: dict[str, Any] = {}
        if env_id.startswith(DMC):
            self.kwargs = {"task_kwargs": {"time_limit": 0.2}}  # 2-10 agent steps
        elif env_id.startswith(ATARI):
            self.kwargs = {"max_num_frames_per_episode": 40}  # 10 agent steps
        self.examples = 1 if env_id.startswith((MAZE, ATARI)) else 2 if self.heavy else 10
        self.max_ops = 4 if self.heavy else 6
        self.run_length = 12 if self.heavy else 1200  # reaches every light episode's end
        self.max_resets = 1 if env_id.startswith(MAZE) else 3 if self.heavy else 1000

    def shorten(self, env: gym.Env, env_id: str) -> None:
        """After a reset: Memory Maze episodes end after 3 steps (its time limit, in seconds)."""
        if not env_id.startswith(MAZE):
            return
        inner = env.unwrapped.dm_env
        while "env" in vars(inner):  # memory-maze wrappers delegate; walk to the composer env
            inner = inner.env
        inner._time_limit = 3 * inner.control_timestep() - 1e-3


def _valid_action(space: spaces.Space) -> st.SearchStrategy[Any]:
    """Valid actions for ``space``, in the forms users and SB3 pass them."""
    if isinstance(space, spaces.Discrete):
        values = st.integers(int(space.start), int(space.start + space.n - 1))
        # a Python int, numpy scalars (Discrete.sample, DummyVecEnv) or a 0-d array (predict)
        return values.flatmap(
            lambda a: st.sampled_from([a, np.int64(a), np.int32(a), np.asarray(a)])
        )
    if isinstance(space, spaces.MultiDiscrete):
        cells = [
            st.integers(int(s), int(s + n - 1))
            for s, n in zip(space.start.reshape(-1), space.nvec.reshape(-1), strict=True)
        ]
        dtype = st.sampled_from([np.int64, np.int32, None])  # None: a list of Python ints
        return st.tuples(st.tuples(*cells), dtype).map(
            lambda t: (
                np.asarray(t[0]).reshape(space.shape).tolist()
                if t[1] is None
                else np.asarray(t[0], dtype=t[1]).reshape(space.shape)
            )
        )
    if isinstance(space, spaces.Box):
        low = np.broadcast_to(space.low, space.shape).astype(np.float64)
        high = np.broadcast_to(space.high, space.shape).astype(np.float64)
        unit = st.lists(st.floats(0.0, 1.0), min_size=low.size, max_size=low.size)
        dtype = st.sampled_from([np.float32, np.float64])
        return st.tuples(unit, dtype).map(
            lambda t: (low + np.asarray(t[0]).reshape(low.shape) * (high - low)).astype(t[1])
        )
    raise AssertionError(f"no action strategy for {space}")


_JUNK = st.sampled_from([None, "1", b"0", True, object(), {"a": 1}, 1j, [[0], [0, 1]]])


def _invalid_action(space: spaces.Space) -> st.SearchStrategy[Any]:
    """Actions outside ``space``: wrong types, floats, NaN, wrong shapes, out of range."""
    if isinstance(space, spaces.Discrete):
        lo, hi = int(space.start), int(space.start + space.n - 1)
        return st.one_of(
            _JUNK,
            st.floats(allow_nan=True, allow_infinity=True),  # 1.0 and 1.5 alike
            st.integers(max_value=lo - 1),
            st.integers(min_value=hi + 1),
            st.integers(lo, hi).map(lambda a: np.array([a])),  # shape (1,)
            st.integers(lo, hi).map(np.float32),
        )
    if isinstance(space, spaces.MultiDiscrete):
        size = space.nvec.size
        n_max = int((space.start + space.nvec).max())
        return st.one_of(
            _JUNK,
            st.integers(0, 3),  # a scalar
            st.lists(st.floats(allow_nan=True), min_size=size, max_size=size),
            st.lists(st.text(max_size=2), min_size=size, max_size=size),
            st.lists(st.integers(0, 3), min_size=0, max_size=5).filter(lambda v: len(v) != size),
            st.lists(st.integers(n_max, n_max + 5), min_size=size, max_size=size),
            st.lists(st.integers(-5, -1), min_size=size, max_size=size),
        )
    if isinstance(space, spaces.Box):
        shape = space.shape
        bad_value = st.sampled_from([np.nan, np.inf, -np.inf, 1e9, -1e9])
        return st.one_of(
            _JUNK,
            bad_value.map(lambda v: np.full(shape, v)),
            st.just(np.zeros((*shape, 2))),
            st.just(np.zeros(shape, dtype=bool)),
            st.just(np.zeros(shape).astype(str)),
        )
    raise AssertionError(f"no invalid-action strategy for {space}")


def _program(space: spaces.Space, plan: _Plan) -> st.SearchStrategy[list[tuple]]:
    """Operations: explicit actions, seeded random runs, invalid actions and resets."""
    seeds = st.one_of(st.none(), st.integers(0, 2**31 - 1))
    explicit = st.lists(_valid_action(space), min_size=1, max_size=8 if plan.heavy else 25)
    return st.lists(
        st.one_of(
            explicit.map(lambda acts: ("act", acts)),
            st.tuples(st.integers(0, 2**16), st.integers(1, plan.run_length)).map(
                lambda t: ("random", *t)
            ),
            st.lists(_invalid_action(space), min_size=1, max_size=4).map(lambda b: ("bad", b)),
            seeds.map(lambda s: ("reset", s)),
        ),
        min_size=1,
        max_size=plan.max_ops,
    )


class _Model:
    """The guard's expected state, and the checks of every step against it."""

    def __init__(self, env: gym.Env, env_id: str, plan: _Plan, seeds: Callable[[], Any]) -> None:
        self.env, self.env_id, self.plan, self.seeds = env, env_id, plan, seeds
        self.label = re.escape(env_label(env))
        self.phase = "before the first reset()"
        self.resets = 0

    def reset(self, seed: int | None) -> bool:
        """Reset (if the budget allows) and check the first observation."""
        if self.resets >= self.plan.max_resets:
            return False
        self.resets += 1
        obs, info = self.env.reset(seed=seed)
        self.plan.shorten(self.env, self.env_id)
        assert self.env.observation_space.contains(obs), f"reset(seed={seed}): {obs!r}"
        assert isinstance(info, dict)
        self.phase = "running"
        return True

    def refused(self, action: Any, seed: int | None = None) -> bool:
        """Expect the order error; reset (``seed``, else drawn) to go on. False: no reset left."""
        message = self.label + re.escape(f": step() called {self.phase}; call reset() first.")
        with pytest.raises(ResetNeededError, match=f"^{message}$"):
            self.env.step(action)
        return self.reset(self.seeds() if seed is None else seed)

    def step(self, action: Any) -> bool:
        """One valid step (or its refusal); False ends the program."""
        if self.phase != "running":
            return self.refused(action)
        obs, reward, terminated, truncated, info = self.env.step(action)
        where = f"{self.env_id} step({action!r})"
        assert self.env.observation_space.contains(obs), f"{where}: {obs!r}"
        assert type(terminated) is bool and type(truncated) is bool, where
        assert type(reward) is float and np.isfinite(reward), where
        assert isinstance(info, dict), where
        if terminated or truncated:
            self.phase = "after the episode ended ({})".format(
                "terminated" if terminated else "truncated"
            )
        return True

    def bad(self, action: Any) -> bool:
        """An invalid action: refused by the order check first, else by the action check."""
        if self.phase != "running":
            return self.refused(action)
        with pytest.raises(InvalidActionError) as err:
            self.env.step(action)
        text = str(err.value)
        assert text.startswith("Invalid action ") and env_label(self.env) in text, text
        assert text.endswith(f"The action space is {self.env.action_space}."), text
        return True

    def run(self, program: list[tuple]) -> None:
        for op in program:
            if op[0] == "reset":
                if not self.reset(op[1]):
                    return
                continue
            if op[0] == "random":
                self.env.action_space.seed(op[1])
                actions: list[Any] = [self.env.action_space.sample() for _ in range(op[2])]
            else:
                actions = op[1]
            checker = self.bad if op[0] == "bad" else self.step
            for action in actions:
                if not checker(action):
                    return


@pytest.mark.parametrize("env_id", IDS)
def test_fuzz_every_registered_id(env_id: str) -> None:
    """Never a bare error: each step is a valid transition or one of the two shared errors."""
    if env_id.startswith((MAZE, DMC)):
        pytest.importorskip("dm_control")
    if env_id.startswith(MAZE) and importlib.util.find_spec("memory_maze") is None:
        pytest.skip("memory-maze is not installed")
    if env_id.startswith(ATARI):
        pytest.importorskip("ale_py")
    plan = _Plan(env_id)
    shared = gym.make(env_id, **plan.kwargs) if plan.heavy else None  # built once: slow
    if shared is not None:  # its step before the first reset, once
        before = re.escape(f"{env_label(shared)}: step() called before the first reset()")
        with pytest.raises(ResetNeededError, match=f"^{before}"):
            shared.step(shared.action_space.sample())

    @settings(
        max_examples=plan.examples,
        deadline=None,
        derandomize=True,
        database=None,
        suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
    )
    @given(data=st.data())
    def fuzz(data: st.DataObject) -> None:
        env = shared if shared is not None else gym.make(env_id, **plan.kwargs)
        seeds = st.one_of(st.none(), st.integers(0, 2**31 - 1))
        model = _Model(env, env_id, plan, lambda: data.draw(seeds, label="reset seed"))
        # The first reset is seeded, so that every example replays exactly.
        first_seed = data.draw(st.integers(0, 2**31 - 1), label="first reset seed")
        try:
            if shared is None:  # a fresh env refuses a step, then the first reset
                model.refused(data.draw(_valid_action(env.action_space)), seed=first_seed)
            else:  # a heavy env kept from an earlier example: start from a reset
                model.reset(first_seed)
            model.run(data.draw(_program(env.action_space, plan), label="program"))
        finally:
            if shared is None:
                env.close()

    try:
        fuzz()
    finally:
        if shared is not None:
            shared.close()
