"""Long memory on a CPU: R2I against our DreamerV3 GRU and RecurrentPPO (issue 16, item 4).

One command::

    python -m benchmarks.long_memory [--quick | --tiny] [--out DIR] [--steps N] [--seeds K]
                                     [--tasks T1,T2] [--agents A1,A2] [--merge A.json ...]

Tasks: ``r2i/RepeatPrevious-Medium-v0`` and ``-Hard-v0`` (recall the suit dealt 31 / 63
steps ago), ``r2i/Autoencode-Easy-v0`` (play 52 cards back in reverse) and
``r2i/MemoryLength-{100,200,400}-v0`` (BSuite: the answer is the bit seen L steps before).

Agents, at the same env steps: ``r2i`` (``preset="cpu"``, S3M), ``dreamerv3-gru`` (the same
with ``sequence_model="gru"``), ``recurrent-ppo`` (sb3-contrib ``RecurrentPPO``, defaults) and
``r2i-paper-loss`` (the cpu preset's sizes with DreamerV3's world-model loss: heads on (z, h),
a zero-initialised twohot reward head, KL_rep 0.1, KL_dyn into the S3M), for the question of
what R2I's edge over the GRU is at this scale. The cpu preset sizes R2I's replay windows from
the env (``R2IConfig.fit_window``: two of the longest episodes, same steps per batch), and it
trains at its own ``train_ratio`` of 256.

Every ``eval_every`` env steps each agent is evaluated with ``evaluate_policy``
(deterministic). Records hold ``agent``, ``task``, ``seed``, ``env_steps``, ``final_return``,
``success`` (MemoryLength: the share of final evaluation episodes answered right; ``None``
elsewhere), ``wall_s``, the kwargs (config overrides) and, in the header, the commit. The
JSON is written after every evaluation. Writes ``<out>/long_memory.json`` and ``.png``.
"""

from __future__ import annotations

import os
import pathlib
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import numpy as np  # noqa: E402

from benchmarks import harness  # noqa: E402

TASKS = [
    ("RepeatPrevious-Medium", "r2i/RepeatPrevious-Medium-v0"),
    ("RepeatPrevious-Hard", "r2i/RepeatPrevious-Hard-v0"),
    ("Autoencode-Easy", "r2i/Autoencode-Easy-v0"),
    *[(f"MemoryLength-{n}", f"r2i/MemoryLength-{n}-v0") for n in (100, 200, 400)],
]
# R2I mean final return over seeds (MemoryLength: share right) the issue asks for.
TARGETS = {
    "RepeatPrevious-Medium": 0.8,
    "RepeatPrevious-Hard": 0.5,
    "Autoencode-Easy": 0.0,
    "MemoryLength-200": 0.8,
}
PAPER_LOSS = harness.PAPER_LOSS
R2I_CPU = {"preset": "cpu"}
SIZED = {"train_ratio": 64.0}
GRU_EQUAL_COST = {"units": 256, "deter": 256}
# On Autoencode-Easy at train_ratio 16 gru-256 is the cheaper run (its train step is a fraction
# of the sized S3M's there), so the equal-cost GRU is the next width up of agent_cost's sweep
# (benchmarks/results/learn_profile/learn_profile_sized.json has both ratios).
GRU_AUTOENCODE = {"units": 384, "deter": 384}
R2I_TINY = {"preset": "cpu", "batch_size": 2, "batch_length": 8, "learning_starts": 32,
            "train_ratio": 16}  # fmt: skip

MODES: dict[str, dict[str, Any]] = {
    "full": dict(tasks=TASKS, seeds=3, steps=131_072, eval_every=8192, r2i=R2I_CPU, ppo={},
                 episodes=20),
    "quick": dict(tasks=TASKS[:1], seeds=1, steps=8192, eval_every=4096, r2i=R2I_CPU, ppo={},
                  episodes=10),
    "tiny": dict(tasks=[("MemoryLength-100", "r2i/MemoryLength-100-v0")], seeds=1, steps=256,
                 eval_every=128, r2i=R2I_TINY, ppo={"n_steps": 128}, episodes=2),
}  # fmt: skip


