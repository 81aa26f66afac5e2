"""The world model: encoder, sequence model, heads, and its loss (paper §3.1, Eq. 1-4; official
``agent.py``, ``WorldModel.loss``).

Shapes: B batch, T replay length, E embedding, A action encoding, S x K latents.
The batch dict holds the observation keys, ``action`` (B, T) int or (B, T, A) float,
``reward`` (B, T), ``is_first``, ``is_last``, ``is_terminal`` (B, T) bool. Step t holds
o_t, the reward received on arriving at o_t, and the action chosen at o_t.
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from r2i_agent import distributions as dists
from r2i_agent.config import WorldModelConfig
from r2i_agent.nets import MLP, ConvDecoder, ConvEncoder
from r2i_agent.sequence import State, make_sequence_model
from r2i_agent.spaces import ActionSpec, ObsKey, ObsSpec

sg = jax.lax.stop_gradient


def encode_action(spec: ActionSpec, action: jax.Array) -> jax.Array:
    """Core action -> the float vector fed to the sequence model: one-hot, or a / max(1, |a|)."""
    if spec.discrete:
        return jax.nn.one_hot(action, spec.size, dtype=jnp.float32)
    action = action.astype(jnp.float32)
    return action / sg(jnp.maximum(1.0, jnp.abs(action)))


def _vector_input(
    key: ObsKey, value: jax.Array, lead: int, symlog_onehot: bool = True
) -> jax.Array:
    """One non-image observation entry -> float32 (..., size): a symlog vector, or a one-hot,
    symlogged too (0 or log 2) with ``symlog_onehot`` as the official code's ``symlog_inputs``
    and ``symlog_mse`` do with every vector key (official ``jaxutils.py``)."""
    batch_shape = value.shape[:lead]
    if key.kind == "onehot":
        value = value.reshape((*batch_shape, len(key.nvec))).astype(jnp.int32)
        parts = [jax.nn.one_hot(value[..., i], n) for i, n in enumerate(key.nvec)]
        onehot = jnp.concatenate(parts, -1)
        return dists.symlog(onehot) if symlog_onehot else onehot
    return dists.symlog(value.reshape((*batch_shape, -1)).astype(jnp.float32))


def _image_input(key: ObsKey, value: jax.Array) -> jax.Array:
    """uint8 image -> float32 (..., H, W, C) in [-0.5, 0.5]."""
    image = value.astype(jnp.float32) / 255.0 - 0.5
    if key.channels_first:
        image = jnp.moveaxis(image, -3, -1)
    return image


def decoder_targets(
    obs_spec: ObsSpec, obs: dict[str, jax.Array], lead: int, symlog_onehot: bool = True
) -> dict[str, jax.Array]:
    """Targets the decoder regresses: symlog vectors, (symlog) one-hots, images in [-0.5, 0.5]."""
    targets = {}
    for key in obs_spec.keys:
        if key.kind == "image":
            targets[key.name] = _image_input(key, obs[key.name])
        else:
            targets[key.name] = _vector_input(key, obs[key.name], lead, symlog_onehot)
    return targets


def features(state: State, which: str = "output") -> jax.Array:
    """Actor/critic/head inputs (paper §3.1; official ``actor.inputs``): output (z, h), hidden
    (z, x) or full (z, h, x).

    Complex x becomes [Re, Im] interleaved per state, layer-major. A GRU has no separate x:
    its recurrent state is h, so "hidden" and "full" fall back to (z, h).
    """
    stoch = state["stoch"].reshape((*state["stoch"].shape[:-2], -1))
    if which == "output" or "hidden" not in state:
        return jnp.concatenate([stoch, state["deter"]], -1)
    hidden = state["hidden"]
    x = jnp.stack([hidden.real, hidden.imag], -1).reshape((*hidden.shape[:-2], -1))
    if which == "hidden":
        return jnp.concatenate([stoch, x], -1)
    return jnp.concatenate([stoch, state["deter"], x], -1)


class WorldModel(nn.Module):
    """Parameters and per-step maths of the world model; the losses are pure functions below."""

    cfg: WorldModelConfig
    obs_spec: ObsSpec
    act_spec: ActionSpec

    def setup(self) -> None:
        cfg = self.cfg
        vec = self.obs_spec.vector_keys
        self.vector_encoder = MLP(cfg.encoder_layers, cfg.encoder_units) if vec else None
        self.image_encoder = ConvEncoder(cfg.cnn_depth) if self.obs_spec.image_keys else None
        self.dynamics = make_sequence_model(cfg)
        self.vector_decoders = {
            key.name: MLP(cfg.decoder_layers, cfg.decoder_units, out=key.size) for key in vec
        }
        self.image_decoders = {
            key.name: ConvDecoder(key.image_hwc, cfg.cnn_depth) for key in self.obs_spec.image_keys
        }
        reward_out = cfg.reward_bins if cfg.reward_head == "twohot" else 1
        self.reward_head = MLP(
            cfg.head_layers, cfg.head_units, out=reward_out, outscale=cfg.reward_outscale
        )
        self.cont_head = MLP(cfg.head_layers, cfg.head_units, out=1)

    # ---------------------------------------------------------------- encoder / decoder
    def encode(self, obs: dict[str, jax.Array], lead: int) -> jax.Array:
        """Observation dict with ``lead`` batch dims -> embedding (..., E)."""
        parts = []
        if self.vector_encoder is not None:
            symlog_onehot = self.cfg.symlog_onehot
            inputs = [
                _vector_input(k, obs[k.name], lead, symlog_onehot)
                for k in self.obs_spec.vector_keys
            ]
            parts.append(self.vector_encoder(jnp.concatenate(inputs, -1)))
        if self.image_encoder is not None:
            images = [_image_input(k, obs[k.name]) for k in self.obs_spec.image_keys]
            parts.append(self.image_encoder(jnp.concatenate(images, -1)))
        return jnp.concatenate(parts, -1)

    def decode(self, feat: jax.Array) -> dict[str, jax.Array]:
        out = {name: dec(feat) for name, dec in self.vector_decoders.items()}
        out.update({name: dec(feat) for name, dec in self.image_decoders.items()})
        return out

    def heads(self, feat: jax.Array) -> tuple[jax.Array, jax.Array]:
        """Reward head output (..., bins or 1; see :func:`reward_mean`) and continue logit (...)."""
        return self.reward_head(feat), self.cont_head(feat)[..., 0]

    # ---------------------------------------------------------------- dynamics
    def initial(self, batch_shape: tuple[int, ...]) -> State:
        return self.dynamics.initial(batch_shape)

    def img_step(self, state: State, action: jax.Array, key: jax.Array) -> State:
        return self.dynamics.img_step(state, action, key)

    def prior_logits(self, deter: jax.Array) -> jax.Array:
        return self.dynamics.prior_logits(deter)

    def obs_step(
        self, state: State, prev_action: jax.Array, embed: jax.Array, is_first: jax.Array, key
    ) -> tuple[State, State]:
        return self.dynamics.obs_step(state, prev_action, embed, is_first, key)

    def observe_parallel(
        self, embed: jax.Array, prev_action: jax.Array, is_first: jax.Array, state0: State, key
    ) -> tuple[State, State]:
        return self.dynamics.observe(embed, prev_action, is_first, state0, key, self.cfg.ssm.scan)

    def init_all(self, obs: dict[str, jax.Array], action: jax.Array, is_first: jax.Array, key):
        """Touch every submodule once (used by ``init``)."""
        embed = self.encode(obs, 2)
        state0 = self.initial(is_first.shape[:1])
        act = encode_action(self.act_spec, action)
        post, _ = self.obs_step(state0, act[:, 0], embed[:, 0], is_first[:, 0], key)
        self.img_step(post, act[:, 0], key)
        feat = features(post, self.cfg.head_features)
        self.heads(feat)
        self.decode(feat)
        if self.cfg.sequence_model == "s3m":
            self.observe_parallel(embed, act, is_first, state0, key)
        return feat


def observe(
    wm: WorldModel,
    params: Any,
    embed: jax.Array,
    prev_action: jax.Array,
    is_first: jax.Array,
    state0: State,
    key: jax.Array,
) -> tuple[State, State]:
    """Posterior and prior states for a whole sequence, (B, T, ...).

    S3M: one parallel pass (resettable scan). GRU: its recurrent posterior, stepped by
    ``lax.scan`` over T.
    """
    if wm.cfg.sequence_model == "s3m":
        return wm.apply(
            params, embed, prev_action, is_first, state0, key, method=WorldModel.observe_parallel
        )

    def step(state: State, inputs: tuple) -> tuple[State, tuple[State, State]]:
        emb, act, first, k = inputs
        post, prior = wm.apply(params, state, act, emb, first, k, method=WorldModel.obs_step)
        return post, (post, prior)

    keys = jax.random.split(key, embed.shape[1])
    time_major = (jnp.swapaxes(embed, 0, 1), jnp.swapaxes(prev_action, 0, 1), is_first.T, keys)
    _, (post, prior) = jax.lax.scan(step, state0, time_major)
    swap = lambda x: jnp.swapaxes(x, 0, 1)  # noqa: E731
    return jax.tree.map(swap, post), jax.tree.map(swap, prior)


def shifted_actions(act_spec: ActionSpec, action: jax.Array) -> jax.Array:
    """a_{t-1} for every t: (B, T[, A]) -> (B, T, A) encoded, zero at t = 0."""
    encoded = encode_action(act_spec, action)
    return jnp.concatenate([jnp.zeros_like(encoded[:, :1]), encoded[:, :-1]], 1)


def observe_batch(
    wm: WorldModel, params: Any, batch: dict[str, jax.Array], key: jax.Array
) -> tuple[State, State]:
    """:func:`observe` on a replay batch: encode o_t, shift the actions, start from x_init."""
    obs = {k.name: batch[k.name] for k in wm.obs_spec.keys}
    embed = wm.apply(params, obs, 2, method=WorldModel.encode)
    state0 = wm.apply(params, batch["is_first"].shape[:1], method=WorldModel.initial)
    prev_action = shifted_actions(wm.act_spec, batch["action"])
    return observe(wm, params, embed, prev_action, batch["is_first"], state0, key)


def world_model_loss(
    params: Any,
    wm: WorldModel,
    batch: dict[str, jax.Array],
    key: jax.Array,
    reward_scale: jax.Array | float = 1.0,
) -> tuple[jax.Array, tuple[dict[str, jax.Array], State]]:
    """Eq. 4: prediction + 0.5 max(1, KL_dyn) + 0.1 max(1, KL_rep), averaged over (B, T).

    ``reward_scale`` is s of :func:`reward_loss` (see :func:`reward_scale`). Returns the loss and
    (per-term means, the posterior states (B, T, ...)).
    """
    cfg = wm.cfg
    obs = {k.name: batch[k.name] for k in wm.obs_spec.keys}
    post, prior = observe_batch(wm, params, batch, key)

    feat = features(post, cfg.head_features)
    recon = wm.apply(params, feat, method=WorldModel.decode)
    reward_logits, cont_logit = wm.apply(params, feat, method=WorldModel.heads)
    targets = decoder_targets(wm.obs_spec, obs, 2, cfg.symlog_onehot)

    terms: dict[str, jax.Array] = {}
    for key_spec in wm.obs_spec.keys:
        name = key_spec.name
        err = (recon[name] - targets[name]) ** 2
        terms[f"dec/{name}"] = err.reshape((*err.shape[:2], -1)).sum(-1)
    terms["rew"] = reward_loss(
        cfg, reward_logits, batch["reward"].astype(jnp.float32), reward_scale
    )
    cont_target = 1.0 - batch["is_terminal"].astype(jnp.float32)
    terms["con"] = optax_sigmoid_bce(cont_logit, cont_target)
    prior_logit = prior["logit"]
    if cfg.prior_stop_grad:  # the dynamics KL trains the prior head only, not the S3M/GRU
        prior_logit = wm.apply(params, sg(post["deter"]), method=WorldModel.prior_logits)
    kl_dyn = dists.categorical_kl(sg(post["logit"]), prior_logit)
    kl_rep = dists.categorical_kl(post["logit"], sg(prior_logit))
    terms["dyn"] = jnp.maximum(kl_dyn, cfg.free_nats)
    terms["rep"] = jnp.maximum(kl_rep, cfg.free_nats)

    scales = {"dyn": cfg.dyn_scale, "rep": cfg.rep_scale}
    loss = sum(scales.get(name, 1.0) * term for name, term in terms.items()).mean()
    metrics = {f"loss/{name}": term.mean() for name, term in terms.items()}
    metrics["wm/kl_dyn"] = kl_dyn.mean()
    metrics["wm/kl_rep"] = kl_rep.mean()
    metrics["wm/post_entropy"] = dists.categorical_entropy(post["logit"]).sum(-1).mean()
    metrics["wm/prior_entropy"] = dists.categorical_entropy(prior_logit).sum(-1).mean()
    metrics["wm/reward_pred"] = reward_mean(cfg, reward_logits, reward_scale).mean()
    return loss, (metrics, post)


def reward_loss(
    cfg: WorldModelConfig, out: jax.Array, reward: jax.Array, scale: jax.Array | float = 1.0
) -> jax.Array:
    """-log p(r): twohot NLL over symlog bins (``jaxutils.py``), or (out - symlog(r) / s)^2."""
    if cfg.reward_head == "symlog_mse":
        return (out[..., 0] - dists.symlog(reward) / sg(scale)) ** 2
    return dists.twohot_nll(out, reward, dists.twohot_bins(cfg.reward_bins))


def reward_mean(cfg: WorldModelConfig, out: jax.Array, scale: jax.Array | float = 1.0) -> jax.Array:
    """The predicted reward from the reward head's output (..., bins or 1) -> (...)."""
    if cfg.reward_head == "symlog_mse":
        return dists.symexp(out[..., 0] * scale)
    return dists.twohot_mean(out, dists.twohot_bins(cfg.reward_bins))


