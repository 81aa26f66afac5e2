"""R2I learning curve on DMC cartpole-swingup (proprioceptive, action repeat 2) on this CPU.

Trains ``R2I(env_id, preset="cpu", train_ratio=128, seed=0)`` in chunks of ``--chunk``
agent steps and, after each chunk, evaluates 3 deterministic episodes with SB3's
``evaluate_policy`` on the training VecEnv. A random policy returns about 13 (measured in
``tests/test_dmc.py``).

    python -m benchmarks.dmc_learning [--chunks 3] [--chunk 2500] [--out DIR]

writes ``dmc_learning.json`` and ``dmc_learning.png`` to DIR (default
``benchmarks/results/dmc_learning``). 3 x 2500 steps took 47 minutes on the shared 2-core CPU
(load average 6-8).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "osmesa")

from benchmarks import harness  # noqa: E402


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="dm_control/cartpole-swingup-v0")
    parser.add_argument("--chunks", type=int, default=3)
    parser.add_argument("--chunk", type=int, default=2500)
    parser.add_argument("--out", default=str(harness.study_dir("dmc_learning")))
    args = parser.parse_args(argv)
    from stable_baselines3.common.evaluation import evaluate_policy

    from r2i_agent import R2I

    start = time.time()
    model = R2I(args.env, preset="cpu", train_ratio=128, seed=0)
    curve = []
    for _ in range(args.chunks):
        model.learn(args.chunk, reset_num_timesteps=False)
        mean, std = evaluate_policy(model, model.get_env(), n_eval_episodes=3)
        point = {"agent_steps": model.num_timesteps, "return": float(mean),
                 "return_std": float(std), "wall_s": time.time() - start}  # fmt: skip
        curve.append(point)
        print(json.dumps(point), flush=True)
    report = {"command": harness.command_line("dmc_learning", argv), "env": args.env,
              "machine": harness.machine_info(), "curve": curve}  # fmt: skip
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    harness.write_json(out / "dmc_learning.json", report)
    plt = harness.pyplot()
    fig, ax = plt.subplots(figsize=(5, 3.5))
    ax.plot([p["agent_steps"] for p in curve], [p["return"] for p in curve], "o-", label="R2I")
    ax.axhline(13, color="grey", ls="--", lw=0.8, label="random")
    ax.set(xlabel="agent steps (x2 env steps)", ylabel="return", title=args.env)
    ax.legend()
    harness.save_figure(fig, out / "dmc_learning.png", dpi=120)
    return report


if __name__ == "__main__":
    main()