def agents(r2i: dict[str, Any], ppo: dict[str, Any]) -> list[harness.AgentSpec]:
    """R2I (S3M), the same with a GRU (DreamerV3), RecurrentPPO, R2I with the paper's loss."""
    return [
        harness.AgentSpec("r2i", "r2i", {**r2i, "sequence_model": "s3m"}),
        harness.AgentSpec("dreamerv3-gru", "r2i", {**r2i, "sequence_model": "gru"}),
        harness.AgentSpec("recurrent-ppo", "recurrent-ppo", dict(ppo)),
        harness.AgentSpec("r2i-paper-loss", "r2i", {**r2i, "sequence_model": "s3m", **PAPER_LOSS}),
        # Issue 30: the cpu preset's S3M sized for the task's memory (fit_memory), at the
        # train_ratio of 64 that its MEMORY_SIZES row sets, unless --r2i-train-ratio names one.
        harness.AgentSpec("r2i-sized", "r2i", {**SIZED, **r2i, "sequence_model": "s3m"}),
        # The GRU of equal cost per full-agent train step on the sized S3M's batch
        # (benchmarks/results/agent_cost: gru-256 at 0.87x the sized S3M's seconds per step).
        harness.AgentSpec(
            "dreamerv3-gru-sized",
            "r2i",
            {**SIZED, **r2i, "sequence_model": "gru", **GRU_EQUAL_COST},
        ),  # fmt: skip
        harness.AgentSpec(
            "dreamerv3-gru-384", "r2i", {**SIZED, **r2i, "sequence_model": "gru", **GRU_AUTOENCODE}
        ),
    ]


_COMMIT = harness.code_version().get("commit")


def finish(record: dict[str, Any]) -> dict[str, Any]:
    """Add ``success`` (on MemoryLength the share of final episodes right, return > 0) and
    the commit the run started from."""
    record.setdefault("commit", _COMMIT)
    if record["task"].startswith("MemoryLength"):
        for point in record["curve"]:
            point["success"] = float(np.mean([r > 0 for r in point["returns"]]))
        record["success"] = record["curve"][-1]["success"]
    else:
        record["success"] = None
    return record


def summary(result: dict[str, Any]) -> list[dict[str, Any]]:
    """Per (task, agent), in the file's order (the plan's; ``--merge`` keeps it): seeds, final
    returns, success, env steps, wall time, partial runs."""
    rows: dict[tuple[str, str], dict[str, Any]] = {}
    for r in result["records"]:
        row = rows.setdefault((r["task"], r["agent"]), {"task": r["task"], "agent": r["agent"],
                              "returns": [], "success": [], "steps": [], "wall": [],
                              "partial": 0})  # fmt: skip
        row["returns"].append(r["final_return"])
        if r["success"] is not None:
            row["success"].append(r["success"])
        row["steps"].append(r["env_steps"])
        row["wall"].append(r["wall_s"])
        row["partial"] += int(bool(r.get("partial")))
    return list(rows.values())


