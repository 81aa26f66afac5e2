"""What the core needs to know about gymnasium spaces: observation keys and kinds, action kind.

Supported observations: ``Box`` vectors (any shape, flattened), ``Box`` uint8 images
(H, W, C) or (C, H, W), ``Discrete`` and ``MultiDiscrete`` (one-hot encoded), and ``Dict``
of those. Supported actions: ``Discrete``, ``MultiDiscrete`` (flattened to one Discrete)
and bounded ``Box``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from gymnasium import spaces

SUPPORTED_OBS = "Box (vector or uint8 image), Discrete, MultiDiscrete, or a Dict of these"
SUPPORTED_ACT = "Discrete, MultiDiscrete or a bounded Box"


@dataclass(frozen=True)
class ObsKey:
    """One observation entry: ``kind`` decides its encoder and decoder loss."""

    name: str
    kind: Literal["vector", "onehot", "image"]
    shape: tuple[int, ...]  # as stored in replay
    dtype: str
    nvec: tuple[int, ...] = ()  # classes per entry, for "onehot"
    channels_first: bool = False  # image stored (C, H, W), e.g. after VecTransposeImage

    @property
    def size(self) -> int:
        """Width of the encoder input (vectors and one-hot)."""
        if self.kind == "onehot":
            return int(sum(self.nvec))
        return int(np.prod(self.shape))

    @property
    def image_hwc(self) -> tuple[int, int, int]:
        if self.channels_first:
            c, h, w = self.shape
            return h, w, c
        h, w, c = self.shape
        return h, w, c


@dataclass(frozen=True)
class ObsSpec:
    keys: tuple[ObsKey, ...]
    is_dict: bool

    @property
    def vector_keys(self) -> tuple[ObsKey, ...]:
        return tuple(k for k in self.keys if k.kind != "image")

    @property
    def image_keys(self) -> tuple[ObsKey, ...]:
        return tuple(k for k in self.keys if k.kind == "image")


@dataclass(frozen=True)
class ActionSpec:
    kind: Literal["discrete", "continuous"]
    size: int  # number of discrete actions, or Box dimension
    nvec: tuple[int, ...] = ()  # MultiDiscrete sizes (flattened row-major)
    low: tuple[float, ...] = ()
    high: tuple[float, ...] = ()
    shape: tuple[int, ...] = ()  # the env's Box shape

    @property
    def discrete(self) -> bool:
        return self.kind == "discrete"


def _is_image(space: spaces.Box) -> tuple[bool, bool]:
    if space.dtype != np.uint8 or len(space.shape) != 3:
        return False, False
    if space.shape[-1] in (1, 3, 4):
        return True, False
    if space.shape[0] in (1, 3, 4):
        return True, True
    return False, False


def _require_zero_start(space: spaces.MultiDiscrete, what: str) -> None:
    start = getattr(space, "start", None)
    if start is not None and np.any(np.asarray(start) != 0):
        raise ValueError(
            f"{what}: MultiDiscrete spaces must start at 0 (got start={start!r}); shift the "
            "values with an observation/action wrapper."
        )


def _obs_key(name: str, space: spaces.Space) -> ObsKey:
    if isinstance(space, spaces.Discrete):
        if space.start != 0:
            raise ValueError(f"Observation {name!r}: Discrete spaces must start at 0.")
        return ObsKey(name, "onehot", (), "int64", (int(space.n),))
    if isinstance(space, spaces.MultiDiscrete):
        _require_zero_start(space, f"Observation {name!r}")
        nvec = tuple(int(n) for n in np.asarray(space.nvec).reshape(-1))
        return ObsKey(name, "onehot", tuple(space.shape), "int64", nvec)
    if isinstance(space, spaces.Box):
        image, channels_first = _is_image(space)
        if image:
            key = ObsKey(name, "image", tuple(space.shape), "uint8", (), channels_first)
            h, w, _ = key.image_hwc
            if h % 16 or w % 16:
                raise ValueError(
                    f"Image observation {name!r} has shape {space.shape}; the CNN needs height "
                    "and width divisible by 16 (use 64x64 frames, e.g. gymnasium's "
                    "ResizeObservation)."
                )
            return key
        return ObsKey(name, "vector", tuple(space.shape), "float32")
    raise TypeError(
        f"Unsupported observation space {space!r} for {name!r}. R2I supports {SUPPORTED_OBS}."
    )


def obs_spec(space: spaces.Space) -> ObsSpec:
    """Describe an observation space, or raise ``TypeError`` naming what is supported."""
    if isinstance(space, spaces.Dict):
        return ObsSpec(tuple(_obs_key(k, s) for k, s in space.spaces.items()), True)
    if isinstance(space, spaces.Tuple):
        raise TypeError(
            f"Unsupported observation space {space!r}: Tuple spaces are not supported; use the "
            f"equivalent MultiDiscrete or a Dict. R2I supports {SUPPORTED_OBS}."
        )
    return ObsSpec((_obs_key("obs", space),), False)


def action_spec(space: spaces.Space) -> ActionSpec:
    """Describe an action space, or raise ``TypeError`` naming what is supported."""
    if isinstance(space, spaces.Discrete):
        if space.start != 0:
            raise ValueError("Discrete action spaces must start at 0.")
        return ActionSpec("discrete", int(space.n))
    if isinstance(space, spaces.MultiDiscrete):
        _require_zero_start(space, "MultiDiscrete action space")
        nvec = tuple(int(n) for n in np.asarray(space.nvec).reshape(-1))
        return ActionSpec("discrete", int(np.prod(nvec)), nvec=nvec, shape=tuple(space.shape))
    if isinstance(space, spaces.Box):
        if not (np.all(np.isfinite(space.low)) and np.all(np.isfinite(space.high))):
            raise TypeError(
                f"Unsupported action space {space!r}: Box actions must be bounded "
                "(finite low and high)."
            )
        low = tuple(float(x) for x in np.asarray(space.low, np.float64).reshape(-1))
        high = tuple(float(x) for x in np.asarray(space.high, np.float64).reshape(-1))
        return ActionSpec("continuous", len(low), low=low, high=high, shape=tuple(space.shape))
    raise TypeError(f"Unsupported action space {space!r}. R2I supports {SUPPORTED_ACT}.")


def to_env_action(spec: ActionSpec, action: np.ndarray) -> np.ndarray:
    """Core action (index, or a vector in [-1, 1]) -> the env's action. Leading dim is the batch."""
    action = np.asarray(action)
    if spec.discrete:
        index = action.astype(np.int64)
        if spec.nvec:
            return np.stack(np.unravel_index(index, spec.nvec), -1).reshape(
                (*index.shape, *spec.shape)
            )
        return index
    low, high = np.asarray(spec.low), np.asarray(spec.high)
    scaled = low + (np.clip(action, -1.0, 1.0) + 1.0) * 0.5 * (high - low)
    return scaled.reshape((*action.shape[:-1], *spec.shape)).astype(np.float32)


def from_env_action(spec: ActionSpec, action: np.ndarray, batch: int) -> np.ndarray:
    """The env's action -> the core encoding stored in replay: int index or float in [-1, 1]."""
    action = np.asarray(action)
    if spec.discrete:
        if spec.nvec:
            multi = action.reshape(batch, len(spec.nvec)).astype(np.int64)
            return np.ravel_multi_index(tuple(multi.T), spec.nvec).astype(np.int64)
        return action.reshape(batch).astype(np.int64)
    low, high = np.asarray(spec.low), np.asarray(spec.high)
    flat = action.reshape(batch, spec.size).astype(np.float64)
    return (2.0 * (flat - low) / (high - low) - 1.0).astype(np.float32)
