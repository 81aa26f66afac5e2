"""The full agent's train step, sized S3M against GRU widths, side by side (issue 30, item 4).

Which GRU costs what the sized S3M costs per update? One process builds the agent of each
config on an env's spaces (the cpu preset's losses; world model, actor and critic), compiles
its train step, then times the configs in alternation (``--rounds`` rounds of ``--steps``
steps each), so that every config sees the same machine load. Reports each config's median
seconds per train step, XLA's FLOPs per step, and the GRU width whose cost is nearest the
S3M's (``equal_cost``).

    python -m benchmarks.agent_cost [--env r2i/RepeatPrevious-Medium-v0] [--rounds 3]
                                    [--steps 5] [--gru 128,256,384,512] [--out DIR]

writes ``<out>/agent_cost.json`` and ``.png``. Run it pinned to one core (``taskset -c N``).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import time
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import gymnasium as gym  # noqa: E402
import jax  # noqa: E402
import numpy as np  # noqa: E402

import r2i_agent  # noqa: E402, F401  (registers the envs)
from benchmarks import harness  # noqa: E402
from r2i_agent.agent import Agent  # noqa: E402
from r2i_agent.config import get_preset  # noqa: E402


def configs(env: gym.Env, widths: list[int]) -> dict[str, Any]:
    """The sized S3M (the cpu preset's memory rule for ``env``) and a GRU per width, all on
    the S3M's batch shape and train_ratio."""
    steps = getattr(env.unwrapped, "memory_steps", None)
    sized, _ = get_preset("cpu").fit_memory_steps(steps)
    sized = sized.fit_window(getattr(env.unwrapped, "max_episode_steps", None))
    out = {"s3m-sized": sized}
    for width in widths:
        out[f"gru-{width}"] = sized.override(sequence_model="gru", units=width, deter=width)
    return out


def build(config: Any, env: gym.Env, seed: int = 0) -> tuple[Agent, Any, dict, Any]:
    agent = Agent(config, env.observation_space, env.action_space)
    state = agent.init(jax.random.key(seed))
    batch = agent.dummy_batch(config.batch_size, config.batch_length)
    rng = np.random.default_rng(seed)
    for key in batch:
        if batch[key].dtype == np.int64:
            batch[key] = rng.integers(0, 4, batch[key].shape)
    return agent, state, batch, jax.random.key(1)


def verdict(result: dict[str, Any]) -> str:
    """The study's verdict and table, from its JSON (``tools/generated.py`` writes it)."""
    records = result["records"]
    s3m = next(r for r in records if r["config"] == "s3m-sized")
    equal = result["equal_cost"]
    lines = [
        f"**Verdict.** On `{result['env']}`'s spaces and the sized S3M's batch "
        f"({s3m['batch'][0]} x {s3m['batch'][1]}), the full agent's train step costs "
        f"{s3m['s_per_step']:.3f} s with the sized S3M ({s3m['n_layers']} x P{s3m['state_size']}"
        f" x H{s3m['units']}); the GRU nearest that cost is `{equal['config']}` "
        f"(units = deter = {equal['units']}), at {equal['ratio_to_s3m']:.2f}x the S3M's seconds "
        "per step, so it is the equal-cost GRU of the long-memory runs.",
        "",
        "| config | model | units / deter | s per train step (median) | x the S3M's "
        "| GFLOP per step |",
        "|---|---|---|---|---|---|",
    ]
    for r in records:
        lines.append(
            f"| {r['config']} | {r['sequence_model']} | {r['units']} / {r['deter']} | "
            f"{r['s_per_step']:.3f} | {r['s_per_step'] / s3m['s_per_step']:.2f} | "
            f"{r['flops_per_step'] / 1e9:.1f} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--env", default="r2i/RepeatPrevious-Medium-v0")
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--steps", type=int, default=5, help="timed train steps per round")
    parser.add_argument("--gru", type=harness.comma_list, default=["128", "256", "384", "512"])
    parser.add_argument("--out", default=str(harness.study_dir("agent_cost")))
    args = parser.parse_args(argv)
    env = gym.make(args.env)
    built, records = {}, {}
    for name, config in configs(env, [int(w) for w in args.gru]).items():
        agent, state, batch, key = build(config, env)
        lowered = agent.train_step.lower(state, batch, key)
        cost = lowered.compile().cost_analysis()
        cost = cost[0] if isinstance(cost, list | tuple) else cost
        state, _ = agent.train_step(state, batch, key)  # compile and warm up
        jax.block_until_ready(state)
        built[name] = [agent, state, batch, key]
        wm = config.world_model
        records[name] = {
            "config": name, "sequence_model": wm.sequence_model, "units": wm.units,
            "deter": wm.deter, "n_layers": wm.ssm.n_layers, "state_size": wm.ssm.state_size,
            "batch": [config.batch_size, config.batch_length], "train_ratio": config.train_ratio,
            "flops_per_step": float((cost or {}).get("flops", 0.0)), "times": [],
        }  # fmt: skip
    for _ in range(args.rounds):  # alternate: every config sees the same load
        for name, parts in built.items():
            agent, state, batch, key = parts
            start = time.perf_counter()
            for _ in range(args.steps):
                state, _ = agent.train_step(state, batch, key)
            jax.block_until_ready(state)
            parts[1] = state
            records[name]["times"].append((time.perf_counter() - start) / args.steps)
    for rec in records.values():
        rec["s_per_step"] = float(np.median(rec["times"]))
    s3m = records["s3m-sized"]["s_per_step"]
    grus = [r for r in records.values() if r["sequence_model"] == "gru"]
    nearest = min(grus, key=lambda r: abs(r["s_per_step"] - s3m))
    result = {
        "benchmark": "agent_cost",
        "command": harness.command_line("agent_cost", argv),
        **harness.code_version(),
        "machine": harness.machine_info(),
        "env": args.env,
        "records": list(records.values()),
        "equal_cost": {
            "config": nearest["config"],
            "units": nearest["units"],
            "ratio_to_s3m": nearest["s_per_step"] / s3m,
        },  # fmt: skip
    }
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    harness.write_json(out / "agent_cost.json", result)
    plt = harness.pyplot()
    fig, ax = plt.subplots(figsize=(6, 3.5))
    names = list(records)
    ax.bar(names, [records[n]["s_per_step"] for n in names], color=["C0"] + ["C1"] * len(grus))
    ax.set(ylabel="seconds per train step (one core)", title=f"agent_cost: {args.env}")
    harness.save_figure(fig, out / "agent_cost.png")
    for rec in records.values():
        print(f"{rec['config']}: {rec['s_per_step']:.3f} s/step, "
              f"{rec['flops_per_step'] / 1e9:.1f} GFLOP")  # fmt: skip
    print("equal cost:", result["equal_cost"])
    return result


if __name__ == "__main__":
    main()
