"""Memory Maze env throughput and replay memory (issue 5, item 2).

One command::

    python -m benchmarks.env_throughput [--quick] [--out benchmarks/results/env_throughput]

* **Throughput**: ``r2i/MemoryMaze-9x9-v0`` in SB3's ``SubprocVecEnv`` (one worker process per
  env) for n_envs in {1, 2, 4} (``--quick``: {1, 2} and fewer steps), uniformly random actions.
  The reset (maze build, ~2 s) is timed apart; then ``warmup`` vector steps are discarded and
  ``steps`` vector steps are timed. Env steps/s = ``steps * n_envs / elapsed``.
* **Replay memory**: a real :class:`r2i_agent.replay.SequenceReplay` is filled with real maze
  steps, laid out as ``R2I``'s learner stores them (uint8 ``obs`` frame, int64 ``action``,
  float32 ``reward``, the three bool flags). Reported: ``bytes_per_step()``, that times 1e6
  (memory per million steps), and ``nbytes`` of the buffer at its (known) capacity.

* **Beside ``learn()``** (issue 18 item 4): ``R2I(ENV_ID, preset="cpu", n_envs=N,
  vec_env_cls="subproc", overlap=...)`` for N in the plan's ``n_envs``, with ``overlap`` off
  (the envs wait while the learner trains) and on (the workers step the next vector step
  during each train phase, :mod:`r2i_agent.workers`), side by side in one process. Windows are
  the preset's floor, 16 x 64 (the preset would fit two 1000-step episodes, 1 x 2048: the same
  replayed steps per batch, but no training before 2048 steps per env), and ``train_ratio``
  is each of the plan's ``train_ratios``; after the prefill and the first (compiling) train
  step, ``learn_steps`` env steps of ``learn`` are timed, and within them the train phases.
  The full plan's ratio is 4 (one train step per 256 env steps), not the preset's 256: at
  256 a train step (about 20 s for this CNN model on 2 cores) comes every 4 env steps (about
  0.1 s of env time), so nothing the envs do can show; at 4 the two are comparable, which is
  where workers and overlap can matter. The timed 1024 env steps hold 4 train phases.

Writes ``<out>/env_throughput.json`` (after every measurement) and ``<out>/env_throughput.png``
and prints a markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks import harness  # noqa: E402

ENV_ID = "r2i/MemoryMaze-9x9-v0"

# mode -> (n_envs list, timed vector steps, warm-up vector steps, replay steps, replay capacity)
PLANS: dict[str, dict[str, Any]] = {
    "full": dict(n_envs=[1, 2, 4], steps=300, warmup=20, replay_steps=256, capacity=100_000,
                 train_ratios=[4], learn_steps=1024, prefill=256),
    "quick": dict(n_envs=[1, 2], steps=100, warmup=10, replay_steps=128, capacity=10_000,
                  train_ratios=[4], learn_steps=512, prefill=256),
    "tiny": dict(n_envs=[1], steps=5, warmup=1, replay_steps=8, capacity=64,
                 train_ratios=[64], learn_steps=16, prefill=16),
}  # fmt: skip
# The learn() models: the cpu preset at its window floor (see the module doc); the tiny plan
# shrinks the networks too, to test the code path only.
LEARN_OVERRIDES: dict[str, Any] = dict(batch_size=16, batch_length=64)
TINY_OVERRIDES: dict[str, Any] = dict(
    batch_size=2, batch_length=8, units=16, deter=16, stoch=4, classes=4, n_layers=1,
    state_size=8, cnn_depth=4, encoder_units=16, head_units=16, decoder_units=16,
    actor_units=16, imag_starts=0, imag_horizon=2,
)  # fmt: skip


def _make_env() -> gym.Env:
    import r2i_agent  # noqa: F401  (registers the r2i/ ids in the worker process)

    return gym.make(ENV_ID)


def measure_throughput(n_envs: int, steps: int, warmup: int, seed: int = 0) -> dict[str, Any]:
    """Random-action env steps/s of ``n_envs`` Memory Maze 9x9 envs in a ``SubprocVecEnv``."""
    from stable_baselines3.common.vec_env import SubprocVecEnv

    t0 = time.perf_counter()
    venv = SubprocVecEnv([_make_env] * n_envs)
    start_s = time.perf_counter() - t0
    try:
        venv.seed(seed)
        venv.action_space.seed(seed)
        t0 = time.perf_counter()
        venv.reset()
        reset_s = time.perf_counter() - t0
        actions = [np.array([venv.action_space.sample() for _ in range(n_envs)])
                   for _ in range(warmup + steps)]  # fmt: skip
        for a in actions[:warmup]:
            venv.step(a)
        dones = 0
        t0 = time.perf_counter()
        for a in actions[warmup:]:
            _, _, done, _ = venv.step(a)
            dones += int(np.sum(done))
        elapsed = time.perf_counter() - t0
    finally:
        venv.close()
    return {
        "n_envs": n_envs,
        "vector_steps": steps,
        "env_steps": steps * n_envs,
        "warmup_vector_steps": warmup,
        "elapsed_s": elapsed,
        "env_steps_per_s": steps * n_envs / elapsed,
        "vector_steps_per_s": steps / elapsed,
        "episodes_ended": dones,
        "start_workers_s": start_s,
        "reset_s": reset_s,
    }


def measure_learn(
    n_envs: int, overlap: bool, train_ratio: float, steps: int, prefill: int,
    overrides: dict[str, Any], seed: int = 0,
) -> dict[str, Any]:  # fmt: skip
    """Env steps/s of ``learn()`` with ``n_envs`` SubprocVecEnv workers, ``overlap`` off or on."""
    from r2i_agent import R2I

    model = R2I(
        ENV_ID, preset="cpu", n_envs=n_envs, vec_env_cls="subproc", overlap=overlap,
        seed=seed, train_ratio=train_ratio, learning_starts=prefill, **overrides,
    )  # fmt: skip
    cfg = model.config
    try:
        per_train = cfg.batch_size * cfg.batch_length / train_ratio  # env steps per train step
        t0 = time.perf_counter()
        model.learn(prefill + int(np.ceil(per_train)) + n_envs)  # prefill, first train step
        warm_s = time.perf_counter() - t0
        learner, train, spent = model.learner, model.learner.train, [0.0]

        def timed_train(k: int, batches: Any = None) -> dict[str, float]:
            tick = time.perf_counter()
            out = train(k, batches)
            spent[0] += time.perf_counter() - tick
            return out

        learner.train = timed_train  # type: ignore[method-assign]
        before = learner.train_steps
        t0 = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        elapsed = time.perf_counter() - t0
    finally:
        model.env.close()
    return {
        "n_envs": n_envs,
        "overlap": overlap,
        "train_ratio": train_ratio,
        "batch": [cfg.batch_size, cfg.batch_length],
        "warmup_s": warm_s,
        "env_steps": steps,
        "elapsed_s": elapsed,
        "env_steps_per_s": steps / elapsed,
        "train_steps": learner.train_steps - before,
        "train_s": spent[0],
        "rest_s": elapsed - spent[0],
    }


def measure_replay(replay_steps: int, capacity: int, seed: int = 0) -> dict[str, Any]:
    """Fill a real ``SequenceReplay`` with real maze steps, in the learner's record layout."""
    from r2i_agent.agent import FLAG_KEYS
    from r2i_agent.replay import SequenceReplay

    env = _make_env()
    env.action_space.seed(seed)
    replay = SequenceReplay(capacity, n_envs=1, seed=seed)
    try:
        obs, _ = env.reset(seed=seed)
        first, reward = True, 0.0
        for _ in range(replay_steps):
            action = env.action_space.sample()
            step = {
                "obs": np.asarray(obs),
                "action": np.int64(action),
                "reward": np.float32(reward),
            }
            flags = {"is_first": first, "is_last": False, "is_terminal": False}
            step.update({k: np.bool_(flags[k]) for k in FLAG_KEYS})
            replay.add_env(0, step)
            obs, reward, terminated, truncated, _ = env.step(action)
            first = False
            if terminated or truncated:
                obs, _ = env.reset()
                first = True
    finally:
        env.close()
    sample = replay.sample(1, 1)
    frame = sample["obs"]
    per_step = replay.bytes_per_step()
    return {
        "env_id": ENV_ID,
        "steps_added": replay_steps,
        "capacity": capacity,
        "keys": {k: {"dtype": str(v.dtype), "shape": list(v.shape[2:])} for k, v in sample.items()},
        "obs_dtype": str(frame.dtype),
        "obs_shape": list(frame.shape[2:]),
        "bytes_per_step": per_step,
        "frame_bytes_per_step": int(np.prod(frame.shape[2:])) * frame.dtype.itemsize,
        "bytes_per_million_steps": per_step * 1_000_000,
        "gib_per_million_steps": per_step * 1_000_000 / 2**30,
        "nbytes": replay.nbytes,
        "nbytes_expected": per_step * capacity,
        "float32_frame_bytes_per_million_steps": int(np.prod(frame.shape[2:])) * 4 * 1_000_000,
    }


