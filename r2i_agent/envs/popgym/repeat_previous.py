"""RepeatPrevious: repeat the suit seen k-1 steps ago (popgym 1.0.7 semantics)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from r2i_agent.envs.popgym.deck import FEATURE_SIZES, CardEnv, ResetResult, StepResult


class RepeatPrevious(CardEnv[int]):
    """Each step deals a card and shows its suit; the agent must name the suit shown k-1 steps ago.

    Observation ``Discrete(4)``: the suit of the newly dealt card. Action ``Discrete(4)``: a
    suit. With ``h`` the observations so far (reset's included), the correct action is
    ``h[-k]``; it pays ``+1/(N-k)`` (``-1/(N-k)`` if wrong) once ``len(h) >= k`` and 0 on the
    first k-1 steps, so returns lie in [-1, 1]. An episode is ``N - 1 = 52 * num_decks - 1``
    steps and ends with ``terminated``. Matches popgym 1.0.7 draw-for-draw (same seed, same
    observations, rewards and episode ends), including popgym's k-1 offset.
    """

    def __init__(self, num_decks: int = 1, k: int = 4, render_mode: str | None = None) -> None:
        super().__init__(num_decks, render_mode)
        if isinstance(k, bool) or not isinstance(k, int | np.integer):
            raise TypeError(f"k must be an int, got {type(k).__name__}.")
        if not 1 <= k < self.deck.num_cards:
            raise ValueError(f"k must lie in [1, {self.deck.num_cards - 1}], got {k}.")
        self.k = int(k)
        self.memory_steps = self.k  # past observations needed at once: the last k suits
        self.observation_space = spaces.Discrete(FEATURE_SIZES["suits"])
        self.action_space = spaces.Discrete(FEATURE_SIZES["suits"])
        self._reward_scale = 1.0 / (self.deck.num_cards - self.k)

    def _start_episode(self) -> ResetResult[int]:
        return self.deck.deal("suits"), {}

    def _advance(self, action: int) -> StepResult[int]:
        dealt = self.deck.dealt
        reward = 0.0
        if len(dealt) >= self.k:
            correct = action == self.deck.suits[dealt[-self.k]]
            reward = self._reward_scale if correct else -self._reward_scale
        terminated = len(self.deck) == 1
        return self.deck.deal("suits"), reward, terminated, False, {}

    def _render_grid(self) -> np.ndarray:
        """The last k suits dealt (1 + suit, 0 where nothing was dealt yet), oldest first."""
        grid = np.zeros((1, self.k), dtype=np.int64)
        recent = self.deck.suits[self.deck.dealt[-self.k :]]
        grid[0, self.k - len(recent) :] = 1 + recent
        return grid
