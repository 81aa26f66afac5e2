"""The world model trained alone (the studies ``memory_capacity`` and ``memory_diagnosis``):
one jitted update of Eq. 4's loss with the guarded Adam step, and the readout of a batch's
posterior states and predicted rewards."""

from __future__ import annotations

from typing import Any


def make_update(agent: Any) -> Any:
    """One jitted world-model update: Eq. 4's loss on a batch, the guarded Adam step;
    ``update(params, opt, reward_rms, batch, key) -> (params, opt, reward_rms, metrics)``."""
    import jax

    from r2i_agent import world_model as wm_lib
    from r2i_agent.agent import guarded_update

    wm_cfg = agent.config.world_model

    def update(params, opt, rms, batch, key):
        rms = wm_lib.update_reward_rms(wm_cfg, rms, batch["reward"], rms == 0)
        scale = wm_lib.reward_scale(wm_cfg, rms)

        def loss(p):
            value, (metrics, _) = wm_lib.world_model_loss(p, agent.wm, batch, key, scale)
            return value, metrics

        (value, metrics), grads = jax.value_and_grad(loss, has_aux=True)(params)
        params, opt, _ = guarded_update(agent.wm_tx, grads, opt, params, value)
        return params, opt, rms, metrics

    return jax.jit(update)


def make_readout(agent: Any) -> Any:
    """Posterior states and predicted rewards of a batch (jitted);
    ``readout(params, reward_rms, batch) -> (posterior, predicted reward)``."""
    import jax

    from r2i_agent import world_model as wm_lib
    from r2i_agent.world_model import WorldModel, features, observe_batch

    wm_cfg = agent.config.world_model

    def readout(params, rms, batch):
        post, _ = observe_batch(agent.wm, params, batch, jax.random.key(0))
        logits, _ = agent.wm.apply(
            params, features(post, wm_cfg.head_features), method=WorldModel.heads
        )
        scale = wm_lib.reward_scale(wm_cfg, rms)
        return post, wm_lib.reward_mean(wm_cfg, logits, scale)

    return jax.jit(readout)