def run(mode: str, out: str | os.PathLike[str], seed: int = 0) -> dict[str, Any]:
    plan = PLANS[mode]
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    throughput = [
        measure_throughput(n, plan["steps"], plan["warmup"], seed) for n in plan["n_envs"]
    ]
    replay = measure_replay(plan["replay_steps"], plan["capacity"], seed)
    result: dict[str, Any] = {
        "benchmark": "env_throughput",
        "mode": mode,
        "env_id": ENV_ID,
        "vec_env": "stable_baselines3.common.vec_env.SubprocVecEnv",
        "actions": "uniform random",
        "plan": plan,
        "machine": harness.machine_info(),
        "throughput": throughput,
        "replay": replay,
        "learn_overrides": TINY_OVERRIDES if mode == "tiny" else LEARN_OVERRIDES,
        "learn": [],
    }
    for ratio in plan["train_ratios"]:
        for n in plan["n_envs"]:
            for overlap in (False, True):
                result["learn"].append(measure_learn(
                    n, overlap, ratio, plan["learn_steps"], plan["prefill"],
                    result["learn_overrides"], seed,
                ))  # fmt: skip
                result["wall_s"] = time.perf_counter() - t0
                (out / "env_throughput.json").write_text(json.dumps(result, indent=2) + "\n")
    plot(result, out / "env_throughput.png")
    return result


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    plt = harness.pyplot()
    recs = result["throughput"]
    n = [r["n_envs"] for r in recs]
    fig, axes = plt.subplots(1, 3, figsize=(15, 4))
    ax = axes[0]
    ax.bar([str(k) for k in n], [r["env_steps_per_s"] for r in recs], color="tab:blue")
    ax.set_xlabel("n_envs (SubprocVecEnv workers)")
    ax.set_ylabel("env steps / s (random actions)")
    ax.set_title(f"{result['env_id']} throughput", fontsize=10)
    rep = result["replay"]
    ax = axes[1]
    gib = 1e6 / 2**30
    ax.bar(["uint8 (stored)", "float32 (if stored as float)"],
           [rep["bytes_per_step"] * gib, rep["float32_frame_bytes_per_million_steps"] / 2**30],
           color=["tab:green", "tab:gray"])  # fmt: skip
    ax.set_ylabel("GiB per million steps")
    ax.set_title("replay memory, 64x64x3 frames", fontsize=10)
    ax = axes[2]
    runs = result.get("learn", [])
    ratios = sorted({r["train_ratio"] for r in runs})
    width = 0.8 / max(2 * len(ratios), 1)
    for j, (ratio, overlap) in enumerate((q, o) for q in ratios for o in (False, True)):
        recs = [r for r in runs if r["train_ratio"] == ratio and r["overlap"] == overlap]
        ax.bar([n.index(r["n_envs"]) + (j - len(ratios) + 0.5) * width for r in recs],
               [r["env_steps_per_s"] for r in recs], width,
               label=f"train_ratio {ratio:g}, overlap {'on' if overlap else 'off'}")  # fmt: skip
    ax.set_xticks(range(len(n)), [str(k) for k in n])
    ax.set_xlabel("n_envs (SubprocVecEnv workers)")
    ax.set_ylabel("env steps / s of learn()")
    ax.set_title("beside learn() (cpu preset, 16 x 64)", fontsize=10)
    if runs:
        ax.legend(fontsize=7)
    m = result["machine"]
    fig.suptitle(f"env_throughput.py --{result['mode']}: {m['cpu_model']} ({m['cpu_count']} cores, "
                 f"shared), MUJOCO_GL={m['mujoco_gl']}", fontsize=9)  # fmt: skip
    harness.save_figure(fig, path)


