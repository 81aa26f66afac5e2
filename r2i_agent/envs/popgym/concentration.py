"""Concentration: the card game of pairs, played by memory (popgym 1.0.7 semantics)."""

from __future__ import annotations

import math

import numpy as np
from gymnasium import spaces

from r2i_agent.envs.popgym.deck import (
    FEATURE_SIZES,
    CardEnv,
    ResetResult,
    StepResult,
    cells_to_rows,
)

DECK_TYPES = ("colors", "ranks")


class Concentration(CardEnv[np.ndarray]):
    """The N cards lie face down; flip two per turn and keep them face up if their classes match.

    ``deck_type`` ("colors", F = 2, or "ranks", F = 13) sets what counts as a match.
    Observation ``MultiDiscrete([F + 1] * N)`` (int64): per position, the card's class if it is
    face up or in play, else F. The step flipping the second card still shows both; a mismatch
    hides them in the next observation. Action ``Discrete(N)``: the position to flip. A match
    pays ``+1/(N // 2)``; a mismatch (or the same card twice) ``-2/L``; flipping a face-up card
    ``-len(in play)/L`` and ends the turn, with ``L = ceil(2N - N / (2N - 1))``. Returns lie
    roughly in [-1, 1]. ``terminated`` once every card is face up, ``truncated`` on step L.
    Matches popgym 1.0.7 draw-for-draw within an episode (popgym lets steps run on past
    truncation; here that raises ``RuntimeError``, as for every card task).
    """

    obs_requires_prev_action = True

    def __init__(
        self, num_decks: int = 1, deck_type: str = "ranks", render_mode: str | None = None
    ) -> None:
        super().__init__(num_decks, render_mode)
        if deck_type not in DECK_TYPES:
            raise ValueError(
                f"deck_type must be one of {DECK_TYPES}, got {deck_type!r} (suits come in odd "
                "counts, so they cannot all be paired)."
            )
        n = self.deck.num_cards
        self.deck_type = deck_type
        self.episode_length = math.ceil(2 * n - n / (2 * n - 1))
        self.facedown_card = FEATURE_SIZES[deck_type]
        self.observation_space = spaces.MultiDiscrete(np.full(n, self.facedown_card + 1))
        self.action_space = spaces.Discrete(n)
        self._classes = self.deck.feature(deck_type)
        self._match_reward = 1.0 / (n // 2)
        self._failure_reward = -1.0 / self.episode_length
        self._face_up = np.zeros(n, dtype=bool)
        self._in_play: list[int] = []
        self._steps = 0
        self._last_obs = self._observe()

    @property
    def max_episode_steps(self) -> int:
        """The longest an episode runs: ``episode_length`` flips, then ``truncated``."""
        return self.episode_length

    def _start_episode(self) -> ResetResult[np.ndarray]:
        self._face_up[:] = False
        self._in_play = []
        self._steps = 0
        return self._observe(), {}

    def _advance(self, action: int) -> StepResult[np.ndarray]:
        truncated = self._steps >= self.episode_length - 1
        self._steps += 1
        self._in_play.append(action)
        obs = self._observe()
        reward, terminated = 0.0, False
        if self._face_up[self._in_play].any():
            reward = self._failure_reward * len(self._in_play)
            self._in_play = []
        elif len(self._in_play) == 2:
            first, second = self._in_play
            cards = self.deck.order[self._in_play]
            if first != second and self._classes[cards[0]] == self._classes[cards[1]]:
                reward = self._match_reward
                self._face_up[self._in_play] = True
                terminated = bool(self._face_up.all())
            else:
                reward = 2 * self._failure_reward
            self._in_play = []
        return obs, reward, terminated, truncated, {}

    def _observe(self) -> np.ndarray:
        """Face-up and in-play positions show their class, the rest ``facedown_card``."""
        shown = self._face_up.copy()
        shown[self._in_play] = True
        obs = np.full(self.deck.num_cards, self.facedown_card, dtype=np.int64)
        obs[shown] = self._classes[self.deck.order[shown]]
        self._last_obs = obs
        return obs.copy()

    def _render_grid(self) -> np.ndarray:
        """The table in rows of 13: 0 = face down, 1 + class when shown."""
        shown = self._last_obs != self.facedown_card
        return cells_to_rows(np.where(shown, 1 + self._last_obs, 0), self.deck.num_cards)
