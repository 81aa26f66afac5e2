"""The card deck shared by the POPGym card tasks, and the env base class that owns it.

``Deck`` mirrors the card layout of popgym 1.0.7's ``popgym/core/deck.py``: card id ``i`` of a
``52 * num_decks`` deck has suit ``i % 4``, rank ``(i // 4) % 13`` (0 = Ace, 12 = King) and
colour ``i % 2`` (alternating by id, not the real suit colour). A reset shuffles ``arange(N)``
in place with the env's ``np_random`` and cards are dealt from the end of the shuffled array,
which is what makes every draw identical to popgym's for the same seed.

``CardEnv`` holds everything the six card tasks have in common: the render mode, seeding and
shuffling in ``reset``, guarding ``step`` with the shared ``EdgeGuard`` of
:mod:`r2i_agent.envs._checks` (reset first, valid actions only, no stepping past the end of an
episode) and ``render``. A task fills in ``_start_episode``, ``_advance`` and
``_render_grid``. popgym's hidden-state API (``state_space``, ``get_state``) is not ported.
"""

from __future__ import annotations

from typing import Any, Generic, TypeAlias, TypeVar

import gymnasium as gym
import numpy as np

from r2i_agent.envs._checks import EdgeGuard
from r2i_agent.envs.rendering import grid_to_rgb

CARDS_PER_DECK = 52
#: Number of classes of each card feature, keyed by popgym's field names.
FEATURE_SIZES: dict[str, int] = {"colors": 2, "suits": 4, "ranks": 13}
#: popgym's display names, indexed by class id.
SUIT_NAMES = ("s", "d", "c", "h")
RANK_NAMES = ("a", "2", "3", "4", "5", "6", "7", "8", "9", "10", "j", "q", "k")

ObsT = TypeVar("ObsT")
#: What ``reset`` returns: ``(obs, info)``.
ResetResult: TypeAlias = tuple[ObsT, dict[str, Any]]
#: What ``step`` returns: ``(obs, reward, terminated, truncated, info)``.
StepResult: TypeAlias = tuple[ObsT, float, bool, bool, dict[str, Any]]


def cells_to_rows(cells: np.ndarray, length: int, width: int = len(RANK_NAMES)) -> np.ndarray:
    """Lay 1-D palette indices out in rows of ``width``, zero-padded to ``length`` cells.

    A fixed ``length`` keeps every frame of an episode the same size.
    """
    cells = np.asarray(cells, dtype=np.int64).reshape(-1)
    if cells.size > length:
        raise ValueError(f"{cells.size} cells do not fit in {length}.")
    padded = np.zeros(-(-length // width) * width, dtype=np.int64)
    padded[: cells.size] = cells
    return padded.reshape(-1, width)


class DeckEmptyError(RuntimeError):
    """Raised when a card is dealt from an empty deck."""


class Deck:
    """``num_decks`` standard decks stacked into one shuffled pile of ``52 * num_decks`` cards.

    ``suits``, ``ranks`` and ``colors`` map a card id to its class: int64 ``(N,)``.
    ``order`` is the shuffled pile, int64 ``(N,)``; ``order[p]`` is the card at position ``p``.
    The next card dealt is ``order[remaining - 1]``.
    """

    def __init__(self, num_decks: int) -> None:
        if isinstance(num_decks, bool) or not isinstance(num_decks, int | np.integer):
            raise TypeError(f"num_decks must be an int, got {type(num_decks).__name__}.")
        if num_decks < 1:
            raise ValueError(f"num_decks must be at least 1, got {num_decks}.")
        self.num_decks = int(num_decks)
        self.num_cards = CARDS_PER_DECK * self.num_decks
        per_deck = CARDS_PER_DECK // FEATURE_SIZES["suits"]
        self.suits = np.tile(np.arange(FEATURE_SIZES["suits"]), per_deck * self.num_decks)
        ranks_one_deck = np.repeat(np.arange(FEATURE_SIZES["ranks"]), FEATURE_SIZES["suits"])
        self.ranks = np.tile(ranks_one_deck, self.num_decks)
        self.colors = np.tile(np.arange(FEATURE_SIZES["colors"]), self.num_cards // 2)
        self.order = np.arange(self.num_cards)
        self.remaining = self.num_cards

    def feature(self, name: str) -> np.ndarray:
        """The class of every card id under ``name`` ("colors", "suits" or "ranks")."""
        if name not in FEATURE_SIZES:
            raise ValueError(
                f"Unknown card feature {name!r}; expected one of {list(FEATURE_SIZES)}."
            )
        return getattr(self, name)

    def shuffle(self, rng: np.random.Generator) -> None:
        """Gather every card and shuffle ``arange(N)`` in place with ``rng`` (popgym's order)."""
        self.order = np.arange(self.num_cards)
        rng.shuffle(self.order)
        self.remaining = self.num_cards

    def deal(self, feature: str | None = None) -> int:
        """Deal the next card; return its id, or its class under ``feature`` when given."""
        if self.remaining == 0:
            raise DeckEmptyError("The deck is empty; shuffle it before dealing again.")
        self.remaining -= 1
        card = self.order[self.remaining]
        return int(card if feature is None else self.feature(feature)[card])

    @property
    def dealt(self) -> np.ndarray:
        """Card ids dealt since the last shuffle, first dealt first: int64 ``(N - remaining,)``."""
        return self.order[self.remaining :][::-1]

    def __len__(self) -> int:
        """Cards left to deal."""
        return self.remaining


class CardEnv(EdgeGuard, gym.Env[ObsT, np.int64], Generic[ObsT]):
    """Base of the card tasks: one ``Deck``, seeding, step guards and ``rgb_array`` rendering."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}
    action_space: gym.spaces.Discrete

    def __init__(self, num_decks: int, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"Unsupported render_mode {render_mode!r}; use None or one of "
                f"{self.metadata['render_modes']}."
            )
        self.render_mode = render_mode
        self.deck = Deck(num_decks)
        self._has_reset = False

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> ResetResult[ObsT]:
        """Seed (when ``seed`` is given), shuffle the deck and deal the first observation."""
        super().reset(seed=seed)
        self.deck.shuffle(self.np_random)
        self._has_reset = True
        result = self._start_episode()
        self._guard_reset()
        return result

    def step(self, action: Any) -> StepResult[ObsT]:
        """Validate ``action`` (shared checks) and advance the game by one move."""
        return self._guard_result(*self._advance(self._guard_step(action)))

    def render(self) -> np.ndarray | None:
        """An ``(H, W, 3)`` uint8 picture of the game in ``rgb_array`` mode, else ``None``."""
        if self.render_mode is None:
            gym.logger.warn(
                f"{type(self).__name__}.render called with render_mode=None; "
                'pass render_mode="rgb_array" to get images.'
            )
            return None
        if not self._has_reset:
            raise RuntimeError(f"{type(self).__name__}.render called before reset().")
        return grid_to_rgb(self._render_grid())

    @property
    def max_episode_steps(self) -> int:
        """The longest an episode runs: ``N - 1`` moves for N cards (most card tasks)."""
        return self.deck.num_cards - 1

    def _start_episode(self) -> ResetResult[ObsT]:
        """Deal from the freshly shuffled deck; return the reset observation and info."""
        raise NotImplementedError

    def _advance(self, action: int) -> StepResult[ObsT]:
        """Play one valid action; return ``(obs, reward, terminated, truncated, info)``."""
        raise NotImplementedError

    def _render_grid(self) -> np.ndarray:
        """A small 2-D int grid (palette indices) that ``render`` turns into pixels."""
        raise NotImplementedError
