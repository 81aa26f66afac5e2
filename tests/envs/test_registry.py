"""Every registered bundled id: env checkers, rendering, rollouts, names, and reference parameters.

Issue 2, items 6 and 7: ``import r2i_agent`` registers every env, the ``r2i_agent:`` prefix works
in a fresh interpreter, short names resolve, both env checkers pass, every env renders
``rgb_array`` frames, random rollouts cross episode ends inside the observation space, and the
registered kwargs are popgym 1.0.7's Easy/Medium/Hard parameters and bsuite 0.3.6's sweeps.
The hypothesis fuzzing of every registered id lives in ``test_fuzz.py``.
"""

from __future__ import annotations

import importlib
import importlib.util
import re
import subprocess
import sys
import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces

import r2i_agent
import r2i_agent.envs
from r2i_agent.envs import bundled_envs, bundled_ids, resolve_env_id
from r2i_agent.envs.registration import (
    DISCOUNTING_DELAYS,
    LONG_MEMORY_LENGTHS,
    MEMORY_LENGTHS,
    MEMORY_SIZES,
    POPGYM_FAMILIES,
)

IDS = bundled_ids()
LEVELS = ("Easy", "Medium", "Hard")

# The only checker warnings we accept: unbounded Box observations are the reference spaces
# (bsuite's chains, popgym's VelocityOnlyCartPole).
ALLOWED_WARNINGS = re.compile(r".*A Box observation space (minimum|maximum) value is -?infinity")


IGNORED_CATEGORIES = (DeprecationWarning, PendingDeprecationWarning, FutureWarning)


def _unexpected(caught: list[warnings.WarningMessage]) -> list[str]:
    """The checker warnings (gymnasium and SB3 warn with UserWarning) we do not accept."""
    return [
        f"{w.category.__name__}: {w.message}"
        for w in caught
        if not issubclass(w.category, IGNORED_CATEGORIES)
        and not ALLOWED_WARNINGS.match(str(w.message))
    ]


# --------------------------------------------------------------------------------------------
# The table and the registry agree
# --------------------------------------------------------------------------------------------


def test_table_is_registered_with_its_kwargs() -> None:
    assert len(IDS) == len(set(IDS)) >= 88
    for env in bundled_envs():
        spec = gym.spec(env.env_id)
        assert spec.entry_point == env.entry_point
        assert spec.kwargs == env.kwargs, env.env_id
        assert spec.namespace == "r2i" and spec.version == 0


def test_every_family_and_level_is_there() -> None:
    for family in POPGYM_FAMILIES:
        for level in LEVELS:
            assert f"r2i/{family}-{level}-v0" in IDS
    assert len(POPGYM_FAMILIES) == 14
    lengths = (*MEMORY_LENGTHS, *LONG_MEMORY_LENGTHS)
    assert [f"r2i/MemoryLength-{n}-v0" for n in lengths] == [
        i for i in IDS if re.fullmatch(r"r2i/MemoryLength-\d+-v0", i)
    ]
    assert [f"r2i/MemorySize-{n}-v0" for n in MEMORY_SIZES] == [
        i for i in IDS if i.startswith("r2i/MemorySize-")
    ]
    assert [f"r2i/DiscountingChain-{d}-v0" for d in DISCOUNTING_DELAYS] == [
        i for i in IDS if i.startswith("r2i/DiscountingChain-")
    ]
    assert DISCOUNTING_DELAYS == (1, 3, 10, 30, 100)


def test_generic_memory_length_takes_kwargs() -> None:
    env = gym.make("r2i/MemoryLength-v0", memory_length=7, num_bits=3)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (5,) and env.observation_space.contains(obs)
    steps = 0
    terminated = False
    while not terminated:
        obs, _, terminated, truncated, _ = env.step(0)
        assert not truncated
        steps += 1
    assert steps == 8


# --------------------------------------------------------------------------------------------
# Env checkers and rendering, for every id
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_env_checker(env_id: str) -> None:
    from gymnasium.utils.env_checker import check_env

    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)  # re-makes the env through its spec for each render mode
    env.close()
    assert not _unexpected(caught)


@pytest.mark.parametrize("env_id", IDS)
def test_sb3_env_checker(env_id: str) -> None:
    from stable_baselines3.common.env_checker import check_env

    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env, warn=True)
    env.close()
    assert not _unexpected(caught)


@pytest.mark.parametrize("env_id", IDS)
def test_rgb_array_render(env_id: str) -> None:
    env = gym.make(env_id, render_mode="rgb_array")
    assert "rgb_array" in env.metadata["render_modes"]
    assert env.render_mode == "rgb_array"
    env.action_space.seed(0)
    env.reset(seed=0)
    frames = [env.render()]
    for _ in range(3):
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        frames.append(env.render())
        if terminated or truncated:
            env.reset()
    for frame in frames:
        assert isinstance(frame, np.ndarray)
        assert frame.dtype == np.uint8
        assert frame.ndim == 3 and frame.shape[2] == 3
        assert frame.shape[0] > 0 and frame.shape[1] > 0
    env.close()


