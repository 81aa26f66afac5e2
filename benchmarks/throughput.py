"""``learn()``'s env steps per second with the cpu preset, this tree against an earlier commit
(issue 17, items 3-5).

One command::

    python -m benchmarks.throughput [--quick | --tiny] [--baseline REV] [--steps N]
                                    [--repeats R] [--out DIR]

For each task (``r2i/RepeatPrevious-Easy-v0`` and ``r2i/MemoryLength-100-v0``) one worker
process per version (this tree's, and ``--baseline``'s, default ``a6c955b``, the old main,
checked out and installed apart by ``harness.installed_revision``) builds that version's
``R2I(task, preset="cpu", seed=0)``, runs ``learn`` through the prefill and the first train steps
(their compile included, not timed), then on every repeat times ``learn(N,
reset_num_timesteps=False)``; the two versions take turns (ABBA order,
``harness.SideBySide.compare``), so they never run at once and the ratio comes from one run.
Each version uses its own preset as it stands (the current face fits the window to the task:
8 x 128 and 4 x 256; ``a6c955b`` used 16 x 64 everywhere), both at 1024 replayed steps per
train step and a train ratio of 256.

Every timed ``learn`` also records the returns of the episodes it finished, so the speed can be
read next to the returns per env step (the same env steps, the same seed). Writes
``<out>/throughput.json`` (after every repeat, ``"partial": true`` until done) and ``.png``.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import time
from collections.abc import Callable
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Cold compiles in both versions' workers (they inherit this environment).
os.environ.setdefault("R2I_XLA_CACHE", "off")

from benchmarks import harness  # noqa: E402

TASKS = ("r2i/RepeatPrevious-Easy-v0", "r2i/MemoryLength-100-v0")
DEFAULT_BASELINE = "a6c955b"
# window_episodes=0 keeps the tiny mode's 2 x 8 windows (the face would fit 1 x 128).
TINY = {"batch_size": 2, "batch_length": 8, "learning_starts": 32, "train_ratio": 16,
        "buffer_size": 256, "window_episodes": 0}  # fmt: skip
MODES: dict[str, dict[str, Any]] = {
    "full": dict(tasks=TASKS, steps=256, repeats=3, warm_train_steps=2, overrides={}),
    "quick": dict(tasks=TASKS[:1], steps=128, repeats=2, warm_train_steps=2, overrides={}),
    "tiny": dict(tasks=TASKS[:1], steps=16, repeats=2, warm_train_steps=1, overrides=TINY),
}


def learn_worker(task: dict[str, Any]) -> tuple[dict[str, Any], Callable]:
    """Worker factory (run by a ``harness.Worker`` of either version): this version's
    ``R2I(env, preset="cpu", seed, **overrides)``, ``learn`` through the prefill and
    ``warm_train_steps`` train steps; then ``serve({"steps": N})`` times ``learn(N)`` more."""
    from r2i_agent import R2I

    model = R2I(task["env_id"], preset="cpu", seed=task["seed"], **task["overrides"])
    episodes: list[dict[str, Any]] = []
    update = model._update_info_buffer

    def capture(infos: Any, dones: Any = None) -> Any:  # the episodes Monitor closes
        for info in infos:
            if "episode" in info:
                ep = info["episode"]
                episodes.append({"r": float(ep["r"]), "l": int(ep["l"]), "t": model.num_timesteps})
        return update(infos, dones)

    model._update_info_buffer = capture
    cfg = model.config
    per_train = max(1, round(cfg.batch_size * cfg.batch_length / cfg.train_ratio))
    warm = cfg.learning_starts + task["warm_train_steps"] * per_train
    t = time.perf_counter()
    model.learn(warm, progress_bar=False)
    warm_s = time.perf_counter() - t

    def serve(request: dict[str, Any]) -> dict[str, Any]:
        n0, t0 = len(episodes), model.num_timesteps
        t = time.perf_counter()
        model.learn(int(request["steps"]), reset_num_timesteps=False, progress_bar=False)
        seconds = time.perf_counter() - t
        done = episodes[n0:]
        return {"seconds": seconds, "env_steps": model.num_timesteps - t0,
                "num_timesteps": model.num_timesteps, "returns": [e["r"] for e in done],
                "lengths": [e["l"] for e in done]}  # fmt: skip

    info = {
        "batch_size": cfg.batch_size,
        "batch_length": cfg.batch_length,
        "train_ratio": cfg.train_ratio,
        "learning_starts": cfg.learning_starts,
        "n_envs": model.n_envs,
        "env_steps_per_train_step": per_train,
        "warm_env_steps": model.num_timesteps,
        "warm_s": warm_s,
        "warm_returns": [e["r"] for e in episodes],
    }
    return info, serve


def summarise(side: dict[str, Any]) -> dict[str, Any]:
    """One version's record of one task: env steps/s per repeat, their median, the returns."""
    if "unsupported" in side:
        return {"unsupported": side["unsupported"]}
    replies = side["replies"]
    rates = [r["env_steps"] / r["seconds"] for r in replies]
    returns = [x for r in replies for x in r["returns"]]
    ready = side["ready"]
    return {
        **{
            k: ready[k]
            for k in (
                "module_file",
                "batch_size",
                "batch_length",
                "train_ratio",
                "learning_starts",
                "env_steps_per_train_step",
                "warm_env_steps",
                "warm_s",
                "warm_returns",
            )
        },  # fmt: skip
        "startup_s": ready["startup_s"],
        "repeats": replies,
        "env_steps_per_s_per_repeat": rates,
        "env_steps_per_s": statistics.median(rates) if rates else None,
        "timed_env_steps": sum(r["env_steps"] for r in replies),
        "timed_s": sum(r["seconds"] for r in replies),
        "timed_episodes": len(returns),
        "timed_mean_return": statistics.fmean(returns) if returns else None,
        "last_num_timesteps": replies[-1]["num_timesteps"] if replies else None,
    }


