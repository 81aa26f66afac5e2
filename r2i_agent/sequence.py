"""The two sequence models behind one interface: R2I's S3M and DreamerV3's GRU-RSSM.

A latent state is a dict of arrays with leading batch dims ``(...)``:

* ``deter``: float32 (..., D), the output state h_t;
* ``stoch``: float32 (..., S, K), one-hot z_t (straight-through);
* ``logit``: float32 (..., S, K), the unimix logits z_t was drawn from;
* ``hidden``: complex64 (..., L, P), the SSM states x_t of all layers (S3M only).

Both models provide ``initial``, ``img_step`` (prior, one step), ``obs_step`` (posterior
for acting, one step, with resets) and ``posterior_logits``. The S3M's posterior
q(z_t | o_t) is non-recurrent, so its ``observe`` runs over whole sequences with the
resettable parallel scan (paper §3.1); the GRU's posterior q(z_t | h_t, o_t) is
recurrent and ``world_model.observe`` steps it with ``lax.scan``.
"""

from __future__ import annotations

import flax.linen as nn
import jax
import jax.numpy as jnp

from r2i_agent import distributions as dists
from r2i_agent.config import WorldModelConfig
from r2i_agent.nets import Dense, fan_avg_init
from r2i_agent.ssm import SSMStack

State = dict[str, jax.Array]


def _where_first(is_first: jax.Array, initial: jax.Array, value: jax.Array) -> jax.Array:
    """``initial`` where ``is_first`` (..., T or ...), broadcasting over trailing dims."""
    mask = is_first.reshape(is_first.shape + (1,) * (value.ndim - is_first.ndim))
    return jnp.where(mask, initial, value)


def reset_state(state: State, initial: State, is_first: jax.Array) -> State:
    """Replace each entry of ``state`` by the initial state where ``is_first``."""
    return {k: _where_first(is_first, initial[k], v) for k, v in state.items()}


class _LatentHeads(nn.Module):
    """Shared pieces of both models: the categorical prior/posterior heads and z sampling."""

    cfg: WorldModelConfig

    def setup(self) -> None:
        cfg = self.cfg
        latent = cfg.stoch * cfg.classes
        self.img_out = Dense(cfg.units)
        # The *_stats layers keep the official Linear's default init, uniform fan-avg
        # (``ssm_nets.py``).
        self.img_stats = Dense(latent, norm=False, act=False, init="uniform")
        self.obs_out = Dense(cfg.units)
        self.obs_stats = Dense(latent, norm=False, act=False, init="uniform")

    def _logits(self, x: jax.Array) -> jax.Array:
        logits = x.reshape((*x.shape[:-1], self.cfg.stoch, self.cfg.classes))
        return dists.unimix_logits(logits, self.cfg.unimix)

    def prior_logits(self, deter: jax.Array) -> jax.Array:
        """p(z_t | h_t): (..., D) -> (..., S, K)."""
        return self._logits(self.img_stats(self.img_out(deter)))

    def posterior_from(self, x: jax.Array) -> jax.Array:
        return self._logits(self.obs_stats(self.obs_out(x)))

    def _initial_state(self, batch_shape: tuple[int, ...], **extra: jax.Array) -> State:
        """deter = tanh(w) (learned ``init_deter``), z = the prior's mode there, plus ``extra``."""
        deter = jnp.tanh(self.init_deter)
        logit = self.prior_logits(deter)
        stoch = jax.nn.one_hot(jnp.argmax(logit, -1), self.cfg.classes)
        state = {"deter": deter, "stoch": stoch, "logit": logit, **extra}
        return jax.tree.map(lambda x: jnp.broadcast_to(x, batch_shape + x.shape), state)

    def obs_step(
        self,
        state: State,
        prev_action: jax.Array,
        embed: jax.Array,
        is_first: jax.Array,
        key: jax.Array,
    ) -> tuple[State, State]:
        """Acting step: reset where ``is_first``, prior step ``img_step``, then the posterior.

        Shared by both models; each provides ``initial``, ``img_step`` and ``posterior_logits``.
        """
        prior_key, post_key = jax.random.split(key)
        state = reset_state(state, self.initial(is_first.shape), is_first)
        prev_action = _where_first(is_first, jnp.zeros_like(prev_action), prev_action)
        prior = self.img_step(state, prev_action, prior_key)
        logit = self.posterior_logits(prior["deter"], embed)
        post = {**prior, "logit": logit, "stoch": dists.sample_onehot(post_key, logit)}
        return post, prior


