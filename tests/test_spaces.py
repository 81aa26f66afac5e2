"""Tests for r2i_agent.spaces: observation/action specs, errors for unsupported spaces, and the
env <-> core action conversions (the official POPGym env wrapper: MultiDiscrete actions are
flattened to one Discrete of size prod(nvec); Box actions live in [-1, 1] in the core)."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium import spaces

from r2i_agent.spaces import (
    ActionSpec,
    ObsKey,
    action_spec,
    from_env_action,
    obs_spec,
    to_env_action,
)

# ------------------------------------------------------------------------- observations


def test_vector_box_obs() -> None:
    """Float Box of any shape: one "vector" key named "obs", flattened size."""
    spec = obs_spec(spaces.Box(-1.0, 1.0, (3, 4), np.float64))
    assert not spec.is_dict
    (key,) = spec.keys
    assert key == ObsKey("obs", "vector", (3, 4), "float32")
    assert key.size == 12
    assert spec.vector_keys == (key,) and spec.image_keys == ()
    # uint8 but not image-shaped: still a vector.
    assert obs_spec(spaces.Box(0, 255, (7,), np.uint8)).keys[0].kind == "vector"


@pytest.mark.parametrize(
    ("shape", "channels_first", "hwc"),
    [
        ((64, 64, 3), False, (64, 64, 3)),
        ((3, 64, 64), True, (64, 64, 3)),
        ((32, 48, 1), False, (32, 48, 1)),
    ],
)
def test_image_box_obs(shape: tuple, channels_first: bool, hwc: tuple) -> None:
    """uint8 (H, W, C) or (C, H, W) Box with C in {1, 3, 4}: an "image" key."""
    (key,) = obs_spec(spaces.Box(0, 255, shape, np.uint8)).keys
    assert key.kind == "image" and key.dtype == "uint8" and key.shape == shape
    assert key.channels_first is channels_first
    assert key.image_hwc == hwc


def test_image_size_must_divide_by_16() -> None:
    """The 4-stage stride-2 CNN needs H, W divisible by 16: a clear ValueError otherwise."""
    with pytest.raises(ValueError, match="divisible by 16"):
        obs_spec(spaces.Box(0, 255, (60, 60, 3), np.uint8))


def test_discrete_and_multidiscrete_obs_are_onehot() -> None:
    """Discrete(n) and MultiDiscrete(nvec) observations are one-hot encoded (issue 3 §3)."""
    (key,) = obs_spec(spaces.Discrete(5)).keys
    assert (key.kind, key.shape, key.nvec, key.size, key.dtype) == ("onehot", (), (5,), 5, "int64")
    (key,) = obs_spec(spaces.MultiDiscrete([[2, 3], [4, 5]])).keys
    assert key.kind == "onehot" and key.shape == (2, 2)
    assert key.nvec == (2, 3, 4, 5) and key.size == 14
    with pytest.raises(ValueError, match="start at 0"):
        obs_spec(spaces.Discrete(5, start=1))


def test_dict_obs() -> None:
    """A Dict of supported spaces: one key per entry, in the Dict's order."""
    space = spaces.Dict(
        {
            "image": spaces.Box(0, 255, (64, 64, 3), np.uint8),
            "vec": spaces.Box(-1, 1, (2,), np.float32),
            "cat": spaces.Discrete(3),
        }
    )
    spec = obs_spec(space)
    assert spec.is_dict
    assert [k.name for k in spec.keys] == list(space.spaces)
    assert {k.name: k.kind for k in spec.keys} == {
        "image": "image",
        "vec": "vector",
        "cat": "onehot",
    }
    assert [k.name for k in spec.image_keys] == ["image"]
    assert {k.name for k in spec.vector_keys} == {"vec", "cat"}


@pytest.mark.parametrize(
    "space",
    [
        spaces.Tuple((spaces.Discrete(2), spaces.Discrete(3))),
        spaces.Text(5),
        spaces.MultiBinary(4),
        spaces.Graph(spaces.Box(-1, 1, (2,)), None),
        spaces.Dict({"a": spaces.Tuple((spaces.Discrete(2),))}),
        spaces.Dict({"a": spaces.Dict({"b": spaces.Discrete(2)})}),
    ],
    ids=["tuple", "text", "multibinary", "graph", "dict-tuple", "nested-dict"],
)
def test_unsupported_obs_raise_type_error(space: spaces.Space) -> None:
    """Unsupported observation spaces: TypeError that names what is supported."""
    with pytest.raises(TypeError, match="supports"):
        obs_spec(space)


def test_multidiscrete_obs_with_nonzero_start_is_rejected() -> None:
    """A MultiDiscrete with start != 0 must be rejected like Discrete (or handled)."""
    with pytest.raises(ValueError, match="start"):
        obs_spec(spaces.MultiDiscrete([3, 3], start=[1, 1]))


# ------------------------------------------------------------------------------ actions


