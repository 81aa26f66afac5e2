"""CountRecall: count how often the queried card class was dealt (popgym 1.0.7 semantics)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from r2i_agent.envs.popgym.deck import FEATURE_SIZES, CardEnv, Deck, ResetResult, StepResult


class CountRecall(CardEnv[np.ndarray]):
    """Cards are dealt from a value deck and a query deck; say how often the query class was dealt.

    ``deck_type`` ("colors", "suits" or "ranks") sets the C card classes. Observation
    ``MultiDiscrete([C, C])`` (int64 ``[value class, query class]``, one card from each of two
    independently shuffled decks). Action ``Discrete(N // C + 1)``: the number of dealt value
    cards, the current one included, whose class equals the current query. Every step pays
    ``+1/(N-1)`` if right and ``-1/(N-1)`` if wrong, so returns lie in [-1, 1]. An episode is
    ``N - 1`` steps (N = 52 * num_decks) and ends with ``terminated``. ``info["counts"]`` holds
    the per-class value counts, int64 ``(C,)``. Matches popgym 1.0.7 draw-for-draw, except that
    ``info["counts"]`` is a fresh copy on every call (popgym returns one live array) and
    popgym's unused ``error_clamp`` argument is not accepted.
    """

    def __init__(
        self, num_decks: int = 1, deck_type: str = "colors", render_mode: str | None = None
    ) -> None:
        super().__init__(num_decks, render_mode)
        self._classes = self.deck.feature(deck_type)
        self.deck_type = deck_type
        self.num_distinct_cards = FEATURE_SIZES[deck_type]
        self.max_card_count = self.deck.num_cards // self.num_distinct_cards
        self.observation_space = spaces.MultiDiscrete([self.num_distinct_cards] * 2)
        self.action_space = spaces.Discrete(self.max_card_count + 1)
        self._reward_scale = 1.0 / (self.deck.num_cards - 1)
        self._query_deck = Deck(num_decks)
        self._counts = np.zeros(self.num_distinct_cards, dtype=np.int64)
        self._last = np.zeros(2, dtype=np.int64)

    def _start_episode(self) -> ResetResult[np.ndarray]:
        self._query_deck.shuffle(self.np_random)  # drawn after the value deck, as in popgym
        self._counts[:] = 0
        return self._deal(), {"counts": self._counts.copy()}

    def _advance(self, action: int) -> StepResult[np.ndarray]:
        correct = action == self._counts[self._last[1]]
        obs = self._deal()
        reward = self._reward_scale if correct else -self._reward_scale
        terminated = len(self.deck) == 0
        return obs, reward, terminated, False, {"counts": self._counts.copy()}

    def _deal(self) -> np.ndarray:
        """Deal a value card and a query card; count the value; return ``[value, query]``."""
        value = self._classes[self.deck.deal()]
        query = self._classes[self._query_deck.deal()]
        self._counts[value] += 1
        self._last = np.array([value, query], dtype=np.int64)
        return self._last.copy()

    def _render_grid(self) -> np.ndarray:
        """The dealt value class and the queried class (1 + class)."""
        return 1 + self._last.reshape(1, 2)
