"""Learning curve of the core loop (``Learner``) on one bundled task, with config overrides.

Trains ``Learner(get_preset(PRESET).override(**OVERRIDES), 1 env, seed)`` and, every
``--every`` env steps, evaluates the deterministic policy on 100 episodes (10 envs, seed 100),
as ``tests/test_learning.py`` does; it stops at ``--steps`` env steps or ``--minutes``.

``--probe`` (discrete actions) also splits the agent's error between the world model and the
actor, on 64 replay windows of length 64 at each evaluation: for every posterior state it takes
the policy's greedy action and the action whose one-step imagined reward r_{t+1}(a) the world
model rates highest (``wm_greedy``), and reports how often they agree. On RepeatPrevious it also
scores both, and the action actually taken, against the env's rule (the suit shown k-1 steps
before), on the rewarded steps.

    python -m benchmarks.core_curve r2i/RepeatPrevious-Easy-v0 '{"actor_lr": 3e-4}' \\
        [--key KEY] [--preset cpu] [--steps 20000] [--every 5000] [--minutes 60] [--seed 0]
        [--out DIR]

writes ``<KEY>.json`` and ``.png`` to ``--out`` (default ``benchmarks/results/core_curve``). The
key is a short name for the variant (default: the task, plus 6 hex digits of the overrides when
there are any); the task, preset and overrides are recorded inside the JSON.
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

import r2i_agent  # noqa: F401  (registers the envs)
from benchmarks import harness
from r2i_agent.agent import Agent
from r2i_agent.config import get_preset
from r2i_agent.envs.popgym.repeat_previous import RepeatPrevious
from r2i_agent.train import Learner, evaluate
from r2i_agent.world_model import (
    WorldModel,
    encode_action,
    features,
    observe_batch,
    reward_mean,
    reward_scale,
)


def greedy_fn(agent: Agent) -> Callable:
    """Jitted (wm_params, actor_params, reward_rms, batch, key) -> (policy greedy action,
    argmax_a of the world model's one-step r_{t+1}(a)), both (B, T), at every posterior state."""
    wm, cfg, spec = agent.wm, agent.config.world_model, agent.act_spec
    if not spec.discrete or spec.nvec:
        raise ValueError("--probe needs a Discrete action space (not MultiDiscrete or Box).")

    def fn(wm_params, actor_params, reward_rms, batch, key):
        post, _ = observe_batch(wm, wm_params, batch, key)
        policy = jnp.argmax(agent.actor.apply(actor_params, features(post, agent.feature_kind)), -1)
        scale = reward_scale(cfg, reward_rms)

        def reward_of(action: jax.Array) -> jax.Array:
            act = encode_action(spec, jnp.full(batch["action"].shape, action))
            nxt = wm.apply(wm_params, post, act, key, method=WorldModel.img_step)
            out, _ = wm.apply(wm_params, features(nxt, cfg.head_features), method=WorldModel.heads)
            return reward_mean(cfg, out, scale)

        rewards = jax.vmap(reward_of, out_axes=-1)(jnp.arange(spec.size))
        return policy, jnp.argmax(rewards, -1)

    return jax.jit(fn)


def repeat_previous_rule(batch: dict[str, np.ndarray], k: int) -> tuple[np.ndarray, np.ndarray]:
    """RepeatPrevious's correct action (the suit shown k-1 steps before) and where it is scored:
    the episode began at least k-1 steps earlier inside the window, and the step is not last."""
    obs, first = batch["obs"].astype(np.int64), batch["is_first"]
    correct = np.zeros_like(obs)
    scored = np.zeros_like(first)
    for t in range(k - 1, obs.shape[1]):
        correct[:, t] = obs[:, t - k + 1]
        scored[:, t] = ~first[:, t - k + 2 : t + 1].any(1) & ~batch["is_last"][:, t]
    return correct, scored


def probe(learner: Learner, greedy: Callable, rule_k: int | None) -> dict[str, float]:
    """The --probe record for the learner's current state (see the module docstring)."""
    # Its own generator: probing must not change the batches training draws next.
    batch = learner.replay.sample(64, 64, rng=np.random.default_rng(learner.env_steps))
    state = learner.state
    out = greedy(state.wm_params, state.actor_params, state.reward_rms, batch, jax.random.key(1))
    policy, wm_greedy = (np.asarray(x) for x in out)
    record = {
        "policy_wm_agreement": float((policy == wm_greedy).mean()),
        "actor_entropy": learner.last_metrics.get("actor/entropy", float("nan")),
    }
    if rule_k is not None:
        correct, scored = repeat_previous_rule(batch, rule_k)
        for name, action in (("policy", policy), ("wm_greedy", wm_greedy),
                             ("taken", batch["action"])):  # fmt: skip
            record[f"{name}_accuracy"] = float((action == correct)[scored].mean())
        # Of the policy's errors, the share naming the suit shown one step before or after the
        # right one (a blurred read-out of the lag), and, as a control, two steps away.
        obs, wrong = batch["obs"].astype(np.int64), scored & (policy != correct)
        wrong &= ~np.roll(batch["is_first"], rule_k - 1, 1) & ~np.roll(batch["is_first"], rule_k, 1)
        wrong[:, : rule_k + 2] = False
        for name, gap in (("neighbour", 1), ("far", 2)):
            named = policy == np.roll(obs, rule_k - 1 + gap, 1)
            if rule_k - 1 - gap >= 0:  # the newer suit, if it was shown before step t
                named |= policy == np.roll(obs, rule_k - 1 - gap, 1)
            record[f"policy_errors_on_{name}_lag"] = float(named[wrong].mean())
    return record


def run(
    env_id: str, overrides: dict[str, Any], preset: str, steps: int, every: int, minutes: float,
    seed: int, with_probe: bool = False, on_eval: Callable[[dict], None] | None = None,
) -> dict[str, Any]:  # fmt: skip
    """The curve: a list of {env_steps, train_steps, mean_return, seconds[, probe fields]}.

    ``on_eval`` gets the result so far after every evaluation (``main`` saves it each time)."""
    venv = DummyVecEnv([lambda: gym.make(env_id)])
    venv.seed(seed)
    eval_env = DummyVecEnv([lambda: gym.make(env_id) for _ in range(10)])
    learner = Learner(get_preset(preset).override(**overrides), venv, seed=seed)
    unwrapped = venv.envs[0].unwrapped
    rule_k = unwrapped.k if isinstance(unwrapped, RepeatPrevious) else None
    greedy = greedy_fn(learner.agent) if with_probe else None
    start, curve = time.time(), []
    while learner.env_steps < steps and time.time() - start < 60 * minutes:
        learner.learn(every)
        mean = float(evaluate(learner.agent, learner.state, eval_env, 100, seed=100).mean())
        curve.append({"env_steps": learner.env_steps, "train_steps": learner.train_steps,
                      "mean_return": mean, "seconds": time.time() - start})  # fmt: skip
        if with_probe:
            curve[-1].update(probe(learner, greedy, rule_k))
        extra = {
            k: round(v, 3) for k, v in curve[-1].items() if k.endswith(("accuracy", "agreement"))
        }
        print(f"  env steps {learner.env_steps}: mean return {mean:.3f} {extra or ''}", flush=True)
        result = {"env_id": env_id, "preset": preset, "overrides": overrides, "seed": seed,
                  "curve": curve}  # fmt: skip
        if on_eval is not None:
            on_eval(result)
    return result


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("env_id")
    parser.add_argument("overrides", nargs="?", default="{}", help="JSON config overrides")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--every", type=int, default=5_000)
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--probe", action="store_true", help="world model vs actor (see above)")
    parser.add_argument("--key", default=None, help="the variant's file name (see above)")
    parser.add_argument("--out", default=str(harness.study_dir("core_curve")))
    args = parser.parse_args(argv)
    overrides = json.loads(args.overrides)
    slug = harness.variant_key(overrides, args.key, args.env_id.split("/")[-1])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    command = harness.command_line("core_curve", argv)

    def save(result: dict[str, Any]) -> dict[str, Any]:
        report = {"command": command, "machine": harness.machine_info(), **result}
        harness.write_json(out / f"{slug}.json", report)
        curve = result["curve"]
        steps = [c["env_steps"] for c in curve]
        plt = harness.pyplot()
        probed = bool(curve) and "policy_accuracy" in curve[0]
        fig, axes = plt.subplots(1, 1 + probed, figsize=(6 + 5 * probed, 3.5), squeeze=False)
        axes[0, 0].plot(steps, [c["mean_return"] for c in curve], "o-")
        axes[0, 0].set(xlabel="env steps", ylabel="mean return (100 episodes)",
                       title=f"{args.env_id} {args.preset} {overrides or ''}")  # fmt: skip
        if probed:
            for name in ("policy_accuracy", "wm_greedy_accuracy", "taken_accuracy"):
                axes[0, 1].plot(steps, [c[name] for c in curve], "o-", label=name)
            axes[0, 1].set(xlabel="env steps", ylabel="accuracy on rewarded replay steps")
            axes[0, 1].legend()
        harness.save_figure(fig, out / f"{slug}.png", dpi=110)
        return report

    result = run(args.env_id, overrides, args.preset, args.steps, args.every, args.minutes,
                 args.seed, args.probe, on_eval=save)  # fmt: skip
    return save(result)


if __name__ == "__main__":
    main()
