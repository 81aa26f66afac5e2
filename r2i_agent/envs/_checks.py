"""The one reset-order guard and action check that every bundled env shares.

Every env ``r2i_agent.envs`` bundles (the POPGym family, the BSuite ports, Memory Maze, the
DMC and Atari ids through :class:`EdgeGuardWrapper`) behaves alike at its edges:

* ``step()`` before the first ``reset()``, or after a step that returned ``terminated`` or
  ``truncated``, raises :class:`ResetNeededError` (a ``RuntimeError``, and also a
  ``gymnasium.error.ResetNeeded``) with one message::

      r2i/MineSweeper-Easy-v0 (MineSweeper): step() called after the episode ended
      (terminated); call reset() first.

  ``before the first reset()`` and ``(truncated)`` replace the middle part as it applies. The
  ids are registered with ``order_enforce=False``, so ``gymnasium.make(id)`` raises this same
  error (not gymnasium's ``OrderEnforcing`` one) before the first reset. A ``TimeLimit`` that
  ``gymnasium.make(id, max_episode_steps=n)`` adds truncates *outside* the env: the env never
  sees that truncation, so stepping on past it continues the episode, as a ``TimeLimit`` does
  with any gymnasium env. Only the env's own ends (its built-in episode lengths) are guarded.
* every action is checked against the action space by :func:`check_action`, and anything
  else raises :class:`InvalidActionError` (a ``ValueError``) with one message::

      Invalid action 1.5 for r2i/LabyrinthEscape-Easy-v0 (LabyrinthEscape): not a scalar
      integer (got float). The action space is Discrete(4).

  ``Discrete`` takes a Python ``int``, a numpy integer scalar or a 0-d integer array, inside
  the space. Floats are refused even when integral (``1.0``, ``np.float32(2)``), as are
  ``bool``, ``None``, strings and arrays of any other shape: no value is ever truncated or
  coerced. ``MultiDiscrete`` takes an integer array (or a list/tuple of ints) of exactly the
  space's shape, inside ``nvec``. ``Box`` takes a real array of exactly the space's shape,
  finite and inside ``[low, high]`` (never clipped); it is cast to the space's dtype.

The PettingZoo ``TwoAgentMemory`` uses :func:`check_action` per agent and raises
:class:`ResetNeededError` when stepped with no live agents.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import ResetNeeded

__all__ = [
    "EdgeGuard",
    "EdgeGuardWrapper",
    "InvalidActionError",
    "ResetNeededError",
    "check_action",
    "env_label",
    "reset_needed_message",
]

NEVER_RESET = "before the first reset()"
TERMINATED = "after the episode ended (terminated)"
TRUNCATED = "after the episode ended (truncated)"
RUNNING = "running"
_REPR_LIMIT = 80


class ResetNeededError(RuntimeError, ResetNeeded):
    """``step()`` before the first ``reset()`` or after the episode ended."""


class InvalidActionError(ValueError):
    """An action that is not an element of the env's action space."""


def env_label(env: Any) -> str:
    """``"<registered id> (<class>)"`` for an env made by ``gymnasium.make``, else the class."""
    base = env.unwrapped if isinstance(env, gym.Wrapper) else env
    name = type(base).__name__
    spec = getattr(base, "spec", None)
    env_id = getattr(spec, "id", None)
    return f"{env_id} ({name})" if env_id else name


def reset_needed_message(label: str, phase: str) -> str:
    """The shared ``ResetNeededError`` message for an env in ``phase`` (see the module doc)."""
    return f"{label}: step() called {phase}; call reset() first."


def _short_repr(value: Any) -> str:
    text = repr(value)
    return text if len(text) <= _REPR_LIMIT else text[: _REPR_LIMIT - 3] + "..."


def _kind(value: Any, arr: np.ndarray | None = None) -> str:
    """What ``value`` is, for a message: ``float``, ``float64 array of shape (2,)``, ``list of
    <U1``; ``arr`` is ``np.asarray(value)`` when it was built."""
    if isinstance(value, np.ndarray):
        return f"{value.dtype} array of shape {value.shape}"
    if arr is not None and isinstance(value, list | tuple):
        return f"{type(value).__name__} of {arr.dtype}"
    return type(value).__name__


def _invalid(action: Any, label: str, space: spaces.Space, reason: str) -> InvalidActionError:
    return InvalidActionError(
        f"Invalid action {_short_repr(action)} for {label}: {reason}. The action space is {space}."
    )


def _as_array(action: Any, label: str, space: spaces.Space) -> np.ndarray:
    """``np.asarray(action)``, refusing ``None`` and anything numpy cannot make an array of."""
    if action is None:
        raise _invalid(action, label, space, "None is not an action")
    try:
        return np.asarray(action)
    except (ValueError, TypeError) as err:  # ragged lists and the like
        raise _invalid(action, label, space, f"not an array ({err})") from None


def _is_int_dtype(dtype: np.dtype) -> bool:
    return np.issubdtype(dtype, np.integer) and dtype != np.bool_


