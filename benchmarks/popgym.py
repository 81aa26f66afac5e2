"""POPGym return curves: R2I against RecurrentPPO (issue 6, item 3).

One command::

    python -m benchmarks.popgym [--quick | --full] [--out benchmarks/results/popgym] [--steps N]
                                [--seeds K]

Tasks: the bundled POPGym ports ``r2i/RepeatPrevious-*``, ``r2i/Autoencode-*`` and
``r2i/Concentration-*`` (popgym 1.0.7 parameters; episode returns lie in about [-1, 1]).
Agents, given the same env-step budget: ``r2i`` (``R2I(env, sequence_model="s3m")``) and
``recurrent-ppo`` (sb3-contrib ``RecurrentPPO("MlpLstmPolicy", env)``, default settings).
Every ``eval_every`` env steps (and before training) each agent is evaluated with SB3's
``evaluate_policy`` (deterministic); the curve is evaluation return against env steps.

* default: the Easy level of the three tasks on a CPU, R2I with ``preset="cpu"`` at
  ``train_ratio=8`` (a compute limit, see ``R2I_CPU``), 3 seeds, 12,288 env steps;
* ``--quick``: the same with 1 seed and 2048 env steps (at most 5 minutes on the 2-core CPU);
* ``--full``: Easy, Medium and Hard with R2I's paper preset (no ``preset`` argument, which
  picks ``small-memory`` for these spaces), for a GPU.

Writes ``<out>/popgym.json`` and ``<out>/popgym.png`` and prints a markdown table.
"""

from __future__ import annotations

import math
import os
import pathlib
import sys
from typing import Any

if "--full" not in sys.argv:  # the GPU mode leaves JAX its default backend
    os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402

from benchmarks import harness  # noqa: E402

FAMILIES = ("RepeatPrevious", "Autoencode", "Concentration")
LEVELS = ("Easy", "Medium", "Hard")


def task_list(levels: tuple[str, ...], families: tuple[str, ...] = FAMILIES) -> list[tuple]:
    """``(task name, env id)`` pairs, level by level."""
    return [(f"{f}-{lv}", f"r2i/{f}-{lv}-v0") for lv in levels for f in families]


# On the CPU, R2I runs the cpu preset at train_ratio 8 instead of the preset's 256 (which costs
# ~0.2 s of gradient steps per env step on the shared 2-core machine): the compute budget of
# the memory study, not a tuned value. --r2i-train-ratio changes it; --full uses the paper's.
R2I_CPU = {"preset": "cpu", "train_ratio": 8}
R2I_TINY = {"preset": "cpu", "batch_size": 2, "batch_length": 8, "learning_starts": 32,
            "train_ratio": 16}  # fmt: skip

MODES: dict[str, dict[str, Any]] = {
    "default": dict(tasks=task_list(("Easy",)), seeds=3, steps=12288, eval_every=2048,
                    r2i=R2I_CPU, ppo={}, episodes=5),
    "quick": dict(tasks=task_list(("Easy",)), seeds=1, steps=2048, eval_every=2048,
                  r2i=R2I_CPU, ppo={}, episodes=3),
    # For a GPU: the paper preset and its train_ratio; not run on this project's CPU machine.
    "full": dict(tasks=task_list(LEVELS), seeds=3, steps=204800, eval_every=20480, r2i={},
                 ppo={}, episodes=10),
    # For the tests only: one task, a few hundred steps, tiny batches, short PPO rollouts.
    "tiny": dict(tasks=task_list(("Easy",), ("RepeatPrevious",)), seeds=1, steps=256,
                 eval_every=128, r2i=R2I_TINY, ppo={"n_steps": 128}, episodes=2),
}  # fmt: skip


def agents(r2i: dict[str, Any], ppo: dict[str, Any]) -> list[harness.AgentSpec]:
    """R2I (S3M) and RecurrentPPO."""
    return [
        harness.AgentSpec("r2i", "r2i", {**r2i, "sequence_model": "s3m"}),
        harness.AgentSpec("recurrent-ppo", "recurrent-ppo", dict(ppo)),
    ]


