"""Data checks at the two doors into the agent: replay (what the env returns) and ``predict``
(what a caller passes). Issue 20, items 2 and 3.

One bad value must never silently disable learning: a NaN stored in replay poisons every batch
that samples it, so each world-model update is then skipped as non-finite (``guarded_update``).
So observations and rewards are checked as they enter replay and as ``predict`` reads them, and
anything outside the observation space, or non-finite, is a ``ValueError`` that names where it
came from (the env index and the env step, or ``predict``), the entry, the value and the
space. This is SB3's ``VecCheckNan`` policy (raise, do not repair) applied by default.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
from gymnasium import spaces

__all__ = [
    "carry_from_state",
    "check_finite_tree",
    "check_observations",
    "check_rewards",
    "episode_starts",
    "observation_problem",
]

_ADVICE = (
    "R2I stops rather than store it, since one such value in replay would spoil every batch "
    "that samples it. Fix the env, or clip or replace the values in a gymnasium wrapper."
)


def _show(value: np.ndarray) -> str:
    return np.array2string(np.asarray(value), threshold=12, edgeitems=3, precision=4)


def observation_problem(space: spaces.Space, value: np.ndarray) -> tuple[str, int] | None:
    """Why the batch ``value (n, *space.shape)`` holds something outside ``space``, with the
    index of the first offending row; ``None`` when every row is an observation of ``space``.

    Box: numeric, finite and inside ``[low, high]`` (where bounded); Discrete / MultiDiscrete:
    integral and in ``[0, n)``. Only the space kinds :mod:`r2i_agent.spaces` supports occur.
    """
    value = np.asarray(value)
    if value.dtype.kind not in "biuf":
        return f"is not numeric (dtype {value.dtype})", 0
    rows = value.reshape(len(value), -1) if value.ndim else value.reshape(1, 1)
    if rows.dtype.kind == "f":
        bad = ~np.isfinite(rows).all(axis=1)
        if bad.any():
            return "is not finite", int(np.argmax(bad))
    if isinstance(space, spaces.Box):
        if rows.dtype == np.uint8 and space.dtype == np.uint8:
            low, high = np.asarray(space.low), np.asarray(space.high)
            if low.min() == 0 and high.max() == 255:
                return None  # every uint8 is inside
        low = np.asarray(space.low, np.float64).reshape(1, -1)
        high = np.asarray(space.high, np.float64).reshape(1, -1)
        outside = ((rows < low) | (rows > high)).any(axis=1)
        if outside.any():
            return "is outside the space's bounds", int(np.argmax(outside))
        return None
    if isinstance(space, spaces.Discrete | spaces.MultiDiscrete):
        if rows.dtype.kind == "f":
            fractional = (rows != np.round(rows)).any(axis=1)
            if fractional.any():
                return "is not a whole number", int(np.argmax(fractional))
        n = np.asarray(space.nvec if isinstance(space, spaces.MultiDiscrete) else space.n)
        outside = ((rows < 0) | (rows >= n.reshape(1, -1))).any(axis=1)
        if outside.any():
            return "is outside the space's range", int(np.argmax(outside))
    return None


def check_observations(
    space: spaces.Space, obs: Mapping[str, np.ndarray], where: str, row_name: str = "env"
) -> None:
    """Raise ``ValueError`` unless every row of every entry of ``obs`` is in ``space``.

    :param space: the observation space (a ``Dict`` for dict observations).
    :param obs: ``{key: (n, ...)}``, keyed as the core keys them (``"obs"`` for a non-dict
        space).
    :param where: who produced them, e.g. ``"vector step 12"`` or ``"predict"``.
    :param row_name: what a row is (``"env"``: the message names ``env i``); ``""``: not named.
    """
    for key, value in obs.items():
        sub = space.spaces[key] if isinstance(space, spaces.Dict) else space
        problem = observation_problem(sub, value)
        if problem is None:
            continue
        text, row = problem
        value = np.asarray(value)
        origin = f"{where}, {row_name} {row}" if row_name else where
        name = f"observation entry {key!r}" if isinstance(space, spaces.Dict) else "observation"
        raise ValueError(
            f"{origin}: the {name} {text}: {_show(value[row])} is not in {sub}. "
            + (_ADVICE if row_name == "env" else "Pass observations of the model's space.")
        )


def check_rewards(rewards: np.ndarray, where: str) -> None:
    """Raise ``ValueError`` naming the first env whose reward is not finite."""
    rewards = np.asarray(rewards, np.float64).reshape(-1)
    bad = ~np.isfinite(rewards)
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{where}, env {i}: the reward is not finite ({rewards[i]!r}). {_ADVICE}")


def check_finite_tree(groups: Mapping[str, Mapping[str, Any]], source: str) -> None:
    """Raise ``ValueError`` naming the first group and entry of ``{group: {name: tensor}}`` (a
    saved model's parameters) that holds a NaN or an infinity."""
    for group, entries in groups.items():
        for name, tensor in entries.items():
            array = np.asarray(tensor.cpu() if hasattr(tensor, "cpu") else tensor)
            if array.dtype.kind in "fc" and not np.isfinite(array).all():
                count = int(array.size - np.isfinite(array).sum())
                raise ValueError(
                    f"Cannot load {source}: {group}/{name} holds {count} non-finite value(s) "
                    "(NaN or inf). The file is corrupt, or was saved from a diverged model; "
                    "R2I refuses it rather than run on NaN weights."
                )


# ------------------------------------------------------------------- predict's recurrent state


def carry_from_state(
    state: Any, keys: tuple[str, ...], template: Mapping[str, np.ndarray], n: int
) -> dict[str, np.ndarray]:
    """``predict``'s ``state`` (the tuple it returned, one array per carry key) -> the policy
    carry for ``n`` observations, or a ``ValueError`` saying what to pass instead."""
    if not isinstance(state, tuple | list) or len(state) != len(keys):
        raise ValueError(
            f"state must be the tuple predict() returned, ({', '.join(keys)}); got "
            f"{type(state).__name__}"
            + (f" of length {len(state)}" if isinstance(state, tuple | list) else "")
            + ". Pass state=None to start from the initial state."
        )
    carry = {}
    for key, value in zip(keys, state):
        like = template[key]
        value = np.asarray(value)
        want = (n, *like.shape[1:])
        if value.shape != want:
            raise ValueError(
                f"state entry {key!r} has shape {value.shape}, expected {want} for {n} "
                "observation(s). Pass the state the previous predict() returned for the "
                "same number of envs, or state=None."
            )
        carry[key] = value.astype(like.dtype, copy=False)
    return carry


def episode_starts(episode_start: Any, n: int) -> np.ndarray:
    """``predict``'s ``episode_start`` (None, one flag, or one per observation) -> (n,) bool."""
    if episode_start is None:
        return np.zeros(n, bool)
    starts = np.asarray(episode_start).astype(bool).reshape(-1)
    if starts.size == 1:
        return np.full(n, bool(starts[0]))
    if starts.size != n:
        raise ValueError(f"episode_start has {starts.size} entries for {n} observation(s).")
    return starts
