"""The pure-functional R2I agent: parameters, optimisers, and the two jitted steps.

``Agent`` holds only static things (modules, optimisers, specs). All numbers live in a
``TrainState`` pytree. The two compiled functions are

* ``train_step(state, batch, key) -> (state, metrics)``: one world-model update
  (paper Eq. 4) followed by one actor-critic update on imagined rollouts that start
  from every posterior state of the batch (paper Appendix D);
* ``policy_step(params, carry, obs, is_first, key, deterministic) -> (carry, action)``:
  one acting step with the world model's one-step (recurrent) mode.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from gymnasium import spaces

from r2i_agent import distributions as dists
from r2i_agent.actor_critic import (
    Actor,
    Critic,
    ReturnNorm,
    Trajectory,
    imagine,
    lambda_returns,
    policy_log_prob,
    policy_sample,
    trajectory_weight,
    update_return_norm,
)
from r2i_agent.config import R2IConfig
from r2i_agent.sequence import State
from r2i_agent.spaces import action_spec, obs_spec
from r2i_agent.ssm import KERNELS
from r2i_agent.world_model import (
    WorldModel,
    encode_action,
    features,
    reward_mean,
    reward_scale,
    update_reward_rms,
    world_model_loss,
)

sg = jax.lax.stop_gradient

# S5 parameters get their own optimiser chain each, without weight decay (official
# ``jaxutils.py``, ``Optimizer``).
SSM_PARAM_NAMES = ("Lambda_re", "Lambda_im", "B", "C", "D", "log_step")
FLAG_KEYS = ("is_first", "is_last", "is_terminal")


class TrainState(NamedTuple):
    wm_params: Any
    wm_opt: Any
    actor_params: Any
    actor_opt: Any
    critic_params: Any
    critic_opt: Any
    slow_critic_params: Any
    return_norm: ReturnNorm
    reward_rms: jax.Array  # float32, EMA of the batch RMS of symlog(r) (reward_norm_floor)
    updates: jax.Array  # int32, train steps taken
    skipped: jax.Array  # int32 (3,), non-finite updates skipped: world model, actor, critic


@jax.jit
def split_key(key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """``jax.random.split(key)`` as a pair, in one dispatch: the host-side key streams (acting,
    ``predict``, evaluation) advance once per env step, and unpacking the split's array in
    Python costs two more dispatches (0.14 ms against 0.02 ms, timed by hand). The same keys."""
    new, sub = jax.random.split(key)
    return new, sub


def _kernel_mask(params: Any) -> Any:
    return jax.tree_util.tree_map_with_path(
        lambda path, _: getattr(path[-1], "key", None) == "kernel", params
    )


def adam_chain(lr: float, eps: float, clip: float, weight_decay: float = 0.0):
    """Global-norm clip -> Adam -> (decoupled weight decay) -> -lr (official ``jaxutils.py``,
    ``Optimizer``)."""
    parts = [optax.clip_by_global_norm(clip), optax.scale_by_adam(eps=eps)]
    if weight_decay:
        # Decoupled weight decay on dense/conv kernels only (official ``jaxutils.py``).
        parts.append(optax.add_decayed_weights(weight_decay, mask=_kernel_mask))
    parts.append(optax.scale(-lr))
    return optax.chain(*parts)


def world_model_optimizer(cfg: R2IConfig) -> optax.GradientTransformation:
    wm = cfg.world_model

    def label(path: tuple, _leaf: Any) -> str:
        name = getattr(path[-1], "key", str(path[-1]))
        return name if name in SSM_PARAM_NAMES else "default"

    groups = {
        name: adam_chain(wm.model_lr, wm.model_eps, wm.model_clip) for name in SSM_PARAM_NAMES
    }
    groups["default"] = adam_chain(wm.model_lr, wm.model_eps, wm.model_clip, wm.model_weight_decay)
    return optax.multi_transform(
        groups, lambda params: jax.tree_util.tree_map_with_path(label, params)
    )


def _all_finite(tree: Any) -> jax.Array:
    leaves = jax.tree.leaves(tree)
    return jnp.all(jnp.stack([jnp.all(jnp.isfinite(x)) for x in leaves]))


def guarded_update(
    tx: optax.GradientTransformation, grads: Any, opt_state: Any, params: Any, loss: jax.Array
) -> tuple[Any, Any, jax.Array]:
    """Apply an optax update only if the loss and every gradient are finite.

    Returns (params, opt_state, skipped) where ``skipped`` is 1 when the update was dropped.
    The choice is a ``lax.cond``, not a select per leaf: the same results, and much less
    compiled code (a select on every parameter and optimiser leaf made XLA repeat the Adam
    arithmetic in each one's fusion; benchmarks/results/compile_time).
    """
    finite = jnp.isfinite(loss) & _all_finite(grads)

    def apply(args: tuple[Any, Any, Any]) -> tuple[Any, Any]:
        grads, opt_state, params = args
        updates, new_opt = tx.update(grads, opt_state, params)
        return optax.apply_updates(params, updates), new_opt

    def skip(args: tuple[Any, Any, Any]) -> tuple[Any, Any]:
        return args[2], args[1]

    new_params, new_opt = jax.lax.cond(finite, apply, skip, (grads, opt_state, params))
    return new_params, new_opt, (~finite).astype(jnp.int32)


class Agent:
    """Static description of an R2I agent for one observation and action space."""

    def __init__(
        self, config: R2IConfig, observation_space: spaces.Space, action_space: spaces.Space
    ) -> None:
        self.config = config
        self.observation_space = observation_space
        self.action_space = action_space
        self.obs_spec = obs_spec(observation_space)
        self.act_spec = action_spec(action_space)
        wm_cfg, ac_cfg = config.world_model, config.actor_critic
        self.wm = WorldModel(wm_cfg, self.obs_spec, self.act_spec)
        self.actor = Actor(ac_cfg, self.act_spec)
        self.critic = Critic(ac_cfg, wm_cfg.reward_bins)
        self.wm_tx = world_model_optimizer(config)
        self.actor_tx = adam_chain(ac_cfg.actor_lr, ac_cfg.ac_eps, ac_cfg.actor_clip)
        self.critic_tx = adam_chain(ac_cfg.critic_lr, ac_cfg.ac_eps, ac_cfg.critic_clip)
        self.feature_kind = ac_cfg.policy_features
        self._carry_shapes: dict[str, tuple[tuple[int, ...], Any]] | None = None
        self.init = jax.jit(self._init)
        self.train_step = jax.jit(self._train_step, donate_argnums=0)
        self.policy_step = jax.jit(self._policy_step, static_argnames="deterministic")
        self._acting_params_jit = jax.jit(self._acting_params)

    # ------------------------------------------------------------------ shapes
    def dummy_batch(self, batch_size: int, batch_length: int) -> dict[str, np.ndarray]:
        """A zero batch with the replay's keys, shapes and dtypes."""
        lead = (batch_size, batch_length)
        batch = {k.name: np.zeros(lead + k.shape, k.dtype) for k in self.obs_spec.keys}
        batch["action"] = np.zeros(lead + self.action_shape, self.action_dtype)
        batch["reward"] = np.zeros(lead, np.float32)
        for flag in FLAG_KEYS:
            batch[flag] = np.zeros(lead, bool)
        batch["is_first"][:, 0] = True
        return batch

    @property
    def action_shape(self) -> tuple[int, ...]:
        return () if self.act_spec.discrete else (self.act_spec.size,)

    @property
    def action_dtype(self) -> type:
        return np.int64 if self.act_spec.discrete else np.float32

    # ------------------------------------------------------------------ init
    def _init(self, key: jax.Array) -> TrainState:
        """Fresh parameters and optimiser states (jitted as ``init``)."""
        wm_key, actor_key, critic_key, obs_key = jax.random.split(key, 4)
        batch = self.dummy_batch(1, 2)
        obs = {k.name: batch[k.name] for k in self.obs_spec.keys}
        wm_params = self.wm.init(
            wm_key, obs, batch["action"], batch["is_first"], obs_key, method=WorldModel.init_all
        )
        state = self.wm.apply(wm_params, (1,), method=WorldModel.initial)
        # The carry's shapes, known while tracing: initial_carry need not trace _init again.
        self._carry_shapes = {k: (tuple(v.shape[1:]), v.dtype) for k, v in state.items()}
        feat = features(state, self.feature_kind)
        actor_params = self.actor.init(actor_key, feat)
        critic_params = self.critic.init(critic_key, feat)
        return TrainState(
            wm_params=wm_params,
            wm_opt=self.wm_tx.init(wm_params),
            actor_params=actor_params,
            actor_opt=self.actor_tx.init(actor_params),
            critic_params=critic_params,
            critic_opt=self.critic_tx.init(critic_params),
            slow_critic_params=jax.tree.map(jnp.copy, critic_params),
            return_norm=ReturnNorm(jnp.zeros((), jnp.float32), jnp.zeros((), jnp.float32)),
            reward_rms=jnp.zeros((), jnp.float32),
            updates=jnp.zeros((), jnp.int32),
            skipped=jnp.zeros((3,), jnp.int32),
        )

    # ------------------------------------------------------------------ acting
    def initial_carry(self, n_envs: int) -> dict[str, np.ndarray]:
        """A zero policy carry for ``n_envs`` envs; pass ``is_first=True`` on its first use."""
        if self._carry_shapes is None:  # set by tracing _init (init or its eval_shape)
            jax.eval_shape(self._init, jax.random.key(0))
        carry = {
            k: np.zeros((n_envs, *shape), dtype) for k, (shape, dtype) in self._carry_shapes.items()
        }
        carry["action"] = np.zeros((n_envs, *self.action_shape), self.action_dtype)
        return carry

    def acting_params(self, wm_params: Any, actor_params: Any) -> tuple[Any, Any]:
        """``policy_step``'s parameters: the world model's, plus the S3M layers' step kernels
        Λ̄, B̄ and C̃ as real matrices (``ssm.step_kernels``); the GRU's are returned as given.

        The kernels depend on the parameters alone. Computed here once per parameter update,
        they are not recomputed at every env step. ``policy_step`` gives the same results with
        the plain parameters (tests/test_agent.py); only its cost differs.
        """
        if self.config.world_model.sequence_model != "s3m":
            return wm_params, actor_params
        return self._acting_params_jit(wm_params, actor_params)

    def _acting_params(self, wm_params: Any, actor_params: Any) -> tuple[Any, Any]:
        state = self.wm.apply(wm_params, (1,), method=WorldModel.initial)
        action = encode_action(self.act_spec, np.zeros((1, *self.action_shape), self.action_dtype))
        _, kernels = self.wm.apply(
            wm_params, state, action, jax.random.key(0), method=WorldModel.img_step,
            mutable=[KERNELS],
        )  # fmt: skip
        return {**wm_params, **kernels}, actor_params

    def _policy_step(
        self,
        params: tuple[Any, Any],
        carry: dict[str, jax.Array],
        obs: dict[str, jax.Array],
        is_first: jax.Array,
        key: jax.Array,
        deterministic: bool = False,
    ) -> tuple[dict[str, jax.Array], jax.Array]:
        """One acting step: posterior at o_t from (carry, a_{t-1}), then a_t ~ pi."""
        wm_params, actor_params = params
        obs_key, act_key = jax.random.split(key)
        carry = dict(carry)
        prev_action = encode_action(self.act_spec, carry.pop("action"))
        embed = self.wm.apply(wm_params, obs, 1, method=WorldModel.encode)
        post, _ = self.wm.apply(
            wm_params, carry, prev_action, embed, is_first, obs_key, method=WorldModel.obs_step
        )
        raw = self.actor.apply(actor_params, features(post, self.feature_kind))
        action = policy_sample(self.act_spec, raw, act_key, deterministic).action
        return {**post, "action": action}, action

    # ------------------------------------------------------------------ training
    def _train_step(
        self, state: TrainState, batch: dict[str, jax.Array], key: jax.Array
    ) -> tuple[TrainState, dict[str, jax.Array]]:
        wm_key, ac_key, start_key = jax.random.split(key, 3)
        wm_cfg = self.config.world_model
        reward_rms = update_reward_rms(
            wm_cfg, state.reward_rms, batch["reward"], state.updates == 0
        )
        state = state._replace(reward_rms=reward_rms)
        # Named scopes only label the XLA ops (profiles: benchmarks/xla_options.py).
        with jax.named_scope("world_model"):
            (wm_loss, (metrics, post)), wm_grads = jax.value_and_grad(
                world_model_loss, has_aux=True
            )(state.wm_params, self.wm, batch, wm_key, reward_scale(wm_cfg, reward_rms))
        with jax.named_scope("update"):
            wm_params, wm_opt, wm_skip = guarded_update(
                self.wm_tx, wm_grads, state.wm_opt, state.wm_params, wm_loss
            )
        metrics["loss/world_model"] = wm_loss
        metrics["grad_norm/world_model"] = optax.tree.norm(wm_grads)

        # Imagination starts from every posterior state: (B, T, ...) -> (B * T, ...), or from
        # ``imag_starts`` of them drawn without replacement.
        start = jax.tree.map(lambda x: sg(x.reshape((-1, *x.shape[2:]))), post)
        start_cont = 1.0 - batch["is_terminal"].reshape(-1).astype(jnp.float32)
        n_starts = self.config.actor_critic.imag_starts
        if 0 < n_starts < start_cont.shape[0]:
            pick = jax.random.permutation(start_key, start_cont.shape[0])[:n_starts]
            start = jax.tree.map(lambda x: x[pick], start)
            start_cont = start_cont[pick]
        # REINFORCE needs no gradient through the rollout: imagine once, outside the grad.
        traj = None
        if self.act_spec.discrete:
            with jax.named_scope("imagination"):
                traj = self.imagine(wm_params, state.actor_params, start, ac_key)
        with jax.named_scope("actor"):
            (actor_loss, aux), actor_grads = jax.value_and_grad(self._actor_loss, has_aux=True)(
                state.actor_params, state, wm_params, start, start_cont, ac_key, traj
            )
        with jax.named_scope("update"):
            actor_params, actor_opt, actor_skip = guarded_update(
                self.actor_tx, actor_grads, state.actor_opt, state.actor_params, actor_loss
            )
        traj_feat, returns, weight, return_norm, ac_metrics = aux
        # A skipped (non-finite) actor update must not poison the return statistics either.
        return_norm = jax.tree.map(
            lambda new, old: jnp.where(actor_skip, old, new), return_norm, state.return_norm
        )
        metrics.update(ac_metrics)
        metrics["grad_norm/actor"] = optax.tree.norm(actor_grads)

        with jax.named_scope("critic"):
            critic_loss, critic_grads = jax.value_and_grad(self._critic_loss)(
                state.critic_params, state.slow_critic_params, traj_feat, returns, weight
            )
        with jax.named_scope("update"):
            critic_params, critic_opt, critic_skip = guarded_update(
                self.critic_tx, critic_grads, state.critic_opt, state.critic_params, critic_loss
            )
        metrics["loss/critic"] = critic_loss
        metrics["grad_norm/critic"] = optax.tree.norm(critic_grads)

        frac = self.config.actor_critic.slow_critic_fraction
        slow = jax.tree.map(
            lambda s, o: (1 - frac) * s + frac * o, state.slow_critic_params, critic_params
        )
        skipped = state.skipped + jnp.stack([wm_skip, actor_skip, critic_skip])
        metrics["train/skipped_updates"] = skipped.sum()
        new_state = TrainState(
            wm_params=wm_params,
            wm_opt=wm_opt,
            actor_params=actor_params,
            actor_opt=actor_opt,
            critic_params=critic_params,
            critic_opt=critic_opt,
            slow_critic_params=slow,
            return_norm=return_norm,
            reward_rms=reward_rms,
            updates=state.updates + 1,
            skipped=skipped,
        )
        return new_state, metrics

    def _actor_loss(
        self,
        actor_params: Any,
        state: TrainState,
        wm_params: Any,
        start: State,
        start_cont: jax.Array,
        key: jax.Array,
        traj: Trajectory | None = None,
    ):
        """REINFORCE (discrete) or dynamics backprop (Box) with a fixed entropy bonus (Eq. D).

        ``traj`` is the rollout imagined beforehand for REINFORCE; for Box actions it is
        imagined here so that the return's gradient flows through the dynamics.
        """
        cfg = self.config.actor_critic
        if traj is None:
            traj = self.imagine(wm_params, actor_params, start, key)
        states, actions = traj
        feat = features(states, self.feature_kind)  # (H + 1, K, F)
        reward_logits, cont_logit = self.wm.apply(
            wm_params,
            features(states, self.config.world_model.head_features),
            method=WorldModel.heads,
        )
        wm_cfg = self.config.world_model
        reward = reward_mean(wm_cfg, reward_logits, reward_scale(wm_cfg, state.reward_rms))
        bins = dists.twohot_bins(wm_cfg.reward_bins)
        cont = (cont_logit > 0).astype(jnp.float32).at[0].set(start_cont)
        value_feat = sg(feat) if self.act_spec.discrete else feat
        value = dists.twohot_mean(self.critic.apply(state.critic_params, value_feat), bins)
        returns = lambda_returns(reward, cont, value, cfg.gamma, cfg.lam)  # (H, K)
        weight = trajectory_weight(cont, cfg.gamma)[:-1]
        return_norm, scale = update_return_norm(state.return_norm, sg(returns), cfg)
        advantage = (returns - value[:-1]) / sg(scale)
        policy = policy_log_prob(
            self.act_spec, self.actor.apply(actor_params, sg(feat[:-1])), sg(actions)
        )
        objective = policy.log_prob * sg(advantage) if self.act_spec.discrete else advantage
        loss = -(weight * (objective + cfg.entropy * policy.entropy)).mean()
        metrics = {
            "loss/actor": loss,
            "actor/entropy": policy.entropy.mean(),
            "actor/return_mean": returns.mean(),
            "actor/return_scale": scale,
            "actor/advantage_mean": advantage.mean(),
            "actor/advantage_std": advantage.std(),
            "actor/imag_reward_mean": reward[1:].mean(),
            "actor/imag_cont_mean": cont[1:].mean(),
            "critic/value_mean": value.mean(),
        }
        return loss, (sg(feat[:-1]), sg(returns), weight, return_norm, metrics)

    def imagine(self, wm_params: Any, actor_params: Any, start: State, key: jax.Array):
        """H imagined steps from every start state (one-step SSM mode)."""
        horizon = self.config.actor_critic.imag_horizon
        return imagine(
            self.wm, wm_params, self.actor, actor_params, self.feature_kind, start, horizon, key
        )

    def _critic_loss(
        self,
        critic_params: Any,
        slow_params: Any,
        feat: jax.Array,
        returns: jax.Array,
        weight: jax.Array,
    ) -> jax.Array:
        """Twohot NLL of the lambda-return plus the slow-critic regulariser (official
        ``agent.py``, ``VFunction.loss``)."""
        cfg = self.config.actor_critic
        bins = dists.twohot_bins(self.config.world_model.reward_bins)
        logits = self.critic.apply(critic_params, feat)
        slow_value = dists.twohot_mean(self.critic.apply(slow_params, feat), bins)
        nll = dists.twohot_nll(logits, returns, bins)
        reg = dists.twohot_nll(logits, sg(slow_value), bins)
        return (weight * (nll + cfg.slow_critic_reg * reg)).mean()