def markdown(result: dict[str, Any]) -> str:
    lines = ["| n_envs | env steps/s | vector steps/s | reset s |", "|---|---|---|---|"]
    for r in result["throughput"]:
        lines.append(f"| {r['n_envs']} | {r['env_steps_per_s']:.1f} | "
                     f"{r['vector_steps_per_s']:.1f} | {r['reset_s']:.2f} |")  # fmt: skip
    rep = result["replay"]
    lines += [
        "",
        f"Replay: {rep['bytes_per_step']} bytes/step ({rep['frame_bytes_per_step']} of them the "
        f"{rep['obs_dtype']} frame), {rep['bytes_per_million_steps'] / 1e9:.2f} GB "
        f"({rep['gib_per_million_steps']:.2f} GiB) per million steps; nbytes at capacity "
        f"{rep['capacity']}: {rep['nbytes']} ({rep['nbytes'] / 2**20:.1f} MiB).",
    ]
    if result.get("learn"):
        lines += ["", "| train_ratio | n_envs | overlap | env steps/s of learn() | train s | "
                  "rest s | train steps |", "|---|---|---|---|---|---|---|"]  # fmt: skip
        for r in result["learn"]:
            on = "on" if r["overlap"] else "off"
            lines.append(f"| {r['train_ratio']:g} | {r['n_envs']} | {on} | "
                         f"{r['env_steps_per_s']:.2f} | {r['train_s']:.1f} | "
                         f"{r['rest_s']:.1f} | {r['train_steps']} |")  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="n_envs 1 and 2, few steps")
    parser.add_argument("--out", default=str(harness.study_dir("env_throughput")))
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    result = run("quick" if args.quick else "full", args.out, args.seed)
    print(markdown(result))
    print(f"\nwall {result['wall_s']:.0f} s; wrote {args.out}/env_throughput.json and .png")


if __name__ == "__main__":
    main()
