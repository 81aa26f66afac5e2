"""Imagination, lambda-returns, return normalisation, actor and critic losses (paper Appendix D).

Shapes: K imagination starts (= B * T posterior states), H imagination horizon; a
trajectory holds H + 1 states (the start included) and H actions.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp

from r2i_agent import distributions as dists
from r2i_agent.config import ActorCriticConfig
from r2i_agent.nets import MLP
from r2i_agent.sequence import State
from r2i_agent.spaces import ActionSpec
from r2i_agent.world_model import WorldModel, encode_action, features

sg = jax.lax.stop_gradient


class Actor(nn.Module):
    """pi(a | features): unimix categorical (discrete) or bounded Normal (Box)."""

    cfg: ActorCriticConfig
    act_spec: ActionSpec

    @nn.compact
    def __call__(self, feat: jax.Array) -> jax.Array:
        out = self.act_spec.size * (1 if self.act_spec.discrete else 2)
        return MLP(self.cfg.actor_layers, self.cfg.actor_units, out=out)(feat)


class Critic(nn.Module):
    """v(features) as twohot logits over symlog bins; zero-initialised output (official
    ``configs.yaml``: ``critic.outscale: 0.0``)."""

    cfg: ActorCriticConfig
    bins: int = 255

    @nn.compact
    def __call__(self, feat: jax.Array) -> jax.Array:
        return MLP(self.cfg.actor_layers, self.cfg.actor_units, out=self.bins, outscale=0.0)(feat)


class PolicyOutput(NamedTuple):
    action: jax.Array  # (..., ) int index or (..., A) float in [-1, 1]
    log_prob: jax.Array  # (...)
    entropy: jax.Array  # (...)


def policy_sample(
    spec: ActionSpec, raw: jax.Array, key: jax.Array, deterministic: bool = False
) -> PolicyOutput:
    """Sample (or take the mode of) the actor's distribution given its raw outputs."""
    if spec.discrete:
        logits = dists.unimix_logits(raw, 0.01)
        index = jnp.argmax(logits, -1) if deterministic else dists.sample_index(key, logits)
        log_prob = jnp.take_along_axis(jax.nn.log_softmax(logits), index[..., None], -1)[..., 0]
        return PolicyOutput(index, log_prob, dists.categorical_entropy(logits))
    mean, std = dists.bounded_normal_params(*jnp.split(raw, 2, -1))
    noise = jax.random.normal(key, mean.shape)
    action = mean if deterministic else mean + std * noise
    log_prob = dists.normal_log_prob(sg(action), mean, std)
    return PolicyOutput(action, log_prob, dists.normal_entropy(std))


def policy_log_prob(spec: ActionSpec, raw: jax.Array, action: jax.Array) -> PolicyOutput:
    """log pi(action) and entropy, for actions taken earlier."""
    if spec.discrete:
        logits = dists.unimix_logits(raw, 0.01)
        log_prob = jnp.take_along_axis(jax.nn.log_softmax(logits), action[..., None], -1)[..., 0]
        return PolicyOutput(action, log_prob, dists.categorical_entropy(logits))
    mean, std = dists.bounded_normal_params(*jnp.split(raw, 2, -1))
    return PolicyOutput(action, dists.normal_log_prob(action, mean, std), dists.normal_entropy(std))


class Trajectory(NamedTuple):
    states: State  # (H + 1, K, ...)
    actions: jax.Array  # (H, K[, A]) core actions taken at states 0..H-1


def imagine(
    wm: WorldModel,
    wm_params: Any,
    actor: Actor,
    actor_params: Any,
    feature_kind: str,
    start: State,
    horizon: int,
    key: jax.Array,
) -> Trajectory:
    """Roll the prior forward ``horizon`` steps from every start, in one-step SSM mode."""
    spec = actor.act_spec

    def step(state: State, k: jax.Array) -> tuple[State, tuple[State, jax.Array]]:
        act_key, img_key = jax.random.split(k)
        raw = actor.apply(actor_params, sg(features(state, feature_kind)))
        action = policy_sample(spec, raw, act_key).action
        nxt = wm.apply(
            wm_params, state, encode_action(spec, action), img_key, method=WorldModel.img_step
        )
        return nxt, (nxt, action)

    _, (states, actions) = jax.lax.scan(step, start, jax.random.split(key, horizon))
    states = jax.tree.map(lambda s, x: jnp.concatenate([s[None], x], 0), start, states)
    return Trajectory(states, actions)


def lambda_returns(
    reward: jax.Array, cont: jax.Array, value: jax.Array, gamma: float, lam: float
) -> jax.Array:
    """R_t = r_{t+1} + gamma c_{t+1} ((1 - lam) v_{t+1} + lam R_{t+1}), R_H = v_H
    (DreamerV3 eq. 7; official ``agent.py``, ``VFunction.score``).

    ``reward``, ``cont``, ``value``: (H + 1, K), indexed by trajectory state. Returns (H, K).
    """
    disc = gamma * cont[1:]

    def step(nxt: jax.Array, inputs: tuple) -> tuple[jax.Array, jax.Array]:
        r, d, v = inputs
        ret = r + d * ((1 - lam) * v + lam * nxt)
        return ret, ret

    _, returns = jax.lax.scan(step, value[-1], (reward[1:], disc, value[1:]), reverse=True)
    return returns


class ReturnNorm(NamedTuple):
    """EMA of the 5th and 95th return percentiles, both starting at 0 (official ``jaxutils.py``,
    ``Moments``, ``perc_ema``)."""

    low: jax.Array
    high: jax.Array


def update_return_norm(
    norm: ReturnNorm, returns: jax.Array, cfg: ActorCriticConfig
) -> tuple[ReturnNorm, jax.Array]:
    """New EMA state and the scale S = max(1, high - low)."""
    flat = returns.reshape(-1)
    low = jnp.percentile(flat, cfg.retnorm_low)
    high = jnp.percentile(flat, cfg.retnorm_high)
    d = cfg.retnorm_decay
    norm = ReturnNorm(d * norm.low + (1 - d) * low, d * norm.high + (1 - d) * high)
    return norm, jnp.maximum(1.0 / cfg.retnorm_max, norm.high - norm.low)


def trajectory_weight(cont: jax.Array, gamma: float) -> jax.Array:
    """Discounted probability of still being alive: cumprod(gamma c)_t / gamma. (H + 1, K)."""
    return sg(jnp.cumprod(gamma * cont, 0) / gamma)
