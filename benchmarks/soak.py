"""A long ``learn`` with periodic saves and loads, a SIGKILL and a resume (issue 20, item 7).

One command::

    python -m benchmarks.soak [--quick | --tiny] [--steps N] [--out DIR]

A worker process trains ``R2I(task, preset="cpu", ...)`` in chunks of ``--chunk`` env steps;
after each chunk it saves the model and the replay buffer (as ``CheckpointCallback`` with
``save_replay_buffer=True`` does), and after its first chunk and every fourth one it loads the
saved model into a new object and checks that its deterministic actions equal the live
model's. This process samples
the worker's resident memory (RSS, from ``/proc``) every second. Halfway it SIGKILLs the
worker, at a random moment inside a chunk (so possibly inside a save), checks that the last
checkpoint loads, and starts a second worker that resumes from it (``R2I.load`` + ``load_replay_
buffer`` + ``learn(reset_num_timesteps=False)``) up to ``--steps``.

The replay capacity (``buffer_size``) is set below the budget so that the buffer is full for
most of the run. Memory growth is measured in each worker once the buffer is full and the
first load check is done (:func:`steady_from`: that check's second model and its compile of
``predict`` are a one-off cost), as the largest later chunk peak over the first chunk's peak
(:func:`growth`: RSS swings by about 6 % inside every chunk, so peaks are compared with
peaks); the target is at most 5 %. A first full run took its first load check after the
baseline and counted that one-off step as growth (9.4 % in the resumed worker, flat after
it; ``results/soak/history/``). The full mode trains at
``train_ratio`` 16 instead of the preset's 256 (at 256, 100k env steps take hours on 2 cores);
what a soak measures (memory, files, resume) does not depend on it. Writes ``soak.json`` and
``soak.png`` to ``--out``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import random
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any

from benchmarks import harness

TASK = "r2i/RepeatPrevious-Easy-v0"
GROWTH_TARGET = 0.05
MODES: dict[str, dict[str, Any]] = {
    "full": dict(steps=100_000, chunk=5_000, overrides=dict(buffer_size=20_000, train_ratio=16)),
    "quick": dict(steps=20_000, chunk=2_000, overrides=dict(buffer_size=5_000, train_ratio=16)),
    "tiny": dict(
        steps=1_200,
        chunk=200,
        overrides=dict(
            buffer_size=400, train_ratio=16, batch_size=2, batch_length=8, learning_starts=64
        ),
    ),  # fmt: skip
}

WORKER = r"""
import json, pathlib, sys, time
import numpy as np
from r2i_agent import R2I

task, folder, target, chunk, overrides, resume = sys.argv[1:7]
folder, target, chunk = pathlib.Path(folder), int(target), int(chunk)
overrides = json.loads(overrides)
model_path, replay_path = folder / "model.zip", folder / "replay.pkl"
if resume == "1":
    from stable_baselines3.common.env_util import make_vec_env
    model = R2I.load(model_path, env=make_vec_env(task, n_envs=1, seed=1))
    model.load_replay_buffer(replay_path)
else:
    model = R2I(task, preset="cpu", seed=0, **overrides)
probe = np.arange(8) % model.observation_space.n  # a batch of Discrete observations
print(json.dumps({"event": "start", "env_steps": model.num_timesteps,
                  "replay": len(model.learner.replay)}), flush=True)
chunks = 0
while model.num_timesteps < target:
    model.learn(min(chunk, target - model.num_timesteps), reset_num_timesteps=False)
    chunks += 1
    model.save(model_path)
    model.save_replay_buffer(replay_path)
    line = {"event": "chunk", "env_steps": model.num_timesteps, "t": time.time(),
            "replay": len(model.learner.replay), "updates": model._n_updates,
            "capacity": model.config.buffer_size}
    if chunks == 1 or chunks % 4 == 0:
        loaded = R2I.load(model_path)
        same = np.array_equal(loaded.predict(probe, deterministic=True)[0],
                              model.predict(probe, deterministic=True)[0])
        line["load_check"] = bool(same)
        del loaded
    print(json.dumps(line), flush=True)
