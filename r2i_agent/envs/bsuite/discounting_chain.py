"""BSuite ``DiscountingChain`` as a ``gymnasium.Env``.

A port of ``bsuite/environments/discounting_chain.py`` (bsuite 0.3.6) with the same dynamics
and rewards. The ``(1, 2)`` observation is
flattened to ``(2,)``, step 100 is ``terminated=True`` (bsuite's discount 0), and stepping after
the end raises instead of auto-resetting.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from r2i_agent.envs.bsuite._base import BsuiteChainEnv

EPISODE_LEN = 100
REWARD_TIMESTEPS = (1, 3, 10, 30, 100)
"""Chain ``c`` pays its reward on step number ``REWARD_TIMESTEPS[c]``."""


class DiscountingChain(BsuiteChainEnv):
    """Pick one of five chains with the first action; chain ``c`` pays once, after a delay.

    * Observation (float32, ``(2,)``): ``[context, t / 100]``. ``context`` is -1 at reset and
      afterwards the chain picked at step 1 (0…4, not normalised); ``t / 100`` is the time
      *elapsed* (0.01 … 1.0 after steps 1 … 100).
    * Actions ``Discrete(5)``; only the first action of an episode matters.
    * Chain ``c`` pays on step ``REWARD_TIMESTEPS[c]`` (1, 3, 10, 30, 100): ``1.1`` for the bonus
      chain ``mapping_seed % 5``, ``1.0`` for the others. Every episode terminates at step 100.

    ``mapping_seed=None`` draws the bonus chain once, at construction, from fresh OS entropy
    (bsuite draws it from the global legacy ``np.random``, so the two differ); pass it for
    reproducible runs. The registered ``r2i/DiscountingChain-<delay>-v0`` ids pass the index of
    the chain with that delay. The dynamics use no randomness, so ``reset(seed=...)`` only seeds
    ``np_random``.
    """

    _render_cell = 4

    def __init__(self, mapping_seed: int | None = None, render_mode: str | None = None) -> None:
        super().__init__(render_mode=render_mode)
        self.max_episode_steps = EPISODE_LEN  # every episode: 100 steps
        n_chains = len(REWARD_TIMESTEPS)
        if mapping_seed is None:
            bonus = int(np.random.default_rng().integers(n_chains))
        elif isinstance(mapping_seed, bool) or not isinstance(mapping_seed, int | np.integer):
            raise ValueError(f"mapping_seed must be an integer or None, got {mapping_seed!r}.")
        else:
            bonus = int(mapping_seed) % n_chains
        self.bonus_chain = bonus
        self._rewards = np.ones(n_chains)
        self._rewards[bonus] += 0.1  # the same float64 sum as bsuite: 1.0 + 0.1
        self.observation_space = spaces.Box(-np.inf, np.inf, (2,), np.float32)
        self.action_space = spaces.Discrete(n_chains)
        self._t = 0
        self._context = -1

    @property
    def optimal_return(self) -> float:
        """The best episode return, 1.1 (bsuite's ``optimal_return``)."""
        return 1.1

    def _reseed(self, seed: int) -> None:
        """No task randomness to re-create."""

    def _observation(self) -> np.ndarray:
        return np.array([self._context, self._t / EPISODE_LEN], dtype=np.float32)

    def _start_episode(self) -> np.ndarray:
        self._t = 0
        self._context = -1
        return self._observation()

    def _advance(self, action: int) -> tuple[np.ndarray, float, bool]:
        if self._t == 0:
            self._context = action
        self._t += 1
        paid = self._t == REWARD_TIMESTEPS[self._context]
        reward = float(self._rewards[self._context]) if paid else 0.0
        return self._observation(), reward, self._t == EPISODE_LEN

    def _render_grid(self) -> np.ndarray:
        """One row per chain: payout step (yellow, bonus orange), the path taken (white/red)."""
        grid = np.zeros((len(REWARD_TIMESTEPS), EPISODE_LEN + 1), dtype=np.int64)
        for chain, step in enumerate(REWARD_TIMESTEPS):
            grid[chain, step] = 8 if chain == self.bonus_chain else 5
        if self._context < 0:
            grid[:, 0] = 2  # not chosen yet: every chain is open
        else:
            grid[self._context, : self._t] = 1
            grid[self._context, self._t] = 2
        return grid
