"""Partially observed CartPole variants: only positions, only velocities, or noisy positions.

All three subclass gymnasium's ``CartPoleEnv`` (as popgym 1.0.7 does), so the physics, the
initial-state draw ``np_random.uniform(-0.05, 0.05, 4)`` and the fall condition are gymnasium's
own. gymnasium's renderer needs pygame, so ``render()`` draws the scene with numpy instead.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np
from gymnasium.envs.classic_control.cartpole import CartPoleEnv
from gymnasium.spaces import Box

from r2i_agent.envs._checks import EdgeGuard

# Full CartPole state: [x, x_dot, theta, theta_dot].
_POSITIONS = (0, 2)
_VELOCITIES = (1, 3)


class _PartialCartPole(EdgeGuard, CartPoleEnv):
    """CartPole that shows two of the four state entries and pays ``1/L`` per step.

    Subclasses choose the entries (``_kept``) and may transform them (``_observe``). ``L`` is
    ``max_episode_length``: the episode is truncated after ``L`` steps and terminated when the pole
    falls or the cart leaves the track. Stepping before ``reset`` or past either end raises the
    shared ``ResetNeededError`` (popgym steps on past a fall and pays -1, its ``reward_transform``
    of gymnasium's zero reward there; ours never reaches that -1), and actions go through the
    shared check (gymnasium's own ``assert`` never sees an invalid one).
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 50}
    _kept: ClassVar[tuple[int, int]] = _POSITIONS

    def __init__(self, max_episode_length: int = 200, render_mode: str | None = None) -> None:
        if max_episode_length < 1:
            raise ValueError(f"max_episode_length must be positive, got {max_episode_length}.")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"Unsupported render_mode {render_mode!r}.")
        super().__init__(render_mode=render_mode)
        self.max_episode_length = int(max_episode_length)
        self.max_episode_steps = self.max_episode_length  # the longest an episode runs
        self.state_space = self.observation_space
        full_high = self.observation_space.high
        high = full_high[list(self._kept)]
        self.observation_space = Box(low=-high, high=high, dtype=np.float32)
        self._steps = 0

    def _observe(self, full_obs: np.ndarray) -> np.ndarray:
        """The observation shown for a full float32 state vector."""
        return full_obs[list(self._kept)]

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Draw the initial state (gymnasium's CartPole reset) and observe it."""
        self._steps = 0
        full_obs, info = super().reset(seed=seed, options=options)
        self._guard_reset()
        return self._observe(full_obs), dict(info)

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Push the cart left (0) or right (1)."""
        full_obs, reward, terminated, _, info = super().step(self._guard_step(action))
        self._steps += 1
        truncated = self._steps >= self.max_episode_length
        reward = -1.0 if math.isclose(reward, 0.0) else 1.0 / self.max_episode_length
        obs = self._observe(full_obs)
        return self._guard_result(obs, reward, terminated, truncated, dict(info))

    def render(self) -> np.ndarray | None:
        """A 160x240 RGB picture of the track, the cart and the pole."""
        if self.render_mode != "rgb_array" or self.state is None:
            return None
        height, width = 160, 240
        scale = width / (2 * self.x_threshold)
        image = np.full((height, width, 3), 255, dtype=np.uint8)
        track_y = 120
        image[track_y, :] = 0
        cart_x = float(self.state[0]) * scale + width / 2
        left, right = int(round(cart_x - 12)), int(round(cart_x + 12))
        image[track_y - 12 : track_y, max(left, 0) : max(min(right, width), 0)] = 0
        rows, cols = np.mgrid[0:height, 0:width]
        pivot_y, pivot_x = track_y - 9.0, cart_x
        theta = float(self.state[2])
        tip_y = pivot_y - 2 * self.length * scale * math.cos(theta)
        tip_x = pivot_x + 2 * self.length * scale * math.sin(theta)
        seg_y, seg_x = tip_y - pivot_y, tip_x - pivot_x
        along = ((rows - pivot_y) * seg_y + (cols - pivot_x) * seg_x) / (seg_y**2 + seg_x**2)
        along = np.clip(along, 0.0, 1.0)
        dist = np.hypot(rows - (pivot_y + along * seg_y), cols - (pivot_x + along * seg_x))
        image[dist <= 2.5] = (202, 152, 101)
        return image


class PositionOnlyCartPole(_PartialCartPole):
    """CartPole observing only the cart position and pole angle.

    The observation is ``Box([-4.8, -0.419], [4.8, 0.419], (2,), float32)`` = ``[x, theta]``,
    actions ``Discrete(2)``. Each step pays ``1/L`` (``L = max_episode_length``, 200/400/600), so
    returns lie in ``[0, 1]``; a fall terminates and step ``L`` truncates. Parity with popgym
    1.0.7 is draw-for-draw (same initial state per seed, identical steps).
    """

    _kept = _POSITIONS


class VelocityOnlyCartPole(_PartialCartPole):
    """CartPole observing only the cart velocity and pole angular velocity.

    The observation is ``Box(-inf, inf, (2,), float32)`` = ``[x_dot, theta_dot]``, actions
    ``Discrete(2)``. Each step pays ``1/L`` (``L = max_episode_length``, 200/400/600); a fall
    terminates and step ``L`` truncates. Parity with popgym 1.0.7 is draw-for-draw from the first
    step on; popgym's reset wrongly returns ``[x, theta]``, ours returns the velocities.
    """

    _kept = _VELOCITIES


class NoisyPositionOnlyCartPole(PositionOnlyCartPole):
    """PositionOnlyCartPole whose observations carry Gaussian noise.

    The observation ``[x, theta] + N(0, noise_sigma)`` (noise drawn from ``np_random`` as float32,
    also at reset) is clipped to the same ``Box`` as PositionOnlyCartPole; actions
    ``Discrete(2)``. Each step pays ``1/L`` with ``L = max_episode_length`` (200 at every popgym
    level; sigma is 0.1/0.2/0.3). Parity with popgym 1.0.7 is draw-for-draw, noise included.
    """

    def __init__(
        self,
        noise_sigma: float = 0.1,
        max_episode_length: int = 200,
        render_mode: str | None = None,
    ) -> None:
        if noise_sigma < 0:
            raise ValueError(f"noise_sigma must be non-negative, got {noise_sigma}.")
        super().__init__(max_episode_length=max_episode_length, render_mode=render_mode)
        self.noise_sigma = float(noise_sigma)
        self._sigma = np.full(self.observation_space.shape, self.noise_sigma)

    def _observe(self, full_obs: np.ndarray) -> np.ndarray:
        noise = self.np_random.normal(0.0, self._sigma).astype(np.float32)
        noisy = super()._observe(full_obs) + noise
        return np.clip(noisy, self.observation_space.low, self.observation_space.high)
