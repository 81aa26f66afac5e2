"""DreamerV3 output distributions as pure functions (official ``jaxutils.py``, ``nets.py``).

symlog/symexp, twohot regression over symlog-spaced bins, unimix categoricals with
straight-through samples, their KL, and the bounded Normal used for Box actions.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

sg = jax.lax.stop_gradient


def symlog(x: jax.Array) -> jax.Array:
    """sign(x) * log(1 + |x|)."""
    return jnp.sign(x) * jnp.log1p(jnp.abs(x))


def symexp(x: jax.Array) -> jax.Array:
    """Inverse of symlog: sign(x) * (exp(|x|) - 1)."""
    return jnp.sign(x) * jnp.expm1(jnp.abs(x))


# ------------------------------------------------------------------ twohot (``jaxutils.py``)


def twohot_bins(num_bins: int = 255, low: float = -20.0, high: float = 20.0) -> jax.Array:
    """Bin centres, linear in symlog space."""
    return jnp.linspace(low, high, num_bins, dtype=jnp.float32)


def twohot_encode(value: jax.Array, bins: jax.Array) -> jax.Array:
    """Twohot target for ``symlog(value)`` on the two neighbouring bins: (...) -> (..., K)."""
    y = jnp.clip(symlog(value), bins[0], bins[-1])
    upper = jnp.clip(jnp.searchsorted(bins, y, side="right"), 1, len(bins) - 1)
    lower = upper - 1
    width = bins[upper] - bins[lower]
    w_upper = jnp.clip((y - bins[lower]) / width, 0.0, 1.0)
    return (
        jax.nn.one_hot(lower, len(bins)) * (1 - w_upper)[..., None]
        + jax.nn.one_hot(upper, len(bins)) * w_upper[..., None]
    )


def twohot_mean(logits: jax.Array, bins: jax.Array) -> jax.Array:
    """Prediction symexp(E[bin]). (..., K) -> (...)."""
    return symexp(jnp.sum(jax.nn.softmax(logits, -1) * bins, -1))


def twohot_nll(logits: jax.Array, target: jax.Array, bins: jax.Array) -> jax.Array:
    """-log p(target) under the twohot discretisation. (..., K), (...) -> (...)."""
    return -jnp.sum(twohot_encode(target, bins) * jax.nn.log_softmax(logits, -1), -1)


# -------------------------------------------------------------- categoricals (``nets.py``)


def unimix_logits(logits: jax.Array, unimix: float) -> jax.Array:
    """log(0.99 softmax(logits) + 0.01/K): mixes 1 % uniform into each categorical."""
    if unimix <= 0:
        return jax.nn.log_softmax(logits, -1)
    probs = jax.nn.softmax(logits, -1)
    probs = (1 - unimix) * probs + unimix / logits.shape[-1]
    return jnp.log(probs)


CDF_MATMUL_MAX = 64  # up to this many classes the CDF is one matmul with a triangular matrix


def sample_index(key: jax.Array, logits: jax.Array, probs: jax.Array | None = None) -> jax.Array:
    """An index ~ softmax(logits) over the last axis, by inverting the CDF. (..., K) -> (...).

    One uniform per distribution instead of ``jax.random.categorical``'s K Gumbels: on a CPU,
    drawing the 4096 x 32 x 32 Gumbels of one imagination step costs ~10x the whole inverse.
    Index j is chosen when cdf_{j-1} <= u·cdf_K < cdf_j, so p(j) = p_j exactly up to float32
    rounding of the CDF (~1e-7, as for ``categorical``'s default "low" mode) and a class of
    probability 0 is never chosen. ``probs`` is softmax(logits) when the caller has it.
    """
    probs = jax.nn.softmax(logits, -1) if probs is None else probs
    classes = logits.shape[-1]
    if classes <= CDF_MATMUL_MAX:
        upper = jnp.triu(jnp.ones((classes, classes), probs.dtype))
        cdf = jnp.matmul(probs, upper, precision=jax.lax.Precision.HIGHEST)  # no TF32 on GPUs
    else:
        cdf = jnp.cumsum(probs, -1)
    u = jax.random.uniform(key, (*logits.shape[:-1], 1), probs.dtype) * cdf[..., -1:]
    return jnp.minimum(jnp.sum(cdf <= u, -1), classes - 1)


def sample_onehot(key: jax.Array, logits: jax.Array) -> jax.Array:
    """Straight-through one-hot sample: onehot + p - sg(p). (..., K) -> (..., K)."""
    probs = jax.nn.softmax(logits, -1)
    index = sample_index(key, logits, sg(probs))
    onehot = jax.nn.one_hot(index, logits.shape[-1], dtype=logits.dtype)
    return onehot + probs - sg(probs)


def mode_onehot(logits: jax.Array) -> jax.Array:
    """One-hot of the most likely class, with the straight-through gradient."""
    onehot = jax.nn.one_hot(jnp.argmax(logits, -1), logits.shape[-1], dtype=logits.dtype)
    probs = jax.nn.softmax(logits, -1)
    return onehot + probs - sg(probs)


def categorical_kl(lhs_logits: jax.Array, rhs_logits: jax.Array) -> jax.Array:
    """KL(lhs || rhs), summed over the latents and classes. (..., S, K) -> (...)."""
    lhs_logp = jax.nn.log_softmax(lhs_logits, -1)
    rhs_logp = jax.nn.log_softmax(rhs_logits, -1)
    return jnp.sum(jnp.exp(lhs_logp) * (lhs_logp - rhs_logp), (-2, -1))


def categorical_entropy(logits: jax.Array) -> jax.Array:
    """Entropy of each categorical over its last axis. (..., K) -> (...)."""
    logp = jax.nn.log_softmax(logits, -1)
    return -jnp.sum(jnp.exp(logp) * logp, -1)


def categorical_log_prob(logits: jax.Array, onehot: jax.Array) -> jax.Array:
    """log p(onehot). (..., K) -> (...)."""
    return jnp.sum(jax.nn.log_softmax(logits, -1) * onehot, -1)


# --------------------------------------------------------- bounded Normal (``nets.py``)


def bounded_normal_params(raw_mean: jax.Array, raw_std: jax.Array) -> tuple[jax.Array, jax.Array]:
    """DreamerV3's actor Normal: mean tanh(mu) in [-1, 1], std 0.9 sigmoid(s + 2) + 0.1."""
    return jnp.tanh(raw_mean), 0.9 * jax.nn.sigmoid(raw_std + 2.0) + 0.1


def normal_log_prob(x: jax.Array, mean: jax.Array, std: jax.Array) -> jax.Array:
    """Diagonal Normal log-density, summed over the last axis."""
    z = (x - mean) / std
    return jnp.sum(-0.5 * z**2 - jnp.log(std) - 0.5 * jnp.log(2 * jnp.pi), -1)


def normal_entropy(std: jax.Array) -> jax.Array:
    """Diagonal Normal entropy, summed over the last axis."""
    return jnp.sum(0.5 * jnp.log(2 * jnp.pi * jnp.e) + jnp.log(std), -1)