@pytest.mark.parametrize("env_id", IDS)
def test_random_rollouts_cross_episode_ends(env_id: str) -> None:
    """Three whole episodes of random actions, resetting at every end; obs stay in the space."""
    env = gym.make(env_id)
    env.action_space.seed(1)
    obs, info = env.reset(seed=1)
    assert env.observation_space.contains(obs) and isinstance(info, dict)
    episodes = steps = 0
    while episodes < 3:
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        steps += 1
        assert env.observation_space.contains(obs), (env_id, steps, obs)
        assert np.isfinite(float(reward))
        if terminated or truncated:
            episodes += 1
            obs, _ = env.reset()
            assert env.observation_space.contains(obs)
        assert steps < 20_000, f"{env_id}: no episode end after {steps} steps"
    env.close()


# --------------------------------------------------------------------------------------------
# Registration on import, in a fresh interpreter
# --------------------------------------------------------------------------------------------


def _fresh_python(code: str, cwd: Any) -> str:
    env = {k: v for k, v in __import__("os").environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run(
        [sys.executable, "-c", code], cwd=cwd, env=env, capture_output=True, text=True, timeout=120
    )
    assert proc.returncode == 0, proc.stderr[-4000:]
    return proc.stdout


def test_module_prefix_make_in_fresh_interpreter(tmp_path: Any) -> None:
    code = (
        "import sys\n"
        "import gymnasium as gym\n"
        "assert 'r2i_agent' not in sys.modules\n"
        "env = gym.make('r2i_agent:r2i/RepeatPrevious-Hard-v0')\n"
        "obs, info = env.reset(seed=0)\n"
        "assert env.observation_space.contains(obs)\n"
        "obs, r, term, trunc, info = env.step(env.action_space.sample())\n"
        "assert env.observation_space.contains(obs)\n"
        "assert env.unwrapped.spec.id == 'r2i/RepeatPrevious-Hard-v0'\n"
        "assert env.unwrapped.k == 64\n"
        "print('ok')\n"
    )
    assert _fresh_python(code, tmp_path).strip() == "ok"


def test_import_r2i_agent_registers_every_id(tmp_path: Any) -> None:
    code = (
        "import gymnasium as gym\n"
        "import r2i_agent\n"
        "missing = [i for i in r2i_agent.bundled_ids() if i not in gym.registry]\n"
        "assert not missing, missing\n"
        "gym.make('r2i/MemoryLength-30-v0').reset(seed=0)\n"
        "print(len(r2i_agent.bundled_ids()))\n"
    )
    assert int(_fresh_python(code, tmp_path)) == len(IDS)


def test_register_envs_is_idempotent() -> None:
    before = {i: gym.spec(i) for i in IDS}
    r2i_agent.register_envs()
    r2i_agent.envs.register_envs()
    assert all(gym.spec(i) is before[i] for i in IDS)


# --------------------------------------------------------------------------------------------
# Short names
# --------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("name", "expected"),
    [
        ("RepeatPrevious-Hard", "r2i/RepeatPrevious-Hard-v0"),
        ("MemoryLength-30", "r2i/MemoryLength-30-v0"),
        ("MemorySize-40", "r2i/MemorySize-40-v0"),
        ("DiscountingChain-100", "r2i/DiscountingChain-100-v0"),
        ("MemoryLength", "r2i/MemoryLength-v0"),
        ("RepeatPrevious-Hard-v0", "r2i/RepeatPrevious-Hard-v0"),
        ("r2i/RepeatPrevious-Hard", "r2i/RepeatPrevious-Hard-v0"),
        ("r2i/RepeatPrevious-Hard-v0", "r2i/RepeatPrevious-Hard-v0"),
        ("CartPole-v1", "CartPole-v1"),
        ("MountainCar-v0", "MountainCar-v0"),
    ],
)
def test_resolve_env_id(name: str, expected: str) -> None:
    assert resolve_env_id(name) == expected


def test_every_short_name_and_full_id_resolves() -> None:
    for env_id in IDS:
        assert resolve_env_id(env_id) == env_id
        short = env_id.removeprefix("r2i/").removesuffix("-v0")
        assert resolve_env_id(short) == env_id


def test_module_prefixed_id_resolves_to_something_makeable() -> None:
    resolved = resolve_env_id("r2i_agent:r2i/RepeatPrevious-Easy-v0")
    assert resolved.endswith("r2i/RepeatPrevious-Easy-v0")
    gym.make(resolved).reset(seed=0)


