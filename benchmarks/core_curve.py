"""Learning curve of the core loop (``Learner``) on one bundled task, with config overrides.

Trains ``Learner(get_preset(PRESET).override(**OVERRIDES), 1 env, seed)`` and, every
``--every`` env steps, evaluates the deterministic policy on 100 episodes (10 envs, seed 100),
as ``tests/test_learning.py`` does; it stops at ``--steps`` env steps or ``--minutes``.

    python benchmarks/core_curve.py r2i/RepeatPrevious-Easy-v0 '{"actor_lr": 3e-4}' \\
        [--preset cpu] [--steps 20000] [--every 5000] [--minutes 60] [--seed 0] [--out DIR]

writes ``core_curve_<task>_<overrides>.json`` and ``.png`` to ``--out``
(default ``benchmarks/results``).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

import gymnasium as gym
from stable_baselines3.common.vec_env import DummyVecEnv

import r2i_agent  # noqa: F401  (registers the envs)
from r2i_agent.config import get_preset
from r2i_agent.train import Learner, evaluate

sys.path.insert(0, str(Path(__file__).resolve().parent))
import common  # noqa: E402


def run(
    env_id: str, overrides: dict[str, Any], preset: str, steps: int, every: int, minutes: float,
    seed: int,
) -> dict[str, Any]:  # fmt: skip
    """The curve: a list of {env_steps, train_steps, mean_return, seconds}."""
    venv = DummyVecEnv([lambda: gym.make(env_id)])
    venv.seed(seed)
    eval_env = DummyVecEnv([lambda: gym.make(env_id) for _ in range(10)])
    learner = Learner(get_preset(preset).override(**overrides), venv, seed=seed)
    start, curve = time.time(), []
    while learner.env_steps < steps and time.time() - start < 60 * minutes:
        learner.learn(every)
        mean = float(evaluate(learner.agent, learner.state, eval_env, 100, seed=100).mean())
        curve.append({"env_steps": learner.env_steps, "train_steps": learner.train_steps,
                      "mean_return": mean, "seconds": time.time() - start})  # fmt: skip
        print(f"  env steps {learner.env_steps}: mean return {mean:.3f}", flush=True)
    return {"env_id": env_id, "preset": preset, "overrides": overrides, "seed": seed,
            "curve": curve}  # fmt: skip


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("env_id")
    parser.add_argument("overrides", nargs="?", default="{}", help="JSON config overrides")
    parser.add_argument("--preset", default="cpu")
    parser.add_argument("--steps", type=int, default=20_000)
    parser.add_argument("--every", type=int, default=5_000)
    parser.add_argument("--minutes", type=float, default=60.0)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", default="benchmarks/results")
    args = parser.parse_args(argv)
    overrides = json.loads(args.overrides)
    result = run(args.env_id, overrides, args.preset, args.steps, args.every, args.minutes,
                 args.seed)  # fmt: skip
    report = {
        "command": common.command_line("core_curve.py", argv),
        "machine": common.machine_info(),
        **result,
    }
    slug = "_".join([args.env_id.split("/")[-1], *(f"{k}-{v}" for k, v in overrides.items())])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    common.write_json(out / f"core_curve_{slug}.json", report)
    plt = common.pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    ax.plot([c["env_steps"] for c in result["curve"]],
            [c["mean_return"] for c in result["curve"]], "o-")  # fmt: skip
    ax.set(xlabel="env steps", ylabel="mean return (100 episodes)",
           title=f"{args.env_id} {args.preset} {overrides or ''}")  # fmt: skip
    common.save_figure(fig, out / f"core_curve_{slug}.png", dpi=110)
    return report


if __name__ == "__main__":
    main()