print(json.dumps({"event": "done", "env_steps": model.num_timesteps}), flush=True)
"""


def rss_mb(pid: int) -> float | None:
    """Resident memory of ``pid`` in MiB (Linux ``/proc``); ``None`` once it is gone."""
    try:
        for line in pathlib.Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        return None
    return None


class Worker:
    """One worker process, its progress lines and its RSS samples (sampled every second)."""

    def __init__(self, phase: str, args: list[str], t0: float, samples: list[dict]) -> None:
        env = {**os.environ, "JAX_PLATFORMS": "cpu"}
        self.phase, self.t0, self.samples = phase, t0, samples
        self.lines: list[dict[str, Any]] = []
        self.proc = subprocess.Popen(
            [sys.executable, "-c", WORKER, *args], stdout=subprocess.PIPE, text=True, env=env
        )
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._sampler = threading.Thread(target=self._sample, daemon=True)
        self._reader.start()
        self._sampler.start()

    def _read(self) -> None:
        assert self.proc.stdout is not None
        for text in self.proc.stdout:
            if text.startswith("{"):
                line = json.loads(text)
                line["wall_s"] = time.time() - self.t0
                self.lines.append(line)

    def _sample(self) -> None:
        while self.proc.poll() is None:
            mb = rss_mb(self.proc.pid)
            if mb is not None:
                steps = self.lines[-1]["env_steps"] if self.lines else 0
                self.samples.append({"phase": self.phase, "wall_s": time.time() - self.t0,
                                     "rss_mb": mb, "env_steps": steps})  # fmt: skip
            time.sleep(1.0)

    def wait(self) -> int:
        code = self.proc.wait()
        self._reader.join()
        return code


def growth(samples: list[dict], phase: str, full_at: int) -> dict[str, Any]:
    """RSS growth within ``phase`` from ``full_at`` env steps: the largest chunk peak after
    the first against that first chunk's peak. RSS swings by about 6 % inside every chunk
    (training and saving allocate and free), so chunk peaks are compared with chunk peaks; a
    leak shows as peaks that climb. ``first_sample_growth`` is the cruder largest sample over
    the first sample."""
    mine = [s for s in samples if s["phase"] == phase and s["env_steps"] >= full_at]
    chunks: dict[int, float] = {}
    for s in mine:
        chunks[s["env_steps"]] = max(chunks.get(s["env_steps"], 0.0), s["rss_mb"])
    if len(chunks) < 2:
        return {"phase": phase, "samples": len(mine), "growth": None}
    peaks = list(chunks.values())
    base, peak = peaks[0], max(peaks)
    crude = max(x["rss_mb"] for x in mine) / mine[0]["rss_mb"] - 1.0
    return {"phase": phase, "samples": len(mine), "from_env_steps": mine[0]["env_steps"],
            "base_mb": base, "peak_mb": peak, "last_mb": mine[-1]["rss_mb"],
            "chunk_peaks_mb": peaks, "growth": peak / base - 1.0,
            "first_sample_growth": crude}  # fmt: skip


def run(mode: str, out: str | os.PathLike[str], steps: int | None = None) -> dict[str, Any]:
    plan = MODES[mode]
    steps = int(steps or plan["steps"])
    chunk, overrides = int(plan["chunk"]), dict(plan["overrides"])
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    folder = pathlib.Path(tempfile.mkdtemp(prefix="r2i-soak-"))  # the checkpoints
    t0 = time.time()
    samples: list[dict] = []
    kill_at = steps // 2
    first = Worker("first", [TASK, str(folder), str(steps), str(chunk), json.dumps(overrides),
                             "0"], t0, samples)  # fmt: skip
    # Kill at a random moment of the chunk after the halfway checkpoint.
    rng = random.Random(0)
    while first.proc.poll() is None and not any(
        line.get("env_steps", 0) >= kill_at for line in first.lines
    ):
        time.sleep(0.5)
    chunk_s = _chunk_seconds(first.lines)
    delay = rng.uniform(0.0, chunk_s) if chunk_s else 0.0
    time.sleep(delay)
    killed_after = first.lines[-1]["env_steps"] if first.lines else 0
    first.proc.send_signal(signal.SIGKILL)
    first.wait()
    leftovers = sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))
    second = Worker("resumed", [TASK, str(folder), str(steps), str(chunk),
                                json.dumps(overrides), "1"], t0, samples)  # fmt: skip
    code = second.wait()
    if code != 0:
        raise RuntimeError(f"the resumed worker failed with exit status {code}")
    start = next(line for line in second.lines if line["event"] == "start")
    phases = [growth(samples, w.phase, steady_from(w.lines, overrides["buffer_size"]))
              for w in (first, second)]  # fmt: skip
    checks = [ln["load_check"] for w in (first, second) for ln in w.lines if "load_check" in ln]
    result = {
        "benchmark": "soak",
        "mode": mode,
        "command": f"soak.run({mode!r})",
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z", time.localtime(t0)),
        "machine": harness.machine_info(),
        "code": harness.code_version(),
        "task": TASK,
        "preset": "cpu",
        "overrides": overrides,
        "env_steps": steps,
        "chunk": chunk,
        "kill": {
            "after_checkpoint_env_steps": killed_after,
            "delay_s": delay,
            "temp_files_left": leftovers,
            "resumed_from_env_steps": start["env_steps"],
            "resumed_replay_steps": start["replay"],
        },  # fmt: skip
        "load_checks": checks,
        "final_env_steps": second.lines[-1]["env_steps"],
        "temp_files_at_end": sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp")),
        "growth": phases,
        "growth_target": GROWTH_TARGET,
        "progress": first.lines + second.lines,
        "rss_samples": samples,
        "wall_s": time.time() - t0,
        "load_average_end": os.getloadavg(),
    }
    shutil.rmtree(folder, ignore_errors=True)
    (out / "soak.json").write_text(json.dumps(result, indent=1) + "\n")
    plot(result, out / "soak.png")
    return result


def steady_from(lines: list[dict], capacity: int) -> int:
    """Env steps from which a worker's memory should stay flat: its replay is full and its
    first load check (a second model in the process, and the compile of ``predict`` for the
    probe batch: a one-off cost) is done."""
    chunks = [ln for ln in lines if ln["event"] == "chunk"]
    full = next((ln["env_steps"] for ln in chunks if ln["replay"] >= capacity), None)
    loaded = next((ln["env_steps"] for ln in chunks if "load_check" in ln), None)
    if full is None or loaded is None:
        return 10**12  # never steady: no growth is reported
    return max(full, loaded)


def _chunk_seconds(lines: list[dict]) -> float:
    walls = [ln["wall_s"] for ln in lines if ln["event"] == "chunk"]
    return (walls[-1] - walls[-2]) if len(walls) >= 2 else 0.0


def markdown(result: dict[str, Any]) -> str:
    kill = result["kill"]
    rows = ["| worker | RSS from (env steps) | first chunk peak MiB | largest chunk peak MiB | "
            "growth | target |", "|---|---|---|---|---|---|"]  # fmt: skip
    for g in result["growth"]:
        if g["growth"] is None:
            rows.append(f"| {g['phase']} | - | - | - | (too few samples) | <= 5 % |")
            continue
        rows.append(f"| {g['phase']} | {g['from_env_steps']} | {g['base_mb']:.0f} | "
                    f"{g['peak_mb']:.0f} | {100 * g['growth']:.1f} % | <= 5 % |")  # fmt: skip
    checks = result["load_checks"]
    return "\n".join([
        *rows, "",
        f"{result['final_env_steps']} env steps of {result['task']} (preset cpu, "
        f"{result['overrides']}), in {result['wall_s']:.0f} s. SIGKILL {kill['delay_s']:.1f} s "
        f"after the checkpoint at {kill['after_checkpoint_env_steps']} env steps; temp files "
        f"left by it: {kill['temp_files_left'] or 'none'}; resumed from "
        f"{kill['resumed_from_env_steps']} env steps with {kill['resumed_replay_steps']} replay "
        f"steps; temp files at the end: {result['temp_files_at_end'] or 'none'}. Save/load "
        f"checks: {sum(checks)}/{len(checks)} gave equal actions.",
    ])  # fmt: skip


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    plt = harness.pyplot()
    fig, ax = plt.subplots(figsize=(8, 4))
    for phase, colour in (("first", "tab:blue"), ("resumed", "tab:orange")):
        mine = [s for s in result["rss_samples"] if s["phase"] == phase]
        ax.plot([s["wall_s"] for s in mine], [s["rss_mb"] for s in mine], color=colour,
                label=f"{phase} worker")  # fmt: skip
    kill_t = max((s["wall_s"] for s in result["rss_samples"] if s["phase"] == "first"), default=0)
    ax.axvline(kill_t, color="red", ls=":", label="SIGKILL")
    ax.set_xlabel("wall s")
    ax.set_ylabel("RSS (MiB)")
    ax.set_ylim(bottom=0)
    ax.legend(fontsize=8)
    m = result["machine"]
    ax.set_title(f"soak.py ({result['mode']}): {result['final_env_steps']} env steps, "
                 f"{m['cpu_model']} ({m['cpu_count']} cores, shared)", fontsize=9)  # fmt: skip
    harness.save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="20k env steps")
    parser.add_argument("--tiny", action="store_true", help="test-sized run")
    parser.add_argument("--steps", type=int, default=None, help="env steps in all")
    parser.add_argument("--out", default=str(harness.study_dir("soak")))
    rescore = "recompute the growth of <out>/soak.json from its samples"
    parser.add_argument("--rescore", action="store_true", help=rescore)
    args = parser.parse_args(argv)
    if args.rescore:
        path = pathlib.Path(args.out) / "soak.json"
        result = json.loads(path.read_text())
        result["growth"] = [growth(result["rss_samples"], g["phase"], g["from_env_steps"])
                            for g in result["growth"]]  # fmt: skip
        result["rescore_command"] = harness.command_line("soak", argv)
        path.write_text(json.dumps(result, indent=1) + "\n")
        harness.print_report(result, markdown(result), args.out, "soak")
        return result
    mode = "tiny" if args.tiny else "quick" if args.quick else "full"
    result = run(mode, args.out, args.steps)
    result["command"] = harness.command_line("soak", argv)
    (pathlib.Path(args.out) / "soak.json").write_text(json.dumps(result, indent=1) + "\n")
    harness.print_report(result, markdown(result), args.out, "soak")
    return result


if __name__ == "__main__":
    main()
