"""One-hot encoding of ``Discrete`` and ``MultiDiscrete`` observations.

:func:`one_hot_encode` and :func:`one_hot_size` are pure functions that the agent core reuses
on (batched) observations; :class:`OneHotObservation` applies them to a single env.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

SUPPORTED = "Discrete or MultiDiscrete"


def _unsupported(space: Any, what: str) -> TypeError:
    return TypeError(
        f"{what} supports {SUPPORTED} spaces only, got {space!r}. Box observations need no "
        "one-hot encoding (pass them through unwrapped); flatten Dict/Tuple spaces first."
    )


def one_hot_size(space: spaces.Space) -> int:
    """One-hot length: ``n`` for ``Discrete(n)``, ``sum(nvec)`` for ``MultiDiscrete``."""
    if isinstance(space, spaces.Discrete):
        return int(space.n)
    if isinstance(space, spaces.MultiDiscrete):
        return int(np.sum(space.nvec))
    raise _unsupported(space, "one_hot_size")


def one_hot_encode(space: spaces.Space, obs: Any, dtype: Any = np.float32) -> np.ndarray:
    """Encode ``obs`` from ``space`` as one-hot vectors of length :func:`one_hot_size`.

    Leading batch dimensions are kept: for ``Discrete`` an obs of shape ``B`` gives
    ``B + (n,)``; for ``MultiDiscrete(nvec)`` an obs of shape ``B + nvec.shape`` gives
    ``B + (sum(nvec),)``, the per-component one-hots concatenated in row-major (C) order of
    ``nvec``. Values are offset by the space's ``start``. Out-of-range values raise
    ``ValueError``.
    """
    if isinstance(space, spaces.Discrete):
        sizes = np.array([space.n], dtype=np.int64)
        starts = np.array([space.start], dtype=np.int64)
        comp_shape: tuple[int, ...] = ()
    elif isinstance(space, spaces.MultiDiscrete):
        sizes = np.asarray(space.nvec, dtype=np.int64).reshape(-1)
        starts = np.asarray(space.start, dtype=np.int64).reshape(-1)
        comp_shape = tuple(space.nvec.shape)
    else:
        raise _unsupported(space, "one_hot_encode")
    values = np.asarray(obs)
    if not np.issubdtype(values.dtype, np.integer):
        if not np.all(np.mod(values, 1) == 0):
            raise ValueError(f"one_hot_encode expects integer observations for {space}.")
        values = values.astype(np.int64)
    ndim = len(comp_shape)
    if values.ndim < ndim or values.shape[values.ndim - ndim :] != comp_shape:
        raise ValueError(
            f"Observation shape {values.shape} does not end with the component shape "
            f"{comp_shape} of {space}."
        )
    batch_shape = values.shape[: values.ndim - ndim]
    index = values.reshape(batch_shape + (sizes.size,)).astype(np.int64) - starts
    if np.any(index < 0) or np.any(index >= sizes):
        raise ValueError(f"Observation {values.tolist()} is outside {space}.")
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    out = np.zeros(batch_shape + (int(sizes.sum()),), dtype=dtype)
    np.put_along_axis(out, index + offsets, 1, axis=-1)
    return out


class OneHotObservation(gym.ObservationWrapper):
    """Replace a ``Discrete``/``MultiDiscrete`` observation with a one-hot float32 ``Box``.

    The new space is ``Box(0, 1, (one_hot_size(space),), float32)``. Other observation spaces
    raise ``TypeError``.
    """

    def __init__(self, env: gym.Env) -> None:
        space = env.observation_space
        if not isinstance(space, spaces.Discrete | spaces.MultiDiscrete):
            raise _unsupported(space, "OneHotObservation")
        super().__init__(env)
        self._source_space = space
        self.observation_space = spaces.Box(0.0, 1.0, (one_hot_size(space),), np.float32)

    def observation(self, observation: Any) -> np.ndarray:
        return one_hot_encode(self._source_space, observation)