def run(
    mode: str,
    out: str | os.PathLike[str],
    baseline: str = DEFAULT_BASELINE,
    steps: int | None = None,
    repeats: int | None = None,
    command: str | None = None,
) -> dict[str, Any]:
    """Run plan ``mode`` ("full", "quick" or "tiny") against ``baseline``; write
    throughput.json (after every reply) and .png; return the result."""
    plan = MODES[mode]
    steps, repeats = int(steps or plan["steps"]), int(repeats or plan["repeats"])
    header: dict[str, Any] = {
        "mode": mode,
        "preset": "cpu",
        "steps_per_repeat": steps,
        "repeats": repeats,
        "warm_train_steps": plan["warm_train_steps"],
        "overrides": plan["overrides"],
        "method": (
            "one worker process per version, R2I(task, preset='cpu', seed=0, **overrides); "
            "learn(learning_starts + warm_train_steps train steps' env steps) untimed, then "
            f"{repeats} x timed learn({steps}, reset_num_timesteps=False), the versions "
            "alternating (ABBA); env steps/s = median over repeats of env steps / wall s"
        ),
        "tasks": [],
    }
    command = command or harness.command_line("throughput", None)
    with harness.SideBySide("throughput", out, header, baseline, plot, command) as run:
        result = run.result
        for env_id in plan["tasks"]:
            task = {"factory": "benchmarks.throughput:learn_worker", "env_id": env_id, "seed": 0,
                    "overrides": plan["overrides"],
                    "warm_train_steps": plan["warm_train_steps"]}  # fmt: skip
            live: dict[str, Any] = {"env_id": env_id, "replies": {v: [] for v in harness.VERSIONS}}
            result["in_progress"] = live

            def on_reply(label: str, _r: int, reply: dict[str, Any], live=live) -> None:
                live["replies"][label].append(reply)
                run.save()

            sides = run.compare(task, repeats, {"steps": steps}, on_reply)
            rec: dict[str, Any] = {"env_id": env_id}
            rec.update({v: summarise(sides[v]) for v in harness.VERSIONS})
            cur = rec["current"].get("env_steps_per_s")
            old = rec["baseline"].get("env_steps_per_s")
            rec["current_over_baseline"] = cur / old if cur and old else None
            result["tasks"].append(rec)
            result.pop("in_progress")
            run.save()
    return result