def finish(record: dict[str, Any]) -> dict[str, Any]:
    """Add the best evaluation return of the curve."""
    record["best_return"] = max(p["mean_return"] for p in record["curve"])
    return record


def curves(result: dict[str, Any], agent: str, task: str) -> tuple[np.ndarray, np.ndarray]:
    """Env steps and the (seeds, points) matrix of evaluation returns of one agent on a task."""
    recs = [r for r in result["records"] if r["agent"] == agent and r["task"] == task]
    if not recs:
        return np.zeros(0), np.zeros((0, 0))
    n = min(len(r["curve"]) for r in recs)
    steps = np.array([p["env_steps"] for p in recs[0]["curve"][:n]])
    returns = np.array([[p["mean_return"] for p in r["curve"][:n]] for r in recs])
    return steps, returns


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    """One panel per task: evaluation return against env steps, mean over seeds and range."""
    plt = harness.pyplot()
    tasks = result["budget"]["tasks"]
    ncols = min(3, len(tasks))
    nrows = math.ceil(len(tasks) / ncols)
    fig, axes = plt.subplots(
        nrows, ncols, figsize=(max(6.0, 4.5 * ncols), 3.5 * nrows), squeeze=False
    )
    for ax, task in zip(axes.flat, tasks):
        for spec in result["agents"]:
            steps, returns = curves(result, spec["name"], task)
            if returns.size == 0:
                continue
            ax.plot(steps, returns.mean(0), marker="o", label=spec["name"])
            if len(returns) > 1:
                ax.fill_between(steps, returns.min(0), returns.max(0), alpha=0.2)
        ax.set_title(task, fontsize=10)
        ax.set_xlabel("env steps")
        ax.set_ylabel("evaluation return")
        ax.legend(fontsize=8)
    for ax in list(axes.flat)[len(tasks) :]:
        ax.axis("off")
    m, b = result["machine"], result["budget"]
    fig.suptitle(f"popgym.py ({result['mode']}): {len(b['seeds'])} seed(s), mean and range; "
                 f"{m['cpu_model']} ({m['cpu_count']} cores), jax {m['backend']}",
                 fontsize=9)  # fmt: skip
    harness.save_figure(fig, path)


def markdown(result: dict[str, Any]) -> str:
    """One row per (agent, task): final and best return over seeds, the mean curve."""
    lines = [
        "| agent | task | seeds | final eval return | best eval return | env steps | "
        "wall s per run | mean curve (env steps: return) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for task in result["budget"]["tasks"]:
        for spec in result["agents"]:
            name = spec["name"]
            recs = [r for r in result["records"] if r["agent"] == name and r["task"] == task]
            if not recs:
                continue
            steps, returns = curves(result, spec["name"], task)
            curve = ", ".join(f"{s}: {v:.2f}" for s, v in zip(steps, returns.mean(0)))
            lines.append(
                f"| {spec['name']} | {task} | {len(recs)} | "
                f"{harness.mean_sd([r['final_return'] for r in recs])} | "
                f"{harness.mean_sd([r['best_return'] for r in recs])} | "
                f"{int(np.mean([r['env_steps'] for r in recs]))} | "
                f"{np.mean([r['wall_s'] for r in recs]):.0f} | {curve} |"
            )
    return "\n".join(lines)


STUDY = harness.GridStudy(
    name="popgym", doc=__doc__, modes=MODES, agents=agents, finish=finish, markdown=markdown,
    plot=plot, default_mode="default", exclusive_flags=True,
    flags=(("quick", "Easy, 1 seed, 2048 steps (<= 5 min)"),
           ("full", "all levels, paper preset (GPU)"),
           ("tiny", "test-sized run (1 task)")),
    train_ratio_default="CPU default 8", eval_at_start=True,
)  # fmt: skip
run = STUDY.run
"""Run a mode ("default", "quick", "full" or "tiny"); write popgym.json + .png; return it."""
main = STUDY.main


if __name__ == "__main__":
    main()
