"""The six POPGym card tasks against popgym 1.0.7: parity, golden sequences, oracles and API."""

from __future__ import annotations

import warnings
from collections.abc import Callable
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from r2i_agent.envs.popgym.autoencode import Autoencode
from r2i_agent.envs.popgym.concentration import Concentration
from r2i_agent.envs.popgym.count_recall import CountRecall
from r2i_agent.envs.popgym.deck import CardEnv, Deck
from r2i_agent.envs.popgym.higher_lower import HigherLower
from r2i_agent.envs.popgym.repeat_first import RepeatFirst
from r2i_agent.envs.popgym.repeat_previous import RepeatPrevious
from r2i_agent.envs.registration import POPGYM_FAMILIES

LEVELS = ("Easy", "Medium", "Hard")
OURS: dict[str, type[CardEnv]] = {
    "RepeatPrevious": RepeatPrevious,
    "RepeatFirst": RepeatFirst,
    "Autoencode": Autoencode,
    "CountRecall": CountRecall,
    "HigherLower": HigherLower,
    "Concentration": Concentration,
}
# Seeded episodes per (Easy, Medium, Hard): at least 200 per family, fewer on the long episodes.
SEEDS_PER_LEVEL: dict[str, tuple[int, int, int]] = {
    "RepeatPrevious": (100, 60, 40),
    "RepeatFirst": (150, 30, 20),
    "Autoencode": (100, 60, 40),
    "CountRecall": (100, 60, 40),
    "HigherLower": (100, 60, 40),
    "Concentration": (100, 60, 60),
}


def popgym_module(family: str) -> Any:
    """popgym 1.0.7's module for ``family`` (same file name as ours); skips if popgym is absent."""
    return pytest.importorskip(f"popgym.envs.{OURS[family].__module__.rsplit('.', 1)[1]}")


def popgym_env(family: str, **kwargs: Any) -> gym.Env:
    """popgym's own class for ``family``, built with ``kwargs``."""
    return getattr(popgym_module(family), family)(**kwargs)


def level_kwargs(family: str, level: str) -> dict[str, Any]:
    """The constructor kwargs the registration table gives ``family`` at ``level``."""
    return dict(POPGYM_FAMILIES[family][2][LEVELS.index(level)])


def as_array(obs: Any) -> np.ndarray:
    """popgym's observation (int, tuple of ints or int array) as an int64 array."""
    return np.asarray(obs, dtype=np.int64)


def assert_obs_ok(env: CardEnv, obs: Any) -> None:
    """The observation lies in the space with the right Python/numpy type."""
    if isinstance(env.observation_space, gym.spaces.Discrete):
        assert isinstance(obs, int | np.integer) and not isinstance(obs, bool), type(obs)
    else:
        assert isinstance(obs, np.ndarray) and obs.dtype == np.int64, obs
    assert env.observation_space.contains(obs), obs


def concentration_cheat(env: Concentration, rng: np.random.Generator) -> int:
    """Flip a matching pair using the hidden deck (reaches termination); random 30% of the time."""
    if rng.random() < 0.3:
        return int(rng.integers(env.action_space.n))
    classes = env.deck.feature(env.deck_type)[env.deck.order]
    down = np.flatnonzero(~env._face_up)
    if env._in_play:
        first = env._in_play[0]
        partners = down[(classes[down] == classes[first]) & (down != first)]
        return int(partners[0])
    return int(down[0])


