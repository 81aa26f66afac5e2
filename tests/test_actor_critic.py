"""Tests for r2i_agent.actor_critic: lambda-returns, trajectory weights, the percentile return
EMA and the actor distributions (paper Appendix D; official ``agent.py``, ``jaxutils.py``), each
against a float64
numpy reference written here, with fixed seeds."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from r2i_agent.actor_critic import (
    Actor,
    Critic,
    ReturnNorm,
    lambda_returns,
    policy_log_prob,
    policy_sample,
    trajectory_weight,
    update_return_norm,
)
from r2i_agent.config import ActorCriticConfig
from r2i_agent.spaces import ActionSpec

# ------------------------------------------------------------------ float64 numpy references


def np_lambda_returns(
    reward: np.ndarray, cont: np.ndarray, value: np.ndarray, gamma: float, lam: float
) -> np.ndarray:
    """Official ``agent.py``, written as a plain loop: R_H = v_H and, for t = H-1 ... 0,
    R_t = r_{t+1} + gamma c_{t+1} ((1 - lam) v_{t+1} + lam R_{t+1})."""
    reward, cont, value = (np.asarray(x, np.float64) for x in (reward, cont, value))
    horizon = reward.shape[0] - 1
    out = np.zeros((horizon, *reward.shape[1:]))
    nxt = value[horizon]
    for t in reversed(range(horizon)):
        nxt = reward[t + 1] + gamma * cont[t + 1] * ((1 - lam) * value[t + 1] + lam * nxt)
        out[t] = nxt
    return out


def np_log_softmax(x: np.ndarray) -> np.ndarray:
    x = np.asarray(x, np.float64)
    m = x.max(-1, keepdims=True)
    return x - m - np.log(np.exp(x - m).sum(-1, keepdims=True))


def np_sigmoid(x: np.ndarray) -> np.ndarray:
    return 1.0 / (1.0 + np.exp(-np.asarray(x, np.float64)))


# ------------------------------------------------------------------------ lambda-return


@pytest.mark.parametrize("seed", range(6))
def test_lambda_returns_match_loop(seed: int) -> None:
    """Official ``agent.py`` / paper Appendix D: lambda-returns vs a Python loop, random H, K,
    gamma, lam,
    with terminations (c = 0) and soft continues."""
    rng = np.random.default_rng(seed)
    horizon, k = int(rng.integers(1, 20)), int(rng.integers(1, 8))
    gamma, lam = float(rng.uniform(0.8, 1.0)), float(rng.uniform(0.0, 1.0))
    if seed == 0:
        gamma, lam = 0.997, 0.95  # the paper's values
    reward = rng.normal(size=(horizon + 1, k)).astype(np.float32)
    value = (3 * rng.normal(size=(horizon + 1, k))).astype(np.float32)
    cont = np.where(rng.random((horizon + 1, k)) < 0.2, 0.0, rng.uniform(0.5, 1, (horizon + 1, k)))
    cont = cont.astype(np.float32)
    out = np.asarray(lambda_returns(*map(jnp.asarray, (reward, cont, value)), gamma, lam))
    assert out.shape == (horizon, k)
    np.testing.assert_allclose(
        out, np_lambda_returns(reward, cont, value, gamma, lam), rtol=1e-5, atol=1e-5
    )


def test_lambda_returns_special_cases() -> None:
    """lam = 0 is the one-step TD target; lam = 1 with c = 1 the discounted reward sum
    bootstrapped by v_H; c = 0 cuts the bootstrap (official ``agent.py``)."""
    rng = np.random.default_rng(10)
    h, k, gamma = 6, 3, 0.9
    reward = rng.normal(size=(h + 1, k)).astype(np.float32)
    value = rng.normal(size=(h + 1, k)).astype(np.float32)
    ones = np.ones((h + 1, k), np.float32)
    td = np.asarray(lambda_returns(reward, ones, value, gamma, 0.0))
    np.testing.assert_allclose(td, reward[1:] + gamma * value[1:], rtol=1e-5, atol=1e-6)
    mc = np.asarray(lambda_returns(reward, ones, value, gamma, 1.0))
    ref0 = sum(gamma**i * reward[1 + i].astype(np.float64) for i in range(h)) + gamma**h * value[h]
    np.testing.assert_allclose(mc[0], ref0, rtol=1e-5, atol=1e-5)
    dead = ones.copy()
    dead[1:] = 0.0
    np.testing.assert_allclose(lambda_returns(reward, dead, value, gamma, 0.95), reward[1:])


def test_trajectory_weight() -> None:
    """Official ``agent.py`` imagination: weight_t = cumprod(gamma c)_t / gamma, so w_0 = c_0 and
    w_t = c_0 prod_{i=1..t} gamma c_i."""
    rng = np.random.default_rng(11)
    cont = (rng.random((16, 5)) > 0.1).astype(np.float32)
    cont[0, 0] = 0.0
    gamma = 0.997
    out = np.asarray(trajectory_weight(jnp.asarray(cont), gamma))
    ref = np.zeros((16, 5))
    for j in range(5):
        w = float(cont[0, j])
        ref[0, j] = w
        for t in range(1, 16):
            w *= gamma * float(cont[t, j])
            ref[t, j] = w
    np.testing.assert_allclose(out, ref, rtol=1e-5, atol=1e-7)
    assert np.all(out[:, 0] == 0.0)
    # Stop-gradient (official ``agent.py``: weighted by sg(weight)).
    grad = jax.grad(lambda c: trajectory_weight(c, gamma).sum())(jnp.asarray(cont))
    np.testing.assert_array_equal(grad, 0.0)


# ----------------------------------------------------------------- return normalisation


def test_return_norm_percentile_ema() -> None:
    """Official ``jaxutils.py``: low <- 0.99 low + 0.01 P5(R), high <- 0.99 high + 0.01 P95(R),
    both from 0
    without bias correction; scale S = max(1, high - low) with the updated EMA."""
    cfg = ActorCriticConfig()
    rng = np.random.default_rng(12)
    norm = ReturnNorm(jnp.zeros((), jnp.float32), jnp.zeros((), jnp.float32))
    low = high = 0.0
    for step in range(400):
        spread = 0.2 if step < 200 else 200.0  # scale first clipped at 1, later > 1
        returns = (spread * rng.normal(size=(15, 37)) + rng.normal()).astype(np.float32)
        norm, scale = update_return_norm(norm, jnp.asarray(returns), cfg)
        flat = returns.astype(np.float64).reshape(-1)
        low = 0.99 * low + 0.01 * np.percentile(flat, 5)
        high = 0.99 * high + 0.01 * np.percentile(flat, 95)
        np.testing.assert_allclose(float(norm.low), low, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(float(norm.high), high, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(float(scale), max(1.0, high - low), rtol=1e-4)
        if step == 199:
            assert float(scale) == 1.0
    assert float(scale) > 100.0


def test_return_norm_percentiles_interpolate() -> None:
    """The percentiles use linear interpolation between order statistics (numpy's default)."""
    cfg = ActorCriticConfig(retnorm_decay=0.0)  # EMA off: the state is the batch percentile
    returns = np.arange(21, dtype=np.float32) ** 2
    norm, scale = update_return_norm(
        ReturnNorm(jnp.float32(0), jnp.float32(0)), jnp.asarray(returns), cfg
    )
    ref = returns.astype(np.float64)
    np.testing.assert_allclose(float(norm.low), np.percentile(ref, 5), rtol=1e-6)
    np.testing.assert_allclose(float(norm.high), np.percentile(ref, 95), rtol=1e-6)
    np.testing.assert_allclose(float(scale), float(norm.high - norm.low), rtol=1e-6)


# ---------------------------------------------------------------- actor distributions


def test_discrete_policy_matches_numpy() -> None:
    """Official ``nets.py``, ``agent.py``: the actor's categorical has 1 % unimix; log pi(a) and
    entropy of
    probs = 0.99 softmax + 0.01/A; deterministic = argmax; samples follow probs."""
    spec = ActionSpec("discrete", 5)
    rng = np.random.default_rng(13)
    raw = (3 * rng.normal(size=(4, 5))).astype(np.float32)
    probs = 0.99 * np.exp(np_log_softmax(raw)) + 0.01 / 5
    out = policy_sample(spec, jnp.asarray(raw), jax.random.key(0))
    assert out.action.shape == (4,)
    np.testing.assert_allclose(
        out.log_prob, np.log(probs[np.arange(4), np.asarray(out.action)]), rtol=1e-5
    )
    np.testing.assert_allclose(out.entropy, -np.sum(probs * np.log(probs), -1), rtol=1e-5)
    det = policy_sample(spec, jnp.asarray(raw), jax.random.key(0), deterministic=True)
    np.testing.assert_array_equal(det.action, np.argmax(raw, -1))
    actions = jnp.asarray(rng.integers(0, 5, (4,)))
    lp = policy_log_prob(spec, jnp.asarray(raw), actions)
    np.testing.assert_allclose(lp.log_prob, np.log(probs[np.arange(4), actions]), rtol=1e-5)
    np.testing.assert_allclose(lp.entropy, out.entropy, rtol=1e-6)
    many = policy_sample(spec, jnp.broadcast_to(raw[0], (50000, 5)), jax.random.key(1))
    freq = np.bincount(np.asarray(many.action), minlength=5) / 50000
    np.testing.assert_allclose(freq, probs[0], atol=0.01)
    assert freq.min() > 0  # unimix keeps every action possible


def test_continuous_policy_matches_numpy() -> None:
    """Official ``nets.py``: bounded Normal, mean tanh(mu), std 0.9 sigmoid(s + 2) + 0.1; a = mean
    + std
    * eps, log-density and entropy summed over action dims; deterministic = mean."""
    spec = ActionSpec("continuous", 3, low=(-1.0,) * 3, high=(1.0,) * 3, shape=(3,))
    rng = np.random.default_rng(14)
    raw = (2 * rng.normal(size=(6, 6))).astype(np.float32)
    mean = np.tanh(raw[:, :3].astype(np.float64))
    std = 0.9 * np_sigmoid(raw[:, 3:] + 2.0) + 0.1
    out = policy_sample(spec, jnp.asarray(raw), jax.random.key(2))
    a = np.asarray(out.action, np.float64)
    assert a.shape == (6, 3)
    ref_lp = np.sum(-0.5 * ((a - mean) / std) ** 2 - np.log(std) - 0.5 * np.log(2 * np.pi), -1)
    np.testing.assert_allclose(out.log_prob, ref_lp, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(
        out.entropy, np.sum(0.5 * np.log(2 * np.pi * np.e) + np.log(std), -1), rtol=1e-5
    )
    det = policy_sample(spec, jnp.asarray(raw), jax.random.key(2), deterministic=True)
    np.testing.assert_allclose(det.action, mean, rtol=1e-5, atol=1e-6)
    lp = policy_log_prob(spec, jnp.asarray(raw), out.action)
    np.testing.assert_allclose(lp.log_prob, ref_lp, rtol=1e-5, atol=1e-5)
    # Reparameterised: d a / d mu = (1 - tanh^2) for the sampled action (agent.py).
    grad = jax.grad(lambda r: policy_sample(spec, r, jax.random.key(2)).action.sum())(
        jnp.asarray(raw)
    )
    np.testing.assert_allclose(grad[:, :3], 1 - mean**2, rtol=1e-4, atol=1e-6)


def test_actor_and_critic_heads() -> None:
    """Actor output size (A logits, or 2A for Box); critic twohot logits zero-initialised, so
    its value is exactly 0 at init (official ``nets.py``: critic outscale 0)."""
    cfg = ActorCriticConfig(actor_layers=1, actor_units=8)
    feat = jnp.asarray(np.random.default_rng(15).normal(size=(3, 10)), jnp.float32)
    for spec, size in ((ActionSpec("discrete", 4), 4), (ActionSpec("continuous", 2), 4)):
        actor = Actor(cfg, spec)
        params = actor.init(jax.random.key(0), feat)
        assert actor.apply(params, feat).shape == (3, size)
    critic = Critic(cfg, 255)
    params = critic.init(jax.random.key(1), feat)
    np.testing.assert_array_equal(critic.apply(params, feat), 0.0)
