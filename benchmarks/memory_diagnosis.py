"""Can the world model learn the reward of a memory task? A world-model-only diagnostic.

The full agent cannot solve ``r2i/MemoryLength-10-v0`` before its world model predicts the
terminal reward, which needs the context bit seen 10 steps earlier. This script collects
random-policy data into replay, trains only the world model, and tracks the accuracy of the
predicted reward sign on the terminal steps of episodes that lie wholly inside the window.

Tasks: ``xor`` is bsuite's memory_len (+1 iff the last action equals the remembered bit);
``noxor`` pays +1 iff the remembered bit is +1, whatever the action (pure memory, no XOR);
``repeat`` is POPGym's RepeatPrevious with k = LENGTH (4, 32 or 64 for Easy, Medium, Hard),
scored on every rewarded step (reward ±1/(N-k) for the suit seen k-1 steps earlier).

    python -m benchmarks.memory_diagnosis [--quick] [--out benchmarks/results/memory_diagnosis]
    python -m benchmarks.memory_diagnosis --variant TASK LENGTH OVERRIDES [--key KEY] [--steps N]

writes ``memory_diagnosis.json`` and ``memory_diagnosis.png``; a single ``--variant`` writes
``<KEY>.json`` and ``.png`` instead (default key: ``<task><length>``, plus 6 hex digits of the
overrides when there are any; the overrides are recorded inside the JSON).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
import jax
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv

import r2i_agent  # noqa: F401  (registers the envs)
from benchmarks import harness
from r2i_agent import world_model as wm_lib
from r2i_agent.config import get_preset
from r2i_agent.envs.bsuite.memory_chain import MemoryChain
from r2i_agent.train import Learner
from r2i_agent.world_model import WorldModel, features, world_model_loss

# The cpu preset's sizes with the paper's (DreamerV3's) world-model loss; the cpu preset's own
# loss changes are the overrides of CPU_LOSS.
BASE = {"batch_size": 8, "batch_length": 32, "model_lr": 1e-3, "head_layers": 2,
        **harness.PAPER_LOSS}  # fmt: skip
CPU_LOSS = {
    "head_features": "full",
    "reward_head": "symlog_mse",
    "reward_outscale": 1.0,
    "reward_norm_floor": 0.01,
    "rep_scale": 0.0,
    "prior_stop_grad": True,
}


class NoXorChain(MemoryChain):
    """MemoryChain whose terminal reward is +1 iff the context bit is 1, whatever the action."""

    def step(self, action: Any):
        obs, reward, terminated, truncated, info = super().step(action)
        if terminated:
            reward = 1.0 if self._context[self._query] == 1 else -1.0
        return obs, reward, terminated, truncated, info


def make_learner(task: str, memory_length: int, overrides: dict, seed: int) -> Learner:
    def make() -> gym.Env:
        if task == "noxor":
            return NoXorChain(memory_length)
        if task == "repeat":
            return gym.make(f"r2i/RepeatPrevious-{REPEAT_LEVELS[memory_length]}-v0")
        return gym.make(f"r2i/MemoryLength-{memory_length}-v0")

    config = get_preset("cpu").override(**{**BASE, **overrides})
    venv = DummyVecEnv([make for _ in range(8)])
    venv.seed(seed)
    return Learner(config, venv, seed=seed)


REPEAT_LEVELS = {4: "Easy", 32: "Medium", 64: "Hard"}  # RepeatPrevious's k per level


def scored_steps(task: str, memory_length: int, batch: dict[str, np.ndarray]) -> np.ndarray:
    """Steps whose reward depends only on observations inside the window."""
    if task != "repeat":
        return whole_episode_terminals(batch)
    # A rewarded step has k-1 earlier steps of its episode; they lie in the window from k-1 on.
    position = np.arange(batch["reward"].shape[1])[None, :]
    return (batch["reward"] != 0) & (position >= memory_length - 1)


def whole_episode_terminals(batch: dict[str, np.ndarray]) -> np.ndarray:
    """Mask of terminal steps whose episode starts (time_remaining == 1) inside the window."""
    mask = np.zeros(batch["is_last"].shape, bool)
    for row in range(mask.shape[0]):
        for start in np.flatnonzero(batch["is_first"][row]):
            if batch["obs"][row, start, 0] != 1.0:
                continue  # a window that begins mid-episode
            ends = np.flatnonzero(batch["is_last"][row, start:])
            if len(ends):
                mask[row, start + ends[0]] = True
    return mask


def run_variant(
    task: str, memory_length: int, overrides: dict, steps: int, every: int, seed: int = 0
) -> dict[str, Any]:
    learner = make_learner(task, memory_length, overrides, seed)
    learner.reset()
    for _ in range(2000 if steps > 1000 else 1000):
        learner.env_step(random=True)
    agent, cfg = learner.agent, learner.config

    wm_cfg = cfg.world_model
    update = harness.wm.make_update(agent)  # Eq. 4's loss, the guarded Adam step

    @jax.jit
    def reward_mean(params, rms, batch, key):
        _, (_, post) = world_model_loss(params, agent.wm, batch, key)
        feat = features(post, wm_cfg.head_features)
        logits, _ = agent.wm.apply(params, feat, method=WorldModel.heads)
        return wm_lib.reward_mean(wm_cfg, logits, wm_lib.reward_scale(wm_cfg, rms))

    evaluation = learner.replay.sample(256, cfg.batch_length)
    mask = scored_steps(task, memory_length, evaluation)
    params, opt = learner.state.wm_params, learner.state.wm_opt
    rms = jax.numpy.zeros((), jax.numpy.float32)
    curve, start = [], time.time()
    for step in range(steps + 1):
        if step % every == 0:
            pred = np.asarray(reward_mean(params, rms, evaluation, jax.random.key(0)))
            acc = float(np.mean(np.sign(pred[mask]) == np.sign(evaluation["reward"][mask])))
            curve.append({"step": step, "sign_accuracy": acc, "seconds": time.time() - start})
            print(
                f"  {task}-{memory_length} {overrides} step {step}: accuracy {acc:.3f}", flush=True
            )
        if step == steps:
            break
        batch = learner.replay.sample(cfg.batch_size, cfg.batch_length)
        params, opt, rms, _ = update(params, opt, rms, batch, jax.random.key(step))
    return {
        "task": task,
        "memory_length": memory_length,
        "overrides": {**BASE, **overrides},
        "scored_steps": int(mask.sum()),
        "curve": curve,
    }


def plan(quick: bool) -> tuple[list[tuple[str, int, dict]], int, int]:
    variants = [
        ("xor", 1, {}),
        ("noxor", 10, {}),
        ("noxor", 10, {"head_features": "full"}),
        ("xor", 10, {"head_features": "full"}),
    ]
    if not quick:
        variants += [
            ("xor", 10, {}),
            ("xor", 10, {"sequence_model": "gru"}),
            ("xor", 10, CPU_LOSS),  # the cpu preset's loss: learns (benchmarks/README.md)
            ("xor", 10, {**CPU_LOSS, "rep_scale": 0.1, "prior_stop_grad": False}),  # KL as paper
            ("xor", 10, {**CPU_LOSS, "reward_outscale": 0.0}),  # zero-init reward output
        ]
    return variants, (1500 if quick else 4000), (250 if quick else 500)


def plot(results: list[dict], path: Path) -> None:
    plt = harness.pyplot()
    fig, ax = plt.subplots(figsize=(7, 4))
    for r in results:
        extra = {k: v for k, v in r["overrides"].items() if k not in BASE or BASE[k] != v}
        label = f"{r['task']}-{r['memory_length']} {extra or ''}".strip()
        ax.plot(
            [c["step"] for c in r["curve"]],
            [c["sign_accuracy"] for c in r["curve"]],
            "o-",
            label=label,
        )
    ax.axhline(0.5, color="grey", lw=0.8, ls="--")
    ax.set(
        xlabel="world-model updates", ylabel="reward-sign accuracy, scored steps", ylim=(0.3, 1.02)
    )
    ax.legend(fontsize=7)
    harness.save_figure(fig, path, dpi=120)


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="4 variants, 1500 updates each")
    parser.add_argument("--out", default=str(harness.study_dir("memory_diagnosis")))
    parser.add_argument("--key", default=None, help="a --variant's file name (see above)")
    parser.add_argument(
        "--variant",
        nargs=3,
        metavar=("TASK", "LENGTH", "OVERRIDES"),
        help='one variant only, e.g. xor 10 \'{"sequence_model": "gru"}\' (JSON config overrides)',
    )
    parser.add_argument("--steps", type=int, default=None, help="updates per variant")
    args = parser.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    variants, steps, every = plan(args.quick)
    if args.variant:
        task, length, overrides = args.variant
        variants = [(task, int(length), json.loads(overrides))]
    steps = args.steps or steps
    results = [run_variant(t, m, o, steps, every) for t, m, o in variants]
    name = "memory_diagnosis"
    if args.variant:
        name = harness.variant_key(variants[0][2], args.key, f"{task}{length}")
    report = {
        "command": harness.command_line("memory_diagnosis", argv),
        "machine": harness.machine_info(),
        "results": results,
    }
    harness.write_json(out / f"{name}.json", report)
    plot(results, out / f"{name}.png")
    return report


if __name__ == "__main__":
    main()