def run_parity(
    family: str,
    kwargs: dict[str, Any],
    seeds: list[int],
    policy: Callable[[CardEnv, np.random.Generator], int] | None = None,
) -> None:
    """Play both implementations side by side on every seed; assert every step agrees.

    After every 4th seeded episode one more episode starts from ``reset()`` without a seed, so
    the continued RNG stream is compared too.
    """
    ours, ref = OURS[family](**kwargs), popgym_env(family, **kwargs)
    rng = np.random.default_rng(1234)
    n = ours.deck.num_cards
    max_len = {"Autoencode": 2 * n - 1, "Concentration": concentration_limit(n)}.get(family, n - 1)

    def play(seed: int | None) -> None:
        obs, info = ours.reset(seed=seed)
        ref_obs, ref_info = ref.reset(seed=seed)
        assert_obs_ok(ours, obs)
        np.testing.assert_array_equal(as_array(obs), as_array(ref_obs))
        assert info.keys() == ref_info.keys()
        for key in info:
            np.testing.assert_array_equal(info[key], ref_info[key])
        length = 0
        while True:
            action = policy(ours, rng) if policy else int(rng.integers(ours.action_space.n))
            obs, reward, terminated, truncated, info = ours.step(action)
            ref_obs, ref_reward, ref_terminated, ref_truncated, ref_info = ref.step(action)
            length += 1
            where = f"{family} {kwargs} seed={seed} step={length}"
            assert_obs_ok(ours, obs)
            np.testing.assert_array_equal(as_array(obs), as_array(ref_obs), err_msg=where)
            assert isinstance(reward, float)
            assert reward == ref_reward, where  # bit-identical, not just close
            assert (terminated, truncated) == (ref_terminated, ref_truncated), where
            assert info.keys() == ref_info.keys(), where
            for key in info:
                np.testing.assert_array_equal(info[key], ref_info[key], err_msg=where)
            if terminated or truncated:
                break
            assert length < max_len, where
        if family == "Concentration":
            assert length <= max_len
        else:
            assert length == max_len, f"{family} {kwargs}: episode of {length} steps"

    for episode, seed in enumerate(seeds):
        play(seed)
        if episode % 4 == 3:
            play(None)


def concentration_limit(n: int) -> int:
    """Concentration's step limit for ``n`` cards, ``ceil(2n - n / (2n - 1))``."""
    return int(np.ceil(2 * n - n / (2 * n - 1)))


@pytest.mark.parametrize("level", LEVELS)
@pytest.mark.parametrize("family", list(OURS))
def test_parity_random_actions(family: str, level: str) -> None:
    count = SEEDS_PER_LEVEL[family][LEVELS.index(level)]
    seeds = list(range(1000 * LEVELS.index(level), 1000 * LEVELS.index(level) + count))
    run_parity(family, level_kwargs(family, level), seeds)


def test_parity_seed_counts() -> None:
    """At least 200 seeded parity episodes per family, summed over the levels."""
    for family, counts in SEEDS_PER_LEVEL.items():
        assert sum(counts) >= 200, family


@pytest.mark.parametrize("level", LEVELS)
def test_parity_concentration_to_termination(level: str) -> None:
    """A near-perfect player reaches ``terminated``; popgym agrees on every step."""
    kwargs = level_kwargs("Concentration", level)
    run_parity("Concentration", kwargs, list(range(8)), policy=concentration_cheat)
    env = Concentration(**kwargs)
    env.reset(seed=0)
    terminated = truncated = False
    rng = np.random.default_rng(0)
    while not (terminated or truncated):
        _, _, terminated, truncated, _ = env.step(concentration_cheat(env, rng))
    assert terminated


@pytest.mark.parametrize("level", LEVELS)
@pytest.mark.parametrize("family", list(OURS))
def test_spaces_and_params_match_popgym(family: str, level: str) -> None:
    """Spaces equal popgym's (Tuple -> MultiDiscrete); the table equals popgym's level class."""
    kwargs = level_kwargs(family, level)
    ours, ref = OURS[family](**kwargs), popgym_env(family, **kwargs)
    ref_obs_space = ref.observation_space
    if isinstance(ref_obs_space, gym.spaces.Tuple):
        ref_obs_space = gym.spaces.MultiDiscrete([space.n for space in ref_obs_space.spaces])
    assert ours.observation_space == ref_obs_space
    assert ours.action_space == ref.action_space
    # popgym's own Easy/Medium/Hard subclass must be built with the same parameters.
    leveled = getattr(popgym_module(family), f"{family}{level}")()

    def scalars(env: gym.Env) -> dict[str, Any]:
        found = {k: v for k, v in vars(env).items() if isinstance(v, int | float | str)}
        decks = [v for v in vars(env).values() if hasattr(v, "num_cards")]
        return {**found, "num_cards": [deck.num_cards for deck in decks]}

    assert scalars(leveled) == scalars(ref)


