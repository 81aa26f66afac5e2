"""Network blocks (official ``nets.py``): Linear -> LayerNorm -> SiLU MLPs, 64x64 CNN coders."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np


def fan_avg_init(
    outscale: float = 1.0, dist: Literal["normal", "uniform"] = "normal"
) -> nn.initializers.Initializer:
    """DreamerV3's fan-avg inits: ``"normal"``, truncated normal with std sqrt(outscale /
    fan_avg), or ``"uniform"`` on ±sqrt(3 outscale / fan_avg) (the official ``Linear``'s
    default, used by its ``*_stats`` layers and the CNN decoder's input layer).

    ``outscale=0`` gives all zeros (reward head and critic output).
    """
    if outscale == 0.0:
        return nn.initializers.zeros
    kind = "truncated_normal" if dist == "normal" else "uniform"
    return nn.initializers.variance_scaling(outscale, "fan_avg", kind)


class Dense(nn.Module):
    """Linear layer, optionally followed by LayerNorm (eps 1e-3) and SiLU; no bias when normed."""

    features: int
    norm: bool = True
    act: bool = True
    outscale: float = 1.0
    init: Literal["normal", "uniform"] = "normal"

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        init = fan_avg_init(self.outscale, self.init)
        x = nn.Dense(self.features, use_bias=not self.norm, kernel_init=init)(x)
        if self.norm:
            x = nn.LayerNorm(epsilon=1e-3)(x)
        if self.act:
            x = jax.nn.silu(x)
        return x


class MLP(nn.Module):
    """``layers`` x (Linear -> LayerNorm -> SiLU), then an optional plain linear output."""

    layers: int
    units: int
    out: int | None = None
    outscale: float = 1.0

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for _ in range(self.layers):
            x = Dense(self.units)(x)
        if self.out is not None:
            x = Dense(self.out, norm=False, act=False, outscale=self.outscale)(x)
        return x


class ConvEncoder(nn.Module):
    """4 stride-2 stages (k=4) with depths d, 2d, 4d, 8d: (..., 64, 64, C) -> (..., 4*4*8d)."""

    depth: int = 32
    stages: int = 4

    @nn.compact
    def __call__(self, image: jax.Array) -> jax.Array:
        lead = image.shape[:-3]
        x = image.reshape((-1, *image.shape[-3:]))
        for i in range(self.stages):
            x = nn.Conv(self.depth * 2**i, (4, 4), strides=2, padding="SAME", use_bias=False)(x)
            x = jax.nn.silu(nn.LayerNorm(epsilon=1e-3)(x))
        return x.reshape((*lead, -1))


class ConvDecoder(nn.Module):
    """Mirror of the encoder: features -> (..., H, W, C) image, centred (targets x/255 - 0.5)."""

    shape: Sequence[int]  # (H, W, C), H and W divisible by 2**stages
    depth: int = 32
    stages: int = 4

    @nn.compact
    def __call__(self, features: jax.Array) -> jax.Array:
        height, width, channels = self.shape
        factor = 2**self.stages
        minres = (height // factor, width // factor)
        lead = features.shape[:-1]
        top = self.depth * 2 ** (self.stages - 1)
        # A plain Linear with the official default init, uniform fan-avg (official ``nets.py``).
        dense = nn.Dense(int(np.prod(minres)) * top, kernel_init=fan_avg_init(1.0, "uniform"))
        x = dense(features.reshape((-1, features.shape[-1])))
        x = x.reshape((-1, *minres, top))
        for i in reversed(range(self.stages - 1)):
            x = nn.ConvTranspose(self.depth * 2**i, (4, 4), strides=(2, 2), padding="SAME")(x)
            x = jax.nn.silu(nn.LayerNorm(epsilon=1e-3)(x))
        x = nn.ConvTranspose(channels, (4, 4), strides=(2, 2), padding="SAME")(x)
        return x.reshape((*lead, height, width, channels))


def flatten_trailing(x: jax.Array, n: int) -> jax.Array:
    """Merge the last ``n`` axes into one."""
    return x.reshape((*x.shape[: x.ndim - n], -1))


def concat_features(parts: Sequence[jax.Array]) -> jax.Array:
    return jnp.concatenate(list(parts), -1)
