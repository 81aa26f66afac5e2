"""A generic ``dm_env.Environment`` → ``gymnasium.Env`` converter.

The mapping is the one of shimmy's ``dm_env_step2gym_step``:

* specs → spaces: ``DiscreteArray`` → ``Discrete``, ``BoundedArray`` → ``Box`` with its bounds,
  ``Array`` → ``Box`` (±inf for floats, the dtype's range for ints, 0/1 for bools), a mapping of
  specs → ``Dict``, a tuple/list of specs → ``Tuple``; with ``flatten=True`` all leaves are
  concatenated into one float32 ``Box`` (mapping keys in sorted order, recursively);
* ``terminated = last and discount == 0``, ``truncated = last and discount > 0``;
* a ``None`` reward becomes ``0.0`` and rewards are Python floats;
* step infos carry ``"discount"`` (the dm_env discount, a float) and ``"step_type"``.

dm_env has no standard seeding API, so ``reset(seed=s)`` calls the optional ``reseed(env, s)``
hook. The hook may reseed the env in place and return ``None``, or return a replacement
environment (for example one built with ``seed=s``) that must have the same specs. Without a
hook a seed only seeds ``self.np_random`` and a warning says the dm_env was not reseeded.

dm_env is imported lazily, so importing :mod:`r2i_agent.wrappers` does not require it.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Mapping, Sequence
from typing import TYPE_CHECKING, Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

if TYPE_CHECKING:
    import dm_env as dm_env_lib

ReseedHook = Callable[[Any, int], Any]
"""``reseed(env, seed) -> None | replacement_env``."""


def _dm_env() -> Any:
    try:
        import dm_env as dm_env_lib
    except ImportError as err:  # pragma: no cover - depends on the installed extras
        raise ImportError(
            "DmEnvToGymnasium needs the `dm-env` package: `pip install dm-env` "
            "(it comes with bsuite and dm-control)."
        ) from err
    return dm_env_lib


def spec_to_space(spec: Any) -> spaces.Space:
    """Convert a dm_env spec (or a nested mapping / sequence of specs) to a gymnasium space."""
    specs = _dm_env().specs
    if isinstance(spec, Mapping):
        return spaces.Dict({key: spec_to_space(value) for key, value in spec.items()})
    if isinstance(spec, Sequence) and not isinstance(spec, str | bytes):
        return spaces.Tuple(tuple(spec_to_space(value) for value in spec))
    if isinstance(spec, specs.DiscreteArray):
        return spaces.Discrete(int(spec.num_values))
    dtype = np.dtype(spec.dtype)
    if isinstance(spec, specs.BoundedArray):
        low = np.broadcast_to(spec.minimum, spec.shape).astype(dtype)
        high = np.broadcast_to(spec.maximum, spec.shape).astype(dtype)
        return spaces.Box(low, high, spec.shape, dtype)
    if isinstance(spec, specs.Array):
        if np.issubdtype(dtype, np.floating):
            return spaces.Box(-np.inf, np.inf, spec.shape, dtype)
        if np.issubdtype(dtype, np.integer):
            info = np.iinfo(dtype)
            return spaces.Box(info.min, info.max, spec.shape, dtype)
        if dtype == np.bool_:
            return spaces.Box(False, True, spec.shape, dtype)
        raise TypeError(f"Cannot convert dm_env spec {spec!r}: unsupported dtype {dtype}.")
    raise TypeError(
        f"Cannot convert {spec!r} to a gymnasium space: expected a dm_env specs.Array, "
        "BoundedArray or DiscreteArray, or a mapping / sequence of them."
    )


def _leaves(space: spaces.Space, value: Any = None) -> list[tuple[spaces.Space, Any]]:
    """The (leaf space, leaf value) pairs in flattening order: sorted keys, sequences in order."""
    if isinstance(space, spaces.Dict):
        return [
            pair
            for key in sorted(space.spaces)
            for pair in _leaves(space[key], None if value is None else value[key])
        ]
    if isinstance(space, spaces.Tuple):
        return [
            pair
            for i, sub in enumerate(space.spaces)
            for pair in _leaves(sub, None if value is None else value[i])
        ]
    return [(space, value)]


def _leaf_bounds(space: spaces.Space) -> tuple[np.ndarray, np.ndarray]:
    if isinstance(space, spaces.Discrete):
        return (
            np.array([space.start], dtype=np.float64),
            np.array([space.start + space.n - 1], dtype=np.float64),
        )
    assert isinstance(space, spaces.Box)
    return space.low.reshape(-1).astype(np.float64), space.high.reshape(-1).astype(np.float64)


def flat_space(space: spaces.Space) -> spaces.Box:
    """The float32 ``Box`` holding every leaf of ``space`` concatenated (see :func:`_leaves`)."""
    bounds = [_leaf_bounds(leaf) for leaf, _ in _leaves(space)]
    low = np.concatenate([lo for lo, _ in bounds]).astype(np.float32)
    high = np.concatenate([hi for _, hi in bounds]).astype(np.float32)
    return spaces.Box(low, high, low.shape, np.float32)


def _to_space_value(space: spaces.Space, value: Any) -> Any:
    """Copy a dm_env value into the form ``space.contains`` expects."""
    if isinstance(space, spaces.Dict):
        return {key: _to_space_value(sub, value[key]) for key, sub in space.spaces.items()}
    if isinstance(space, spaces.Tuple):
        return tuple(_to_space_value(sub, value[i]) for i, sub in enumerate(space.spaces))
    if isinstance(space, spaces.Discrete):
        return np.int64(np.asarray(value).item())
    assert isinstance(space, spaces.Box)
    return np.array(value, dtype=space.dtype).reshape(space.shape)


def _to_dm_action(spec: Any, space: spaces.Space, action: Any) -> Any:
    if isinstance(space, spaces.Dict):
        return {key: _to_dm_action(spec[key], space[key], action[key]) for key in space.spaces}
    if isinstance(space, spaces.Tuple):
        return tuple(_to_dm_action(spec[i], sub, action[i]) for i, sub in enumerate(space.spaces))
    return np.asarray(action, dtype=spec.dtype).reshape(spec.shape)


def _scalar(value: Any, name: str) -> float:
    arr = np.asarray(value, dtype=np.float64)
    if arr.size != 1:
        raise ValueError(f"DmEnvToGymnasium needs a scalar {name}, got shape {arr.shape}.")
    return float(arr.reshape(()))


class DmEnvToGymnasium(gym.Env):
    """Present a ``dm_env.Environment`` as a ``gymnasium.Env``.

    :param dm_env_instance: the dm_env environment (bsuite, dm_control, Memory Maze, ...).
    :param render_mode: ``None`` or ``"rgb_array"``; the latter needs ``render_fn``.
    :param flatten: concatenate every observation leaf into one float32 ``Box`` (sorted keys).
    :param reseed: ``reseed(env, seed)`` hook called by ``reset(seed=seed)``; it may return a
        replacement environment with the same specs.
    :param render_fn: ``render_fn(env) -> (H, W, 3) uint8`` used by :meth:`render`.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        dm_env_instance: dm_env_lib.Environment,
        render_mode: str | None = None,
        *,
        flatten: bool = False,
        reseed: ReseedHook | None = None,
        render_fn: Callable[[Any], np.ndarray] | None = None,
    ) -> None:
        dm_env_lib = _dm_env()
        if not isinstance(dm_env_instance, dm_env_lib.Environment):
            raise TypeError(
                f"DmEnvToGymnasium wraps a dm_env.Environment, got {type(dm_env_instance)!r}."
            )
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', got {render_mode!r}.")
        if render_mode is not None and render_fn is None:
            raise ValueError(
                'render_mode="rgb_array" needs render_fn(env) -> uint8 image: dm_env has no '
                "standard render call."
            )
        self._env = dm_env_instance
        self.render_mode = render_mode
        self._flatten = flatten
        self._reseed = reseed
        self._render_fn = render_fn
        self._obs_spec = dm_env_instance.observation_spec()
        self._action_spec = dm_env_instance.action_spec()
        self._structured_space = spec_to_space(self._obs_spec)
        self.observation_space = (
            flat_space(self._structured_space) if flatten else self._structured_space
        )
        self.action_space = spec_to_space(self._action_spec)
        self._needs_reset = True
        self._warned_seed = False

    @property
    def dm_env(self) -> dm_env_lib.Environment:
        """The wrapped dm_env environment."""
        return self._env

    def _convert_obs(self, observation: Any) -> Any:
        if not self._flatten:
            return _to_space_value(self._structured_space, observation)
        parts = [
            np.asarray(value, dtype=np.float32).reshape(-1)
            for _, value in _leaves(self._structured_space, observation)
        ]
        return np.concatenate(parts)

    def _apply_seed(self, seed: int) -> None:
        if self._reseed is None:
            if not self._warned_seed:
                warnings.warn(
                    "DmEnvToGymnasium.reset(seed=...) without a reseed hook only seeds "
                    "np_random: dm_env has no standard seeding, so the wrapped env was not "
                    "reseeded. Pass reseed=(env, seed) -> None | new_env.",
                    UserWarning,
                    stacklevel=3,
                )
                self._warned_seed = True
            return
        replacement = self._reseed(self._env, seed)
        if replacement is None:
            return
        if (
            replacement.observation_spec() != self._obs_spec
            or replacement.action_spec() != self._action_spec
        ):
            raise ValueError("The env returned by reseed() has different specs.")
        self._env = replacement

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Any, dict[str, Any]]:
        super().reset(seed=seed)
        if seed is not None:
            self._apply_seed(int(seed))
        timestep = self._env.reset()
        if not timestep.first():
            raise RuntimeError(f"dm_env reset() returned step type {timestep.step_type}.")
        self._needs_reset = False
        return self._convert_obs(timestep.observation), {}

    def step(self, action: Any) -> tuple[Any, float, bool, bool, dict[str, Any]]:
        if self._needs_reset:
            raise RuntimeError(
                "DmEnvToGymnasium.step() called before reset() or after the episode ended."
            )
        if not self.action_space.contains(_to_space_value(self.action_space, action)):
            raise ValueError(f"Action {action!r} is outside {self.action_space}.")
        timestep = self._env.step(_to_dm_action(self._action_spec, self.action_space, action))
        if timestep.first():
            raise RuntimeError("The dm_env started a new episode inside step().")
        reward = 0.0 if timestep.reward is None else _scalar(timestep.reward, "reward")
        discount = 1.0 if timestep.discount is None else _scalar(timestep.discount, "discount")
        last = bool(timestep.last())
        terminated = last and discount == 0.0
        truncated = last and discount > 0.0
        self._needs_reset = last
        info = {"discount": discount, "step_type": timestep.step_type}
        return self._convert_obs(timestep.observation), reward, terminated, truncated, info

    def render(self) -> np.ndarray | None:
        if self.render_mode is None or self._render_fn is None:
            gym.logger.warn("DmEnvToGymnasium.render() called without render_mode='rgb_array'.")
            return None
        return np.asarray(self._render_fn(self._env), dtype=np.uint8)

    def close(self) -> None:
        self._env.close()
