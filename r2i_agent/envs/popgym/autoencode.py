"""Autoencode: watch a card sequence, then play it back in reverse (popgym 1.0.7 semantics)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from r2i_agent.envs.popgym.deck import (
    FEATURE_SIZES,
    CardEnv,
    ResetResult,
    StepResult,
    cells_to_rows,
)

PLAY = 0
WATCH = 1


class Autoencode(CardEnv[np.ndarray]):
    """Watch the whole deck one suit at a time, then name the suits back in reverse order.

    Observation ``MultiDiscrete([2, 4])`` (int64 ``[mode, suit]``, popgym's
    ``Tuple(Discrete(2), Discrete(4))``): mode 1 = watch, 0 = play. Reset shows ``[1, c_0]``;
    watch steps show ``[1, c_i]``, ignore the action and pay 0; the step dealing the last card
    already shows ``[0, c_{N-1}]``; play steps then show ``[0, 0]``. Action ``Discrete(4)``: in
    the play phase the actions must be ``c_{N-1}, ..., c_0``, each paying ``+1/N`` (``-1/N``
    if wrong), so returns lie in [-1, 1]. An episode is ``2N - 1`` steps (N = 52 * num_decks)
    and ends with ``terminated``. Matches popgym 1.0.7 draw-for-draw (same seed, same
    observations, rewards and episode ends).
    """

    def __init__(self, num_decks: int = 1, render_mode: str | None = None) -> None:
        super().__init__(num_decks, render_mode)
        self.observation_space = spaces.MultiDiscrete([2, FEATURE_SIZES["suits"]])
        self.action_space = spaces.Discrete(FEATURE_SIZES["suits"])
        self._reward_scale = 1.0 / self.deck.num_cards
        self._mode = WATCH
        self._to_recall = 0  # cards still to play back; the next one is dealt[_to_recall - 1]

    @property
    def memory_steps(self) -> int:
        """Past observations needed at once: the whole deck, held until it is played back."""
        return self.deck.num_cards

    @property
    def max_episode_steps(self) -> int:
        """Every episode: ``2N - 1`` steps (N - 1 watched, N played back)."""
        return 2 * self.deck.num_cards - 1

    def _start_episode(self) -> ResetResult[np.ndarray]:
        self._mode = WATCH
        self._to_recall = 0
        return self._observe(self.deck.deal("suits")), {}

    def _advance(self, action: int) -> StepResult[np.ndarray]:
        if self._mode == WATCH:
            suit = self.deck.deal("suits")
            if len(self.deck) == 0:
                self._mode = PLAY
                self._to_recall = self.deck.num_cards
            return self._observe(suit), 0.0, False, False, {}
        self._to_recall -= 1
        correct = action == self.deck.suits[self.deck.dealt[self._to_recall]]
        reward = self._reward_scale if correct else -self._reward_scale
        return self._observe(0), reward, self._to_recall == 0, False, {}

    def _observe(self, suit: int) -> np.ndarray:
        return np.array([self._mode, suit], dtype=np.int64)

    def _render_grid(self) -> np.ndarray:
        """The suits held in deal order (1 + suit, 0 = none), then one cell for 1 + mode."""
        held = len(self.deck.dealt) if self._mode == WATCH else self._to_recall
        cells = np.zeros(self.deck.num_cards + 1, dtype=np.int64)
        cells[:held] = 1 + self.deck.suits[self.deck.dealt[:held]]
        cells[-1] = 1 + self._mode
        return cells_to_rows(cells, cells.size)