def _check_discrete(space: spaces.Discrete, action: Any, label: str) -> int:
    if isinstance(action, bool | np.bool_):
        raise _invalid(action, label, space, f"not a scalar integer (got {_kind(action)})")
    if isinstance(action, int):  # any size: no numpy overflow for huge Python ints
        value = action
    else:
        arr = _as_array(action, label, space)
        if arr.shape != () or not _is_int_dtype(arr.dtype):
            raise _invalid(action, label, space, f"not a scalar integer (got {_kind(action)})")
        value = int(arr)
    start, n = int(space.start), int(space.n)
    if not start <= value < start + n:
        raise _invalid(action, label, space, f"{value} is outside [{start}, {start + n - 1}]")
    return value


def _check_multi_discrete(space: spaces.MultiDiscrete, action: Any, label: str) -> np.ndarray:
    arr = _as_array(action, label, space)
    if not _is_int_dtype(arr.dtype):
        raise _invalid(action, label, space, f"not an integer array (got {_kind(action, arr)})")
    if arr.shape != space.shape:
        raise _invalid(action, label, space, f"expected shape {space.shape}, got {arr.shape}")
    offset = arr.astype(np.int64) - space.start
    if np.any(offset < 0) or np.any(offset >= space.nvec):
        raise _invalid(action, label, space, "an entry is outside its range [start, start+nvec)")
    return arr.astype(space.dtype)


def _check_box(space: spaces.Box, action: Any, label: str) -> np.ndarray:
    arr = _as_array(action, label, space)
    if arr.dtype == np.bool_ or not (
        np.issubdtype(arr.dtype, np.integer) or np.issubdtype(arr.dtype, np.floating)
    ):
        reason = f"not a real-valued array (got {_kind(action, arr)})"
        raise _invalid(action, label, space, reason)
    if arr.shape != space.shape:
        raise _invalid(action, label, space, f"expected shape {space.shape}, got {arr.shape}")
    values = arr.astype(np.float64)
    if not np.all(np.isfinite(values)):
        raise _invalid(action, label, space, "not finite (NaN or infinity)")
    if np.any(values < space.low) or np.any(values > space.high):
        raise _invalid(action, label, space, "outside [low, high] (actions are not clipped)")
    return arr.astype(space.dtype)


def check_action(space: spaces.Space, action: Any, label: str) -> Any:
    """``action`` as an element of ``space``, or raise :class:`InvalidActionError`.

    Returns a Python ``int`` for ``Discrete`` and an array of the space's dtype for
    ``MultiDiscrete`` and ``Box`` (rules in the module docstring). Other spaces fall
    back to ``space.contains``. ``label`` names the env in the message (:func:`env_label`).
    """
    if isinstance(space, spaces.Discrete):
        return _check_discrete(space, action, label)
    if isinstance(space, spaces.MultiDiscrete):
        return _check_multi_discrete(space, action, label)
    if isinstance(space, spaces.Box):
        return _check_box(space, action, label)
    try:
        inside = space.contains(action)
    except Exception:  # noqa: BLE001 - any failure of contains means "not an element"
        inside = False
    if not inside:
        raise _invalid(action, label, space, "not an element of the space")
    return action


class EdgeGuard:
    """Mixin for a bundled ``gymnasium.Env``: reset-order bookkeeping and the action check.

    Call :meth:`_guard_reset` at the end of ``reset``, start ``step`` with
    ``action = self._guard_step(action)`` (raises before any state changes) and return
    ``self._guard_result(...)``, which records a ``terminated``/``truncated`` end.
    """

    _guard_phase: str = NEVER_RESET

    def _guard_reset(self) -> None:
        """A new episode has begun: ``step`` is allowed again."""
        self._guard_phase = RUNNING

    def _guard_step(self, action: Any) -> Any:
        """Raise unless an episode is running; return ``action`` checked by :func:`check_action`."""
        if self._guard_phase != RUNNING:
            raise ResetNeededError(reset_needed_message(env_label(self), self._guard_phase))
        return check_action(self.action_space, action, env_label(self))  # type: ignore[attr-defined]

    def _guard_result(
        self, obs: Any, reward: Any, terminated: Any, truncated: Any, info: dict[str, Any]
    ) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """The step result with a ``float`` reward and ``bool`` flags; records an episode end."""
        terminated, truncated = bool(terminated), bool(truncated)
        if terminated:
            self._guard_phase = TERMINATED
        elif truncated:
            self._guard_phase = TRUNCATED
        return obs, float(reward), terminated, truncated, info


class EdgeGuardWrapper(EdgeGuard, gym.Wrapper):
    """The same guard around an env whose ``step`` is not ours (DMC via shimmy, Atari via ALE).

    The checked action (``int`` / array of the space's dtype) is what the inner env receives.
    """

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        """Reset the inner env and allow ``step`` again."""
        result = self.env.reset(seed=seed, options=options)
        self._guard_reset()
        return result

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        """Refuse a step out of order or an invalid action; otherwise step the inner env."""
        return self._guard_result(*self.env.step(self._guard_step(action)))
