"""RepeatFirst: repeat the first suit of the episode (popgym 1.0.7 semantics)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from r2i_agent.envs.popgym.deck import FEATURE_SIZES, CardEnv, ResetResult, StepResult


class RepeatFirst(CardEnv[int]):
    """Each step deals a card and shows its suit; the agent must always name the first suit.

    Observation ``Discrete(4)``: the suit of the newly dealt card (reset shows the first one).
    Action ``Discrete(4)``: a suit. Every step pays ``+1/(N-1)`` if the action is the suit shown
    at reset and ``-1/(N-1)`` otherwise, so returns lie in [-1, 1]. An episode is
    ``N - 1 = 52 * num_decks - 1`` steps and ends with ``terminated``. Matches popgym 1.0.7
    draw-for-draw (same seed, same observations, rewards and episode ends).
    """

    def __init__(self, num_decks: int = 1, render_mode: str | None = None) -> None:
        super().__init__(num_decks, render_mode)
        self.observation_space = spaces.Discrete(FEATURE_SIZES["suits"])
        self.action_space = spaces.Discrete(FEATURE_SIZES["suits"])
        self._reward_scale = 1.0 / (self.deck.num_cards - 1)
        self.memory_steps = 1  # past observations needed at once: the first suit
        self._first_suit = 0
        self._current_suit = 0

    def _start_episode(self) -> ResetResult[int]:
        self._first_suit = self._current_suit = self.deck.deal("suits")
        return self._first_suit, {}

    def _advance(self, action: int) -> StepResult[int]:
        reward = self._reward_scale if action == self._first_suit else -self._reward_scale
        terminated = len(self.deck) == 1
        self._current_suit = self.deck.deal("suits")
        return self._current_suit, reward, terminated, False, {}

    def _render_grid(self) -> np.ndarray:
        """The first suit and the current suit (1 + suit)."""
        return 1 + np.array([[self._first_suit, self._current_suit]], dtype=np.int64)