def test_deck_layout_matches_popgym() -> None:
    popgym_deck = pytest.importorskip("popgym.core.deck")
    for num_decks in (1, 2, 3):
        ours, ref = Deck(num_decks), popgym_deck.Deck(num_decks)
        np.testing.assert_array_equal(ours.suits, ref.suits_idx)
        np.testing.assert_array_equal(ours.ranks, ref.ranks_idx)
        np.testing.assert_array_equal(ours.colors, ref.colors_idx)
        ours.shuffle(np.random.default_rng(7))
        ref.reset(rng=np.random.default_rng(7))
        ref.add_players("p")
        for _ in range(5):
            ref.deal("p", 1)  # one at a time, as every popgym card env deals
        assert [ours.deal() for _ in range(5)] == ref["p"]
        assert ours.dealt.tolist() == ref["p"]
        assert len(ours) == len(ref)


# reset(seed=0) then action 0 five times (popgym 1.0.7; rewards printed to 5 decimals).
GOLDEN: dict[str, tuple[Any, list[tuple[Any, float]]]] = {
    "RepeatPrevious": (3, [(3, 0), (1, 0), (1, 0), (1, -0.02083), (2, -0.02083)]),
    "RepeatFirst": (3, [(3, -0.01961), (1, -0.01961), (1, -0.01961), (1, -0.01961), (2, -0.01961)]),
    "Autoencode": ((1, 3), [((1, 3), 0), ((1, 1), 0), ((1, 1), 0), ((1, 1), 0), ((1, 2), 0)]),
    "CountRecall": (
        [1, 1],
        [
            ([1, 1], -0.01961),
            ([1, 1], -0.01961),
            ([1, 0], -0.01961),
            ([1, 0], 0.01961),
            ([0, 1], 0.01961),
        ],
    ),
    "HigherLower": (7, [(3, -0.01923), (8, 0.01923), (10, 0.01923), (7, -0.01923), (3, -0.01923)]),
}


@pytest.mark.parametrize("family", list(GOLDEN))
def test_golden_sequences_easy(family: str) -> None:
    env = OURS[family](**level_kwargs(family, "Easy"))
    first, steps = GOLDEN[family]
    obs, _ = env.reset(seed=0)
    np.testing.assert_array_equal(as_array(obs), as_array(first))
    for expected_obs, expected_reward in steps:
        obs, reward, terminated, truncated, _ = env.step(0)
        np.testing.assert_array_equal(as_array(obs), as_array(expected_obs))
        assert abs(reward - expected_reward) <= 5e-6
        assert not (terminated or truncated)


def oracle_return(family: str, env: CardEnv, seed: int) -> float:
    """Play the spec's oracle (it sees only observations) for one episode; return its return."""
    obs, _ = env.reset(seed=seed)
    history = [as_array(obs)]
    recall: list[int] = []  # Autoencode: suits still to play back, last one on top
    total, done = 0.0, False
    while not done:
        if family == "RepeatPrevious":
            action = int(history[-env.k]) if len(history) >= env.k else 0
        elif family == "RepeatFirst":
            action = int(history[0])
        elif family == "Autoencode":
            mode, suit = history[-1]
            if mode == 1 or history[-2][0] == 1:
                recall.append(int(suit))  # watch, or the first play obs (last card dealt)
            action = recall.pop() if mode == 0 else 0
        else:  # CountRecall
            query = history[-1][1]
            action = int(sum(int(o[0] == query) for o in history))
        obs, reward, terminated, truncated, _ = env.step(action)
        history.append(as_array(obs))
        total += reward
        done = terminated or truncated
    return total