def markdown(result: dict[str, Any]) -> str:
    """One row per (task, agent), then every run's curve, from the JSON (the study README's
    table and curve list)."""
    lines = [
        "| task | agent | seeds | env steps | final eval return | success | target | wall s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in summary(result):
        n, part = len(row["returns"]), row["partial"]
        seeds = f"{n}" + (f" ({part} stopped early)" if part else "")
        steps = "/".join(str(s) for s in row["steps"])
        success = harness.mean_sd(row["success"]) if row["success"] else "-"
        target = TARGETS.get(row["task"]) if row["agent"] in ("r2i", "r2i-sized") else None
        lines.append(
            f"| {row['task']} | {row['agent']} | {seeds} | {steps} | "
            f"{harness.mean_sd(row['returns'])} | {success} | "
            f"{'-' if target is None else f'>= {target}'} | {np.mean(row['wall']):.0f} |"
        )
    lines += ["", "Curves (mean evaluation return, and success where defined, at env steps):"]
    for r in result["records"]:
        points = [f"{p['mean_return']:.2f}"
                  + (f" ({p['success']:.2f})" if p.get("success") is not None else "")
                  + f" at {p['env_steps']}" for p in r["curve"]]  # fmt: skip
        tag = f"seed {r['seed']}" + (", stopped" if r.get("partial") else "")
        slope = trend(r["curve"])
        fit = "" if slope is None else f" Trend {slope:+.3f} per 32k env steps."
        lines.append(f"  - {r['agent']} on {r['task']} ({tag}): {', '.join(points)}.{fit}")
    return "\n".join(lines)


def trend(curve: list[dict[str, Any]]) -> float | None:
    """A curve's least-squares slope, in mean return per 32,768 env steps (the issue's measured
    trend), or None below three evaluations."""
    if len(curve) < 3:
        return None
    x = np.array([p["env_steps"] for p in curve], dtype=float) / 32768
    return float(np.polyfit(x, [p["mean_return"] for p in curve], 1)[0])


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    """Evaluation return against env steps, one panel per task (in the plan's order), one line
    per run."""
    plt = harness.pyplot()
    tasks = list(dict.fromkeys(row["task"] for row in summary(result))) or ["(none)"]
    cols = min(3, len(tasks))
    rows = -(-len(tasks) // cols)
    fig, axes = plt.subplots(rows, cols, figsize=(4.2 * cols, 3.4 * rows), squeeze=False)
    colours = {a["name"]: f"C{i}" for i, a in enumerate(result["agents"])}
    for ax, task in zip(axes.flat, tasks):
        for r in (r for r in result["records"] if r["task"] == task):
            x = [p["env_steps"] for p in r["curve"]]
            y = [p["mean_return"] for p in r["curve"]]
            label = f"{r['agent']} s{r['seed']}" + (" (stopped)" if r.get("partial") else "")
            ax.plot(x, y, marker=".", color=colours.get(r["agent"]), label=label)
        if task in TARGETS:
            ax.axhline(TARGETS[task], color="grey", ls=":", lw=1)
        ax.set_title(task, fontsize=10)
        ax.set_xlabel("env steps")
        ax.set_ylabel("eval return")
        if ax.lines:
            ax.legend(fontsize=7)
    for ax in list(axes.flat)[len(tasks) :]:
        ax.axis("off")
    m = result["machine"]
    cpus = dict.fromkeys(r["machine"]["cpu_model"] for r in result.get("merged_from") or [result])
    fig.suptitle(f"long_memory.py ({result['mode']}): {', '.join(cpus)} "
                 f"({m['cpu_count']} cores, shared)", fontsize=9)  # fmt: skip
    harness.save_figure(fig, path)


STUDY = harness.GridStudy(
    name="long_memory", doc=__doc__, modes=MODES, agents=agents, finish=finish,
    markdown=markdown, plot=plot, default_mode="full",
    flags=(("tiny", "test-sized run"), ("quick", "RepeatPrevious-Medium, 8192 steps")),
    train_ratio_default="default: the cpu preset's 256",
    extra={"targets": TARGETS, "paper_loss": PAPER_LOSS}, long_runs=True,
    # Runs of other budgets merge: each task gets the steps its curve needs (records keep
    # theirs); merged records are in the plan's order (task, agent, seed), which readers keep.
    merge_free=("env_steps", "eval_points"), merge_in_plan_order=True,
)  # fmt: skip
run = STUDY.run
"""Run a mode ("full", "quick" or "tiny"); write long_memory.json + .png; return the result."""
main = STUDY.main


if __name__ == "__main__":
    main()
