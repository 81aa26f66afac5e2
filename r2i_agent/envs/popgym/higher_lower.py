"""HigherLower: guess whether the next card ranks higher or lower (popgym 1.0.7 semantics)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from r2i_agent.envs.popgym.deck import (
    FEATURE_SIZES,
    RANK_NAMES,
    SUIT_NAMES,
    CardEnv,
    ResetResult,
    StepResult,
)

HIGHER = 0
LOWER = 1


class HigherLower(CardEnv[int]):
    """Guess whether the next card dealt ranks higher or lower than the current one.

    Observation ``Discrete(13)``: the rank of the current card (0 = Ace ... 12 = King). Action
    ``Discrete(2)``: 0 = higher, 1 = lower. A right guess pays ``+1/N``, a wrong one ``-1/N``
    and an equal rank 0 (N = 52 * num_decks), so returns lie in ``[-(N-1)/N, (N-1)/N]``; card
    counting beats chance. An episode is ``N - 1`` guesses and ends with ``terminated``. Reset's
    ``info["card"]`` is the first card as popgym's ``[suit, rank]`` strings. Matches popgym 1.0.7
    draw-for-draw (same seed, same observations, rewards and episode ends).
    """

    def __init__(self, num_decks: int = 1, render_mode: str | None = None) -> None:
        super().__init__(num_decks, render_mode)
        self.observation_space = spaces.Discrete(FEATURE_SIZES["ranks"])
        self.action_space = spaces.Discrete(2)
        self._reward_scale = 1.0 / self.deck.num_cards
        self._rank = 0

    def _start_episode(self) -> ResetResult[int]:
        card = self.deck.deal()
        self._rank = int(self.deck.ranks[card])
        name = [SUIT_NAMES[self.deck.suits[card]], RANK_NAMES[self._rank]]
        return self._rank, {"card": np.array(name, dtype="<U2")}

    def _advance(self, action: int) -> StepResult[int]:
        terminated = len(self.deck) <= 1
        previous, self._rank = self._rank, self.deck.deal("ranks")
        reward = 0.0
        if self._rank != previous:
            correct = (self._rank > previous) == (action == HIGHER)
            reward = self._reward_scale if correct else -self._reward_scale
        return self._rank, reward, terminated, False, {}

    def _render_grid(self) -> np.ndarray:
        """A bar of 13 cells lit up to the current rank."""
        return (np.arange(FEATURE_SIZES["ranks"]) <= self._rank).astype(np.int64)[None]
