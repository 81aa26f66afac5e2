"""BSuite memory benchmark, paper Figure 4 style: success against memory length (issue 6, item 2).

One command::

    python -m benchmarks.memory [--quick] [--out benchmarks/results/memory] [--steps N] [--seeds K]

Tasks: ``r2i/MemoryLength-<L>-v0`` for L in 10, 30, 60, 100 (bsuite ``memory_len``: recall
the context bit after L steps, return +1 or -1) and ``r2i/DiscountingChain-<d>-v0`` for d in
10, 30, 100 (five chains; the one paying 1.1 instead of 1.0 pays after d steps). Agents, all
given the same env-step budget:

* ``r2i``: ``R2I(env, preset="cpu", sequence_model="s3m", train_ratio=8)`` (the preset's
  train_ratio of 256 does not fit the time bounds on a CPU; see ``R2I_CPU``);
* ``dreamerv3-gru``: the same with ``sequence_model="gru"``;
* ``recurrent-ppo``: sb3-contrib ``RecurrentPPO("MlpLstmPolicy", env)``, default settings.

Both R2I agents replay windows that hold a whole episode (``cover_episodes``): the cue and
the step it pays off must lie in one training sequence, as they do for RecurrentPPO, whose
LSTM trains on whole episodes.

Every agent is evaluated with SB3's ``evaluate_policy`` (deterministic) after each
``eval_every`` env steps. **Success** at the end of training: on MemoryLength, a mean evaluation
return >= 0.9 (>= 95 % of episodes right); on DiscountingChain, choosing the 1.1 chain: an
episode returns exactly 1.1 on the bonus chain and 1.0 on any other (every chain pays once
within the 100 steps), so success is >= 90 % of evaluation episodes returning 1.1 (mean return
>= 1.09). Writes ``<out>/memory.json`` and ``<out>/memory.png`` and prints a markdown table.
"""

from __future__ import annotations

import os
import pathlib
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402

from benchmarks import harness  # noqa: E402

MEMORY_LENGTHS = (10, 30, 60, 100)
DELAYS = (10, 30, 100)
MEMORY_THRESHOLD = 0.9  # mean return on MemoryLength (returns are +1 / -1)
BONUS_REWARD = 1.1  # the bonus chain's payout on DiscountingChain; the others pay 1.0
BONUS_FRACTION = 0.9  # share of evaluation episodes that must take the bonus chain


def task_list(lengths: tuple[int, ...], delays: tuple[int, ...]) -> list[tuple[str, str]]:
    """``(task name, env id)`` pairs, MemoryLength first."""
    tasks = [(f"MemoryLength-{n}", f"r2i/MemoryLength-{n}-v0") for n in lengths]
    return tasks + [(f"DiscountingChain-{d}", f"r2i/DiscountingChain-{d}-v0") for d in delays]


# Same R2I settings for r2i and dreamerv3-gru, quick and full. The cpu preset replays 256 steps
# per env step: 0.5 gradient steps per env step at ~0.4 s each on the shared 2-core CPU (load
# ~6), so the full mode's 42 R2I runs would take ~7 hours at 4096 env steps, and no budget that
# fits an hour reaches RecurrentPPO's first 2048-step rollout. The benchmark therefore runs R2I
# at train_ratio 8 (1/64 gradient step per env step: 48 gradient steps after the preset's 1024
# random prefill steps in a 4096-step run). A compute budget, not a tuned value:
# --r2i-train-ratio 256 restores the preset.
R2I_CPU = {"preset": "cpu", "train_ratio": 8}
COVER_EPISODES = 2  # R2I's replay window: at least this many episodes, so each holds a whole one
R2I_TINY = {"preset": "cpu", "batch_size": 2, "batch_length": 8, "learning_starts": 32,
            "train_ratio": 16}  # fmt: skip