@pytest.mark.parametrize("level", LEVELS)
@pytest.mark.parametrize("family", ["RepeatPrevious", "RepeatFirst", "Autoencode", "CountRecall"])
def test_oracles_score_one(family: str, level: str) -> None:
    env = OURS[family](**level_kwargs(family, level))
    for seed in range(3):
        assert abs(oracle_return(family, env, seed) - 1.0) <= 1e-9


@pytest.mark.parametrize("family", list(OURS))
def test_info_never_shared(family: str) -> None:
    env = OURS[family](**level_kwargs(family, "Easy"))
    reset_info = env.reset(seed=3)[1]
    snapshot = {key: np.array(value, copy=True) for key, value in reset_info.items()}
    reset_info["injected"] = True
    for value in reset_info.values():
        if isinstance(value, np.ndarray) and value.dtype.kind == "i":
            value[:] = 99
    infos = [env.step(0)[4] for _ in range(3)]
    for info in infos:
        assert info is not reset_info and "injected" not in info
        for value in info.values():
            assert not any(np.shares_memory(value, other) for other in reset_info.values())
    assert len({id(info) for info in infos}) == len(infos)
    if family == "CountRecall":
        # counts stay correct after the reset copy was overwritten: 1 at reset + 1 per step.
        assert [int(info["counts"].sum()) for info in infos] == [2, 3, 4]
        assert int(snapshot["counts"].sum()) == 1
        infos[0]["counts"][:] = -1
        assert int(env.step(0)[4]["counts"].sum()) == 5


@pytest.mark.parametrize("family", list(OURS))
def test_check_env(family: str) -> None:
    env = OURS[family](**level_kwargs(family, "Easy"), render_mode="rgb_array")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env)
    messages = [str(w.message) for w in caught if "not having a spec" not in str(w.message)]
    assert messages == []


@pytest.mark.parametrize("family", list(OURS))
def test_render_and_guards(family: str) -> None:
    kwargs = level_kwargs(family, "Medium")
    env = OURS[family](**kwargs, render_mode="rgb_array")
    with pytest.raises(RuntimeError, match="reset"):
        env.step(0)
    with pytest.raises(RuntimeError, match="reset"):
        env.render()
    env.reset(seed=0)
    for _ in range(2):
        frame = env.render()
        assert frame.dtype == np.uint8 and frame.ndim == 3 and frame.shape[2] == 3
        env.step(1)
    with pytest.raises(ValueError, match="Invalid action"):
        env.step(env.action_space.n)
    with pytest.raises(ValueError, match="render_mode"):
        OURS[family](**kwargs, render_mode="human")
    quiet = OURS[family](**kwargs)
    quiet.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert quiet.render() is None
    shapes, done = {frame.shape}, False
    while not done:
        _, _, terminated, truncated, _ = env.step(0)
        done = terminated or truncated
        shapes.add(env.render().shape)
    assert len(shapes) == 1, f"frame size changed during the episode: {shapes}"
    with pytest.raises(RuntimeError, match="ended"):
        env.step(0)
    env.reset(seed=1, options={"ignored": True})
    env.step(0)


def test_constructor_validation() -> None:
    with pytest.raises(ValueError, match="num_decks"):
        RepeatFirst(num_decks=0)
    with pytest.raises(TypeError, match="num_decks"):
        HigherLower(num_decks=1.5)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="k must"):
        RepeatPrevious(num_decks=1, k=52)
    with pytest.raises(ValueError, match="k must"):
        RepeatPrevious(num_decks=1, k=0)
    with pytest.raises(ValueError, match="card feature"):
        CountRecall(deck_type="jokers")
    with pytest.raises(ValueError, match="deck_type"):
        Concentration(deck_type="suits")
