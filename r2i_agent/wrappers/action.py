"""Flatten a ``MultiDiscrete`` action space into one ``Discrete`` space."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces


class FlattenMultiDiscreteAction(gym.ActionWrapper):
    """Expose ``MultiDiscrete(nvec)`` as ``Discrete(prod(nvec))``.

    The flat index is the row-major (C-order) index of the component tuple, exactly
    ``np.ravel_multi_index(a - start, nvec)`` for a 1-D ``nvec``; multi-dimensional ``nvec``
    is raveled in C order first. :meth:`action` maps a flat index to the ``MultiDiscrete``
    action (``start`` added back, the space's dtype and ``nvec`` shape); :meth:`reverse_action`
    maps back.
    """

    def __init__(self, env: gym.Env) -> None:
        space = env.action_space
        if not isinstance(space, spaces.MultiDiscrete):
            raise TypeError(
                "FlattenMultiDiscreteAction needs a MultiDiscrete action space, got "
                f"{space!r}. A Discrete space needs no flattening; Box and Dict spaces are "
                "not supported."
            )
        super().__init__(env)
        self._source_space = space
        self._dims = tuple(int(n) for n in np.asarray(space.nvec).reshape(-1))
        self._start = np.asarray(space.start, dtype=np.int64).reshape(-1)
        self.action_space = spaces.Discrete(int(np.prod(self._dims, dtype=np.int64)))

    def action(self, action: Any) -> np.ndarray:
        """Flat index in ``Discrete(prod(nvec))`` → the ``MultiDiscrete`` action."""
        index = np.asarray(action)
        if index.shape != () or not np.issubdtype(index.dtype, np.integer):
            raise ValueError(f"Expected a scalar integer action, got {action!r}.")
        if not self.action_space.contains(int(index)):
            raise ValueError(f"Action {int(index)} is outside {self.action_space}.")
        parts = np.array(np.unravel_index(int(index), self._dims), dtype=np.int64) + self._start
        return parts.reshape(self._source_space.shape).astype(self._source_space.dtype)

    def reverse_action(self, action: Any) -> int:
        """A ``MultiDiscrete`` action → its flat index."""
        parts = np.asarray(action, dtype=np.int64)
        if parts.shape != self._source_space.shape:
            raise ValueError(
                f"Expected an action of shape {self._source_space.shape}, got {parts.shape}."
            )
        if not self._source_space.contains(parts.astype(self._source_space.dtype)):
            raise ValueError(f"Action {parts.tolist()} is outside {self._source_space}.")
        return int(np.ravel_multi_index(tuple(parts.reshape(-1) - self._start), self._dims))