MODES: dict[str, dict[str, Any]] = {
    "quick": dict(tasks=task_list((10,), (10,)), seeds=1, steps=2048, eval_every=2048,
                  r2i=R2I_CPU, ppo={}, episodes={"MemoryLength": 20, "DiscountingChain": 5}),
    "full": dict(tasks=task_list(MEMORY_LENGTHS, DELAYS), seeds=3, steps=4096, eval_every=2048,
                 r2i=R2I_CPU, ppo={}, episodes={"MemoryLength": 20, "DiscountingChain": 5}),
    # For the tests only: one task, a few hundred steps, tiny batches, short PPO rollouts.
    "tiny": dict(tasks=task_list((10,), ()), seeds=1, steps=256, eval_every=128, r2i=R2I_TINY,
                 ppo={"n_steps": 128}, episodes={"MemoryLength": 2, "DiscountingChain": 2}),
}  # fmt: skip


def episode_length(env_id: str) -> int:
    """Steps in one episode of ``env_id`` (fixed for these tasks), by running one."""
    import gymnasium as gym

    import r2i_agent  # noqa: F401  (registers the r2i/ ids)

    env = gym.make(env_id)
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps, done = steps + 1, terminated or truncated
    env.close()
    return steps


def cover_episodes(env_id: str, spec: harness.AgentSpec) -> harness.AgentSpec:
    """The R2I ``spec`` with ``batch_length`` a power of two >= ``COVER_EPISODES`` episodes.

    With the cpu preset's 64-step windows, MemoryLength-60/100's cue and query (and
    DiscountingChain's choice and payout) would never share a training sequence, so those
    tasks could not be learnt at any budget. ``batch_size`` shrinks to keep the replayed steps
    per batch (and so the gradient steps per env step at a given train_ratio) unchanged.
    """
    if spec.algo != "r2i":
        return spec
    from r2i_agent.config import get_preset

    preset = get_preset(spec.kwargs.get("preset", "cpu"))
    size = spec.kwargs.get("batch_size", preset.batch_size)
    length = spec.kwargs.get("batch_length", preset.batch_length)
    need = COVER_EPISODES * episode_length(env_id)
    if length >= need:
        return spec
    window = 1 << (need - 1).bit_length()
    kwargs = {**spec.kwargs, "batch_length": window, "batch_size": max(1, size * length // window)}
    return harness.AgentSpec(spec.name, spec.algo, kwargs)


def agents(r2i: dict[str, Any], ppo: dict[str, Any]) -> list[harness.AgentSpec]:
    """The three agents: R2I (S3M), the same with a GRU (DreamerV3), RecurrentPPO."""
    return [
        harness.AgentSpec("r2i", "r2i", {**r2i, "sequence_model": "s3m"}),
        harness.AgentSpec("dreamerv3-gru", "r2i", {**r2i, "sequence_model": "gru"}),
        harness.AgentSpec("recurrent-ppo", "recurrent-ppo", dict(ppo)),
    ]


def family(task: str) -> str:
    """``"MemoryLength"`` or ``"DiscountingChain"``."""
    return task.rsplit("-", 1)[0]


def task_param(task: str) -> int:
    """The memory length or delay in a task name."""
    return int(task.rsplit("-", 1)[1])


def bonus_fraction(returns: list[float]) -> float:
    """Share of DiscountingChain episodes that took the bonus chain (returned 1.1, not 1.0)."""
    return float(np.mean([r > (1.0 + BONUS_REWARD) / 2 for r in returns]))


def success(task: str, returns: list[float]) -> bool:
    """The success criterion of ``task`` on the final evaluation's episode returns."""
    if family(task) == "MemoryLength":
        return bool(np.mean(returns) >= MEMORY_THRESHOLD)
    return bonus_fraction(returns) >= BONUS_FRACTION


def finish(record: dict[str, Any]) -> dict[str, Any]:
    """Add ``success`` (and, on DiscountingChain, ``bonus_fraction`` per point) to a record."""
    task = record["task"]
    final = record["curve"][-1]["returns"]
    record["success"] = success(task, final)
    if family(task) == "DiscountingChain":
        for point in record["curve"]:
            point["bonus_fraction"] = bonus_fraction(point["returns"])
        record["bonus_fraction"] = bonus_fraction(final)
    return record


def summary(result: dict[str, Any]) -> list[dict[str, Any]]:
    """Per (agent, task): seeds, successes, final returns, env steps, mean wall time."""
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    for r in result["records"]:
        row = rows.setdefault((r["agent"], r["task"]), {"agent": r["agent"], "task": r["task"],
                              "successes": 0, "returns": [], "steps": [], "wall": []})  # fmt: skip
        row["successes"] += int(r["success"])
        row["returns"].append(r["final_return"])
        row["steps"].append(r["env_steps"])
        row["wall"].append(r["wall_s"])
    return list(rows.values())


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    """Success rate over seeds against memory length / delay, one line per agent."""
    plt = harness.pyplot()
    rows = summary(result)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4))
    panels = (("MemoryLength", "memory length L"), ("DiscountingChain", "delay of the 1.1 chain"))
    for ax, (fam, xlabel) in zip(axes, panels):
        params = sorted({task_param(r["task"]) for r in rows if family(r["task"]) == fam})
        for i, agent in enumerate(a["name"] for a in result["agents"]):
            mine = [r for r in rows if r["agent"] == agent and family(r["task"]) == fam]
            pts = sorted((task_param(r["task"]), r["successes"] / len(r["returns"])) for r in mine)
            if pts:  # a small x offset per agent keeps equal rates apart
                x, y = zip(*pts)
                ax.plot(np.array(x) * 1.05 ** (i - 1), y, marker="osd"[i % 3], label=agent)
        if params:
            ax.set_xscale("log")
            ax.set_xticks(params, [str(p) for p in params])
            ax.set_xlim(min(params) / 1.6, max(params) * 1.6)
            ax.minorticks_off()
        ax.set_ylim(-0.05, 1.05)
        ax.set_xlabel(xlabel)
        ax.set_ylabel("success rate over seeds")
        ax.set_title(f"{fam} ({'return >= 0.9' if fam == 'MemoryLength' else 'takes 1.1 chain'})",
                     fontsize=10)  # fmt: skip
        if ax.lines:
            ax.legend(fontsize=8)
        else:
            ax.text(0.5, 0.5, "not run", ha="center", transform=ax.transAxes)
    m, b = result["machine"], result["budget"]
    counts = sorted({len(r["returns"]) for r in rows}) or [0]
    seeds = f"{counts[0]}" if len(counts) == 1 else f"{counts[0]}-{counts[-1]}"
    fig.suptitle(f"memory.py ({result['mode']} mode): {b['env_steps']} env steps, "
                 f"{seeds} seed(s) per task; {m['cpu_model']} ({m['cpu_count']} cores, shared)",
                 fontsize=9)  # fmt: skip
    harness.save_figure(fig, path)


