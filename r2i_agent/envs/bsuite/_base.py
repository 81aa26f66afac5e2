"""Gymnasium scaffolding shared by the BSuite chain ports.

:class:`BsuiteChainEnv` holds what :mod:`r2i_agent.envs.bsuite.memory_chain` and
:mod:`r2i_agent.envs.bsuite.discounting_chain` have in common: the render-mode check, the
reset/step plumbing (fresh observation and ``info`` on every call, no auto-reset, no
truncation), the shared step guard and action check of :mod:`r2i_agent.envs._checks`, and
``rgb_array`` rendering.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from r2i_agent.envs._checks import EdgeGuard
from r2i_agent.envs.rendering import grid_to_rgb

__all__ = ["BsuiteChainEnv"]


class BsuiteChainEnv(EdgeGuard, gym.Env[np.ndarray, int]):
    """Shared scaffolding of the BSuite chain ports: checks, reset/step plumbing, rendering.

    Subclasses set ``observation_space`` / ``action_space`` and implement
    :meth:`_reseed`, :meth:`_start_episode`, :meth:`_advance` and :meth:`_render_grid`.
    Every ``reset``/``step`` returns a freshly built observation array and a fresh, empty
    ``info`` dict. Episodes end only by termination; these envs never truncate. Stepping
    before ``reset`` or after the end raises ``ResetNeededError`` (bsuite auto-resets there;
    this port does not).
    """

    # ``r2i_suite``: R2I's default preset for these envs is "bsuite" (paper §4.1).
    metadata: ClassVar[dict[str, Any]] = {
        "render_modes": ["rgb_array"], "render_fps": 4, "r2i_suite": "bsuite",
    }  # fmt: skip
    action_space: spaces.Discrete
    observation_space: spaces.Box
    _render_cell = 8

    def __init__(self, render_mode: str | None = None) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"{type(self).__name__} supports render_mode in "
                f"{self.metadata['render_modes']} or None, got {render_mode!r}."
            )
        self.render_mode = render_mode

    # -- hooks for subclasses ---------------------------------------------------------------
    def _reseed(self, seed: int) -> None:
        """React to ``reset(seed=seed)`` (re-create any task RNG)."""
        raise NotImplementedError

    def _start_episode(self) -> np.ndarray:
        """Begin a new episode and return its first observation."""
        raise NotImplementedError

    def _advance(self, action: int) -> tuple[np.ndarray, float, bool]:
        """Apply a valid action; return ``(observation, reward, terminated)``."""
        raise NotImplementedError

    def _render_grid(self) -> np.ndarray:
        """A 2-D grid of palette indices picturing the current state."""
        raise NotImplementedError

    # -- gymnasium API ----------------------------------------------------------------------
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self._reseed(int(seed))
        obs = self._start_episode()
        self._guard_reset()
        return obs, {}

    def _final_info(self, reward: float) -> dict[str, Any]:
        """The ``info`` of an episode's last step (``{}``; a task with a right answer adds
        SB3's ``is_success``, which ``rollout/success_rate`` averages)."""
        del reward
        return {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        obs, reward, terminated = self._advance(self._guard_step(action))
        info = self._final_info(reward) if terminated else {}
        return self._guard_result(obs, reward, terminated, False, info)

    def render(self) -> np.ndarray | None:
        """An ``(H, W, 3)`` uint8 picture of the state when ``render_mode="rgb_array"``."""
        if self.render_mode is None:
            gym.logger.warn(
                f"{type(self).__name__}.render() called without a render_mode; pass "
                'render_mode="rgb_array" at construction.'
            )
            return None
        return grid_to_rgb(self._render_grid(), cell=self._render_cell)
