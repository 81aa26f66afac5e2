"""An episodic Bernoulli bandit: payout probabilities are redrawn every episode."""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np

from r2i_agent.envs._checks import EdgeGuard
from r2i_agent.envs.rendering import grid_to_rgb


class MultiarmedBandit(EdgeGuard, gym.Env):
    """Find and exploit the best of ``num_bandits`` Bernoulli arms within one episode.

    Actions are ``Discrete(num_bandits)``; the observation is ``Discrete(2)``, 1 if the pulled arm
    paid out (0 at reset). Arm probabilities are ``np_random.random(num_bandits, float32)`` at
    reset; each pull pays ``+1/L`` on a payout and ``-1/L`` otherwise, so returns lie in
    ``[-1, 1]``. Every episode lasts exactly ``L = episode_length`` steps and ends truncated, never
    terminated. ``info["bandits"]`` holds the probabilities (a fresh copy every call). Parity with
    popgym 1.0.7 is draw-for-draw; unlike popgym, reset and step never share the info array,
    stepping before ``reset`` or after the truncation raises, and actions go through the shared
    check.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        num_bandits: int = 10,
        episode_length: int = 200,
        render_mode: str | None = None,
    ) -> None:
        if num_bandits < 1 or episode_length < 1:
            raise ValueError("num_bandits and episode_length must be positive.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Unsupported render_mode {render_mode!r}.")
        self.render_mode = render_mode
        self.num_bandits = int(num_bandits)
        self.max_episode_length = int(episode_length)
        self.max_episode_steps = self.max_episode_length  # the longest an episode runs
        self.observation_space = gym.spaces.Discrete(2)
        self.action_space = gym.spaces.Discrete(self.num_bandits)
        self._probs = np.zeros(self.num_bandits, dtype=np.float32)
        self._steps = 0
        self._last: tuple[int, int] | None = None

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[int, dict[str, Any]]:
        """Draw new payout probabilities; the first observation is 0."""
        super().reset(seed=seed)
        self._probs = self.np_random.random(self.num_bandits, dtype=np.float32)
        self._steps = 0
        self._last = None
        self._guard_reset()
        return 0, {"bandits": self._probs.copy()}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict[str, Any]]:
        """Pull arm ``action``."""
        arm = self._guard_step(action)
        # Compared in float32, as in popgym (a Python float meets a float32 scalar).
        paid = int(self.np_random.random() < self._probs[arm])
        reward = (1.0 if paid else -1.0) / self.max_episode_length
        self._steps += 1
        truncated = self._steps >= self.max_episode_length
        self._last = (arm, paid)
        return self._guard_result(paid, reward, False, truncated, {"bandits": self._probs.copy()})

    def render(self) -> np.ndarray | None:
        """One cell per arm: white, or green/red for the last arm pulled and whether it paid."""
        if self.render_mode != "rgb_array":
            return None
        row = np.ones((1, self.num_bandits), dtype=np.int64)
        if self._last is not None:
            arm, paid = self._last
            row[0, arm] = 3 if paid else 2
        return grid_to_rgb(row, cell=16)