def markdown(result: dict[str, Any]) -> str:
    rev = result["baseline"]["commit"][:7]
    lines = [
        "| task | version | B x T | env steps/s (median) | per repeat | timed episodes | "
        "mean return (timed) |",
        "|---|---|---|---|---|---|---|",
    ]
    for rec in result["tasks"]:
        for label in harness.VERSIONS:
            side, name = rec[label], "current" if label == "current" else rev
            if "unsupported" in side:
                lines.append(f"| {rec['env_id']} | {name} | unsupported: {side['unsupported']} "
                             "| - | - | - | - |")  # fmt: skip
                continue
            ret = side["timed_mean_return"]
            per = ", ".join(f"{x:.2f}" for x in side["env_steps_per_s_per_repeat"])
            lines.append(
                f"| {rec['env_id']} | {name} | {side['batch_size']} x {side['batch_length']} | "
                f"{side['env_steps_per_s']:.2f} | {per} | {side['timed_episodes']} | "
                f"{'-' if ret is None else f'{ret:.3f}'} |"
            )
    lines += ["", f"| task | current / {rev} env steps/s |", "|---|---|"]
    for rec in result["tasks"]:
        q = rec["current_over_baseline"]
        lines.append(f"| {rec['env_id']} | {'-' if q is None else f'{q:.2f}'} |")
    return "\n".join(lines)


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    plt = harness.pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    rev = result["baseline"]["commit"][:7]
    tasks = result["tasks"]
    for i, rec in enumerate(tasks):
        for j, label in enumerate(harness.VERSIONS):
            side = rec[label]
            if "unsupported" in side:
                continue
            x = i + (j - 0.5) * 0.4
            name = "current" if label == "current" else rev
            axes[0].bar(x, side["env_steps_per_s"], 0.4, color=f"C{j}",
                        label=name if i == 0 else None)  # fmt: skip
            axes[0].plot([x] * len(side["env_steps_per_s_per_repeat"]),
                         side["env_steps_per_s_per_repeat"], "k.")  # fmt: skip
            if side["timed_mean_return"] is not None:
                axes[1].bar(x, side["timed_mean_return"], 0.4, color=f"C{j}")
    for ax, label in zip(axes, ("learn() env steps/s (dots: repeats)", "mean return, timed")):
        ax.set_xticks(range(len(tasks)), [r["env_id"].removeprefix("r2i/") for r in tasks])
        ax.set_title(label, fontsize=10)
    axes[0].legend(fontsize=8)
    machine = f"{result['machine']['cpu_model']} ({result['machine']['cpu_count']} cores, shared)"
    fig.suptitle(f"throughput.py --{result['mode']}: cpu preset, {machine}", fontsize=10)
    harness.save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="RepeatPrevious-Easy only")
    mode.add_argument("--tiny", action="store_true", help="test-sized run")
    parser.add_argument("--baseline", default=DEFAULT_BASELINE, metavar="REV")
    parser.add_argument("--steps", type=int, default=None, help="env steps per timed repeat")
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--out", default=str(harness.study_dir("throughput")))
    args = parser.parse_args(argv)
    name = "tiny" if args.tiny else "quick" if args.quick else "full"
    command = harness.command_line("throughput", argv)
    result = run(name, args.out, args.baseline, args.steps, args.repeats, command)
    harness.print_report(result, markdown(result), args.out, "throughput")
    return result


if __name__ == "__main__":
    main()