@pytest.mark.parametrize(
    ("name", "first_suggestion"),
    [
        ("RepeatPrevios-Hard", "r2i/RepeatPrevious-Hard-v0"),
        ("repeatprevious-hard", "r2i/RepeatPrevious-Hard-v0"),
        ("LabyrinthEscape-Hardd", "r2i/LabyrinthEscape-Hard-v0"),
    ],
)
def test_unknown_name_lists_closest_ids(name: str, first_suggestion: str) -> None:
    with pytest.raises(ValueError, match=r"Unknown environment") as excinfo:
        resolve_env_id(name)
    message = str(excinfo.value)
    assert repr(name) in message
    match = re.search(r"Closest ids: ([^,.\s]+(?:\.[^,\s]+)?)", message)
    assert match, message
    assert match.group(1).rstrip(".") == first_suggestion, message


def test_unknown_memory_length_suggests_neighbours() -> None:
    with pytest.raises(ValueError) as excinfo:
        resolve_env_id("MemoryLength-31")
    message = str(excinfo.value)
    assert "Closest ids:" in message
    assert "r2i/MemoryLength-30-v0" in message
    assert "r2i/MemoryLength-31-v0" not in message


@pytest.mark.parametrize("bad", [None, 3, ""])
def test_resolve_rejects_non_names(bad: Any) -> None:
    with pytest.raises((TypeError, ValueError)):
        resolve_env_id(bad)


# --------------------------------------------------------------------------------------------
# Registered kwargs == popgym 1.0.7's Easy/Medium/Hard subclasses
# --------------------------------------------------------------------------------------------

# Our family name -> popgym 1.0.7 module (popgym's class names equal our family names).
POPGYM_MODULES = {
    "RepeatPrevious": "repeat_previous",
    "RepeatFirst": "repeat_first",
    "Autoencode": "autoencode",
    "CountRecall": "count_recall",
    "HigherLower": "higher_lower",
    "Concentration": "concentration",
    "MineSweeper": "minesweeper",
    "Battleship": "battleship",
    "MultiarmedBandit": "multiarmed_bandit",
    "PositionOnlyCartPole": "position_only_cartpole",
    "VelocityOnlyCartPole": "velocity_only_cartpole",
    "NoisyPositionOnlyCartPole": "noisy_position_only_cartpole",
    "LabyrinthEscape": "labyrinth_escape",
    "LabyrinthExplore": "labyrinth_explore",
}


def _popgym_num_decks(env: Any) -> int:
    for deck in ("deck", "value_deck"):
        if hasattr(env, deck):
            return int(getattr(env, deck).num_decks)
    raise AssertionError(f"{type(env).__name__} has no deck")


def _popgym_deck_type(env: Any) -> str:
    """popgym stores the deck's class column, not its name; find which column it is."""
    deck = env.deck if hasattr(env, "deck") else env.value_deck
    names = [
        n for n in ("colors", "suits", "ranks") if np.array_equal(getattr(deck, n), env.deck_type)
    ]
    assert len(names) == 1, names
    return names[0]


def _popgym_param(env: Any, key: str) -> Any:
    """The value of constructor parameter ``key`` as a popgym 1.0.7 instance holds it."""
    if key == "num_decks":
        return _popgym_num_decks(env)
    if key == "deck_type":
        return _popgym_deck_type(env)
    if key == "episode_length":  # MultiarmedBandit
        return int(env.max_episode_length)
    if key == "maze_dims":  # popgym's MazeEnv halves the dims it is given
        return tuple(2 * int(d) for d in env.maze_dims)
    if key == "noise_sigma":  # an array with sigma per observed component
        sigma = np.unique(np.asarray(env.noise_sigma))
        assert sigma.size == 1
        return float(sigma[0])
    if key == "dims":
        return tuple(int(d) for d in env.dims)
    return getattr(env, key)


def _as_multidiscrete(space: spaces.Space) -> spaces.Space:
    """popgym's Tuple-of-Discrete spaces as the MultiDiscrete our ports expose."""
    if isinstance(space, spaces.Tuple) and all(isinstance(s, spaces.Discrete) for s in space):
        assert all(int(s.start) == 0 for s in space)
        return spaces.MultiDiscrete([int(s.n) for s in space])
    return space