def update_reward_rms(
    cfg: WorldModelConfig, rms: jax.Array, reward: jax.Array, first: jax.Array
) -> jax.Array:
    """EMA of the batch RMS of symlog(r); ``first`` (the first update) takes the batch's RMS.

    A non-finite batch leaves the statistic unchanged.
    """
    batch_rms = jnp.sqrt(jnp.mean(dists.symlog(reward.astype(jnp.float32)) ** 2))
    new = jnp.where(
        first, batch_rms, cfg.reward_norm_decay * rms + (1 - cfg.reward_norm_decay) * batch_rms
    )
    return jnp.where(jnp.isfinite(batch_rms), new, rms)


def reward_scale(cfg: WorldModelConfig, rms: jax.Array) -> jax.Array | float:
    """s of :func:`reward_loss`: max(rms, ``reward_norm_floor``), or 1 when that is 0 (off)."""
    if cfg.reward_norm_floor <= 0:
        return 1.0
    return jnp.maximum(rms, cfg.reward_norm_floor)


def optax_sigmoid_bce(logit: jax.Array, target: jax.Array) -> jax.Array:
    """Bernoulli NLL of ``target`` under sigmoid(``logit``)."""
    return jnp.maximum(logit, 0) - logit * target + jnp.log1p(jnp.exp(-jnp.abs(logit)))