def markdown(result: dict[str, Any]) -> str:
    """One row per (agent, task): seeds solved, final return over seeds, env steps, wall time."""
    lines = [
        "| agent | task | success (seeds) | final eval return | env steps | wall s per run |",
        "|---|---|---|---|---|---|",
    ]
    for row in summary(result):
        n = len(row["returns"])
        lines.append(
            f"| {row['agent']} | {row['task']} | {row['successes']}/{n} | "
            f"{harness.mean_sd(row['returns'])} | {int(np.mean(row['steps']))} | "
            f"{np.mean(row['wall']):.0f} |"
        )
    return "\n".join(lines)


SUCCESS_RULE = {
    "MemoryLength": f"final mean evaluation return >= {MEMORY_THRESHOLD}",
    "DiscountingChain": f">= {BONUS_FRACTION:.0%} of final evaluation episodes return "
    f"{BONUS_REWARD} (the bonus chain) rather than 1.0",
}
R2I_WINDOW = (f"cover_episodes: batch_length >= {COVER_EPISODES} episodes (power of two), same "
              "batch_size x batch_length")  # fmt: skip

STUDY = harness.GridStudy(
    name="memory", doc=__doc__, modes=MODES, agents=agents, finish=finish, markdown=markdown,
    plot=plot, default_mode="full",
    flags=(("tiny", "test-sized run (1 task)"),
           ("quick", "MemoryLength-10 and DiscountingChain-10, 1 seed, 2048 steps: at most 5 "
            "minutes")),
    train_ratio_default="default 8",
    extra={"success_rule": SUCCESS_RULE, "r2i_window": R2I_WINDOW},
    adapt=cover_episodes, plain_modes=("tiny",),  # the tiny mode keeps its own small windows
)  # fmt: skip
run = STUDY.run
"""Run a mode ("quick", "full" or "tiny"); write memory.json + memory.png; return the result."""
main = STUDY.main


if __name__ == "__main__":
    main()
