"""The README's first command, timed as a user runs it (issue 31, item 4).

One command::

    python -m benchmarks.quickstart [--tiny] [--out DIR] [--steps N]

Runs ``r2i train MemoryLength-10 --preset cpu --steps 5000 --out DIR`` (the README's quick
start) in a child process, as the console script would, and records its wall time, its CPU
time (the child's user + system time), the machine's load before and after, the trained
model's mean evaluation return (the CLI's ``result.json``) and the learning curve it logged
(``metrics.csv``). ``--tiny`` runs 64 env steps with a 2 x 8 batch, for the tests. Writes
``<out>/quickstart.json`` and ``.png`` (the curve).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import pathlib
import resource
import subprocess
import sys
import tempfile
import time
from typing import Any

from benchmarks import harness

ENV = "MemoryLength-10"
STEPS = 5000
TINY = ["--steps", "64", "--eval-episodes", "2", "--set", "batch_size=2", "--set",
        "batch_length=8", "--set", "learning_starts=16", "--set", "train_ratio=16"]  # fmt: skip


def train_argv(run_dir: pathlib.Path, steps: int, tiny: bool) -> list[str]:
    """The README's command line, with the child's own interpreter for ``r2i``."""
    extra = TINY if tiny else ["--steps", str(steps)]
    return [sys.executable, "-m", "r2i_agent.cli", "train", ENV, "--preset", "cpu",
            "--out", str(run_dir), "--no-progress", *extra]  # fmt: skip


def curve(metrics: pathlib.Path) -> list[dict[str, float]]:
    """``(env_steps, mean_return)`` of each logged row with an episode return."""
    if not metrics.exists():
        return []
    with metrics.open(newline="") as file:
        rows = list(csv.DictReader(file))
    logged = [r for r in rows if r.get("rollout/ep_rew_mean") and r.get("time/total_timesteps")]
    return [{"env_steps": float(r["time/total_timesteps"]),
             "mean_return": float(r["rollout/ep_rew_mean"])} for r in logged]  # fmt: skip


def run(out: str | os.PathLike[str], steps: int, tiny: bool) -> dict[str, Any]:
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="r2i-quickstart-") as tmp:
        run_dir = pathlib.Path(tmp) / "ml10"
        argv = train_argv(run_dir, steps, tiny)
        load_start = harness.load_average()
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        done = subprocess.run(argv, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if done.returncode != 0:
            raise RuntimeError(f"{' '.join(argv)} failed:\n{done.stderr[-3000:]}")
        result = json.loads((run_dir / "result.json").read_text(encoding="utf-8"))
        points = curve(run_dir / "metrics.csv")
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    report = {
        "benchmark": "quickstart",
        "command": harness.command_line("quickstart", None),
        "train_command": "r2i " + " ".join(argv[3:]).replace(str(run_dir), "runs/ml10"),
        "machine": harness.machine_info(),
        "code": harness.code_version(),
        "tiny": tiny,
        "load_average_start": load_start,
        "load_average_end": harness.load_average(),
        "wall_s": wall,
        "cpu_s": cpu,
        "env_steps": result["steps"],
        "eval_episodes": result["eval_episodes"],
        "mean_return": result["mean_return"],
        "curve": points,
        "first_at_or_above_0.9": next(
            (p["env_steps"] for p in points if p["mean_return"] >= 0.9), None
        ),
    }
    harness.write_json(out / "quickstart.json", report)
    plot(report, out / "quickstart.png")
    return report


def markdown(report: dict[str, Any]) -> str:
    first = report["first_at_or_above_0.9"]
    reached = f"first at or above 0.9 at {first:,.0f} env steps" if first else "never at 0.9"
    load = report["load_average_start"][0]
    return (
        f"`{report['train_command']}`: {report['wall_s'] / 60:.1f} min of wall time, "
        f"{report['cpu_s']:.0f} s of CPU time, at a load average of {load:.2f} on "
        f"{report['machine']['cpu_model']} ({report['machine']['cpu_count']} cores); mean "
        f"return {report['mean_return']:.3f} over {report['eval_episodes']} episodes after "
        f"{report['env_steps']:,} env steps; the logged episode return {reached}."
    )


def plot(report: dict[str, Any], path: pathlib.Path) -> None:
    plt = harness.pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    points = report["curve"]
    ax.plot([p["env_steps"] for p in points], [p["mean_return"] for p in points], marker=".")
    ax.axhline(0.9, color="grey", ls=":", lw=1)
    ax.set_xlabel("env steps")
    ax.set_ylabel("episode return (last 100)")
    ax.set_title(f"{report['train_command']}\n{report['machine']['cpu_model']}, "
                 f"{report['wall_s'] / 60:.1f} min", fontsize=8)  # fmt: skip
    harness.save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=str(harness.study_dir("quickstart")))
    parser.add_argument("--steps", type=int, default=STEPS)
    parser.add_argument("--tiny", action="store_true", help="64 env steps, a 2 x 8 batch")
    args = parser.parse_args(argv)
    report = run(args.out, args.steps, args.tiny)
    print(markdown(report))
    return report


if __name__ == "__main__":
    main()
