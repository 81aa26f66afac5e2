"""Tests for r2i_agent.distributions (official ``jaxutils.py``, ``nets.py``; paper §3.1 Eq. 1-4).

Every numerical check compares with a float64 numpy reference written here, never with the
code's own helpers, and uses fixed seeds.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from r2i_agent import distributions as dists

# ------------------------------------------------------------------ float64 numpy references


def np_symlog(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    return np.sign(x) * np.log1p(np.abs(x))


def np_symexp(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    return np.sign(x) * np.expm1(np.abs(x))


def np_bins(n: int = 255, low: float = -20.0, high: float = 20.0) -> np.ndarray:
    return low + (high - low) * np.arange(n, dtype=np.float64) / (n - 1)


def np_twohot(value: np.ndarray, bins: np.ndarray) -> np.ndarray:
    """Linear interpolation of symlog(value) between its two neighbouring bins (official
    ``jaxutils.py``)."""
    y = np.clip(np_symlog(value), bins[0], bins[-1])
    step = bins[1] - bins[0]
    out = np.zeros((*y.shape, len(bins)))
    for idx in np.ndindex(y.shape):
        k = min(int(np.floor((y[idx] - bins[0]) / step)), len(bins) - 2)
        w = (y[idx] - bins[k]) / (bins[k + 1] - bins[k])
        out[idx + (k,)] = 1.0 - w
        out[idx + (k + 1,)] += w
    return out


def np_log_softmax(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    m = x.max(-1, keepdims=True)
    return x - m - np.log(np.exp(x - m).sum(-1, keepdims=True))


def np_softmax(x: np.ndarray) -> np.ndarray:
    return np.exp(np_log_softmax(x))


def np_sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.asarray(x, np.float64)))


# ------------------------------------------------------------------------- symlog (jaxutils.py)


def test_symlog_symexp_values() -> None:
    """Official ``jaxutils.py``: symlog(x) = sign(x) log(1 + |x|), symexp its inverse; known
    values."""
    x = np.array([0.0, np.e - 1.0, -(np.e - 1.0), np.e**2 - 1.0, 1.0, -1.0], np.float32)
    np.testing.assert_allclose(
        np.asarray(dists.symlog(jnp.asarray(x))), [0, 1, -1, 2, np.log(2), -np.log(2)], rtol=1e-6
    )
    y = np.array([0.0, 1.0, -1.0, 2.0, 20.0, -20.0], np.float32)
    np.testing.assert_allclose(np.asarray(dists.symexp(jnp.asarray(y))), np_symexp(y), rtol=1e-6)
    assert float(dists.symlog(jnp.float32(0.0))) == 0.0
    assert float(dists.symexp(jnp.float32(0.0))) == 0.0


def test_symlog_matches_numpy_and_round_trips() -> None:
    """Official ``jaxutils.py``: symlog/symexp vs float64 numpy, and symexp(symlog(x)) = x over 12
    decades."""
    rng = np.random.default_rng(0)
    x = (rng.choice([-1.0, 1.0], 2000) * 10.0 ** rng.uniform(-6, 6, 2000)).astype(np.float32)
    x[:3] = [0.0, 1e-30, -1e-30]
    out = np.asarray(dists.symlog(jnp.asarray(x)))
    np.testing.assert_allclose(out, np_symlog(x), rtol=2e-6, atol=1e-37)
    back = np.asarray(dists.symexp(dists.symlog(jnp.asarray(x))))
    np.testing.assert_allclose(back, x, rtol=1e-5, atol=1e-37)
    y = rng.uniform(-20, 20, 2000).astype(np.float32)
    np.testing.assert_allclose(
        np.asarray(dists.symlog(dists.symexp(jnp.asarray(y)))), y, rtol=1e-6, atol=1e-6
    )


# ------------------------------------------------------------------------ twohot (jaxutils.py)


def test_twohot_bins_linear_in_symlog_space() -> None:
    """Official ``jaxutils.py``: 255 bins linearly spaced in symlog space over [-20, 20]."""
    bins = np.asarray(dists.twohot_bins())
    assert bins.shape == (255,) and bins.dtype == np.float32
    np.testing.assert_allclose(bins, np_bins(), atol=2e-6)
    assert bins[0] == -20.0 and bins[-1] == 20.0 and abs(bins[127]) < 1e-6
    np.testing.assert_allclose(np.diff(bins), 40.0 / 254, rtol=1e-4)


def _twohot_values(rng: np.random.Generator) -> np.ndarray:
    """Values inside the bin range, on bin centres, on the edges and outside it."""
    bins = np_bins()
    inside = rng.choice([-1.0, 1.0], 500) * 10.0 ** rng.uniform(-4, 8, 500)
    centres = np_symexp(bins[::7])
    edges = np.array([np_symexp(20.0), -np_symexp(20.0), 0.0])
    outside = np.array([1e9, -1e9, 1e20, -1e20, np.inf, -np.inf])
    return np.concatenate([inside, centres, edges, outside]).astype(np.float32)


def test_twohot_encode_matches_numpy() -> None:
    """Official ``jaxutils.py``: twohot weights of symlog(y) on the two neighbouring bins, clipped
    at the ends."""
    values = _twohot_values(np.random.default_rng(1))
    bins = dists.twohot_bins()
    enc = np.asarray(dists.twohot_encode(jnp.asarray(values), bins))
    ref = np_twohot(values, np_bins())
    assert enc.shape == (len(values), 255)
    np.testing.assert_allclose(enc, ref, atol=3e-5)
    np.testing.assert_allclose(enc.sum(-1), 1.0, atol=1e-6)
    assert np.all(enc >= 0.0)
    # Support: one bin or two adjacent bins.
    for row in enc:
        nz = np.flatnonzero(row > 1e-7)
        assert len(nz) in (1, 2) and (len(nz) == 1 or nz[1] == nz[0] + 1)
    # Outside the range everything sits on the edge bin.
    np.testing.assert_array_equal(enc[-6:, -1], [1, 0, 1, 0, 1, 0])
    np.testing.assert_array_equal(enc[-6:, 0], [0, 1, 0, 1, 0, 1])


def test_twohot_decode_round_trip() -> None:
    """Official ``jaxutils.py``: symexp(sum_i w_i b_i) recovers any value inside [symexp(-20),
    symexp(20)] to
    float32 precision; values outside decode to the clipped edge. twohot_mean of log(weights)
    (softmax(log w) = w) decodes the same way."""
    rng = np.random.default_rng(2)
    bins = dists.twohot_bins()
    inside = rng.choice([-1.0, 1.0], 1000) * 10.0 ** rng.uniform(-4, 8.6, 1000)
    inside = np.concatenate([inside, [0.0, 1.0, -1.0, 0.5 * np_symexp(20.0)]]).astype(np.float32)
    enc = dists.twohot_encode(jnp.asarray(inside), bins)
    sym = np.asarray(jnp.sum(enc * bins, -1))
    # In symlog space the error is a few float32 ulps of |y| <= 20.
    np.testing.assert_allclose(sym, np_symlog(inside), rtol=0, atol=1e-5)
    decoded = np.asarray(dists.twohot_mean(jnp.log(enc), bins))
    np.testing.assert_allclose(decoded, inside, rtol=3e-5, atol=1e-6)

    outside = np.array([1e9, 1e15, -1e9, -1e15], np.float32)
    enc_out = dists.twohot_encode(jnp.asarray(outside), bins)
    dec_out = np.asarray(dists.twohot_mean(jnp.log(enc_out), bins))
    np.testing.assert_allclose(dec_out, np_symexp(np.array([20, 20, -20, -20.0])), rtol=1e-5)


def test_twohot_nll_and_mean_match_numpy() -> None:
    """Official ``jaxutils.py``: loss = -sum twohot(symlog y) * log_softmax(logits); mean
    symexp(E_p[bin])."""
    rng = np.random.default_rng(3)
    logits = (3.0 * rng.normal(size=(6, 5, 255))).astype(np.float32)
    target = (rng.normal(size=(6, 5)) * 10.0 ** rng.uniform(-2, 4, (6, 5))).astype(np.float32)
    bins = dists.twohot_bins()
    nll = np.asarray(dists.twohot_nll(jnp.asarray(logits), jnp.asarray(target), bins))
    ref = -np.sum(np_twohot(target, np_bins()) * np_log_softmax(logits), -1)
    assert nll.shape == (6, 5)
    np.testing.assert_allclose(nll, ref, rtol=1e-5, atol=1e-4)
    mean = np.asarray(dists.twohot_mean(jnp.asarray(logits), bins))
    ref_mean = np_symexp(np.sum(np_softmax(logits) * np_bins(), -1))
    np.testing.assert_allclose(mean, ref_mean, rtol=1e-4, atol=1e-5)


# ------------------------------------------------------------------ categoricals (nets.py)


@pytest.mark.parametrize("classes", [4, 32])
def test_unimix_probabilities(classes: int) -> None:
    """Official ``nets.py``: probs = 0.99 softmax(logits) + 0.01 / K; unimix 0 is a plain
    log-softmax."""
    rng = np.random.default_rng(4)
    logits = (5.0 * rng.normal(size=(7, 3, classes))).astype(np.float32)
    logits[0, 0, 0] = 1e4  # saturated row: still every class >= 0.01 / K
    out = np.asarray(dists.unimix_logits(jnp.asarray(logits), 0.01))
    ref = 0.99 * np_softmax(logits) + 0.01 / classes
    np.testing.assert_allclose(np.exp(out), ref, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(np.exp(out).sum(-1), 1.0, atol=1e-5)
    assert np.exp(out).min() >= 0.01 / classes * (1 - 1e-5)
    plain = np.asarray(dists.unimix_logits(jnp.asarray(logits), 0.0))
    np.testing.assert_allclose(plain, np_log_softmax(logits), rtol=1e-5, atol=1e-4)


def test_straight_through_forward_is_onehot_sample() -> None:
    """Official ``nets.py``: the forward value of onehot + p - sg(p) is a one-hot sample from p."""
    rng = np.random.default_rng(5)
    logits = rng.normal(size=(5,)).astype(np.float32)
    batch = np.broadcast_to(logits, (40000, 5))
    sample = np.asarray(dists.sample_onehot(jax.random.key(0), jnp.asarray(batch)))
    rounded = np.round(sample)
    np.testing.assert_allclose(sample, rounded, atol=1e-6)
    np.testing.assert_array_equal(rounded.sum(-1), 1.0)
    freq = rounded.mean(0)
    p = np_softmax(logits)
    np.testing.assert_allclose(freq, p, atol=4 * np.sqrt(p * (1 - p) / 40000).max())
    mode = np.asarray(dists.mode_onehot(jnp.asarray(logits)))
    np.testing.assert_allclose(mode, np.eye(5)[np.argmax(logits)], atol=1e-6)


@pytest.mark.parametrize("classes", [5, dists.CDF_MATMUL_MAX, 100])
def test_sample_index_frequencies_match_float64_softmax(classes: int) -> None:
    """Inverse-CDF sampling (both CDF forms): per-row frequencies equal softmax(logits), a class
    of probability 0 is never drawn, and the key alone fixes the draw."""
    rng = np.random.default_rng(7)
    logits = rng.normal(scale=1.5, size=(3, classes))
    logits[1, 1] = -np.inf  # probability 0
    logits[2, classes - 1] = -np.inf  # the last class, where the CDF ends
    n = 60000
    batch = jnp.asarray(np.broadcast_to(logits, (n, 3, classes)), jnp.float32)
    index = np.asarray(dists.sample_index(jax.random.key(3), batch))
    assert index.shape == (n, 3) and index.min() >= 0 and index.max() < classes
    p = np_softmax(logits)
    for row in range(3):
        freq = np.bincount(index[:, row], minlength=classes) / n
        tol = 5 * np.sqrt(p[row] * (1 - p[row]) / n) + 1e-12
        np.testing.assert_array_less(np.abs(freq - p[row]), tol)
    assert not np.any(index[:, 1] == 1) and not np.any(index[:, 2] == classes - 1)
    again = np.asarray(dists.sample_index(jax.random.key(3), batch))
    np.testing.assert_array_equal(again, index)
    assert not np.array_equal(np.asarray(dists.sample_index(jax.random.key(4), batch)), index)


@pytest.mark.parametrize("unimix", [0.0, 0.01])
def test_straight_through_gradient_is_softmax_gradient(unimix: float) -> None:
    """Official ``nets.py``: d/dlogits sum(w * sample) = d/dlogits sum(w * probs)
    (straight-through).

    With unimix probs = 0.99 softmax + 0.01/K, the gradient is 0.99 p (w - <p, w>)."""
    rng = np.random.default_rng(6)
    logits = rng.normal(size=(3, 4, 6)).astype(np.float32)
    w = rng.normal(size=(3, 4, 6)).astype(np.float32)

    def loss(lg: jax.Array, fn) -> jax.Array:
        return jnp.sum(jnp.asarray(w) * fn(dists.unimix_logits(lg, unimix)))

    p = np_softmax(logits)
    ref = (1 - unimix) * p * (w - np.sum(p * w, -1, keepdims=True))
    sample_fn = lambda lg: dists.sample_onehot(jax.random.key(1), lg)  # noqa: E731
    for fn in (sample_fn, dists.mode_onehot):
        grad = np.asarray(jax.grad(loss)(jnp.asarray(logits), fn))
        np.testing.assert_allclose(grad, ref, rtol=1e-4, atol=1e-6)


def test_categorical_kl_summed_over_latents() -> None:
    """Official ``nets.py``: KL(q || p) of independent categoricals, summed over the S latents."""
    rng = np.random.default_rng(7)
    lhs = (2.0 * rng.normal(size=(4, 3, 8, 5))).astype(np.float32)
    rhs = (2.0 * rng.normal(size=(4, 3, 8, 5))).astype(np.float32)
    kl = np.asarray(dists.categorical_kl(jnp.asarray(lhs), jnp.asarray(rhs)))
    lq, lp = np_log_softmax(lhs), np_log_softmax(rhs)
    ref = np.sum(np.exp(lq) * (lq - lp), (-2, -1))
    assert kl.shape == (4, 3)
    np.testing.assert_allclose(kl, ref, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(
        np.asarray(dists.categorical_kl(jnp.asarray(lhs), jnp.asarray(lhs))), 0.0, atol=1e-5
    )


def test_categorical_entropy_and_log_prob() -> None:
    """Official ``nets.py``, ``agent.py``: entropy -sum p log p per categorical; log p(onehot)."""
    rng = np.random.default_rng(8)
    logits = (2.0 * rng.normal(size=(6, 7))).astype(np.float32)
    lp = np_log_softmax(logits)
    ent = np.asarray(dists.categorical_entropy(jnp.asarray(logits)))
    np.testing.assert_allclose(ent, -np.sum(np.exp(lp) * lp, -1), rtol=1e-5, atol=1e-6)
    idx = rng.integers(0, 7, 6)
    onehot = np.eye(7, dtype=np.float32)[idx]
    logp = np.asarray(dists.categorical_log_prob(jnp.asarray(logits), jnp.asarray(onehot)))
    np.testing.assert_allclose(logp, lp[np.arange(6), idx], rtol=1e-5, atol=1e-6)


# ---------------------------------------------------------------- bounded Normal (nets.py)


def test_bounded_normal_params() -> None:
    """Official ``nets.py``: mean tanh(mu) in [-1, 1], std 0.9 sigmoid(s + 2) + 0.1 in [0.1, 1]."""
    rng = np.random.default_rng(9)
    mu = np.concatenate([3 * rng.normal(size=50), [-100.0, 100.0]]).astype(np.float32)
    s = np.concatenate([3 * rng.normal(size=50), [-100.0, 100.0]]).astype(np.float32)
    mean, std = map(np.asarray, dists.bounded_normal_params(jnp.asarray(mu), jnp.asarray(s)))
    np.testing.assert_allclose(mean, np.tanh(mu.astype(np.float64)), rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(std, 0.9 * np_sigmoid(s + 2.0) + 0.1, rtol=1e-5, atol=1e-6)
    assert np.all(np.abs(mean) <= 1.0)
    assert np.all((std >= 0.1 - 1e-7) & (std <= 1.0 + 1e-7))
    np.testing.assert_allclose(std[-2:], [0.1, 1.0], atol=1e-6)


def test_normal_log_prob_and_entropy() -> None:
    """Diagonal Normal log-density and entropy, summed over the last axis."""
    rng = np.random.default_rng(10)
    x, mean = rng.normal(size=(2, 5, 3)).astype(np.float32)
    std = rng.uniform(0.1, 1.0, (5, 3)).astype(np.float32)
    logp = np.asarray(dists.normal_log_prob(*map(jnp.asarray, (x, mean, std))))
    x64, m64, s64 = (a.astype(np.float64) for a in (x, mean, std))
    ref = np.sum(-0.5 * ((x64 - m64) / s64) ** 2 - np.log(s64 * np.sqrt(2 * np.pi)), -1)
    np.testing.assert_allclose(logp, ref, rtol=1e-5, atol=1e-5)
    ent = np.asarray(dists.normal_entropy(jnp.asarray(std)))
    np.testing.assert_allclose(ent, np.sum(0.5 * np.log(2 * np.pi * np.e * s64**2), -1), rtol=1e-5)