@pytest.mark.parametrize("level", LEVELS)
@pytest.mark.parametrize("family", list(POPGYM_FAMILIES))
def test_kwargs_equal_popgym_levels(family: str, level: str) -> None:
    module = pytest.importorskip(f"popgym.envs.{POPGYM_MODULES[family]}")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ref = getattr(module, f"{family}{level}")()
    kwargs = gym.spec(f"r2i/{family}-{level}-v0").kwargs
    assert kwargs == POPGYM_FAMILIES[family][2][LEVELS.index(level)]
    for key, value in kwargs.items():
        want = _popgym_param(ref, key)
        got = tuple(value) if isinstance(value, list | tuple) else value
        assert got == want, f"{family}{level}.{key}: registered {value!r}, popgym {want!r}"

    # Parameters left at their defaults must agree too: compare what both instances derive.
    ours = gym.make(f"r2i/{family}-{level}-v0").unwrapped
    assert ours.action_space == _as_multidiscrete(ref.action_space)
    assert ours.observation_space == _as_multidiscrete(ref.observation_space)
    for attr in ("max_episode_length", "episode_length", "k", "board_size", "num_bandits"):
        if hasattr(ref, attr) and hasattr(ours, attr):
            assert getattr(ours, attr) == getattr(ref, attr), f"{family}{level}.{attr}"
    for attr in ("num_distinct_cards", "max_card_count", "facedown_card", "num_mines"):
        if hasattr(ref, attr) and hasattr(ours, attr):
            assert getattr(ours, attr) == getattr(ref, attr), f"{family}{level}.{attr}"
    if hasattr(ref, "ship_sizes"):
        assert tuple(ours.ship_sizes) == tuple(ref.ship_sizes)
    if hasattr(ref, "deck") and hasattr(ours, "deck") and hasattr(ours.deck, "num_decks"):
        assert ours.deck.num_decks == ref.deck.num_decks


# --------------------------------------------------------------------------------------------
# Registered kwargs == bsuite 0.3.6's sweeps
# --------------------------------------------------------------------------------------------


def _bsuite(name: str) -> Any:
    return pytest.importorskip(f"bsuite.experiments.{name}.{name}")


def _bsuite_sweep(name: str) -> Any:
    return pytest.importorskip(f"bsuite.experiments.{name}.sweep")


def test_memory_len_ids_equal_bsuite_sweep() -> None:
    sweep, loader = _bsuite_sweep("memory_len"), _bsuite("memory_len")
    settings_ = [dict(s) for s in sweep.SETTINGS]
    assert [s["memory_length"] for s in settings_] == list(MEMORY_LENGTHS)
    for setting in settings_:
        ref = loader.load(**setting)
        kwargs = gym.spec(f"r2i/MemoryLength-{setting['memory_length']}-v0").kwargs
        assert kwargs == {"memory_length": ref._memory_length, "num_bits": ref._num_bits}


def test_memory_size_ids_equal_bsuite_sweep() -> None:
    sweep, loader = _bsuite_sweep("memory_size"), _bsuite("memory_size")
    settings_ = [dict(s) for s in sweep.SETTINGS]
    assert [s["num_bits"] for s in settings_] == list(MEMORY_SIZES)
    for setting in settings_:
        ref = loader.load(**setting)
        kwargs = gym.spec(f"r2i/MemorySize-{setting['num_bits']}-v0").kwargs
        assert kwargs == {"memory_length": ref._memory_length, "num_bits": ref._num_bits}


def test_discounting_chain_ids_cover_bsuite_sweep() -> None:
    """bsuite sweeps mapping_seed 0..19; only ``mapping_seed % 5`` matters (the bonus chain).

    We register one id per distinct bonus chain, named by that chain's delay.
    """
    sweep, loader = _bsuite_sweep("discounting_chain"), _bsuite("discounting_chain")
    settings_ = [dict(s) for s in sweep.SETTINGS]
    assert [s["mapping_seed"] for s in settings_] == list(range(20))
    delays = list(loader.load(mapping_seed=0)._reward_timestep)
    assert delays == list(DISCOUNTING_DELAYS)

    bonus_by_delay: dict[int, int] = {}
    for delay in DISCOUNTING_DELAYS:
        kwargs = gym.spec(f"r2i/DiscountingChain-{delay}-v0").kwargs
        assert set(kwargs) == {"mapping_seed"}
        ref = loader.load(mapping_seed=kwargs["mapping_seed"])
        bonus = int(np.argmax(ref._rewards))
        assert ref._rewards[bonus] == pytest.approx(1.1)
        assert ref._reward_timestep[bonus] == delay
        assert gym.make(f"r2i/DiscountingChain-{delay}-v0").unwrapped.bonus_chain == bonus
        bonus_by_delay[delay] = bonus
    swept = {int(np.argmax(loader.load(**s)._rewards)) for s in settings_}
    assert set(bonus_by_delay.values()) == swept == set(range(len(DISCOUNTING_DELAYS)))


def test_popgym_modules_cover_every_family() -> None:
    assert set(POPGYM_MODULES) == set(POPGYM_FAMILIES)
    entry_modules = {POPGYM_FAMILIES[f][0].split(":")[0] for f in POPGYM_FAMILIES}
    for module in entry_modules:
        importlib.import_module(module)


# The environments table in docs/environments.md is checked against the registry by
# tests/test_generated_docs.py (tools/generated.py, shared with the README's status table).
