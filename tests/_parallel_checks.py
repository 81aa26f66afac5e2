"""Data parallel checks run in a fresh process with 2 CPU devices (``tests/test_distributed``).

``python tests/_parallel_checks.py OUT.json [learn]`` sets
``XLA_FLAGS=--xla_force_host_platform_device_count=2`` before JAX is imported, then writes
the results as JSON: one train step on 1 and on 2 devices (same batch, same key), a short
``R2I.learn`` with ``devices=None`` and ``devices=2``, and the construction errors. With
``learn``, it instead trains ``R2I("MemoryLength-10", preset="cpu", devices=2)`` for the
measured budget and evaluates it (the slow learning check).
"""

from __future__ import annotations

import json
import os
import sys

os.environ["JAX_PLATFORMS"] = "cpu"  # the forced host devices are CPU devices, also on a GPU box
os.environ["XLA_FLAGS"] = (
    os.environ.get("XLA_FLAGS", "") + " --xla_force_host_platform_device_count=2"
).strip()

import jax  # noqa: E402
import numpy as np  # noqa: E402

from r2i_agent.runtime import enable_compilation_cache  # noqa: E402

# One config for every check here, so that the persistent XLA cache compiles each step once.
TINY = dict(
    units=16, encoder_units=16, head_units=16, actor_units=16, state_size=8, n_layers=1, deter=16
)
SHAPE = dict(batch_size=4, batch_length=16)


def _flat(tree) -> np.ndarray:
    return np.concatenate([np.asarray(x, np.float64).ravel() for x in jax.tree.leaves(tree)])


def compare(new, ref, old=None) -> dict:
    """How far pytree ``new`` is from ``ref``: the largest absolute difference, the share of
    elements outside ``np.isclose(rtol=1e-5, atol=1e-6)``, and (given the ``old`` values both
    started from) the norm of the update's difference over the norm of ``ref``'s update."""
    a, b = _flat(new), _flat(ref)
    out = {
        "max_abs": float(np.max(np.abs(a - b))),
        "not_close": float(np.mean(~np.isclose(a, b, rtol=1e-5, atol=1e-6))),
    }
    if old is not None:
        step = b - _flat(old)
        out["update_norm"] = float(np.linalg.norm(step))
        out["update_rel_diff"] = float(np.linalg.norm(a - b) / np.linalg.norm(step))
    return out


def one_step() -> dict:
    """One train step on 1 device and on 2 (batch sharded, parameters replicated)."""
    import gymnasium as gym

    from r2i_agent import distributed
    from r2i_agent.agent import Agent
    from r2i_agent.config import get_preset
    from r2i_agent.envs import resolve_env_id

    env = gym.make(resolve_env_id("MemoryLength-10"))
    config = get_preset("cpu").override(**SHAPE, **TINY)
    agent = Agent(config, env.observation_space, env.action_space)
    state = jax.device_get(agent.init(jax.random.key(0)))
    rng = np.random.default_rng(0)
    batch = agent.dummy_batch(4, 16)
    for key, value in batch.items():
        if value.dtype == np.bool_:
            batch[key] = rng.random(value.shape) < 0.1
        elif key == "action":
            batch[key] = np.eye(value.shape[-1], dtype=value.dtype)[
                rng.integers(value.shape[-1], size=value.shape[:-1])
            ]
        else:
            batch[key] = rng.standard_normal(value.shape).astype(value.dtype)
    key = jax.random.key(1)
    one, m1 = agent.train_step(jax.device_put(state, jax.devices()[0]), batch, key)
    parallel = distributed.DataParallel(jax.devices()[:2])
    sharded = distributed.ShardedAgent(agent, parallel)
    two, m2 = sharded.train_step(parallel.replicate(state), batch, key)
    params = lambda s: (s.wm_params, s.actor_params, s.critic_params)  # noqa: E731
    return {
        "devices": len(jax.devices()),
        "params": compare(params(two), params(one), params(state)),
        "metrics": compare(m2, m1),
        "two_replicated": all(x.sharding.is_fully_replicated for x in jax.tree.leaves(two)),
        "two_devices": sorted({d.id for x in jax.tree.leaves(two) for d in x.devices()}),
    }


def short_learn() -> dict:
    """``learn`` 300 env steps (with train steps) on 1 and on 2 devices, from the same seed."""
    from r2i_agent import R2I

    kw = dict(preset="cpu", seed=0, train_ratio=16, learning_starts=128, **SHAPE, **TINY)
    runs = {}
    for devices in (None, 2):
        model = R2I("MemoryLength-10", devices=devices, **kw)
        model.learn(300)
        state = model.train_state
        runs[devices] = {
            "params": jax.device_get((state.wm_params, state.actor_params)),
            "updates": int(state.updates),
            "action": model.predict(np.zeros(model.observation_space.shape), deterministic=True)[0],
        }
    one, two = runs[None], runs[2]
    return {
        "updates": [one["updates"], two["updates"]],
        "params": compare(two["params"], one["params"]),
        "same_action": bool(np.array_equal(one["action"], two["action"])),
    }


def errors() -> dict:
    """The construction errors: a batch that does not split, more devices than there are."""
    from r2i_agent import R2I

    out = {}
    for name, kwargs in {"batch": dict(devices=2, batch_size=3), "many": dict(devices=4)}.items():
        try:
            R2I("MemoryLength-10", preset="cpu", seed=0, **TINY, **{**SHAPE, **kwargs})
            out[name] = None
        except ValueError as error:
            out[name] = str(error)
    return out


def learn_to_target() -> dict:
    """``R2I("MemoryLength-10", preset="cpu", devices=2)`` for 5000 env steps, evaluated."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    from r2i_agent import R2I

    model = R2I("MemoryLength-10", preset="cpu", seed=0, devices=2)
    model.learn(5_000)
    env = make_vec_env("r2i/MemoryLength-10-v0", n_envs=1, seed=100)
    mean, std = evaluate_policy(model, env, n_eval_episodes=100)
    return {"mean": float(mean), "std": float(std)}


if __name__ == "__main__":
    enable_compilation_cache()
    if sys.argv[2:] == ["learn"]:
        result = learn_to_target()
    else:
        result = {"one_step": one_step(), "learn": short_learn(), "errors": errors()}
    with open(sys.argv[1], "w") as f:
        json.dump(result, f, default=str)