def test_action_specs() -> None:
    """Discrete; MultiDiscrete flattened to prod(nvec) (official ``configs.yaml``); bounded Box."""
    assert action_spec(spaces.Discrete(4)) == ActionSpec("discrete", 4)
    spec = action_spec(spaces.MultiDiscrete([[2, 3], [4, 1]]))
    assert spec.discrete and spec.size == 24 and spec.nvec == (2, 3, 4, 1) and spec.shape == (2, 2)
    spec = action_spec(spaces.Box(np.float32([-1.0, 0.0]), np.float32([1.0, 5.0])))
    assert not spec.discrete and spec.kind == "continuous" and spec.size == 2
    assert spec.low == (-1.0, 0.0) and spec.high == (1.0, 5.0) and spec.shape == (2,)
    with pytest.raises(ValueError, match="start at 0"):
        action_spec(spaces.Discrete(4, start=2))


@pytest.mark.parametrize(
    "space",
    [
        spaces.Box(-np.inf, np.inf, (2,), np.float32),
        spaces.Box(np.float32([0.0, -np.inf]), np.float32([1.0, 1.0])),
        spaces.Tuple((spaces.Discrete(2), spaces.Discrete(3))),
        spaces.Text(5),
        spaces.MultiBinary(3),
        spaces.Dict({"a": spaces.Discrete(2)}),
    ],
    ids=["unbounded-box", "half-bounded-box", "tuple", "text", "multibinary", "dict"],
)
def test_unsupported_actions_raise_type_error(space: spaces.Space) -> None:
    """Unsupported action spaces (incl. unbounded Box): TypeError with a clear message."""
    with pytest.raises(TypeError, match="Box actions must be bounded|supports"):
        action_spec(space)


def test_multidiscrete_action_with_nonzero_start() -> None:
    """MultiDiscrete(start != 0) actions must be rejected, or converted with the offset."""
    space = spaces.MultiDiscrete([3, 2], start=[1, 5])
    try:
        spec = action_spec(space)
    except ValueError:
        return
    env_actions = to_env_action(spec, np.arange(6))
    assert all(space.contains(a) for a in env_actions)


def test_multidiscrete_action_ravel_unravel_round_trip() -> None:
    """Core index <-> MultiDiscrete action, row-major over the flattened nvec (official
    ``configs.yaml``)."""
    space = spaces.MultiDiscrete([[2, 3], [4, 2]])
    spec = action_spec(space)
    index = np.arange(spec.size)
    env = to_env_action(spec, index)
    assert env.shape == (spec.size, 2, 2)
    # Row-major reference written out: index = ((a0 * 3 + a1) * 4 + a2) * 2 + a3.
    flat = env.reshape(spec.size, 4)
    np.testing.assert_array_equal(
        ((flat[:, 0] * 3 + flat[:, 1]) * 4 + flat[:, 2]) * 2 + flat[:, 3], index
    )
    assert all(space.contains(a.astype(space.dtype)) for a in env)
    np.testing.assert_array_equal(from_env_action(spec, env, spec.size), index)
    space.seed(0)
    actions = np.stack([space.sample() for _ in range(50)])
    back = to_env_action(spec, from_env_action(spec, actions, 50))
    np.testing.assert_array_equal(back, actions)


def test_discrete_action_round_trip() -> None:
    """Discrete actions are stored as the env's own index (one row per env)."""
    spec = action_spec(spaces.Discrete(5))
    index = np.array([0, 4, 2, 1])
    np.testing.assert_array_equal(to_env_action(spec, index), index)
    np.testing.assert_array_equal(from_env_action(spec, to_env_action(spec, index), 4), index)
    assert from_env_action(spec, np.int64(3), 1).shape == (1,)


def test_box_action_scaling_round_trip() -> None:
    """Core [-1, 1] <-> env [low, high] affinely, per dimension, any Box shape; core actions
    outside [-1, 1] are clipped before scaling."""
    low = np.array([[-2.0, 0.0], [10.0, -1.0]], np.float32)
    high = np.array([[2.0, 1.0], [20.0, 1.0]], np.float32)
    space = spaces.Box(low, high, dtype=np.float32)
    spec = action_spec(space)
    assert spec.size == 4 and spec.shape == (2, 2)
    rng = np.random.default_rng(1)
    core = rng.uniform(-1, 1, (6, 4)).astype(np.float32)
    env = to_env_action(spec, core)
    assert env.shape == (6, 2, 2) and env.dtype == np.float32
    ref = low.reshape(-1) + (core.astype(np.float64) + 1.0) / 2.0 * (high - low).reshape(-1)
    np.testing.assert_allclose(env.reshape(6, 4), ref, rtol=1e-6, atol=1e-6)
    np.testing.assert_allclose(from_env_action(spec, env, 6), core, atol=1e-6)
    np.testing.assert_allclose(to_env_action(spec, np.array([[-1.0] * 4, [1.0] * 4])), [low, high])
    clipped = to_env_action(spec, np.array([[-3.0, 3.0, 0.0, 7.0]]))
    np.testing.assert_allclose(clipped[0], [[-2.0, 1.0], [15.0, 1.0]])
    space.seed(0)
    samples = np.stack([space.sample() for _ in range(20)])
    np.testing.assert_allclose(
        to_env_action(spec, from_env_action(spec, samples, 20)), samples, rtol=1e-5, atol=1e-5
    )
