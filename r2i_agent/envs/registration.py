"""The table of bundled environments, their registration, and the short-name resolver.

Every id lives in the ``r2i`` namespace: ``r2i/<Family>-<Easy|Medium|Hard>-v0`` for the
POPGym-style tasks (parameters as in popgym 1.0.7) and ``r2i/MemoryLength-<L>-v0``,
``r2i/MemorySize-<bits>-v0``, ``r2i/DiscountingChain-<delay>-v0`` for the BSuite ports.
"""

from __future__ import annotations

import difflib
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym

NAMESPACE = "r2i"


@dataclass(frozen=True)
class BundledEnv:
    """One registered id: its entry point, constructor kwargs and a one-line description."""

    env_id: str
    entry_point: str
    kwargs: dict[str, Any] = field(default_factory=dict)
    family: str = ""
    description: str = ""


_POP = "r2i_agent.envs.popgym"
_DIFFICULTIES = ("Easy", "Medium", "Hard")

# family -> (entry point, description, (easy, medium, hard) kwargs); popgym 1.0.7 parameters.
POPGYM_FAMILIES: dict[str, tuple[str, str, tuple[dict[str, Any], ...]]] = {
    "RepeatPrevious": (
        f"{_POP}.repeat_previous:RepeatPrevious",
        "repeat the suit seen k-1 steps ago",
        ({"num_decks": 1, "k": 4}, {"num_decks": 2, "k": 32}, {"num_decks": 3, "k": 64}),
    ),
    "RepeatFirst": (
        f"{_POP}.repeat_first:RepeatFirst",
        "repeat the first suit of the episode",
        ({"num_decks": 1}, {"num_decks": 8}, {"num_decks": 16}),
    ),
    "Autoencode": (
        f"{_POP}.autoencode:Autoencode",
        "watch a card sequence, then play it back in reverse",
        ({"num_decks": 1}, {"num_decks": 2}, {"num_decks": 3}),
    ),
    "CountRecall": (
        f"{_POP}.count_recall:CountRecall",
        "count how often the queried card class was dealt",
        (
            {"num_decks": 1, "deck_type": "colors"},
            {"num_decks": 2, "deck_type": "suits"},
            {"num_decks": 4, "deck_type": "ranks"},
        ),
    ),
    "HigherLower": (
        f"{_POP}.higher_lower:HigherLower",
        "guess whether the next card ranks higher or lower",
        ({"num_decks": 1}, {"num_decks": 2}, {"num_decks": 3}),
    ),
    "Concentration": (
        f"{_POP}.concentration:Concentration",
        "the card game of pairs (memory)",
        (
            {"num_decks": 1, "deck_type": "colors"},
            {"num_decks": 2, "deck_type": "colors"},
            {"num_decks": 1, "deck_type": "ranks"},
        ),
    ),
    "MineSweeper": (
        f"{_POP}.minesweeper:MineSweeper",
        "minesweeper seen one clicked cell at a time",
        (
            {"dims": (4, 4), "num_mines": 2},
            {"dims": (6, 6), "num_mines": 6},
            {"dims": (8, 8), "num_mines": 10},
        ),
    ),
    "Battleship": (
        f"{_POP}.battleship:Battleship",
        "battleship seen only as hit or miss",
        ({"board_size": 8}, {"board_size": 10}, {"board_size": 12}),
    ),
    "MultiarmedBandit": (
        f"{_POP}.multiarmed_bandit:MultiarmedBandit",
        "a Bernoulli bandit whose payouts must be remembered",
        (
            {"num_bandits": 10, "episode_length": 200},
            {"num_bandits": 20, "episode_length": 400},
            {"num_bandits": 30, "episode_length": 600},
        ),
    ),
    "PositionOnlyCartPole": (
        f"{_POP}.cartpole:PositionOnlyCartPole",
        "CartPole observing only cart position and pole angle",
        ({"max_episode_length": 200}, {"max_episode_length": 400}, {"max_episode_length": 600}),
    ),
    "VelocityOnlyCartPole": (
        f"{_POP}.cartpole:VelocityOnlyCartPole",
        "CartPole observing only the two velocities",
        ({"max_episode_length": 200}, {"max_episode_length": 400}, {"max_episode_length": 600}),
    ),
    "NoisyPositionOnlyCartPole": (
        f"{_POP}.cartpole:NoisyPositionOnlyCartPole",
        "PositionOnlyCartPole with Gaussian observation noise",
        ({"noise_sigma": 0.1}, {"noise_sigma": 0.2}, {"noise_sigma": 0.3}),
    ),
    "LabyrinthEscape": (
        f"{_POP}.labyrinth:LabyrinthEscape",
        "find the exit of a maze seen through a 3x3 window",
        ({"maze_dims": (10, 10)}, {"maze_dims": (14, 14)}, {"maze_dims": (18, 18)}),
    ),
    "LabyrinthExplore": (
        f"{_POP}.labyrinth:LabyrinthExplore",
        "visit every cell of a maze seen through a 3x3 window",
        ({"maze_dims": (10, 10)}, {"maze_dims": (14, 14)}, {"maze_dims": (18, 18)}),
    ),
}