class S3M(_LatentHeads):
    """R2I's sequence model: u_t = f(z_{t-1}, a_{t-1}) -> L SSM layers -> h_t (paper §3.1)."""

    def setup(self) -> None:
        super().setup()
        cfg = self.cfg
        self.img_in = Dense(cfg.units)
        self.stack = SSMStack(
            n_layers=cfg.ssm.n_layers,
            state_size=cfg.ssm.state_size,
            n_blocks=cfg.ssm.n_blocks,
            dt_min=cfg.ssm.dt_min,
            dt_max=cfg.ssm.dt_max,
            discretization=cfg.ssm.discretization,
            c_init=cfg.ssm.c_init,
            clip_eigs=cfg.ssm.clip_eigs,
        )
        self.out_proj = nn.Dense(cfg.deter, kernel_init=fan_avg_init(1.0))
        shape = (cfg.ssm.n_layers, cfg.ssm.state_size)
        self.init_deter = self.param("init_deter", nn.initializers.zeros, (cfg.deter,))
        self.init_hidden_re = self.param("init_hidden_re", nn.initializers.zeros, shape)
        self.init_hidden_im = self.param("init_hidden_im", nn.initializers.zeros, shape)

    def _x_init(self) -> jax.Array:
        return (self.init_hidden_re + 1j * self.init_hidden_im).astype(jnp.complex64)

    def initial(self, batch_shape: tuple[int, ...]) -> State:
        """The learned initial state: deter tanh(w), hidden x_init, stoch the prior mode."""
        return self._initial_state(batch_shape, hidden=self._x_init())

    def _input(self, stoch: jax.Array, action: jax.Array) -> jax.Array:
        flat = stoch.reshape((*stoch.shape[:-2], -1))
        return self.img_in(jnp.concatenate([flat, action], -1))

    def _output(self, y: jax.Array, hidden: jax.Array, key: jax.Array) -> State:
        deter = jax.nn.silu(self.out_proj(y))
        logit = self.prior_logits(deter)
        stoch = dists.sample_onehot(key, logit)
        return {"deter": deter, "stoch": stoch, "logit": logit, "hidden": hidden}

    def posterior_logits(self, deter: jax.Array, embed: jax.Array) -> jax.Array:
        """q(z_t | o_t): non-recurrent, ``deter`` is ignored."""
        del deter
        return self.posterior_from(embed)

    def img_step(self, state: State, action: jax.Array, key: jax.Array) -> State:
        """One prior step (imagination): x_t = SSM(x_{t-1}, u_t), h_t, z_t ~ p(z_t | h_t)."""
        u = self._input(state["stoch"], action)
        no_reset = jnp.zeros(u.shape[:-1], bool)
        y, hidden = self.stack.step(u, no_reset, state["hidden"], self._x_init())
        return self._output(y, hidden, key)

    def observe(
        self,
        embed: jax.Array,
        prev_action: jax.Array,
        is_first: jax.Array,
        state0: State,
        key: jax.Array,
        mode: str = "parallel",
    ) -> tuple[State, State]:
        """All steps at once: embed (B, T, E), a_{t-1} (B, T, A), is_first (B, T) -> (B, T, ...).

        z_{t-1} and a_{t-1} are masked at ``is_first`` and the SSM state is reset there to
        the learned x_init, exactly as ``obs_step`` does one step at a time.
        """
        post_key, prior_key = jax.random.split(key)
        post_logit = self.posterior_logits(None, embed)
        post_stoch = dists.sample_onehot(post_key, post_logit)
        initial = self.initial(is_first.shape)
        prev_stoch = jnp.concatenate([state0["stoch"][:, None], post_stoch[:, :-1]], 1)
        prev_stoch = _where_first(is_first, initial["stoch"], prev_stoch)
        prev_action = _where_first(is_first, jnp.zeros_like(prev_action), prev_action)
        u = self._input(prev_stoch, prev_action)
        y, hidden = self.stack(u, is_first, state0["hidden"], self._x_init(), mode=mode)
        prior = self._output(y, hidden, prior_key)
        post = {**prior, "logit": post_logit, "stoch": post_stoch}
        return post, prior


class GRUCell(nn.Module):
    """DreamerV3's LayerNorm GRU with the update gate biased towards keeping the state."""

    deter: int

    @nn.compact
    def __call__(self, x: jax.Array, deter: jax.Array) -> jax.Array:
        parts = Dense(3 * self.deter, act=False)(jnp.concatenate([x, deter], -1))
        reset, cand, update = jnp.split(parts, 3, -1)
        reset = jax.nn.sigmoid(reset)
        cand = jnp.tanh(reset * cand)
        update = jax.nn.sigmoid(update - 1.0)
        return update * cand + (1 - update) * deter


class GRURSSM(_LatentHeads):
    """DreamerV3's RSSM: h_t = GRU(h_{t-1}, z_{t-1}, a_{t-1}), q(z_t | h_t, o_t), p(z_t | h_t)."""

    def setup(self) -> None:
        super().setup()
        self.img_in = Dense(self.cfg.units)
        self.cell = GRUCell(self.cfg.deter)
        self.init_deter = self.param("init_deter", nn.initializers.zeros, (self.cfg.deter,))

    def initial(self, batch_shape: tuple[int, ...]) -> State:
        """The learned initial state: deter tanh(w), stoch the prior mode."""
        return self._initial_state(batch_shape)

    def posterior_logits(self, deter: jax.Array, embed: jax.Array) -> jax.Array:
        return self.posterior_from(jnp.concatenate([deter, embed], -1))

    def img_step(self, state: State, action: jax.Array, key: jax.Array) -> State:
        flat = state["stoch"].reshape((*state["stoch"].shape[:-2], -1))
        x = self.img_in(jnp.concatenate([flat, action], -1))
        deter = self.cell(x, state["deter"])
        logit = self.prior_logits(deter)
        return {"deter": deter, "stoch": dists.sample_onehot(key, logit), "logit": logit}


def make_sequence_model(cfg: WorldModelConfig) -> nn.Module:
    """``s3m`` (R2I) or ``gru`` (DreamerV3), chosen by ``cfg.sequence_model``."""
    return S3M(cfg) if cfg.sequence_model == "s3m" else GRURSSM(cfg)