# bsuite 0.3.6 sweeps (experiments/memory_len, memory_size, discounting_chain).
MEMORY_LENGTHS = (
    1,
    2,
    3,
    4,
    5,
    6,
    7,
    8,
    9,
    10,
    12,
    14,
    17,
    20,
    25,
    30,
    40,
    50,
    60,
    70,
    80,
    90,
    100,
)
# Beyond bsuite's sweep: the lengths of R2I's long-memory benchmark (benchmarks/long_memory.py).
LONG_MEMORY_LENGTHS = (200, 400)
MEMORY_SIZES = (1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 12, 14, 17, 20, 25, 30, 40)
DISCOUNTING_DELAYS = (1, 3, 10, 30, 100)

_BS = "r2i_agent.envs.bsuite"


def bundled_envs() -> list[BundledEnv]:
    """Every bundled id with its entry point and kwargs, in table order."""
    table: list[BundledEnv] = []
    for family, (entry, description, levels) in POPGYM_FAMILIES.items():
        for level, kwargs in zip(_DIFFICULTIES, levels, strict=True):
            table.append(
                BundledEnv(f"{NAMESPACE}/{family}-{level}-v0", entry, kwargs, family, description)
            )
    memory_chain = f"{_BS}.memory_chain:MemoryChain"
    table.append(
        BundledEnv(
            f"{NAMESPACE}/MemoryLength-v0",
            memory_chain,
            {"memory_length": 5, "num_bits": 1},
            "MemoryLength",
            "bsuite memory_len: recall a context bit after memory_length steps",
        )
    )
    for length in (*MEMORY_LENGTHS, *LONG_MEMORY_LENGTHS):
        origin = (
            f"bsuite memory_len/{MEMORY_LENGTHS.index(length)}"
            if length in MEMORY_LENGTHS
            else f"memory_len at L = {length}, beyond bsuite's sweep (long-memory benchmark)"
        )
        table.append(
            BundledEnv(
                f"{NAMESPACE}/MemoryLength-{length}-v0",
                memory_chain,
                {"memory_length": length, "num_bits": 1},
                "MemoryLength",
                origin,
            )
        )
    for bits in MEMORY_SIZES:
        table.append(
            BundledEnv(
                f"{NAMESPACE}/MemorySize-{bits}-v0",
                memory_chain,
                {"memory_length": 2, "num_bits": bits},
                "MemorySize",
                f"bsuite memory_size/{MEMORY_SIZES.index(bits)}",
            )
        )
    for chain, delay in enumerate(DISCOUNTING_DELAYS):
        table.append(
            BundledEnv(
                f"{NAMESPACE}/DiscountingChain-{delay}-v0",
                f"{_BS}.discounting_chain:DiscountingChain",
                {"mapping_seed": chain},
                "DiscountingChain",
                f"bsuite discounting_chain: the chain paying 1.1 pays after {delay} steps",
            )
        )
    return table


def register_envs() -> None:
    """Register every bundled id with gymnasium (idempotent)."""
    for env in bundled_envs():
        if env.env_id in gym.registry:
            continue
        # order_enforce=False: the env's own guard (r2i_agent.envs._checks) refuses a step
        # before reset with the same ResetNeededError as after an episode end.
        gym.register(
            id=env.env_id,
            entry_point=env.entry_point,
            kwargs=dict(env.kwargs),
            order_enforce=False,
        )
    from r2i_agent.envs.memory_maze import register_memory_maze

    register_memory_maze()
    from r2i_agent.wrappers.dmc import register_dmc

    register_dmc()
    from r2i_agent.wrappers.atari import register_atari

    register_atari()


def bundled_ids() -> list[str]:
    """The registered ids, in table order."""
    return [env.env_id for env in bundled_envs()]


def registered_ids() -> list[str]:
    """Every id :func:`register_envs` registers: the table, Memory Maze, DMC, then Atari."""
    from r2i_agent.envs.memory_maze import memory_maze_envs
    from r2i_agent.wrappers.atari import ATARI_100K, atari_id
    from r2i_agent.wrappers.dmc import dmc_ids

    register_envs()
    maze = [env_id for env_id, _, _ in memory_maze_envs()]
    return [*bundled_ids(), *maze, *dmc_ids(), *(atari_id(game) for game in ATARI_100K)]


def resolve_env_id(name: str) -> str:
    """Map a short name or a full id to a registered gymnasium id.

    ``"RepeatPrevious-Hard"`` -> ``"r2i/RepeatPrevious-Hard-v0"``,
    ``"MemoryLength-30"`` -> ``"r2i/MemoryLength-30-v0"``. Any id already in gymnasium's
    registry is returned unchanged. An unknown name raises ``ValueError`` listing the
    closest ids.
    """
    if not isinstance(name, str) or not name:
        raise TypeError(f"An environment name must be a non-empty string, got {name!r}.")
    register_envs()
    bare = name.split(":", 1)[1] if ":" in name else name
    candidates = [bare, f"{NAMESPACE}/{bare}", f"{NAMESPACE}/{bare}-v0", f"{bare}-v0"]
    for candidate in candidates:
        if candidate in gym.registry:
            return name if candidate == bare else candidate
    close = difflib.get_close_matches(bare, list(gym.registry), n=5, cutoff=0.5)
    short_close = difflib.get_close_matches(
        f"{NAMESPACE}/{bare}-v0", bundled_ids(), n=5, cutoff=0.5
    )
    suggestions = list(dict.fromkeys(short_close + close))
    hint = f" Closest ids: {', '.join(suggestions)}." if suggestions else ""
    raise ValueError(
        f"Unknown environment {name!r}.{hint} Run `r2i envs` to list the bundled ids, or pass "
        "any id registered with gymnasium."
    )
