"""``R2I.predict`` latency and where it goes, this tree against another commit (issue 17:
"``predict`` at or under 1 ms per call for 8 envs").

One command::

    python -m benchmarks.predict_latency [--baseline REV] [--settings cpu,width256]
                                         [--repeats 6] [--calls 50] [--out DIR] [--tiny]

**Latency.** For every setting (``harness.SIZES``), sequence model and ``n_envs`` (1 and 8), each
version builds ``R2I(env, n_envs, preset=..., sequence_model=...)`` through its own face in a
worker process (``harness.SideBySide.compare``: ``--baseline REV`` installed apart, the two
workers alternating in ABBA order, never at once; without it, this tree alone in this process).
A repeat times ``calls`` calls of ``predict(obs, state=state, episode_start=...)``, numpy in and
out, the state threaded along.
The latency is the median over all timed calls.

**Profile** (this tree only, 8 envs). The compiled policy step is timed alone on arrays already
on the device (so the rest of ``predict`` is the host side), its XLA ops are timed with the
``jax.profiler`` trace and summed by the part of the model their op names come from, and XLA's
cost analysis gives its FLOPs and bytes accessed. Beside it, in the same process, one float32
matmul of 8 rows by a weight matrix of the same number of bytes gives the memory floor: what
reading that many weight bytes once takes on this machine. Writes ``predict_latency.json`` and
``.png``.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import sys
import time
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# No persistent compilation cache, here and in the workers (they inherit this environment).
os.environ.setdefault("R2I_XLA_CACHE", "off")

from benchmarks import harness  # noqa: E402

MODELS = ("s3m", "gru")
N_ENVS = (1, 8)
# Op-name keys -> the reported part of the policy step, first match wins.
PARTS = (
    ("jit(_uniform)", "random numbers (threefry)"),
    ("Actor", "actor MLP"),
    ("/ssm/", "SSM layers: B̄u, C̃x and the recurrence"),
    ("glu_", "SSM layers: GLU"),
    ("/norm/", "SSM layers: GLU"),
    ("/cell/", "GRU cell"),
    ("posterior", "posterior logits and sample"),
    ("img_in", "sequence input (img_in)"),
    ("out_proj", "sequence output (out_proj)"),
    ("prior_logits", "prior logits"),
    ("encode", "encoder"),
    ("Encoder", "encoder"),
)


def build(task: dict[str, Any]) -> tuple[Any, Any, tuple]:
    """``R2I`` of the task, its first observation and the state after one ``predict``."""
    import numpy as np

    from r2i_agent.algorithm import R2I

    setting, n = task["setting"], task["n_envs"]
    model = R2I(harness.ENV_ID, n_envs=n, seed=0, preset=harness.setting_preset(setting),
                sequence_model=task["model"], buffer_size=4096, batch_size=2, batch_length=64,
                **harness.SIZES[setting])  # fmt: skip
    obs = model.env.reset()
    _, state = model.predict(obs, state=None, episode_start=np.ones(n, bool))
    return model, obs, state


def predict_worker(task: dict[str, Any]) -> tuple[dict[str, Any], Any]:
    """Worker factory (``harness.Worker``): ``serve({"calls": K})`` times K ``predict`` calls."""
    import numpy as np

    t0 = time.perf_counter()
    model, obs, state = build(task)
    holder = [state]
    starts = np.zeros(task["n_envs"], bool)

    def serve(request: dict[str, Any]) -> dict[str, Any]:
        times = []
        for _ in range(int(request["calls"])):
            t = time.perf_counter()
            _, holder[0] = model.predict(obs, state=holder[0], episode_start=starts)
            times.append(time.perf_counter() - t)
        return {"times_s": times}

    return {"build_s": time.perf_counter() - t0}, serve


def part_of(op_name: str) -> str:
    return next((name for key, name in PARTS if key in op_name), "other")


def profile(setting: str, model_name: str, n_envs: int, calls: int) -> dict[str, Any]:
    """The policy step of this tree at ``n_envs``: device time, host side, ops by part, FLOPs,
    bytes, and the memory floor of reading as many bytes in one matmul."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from r2i_agent import acting

    model, obs, state = build({"setting": setting, "model": model_name, "n_envs": n_envs})
    agent = model._agent
    params = model.learner.acting_params()
    obs_core, _, _ = acting.batch_observation(model.observation_space, agent, obs)
    carry = dict(zip(model._state_keys, state))
    args = jax.device_put((params, carry, obs_core, np.zeros(n_envs, bool), jax.random.key(0)))
    compiled = agent.policy_step.lower(*args, deterministic=False).compile()
    cost = compiled.cost_analysis()
    cost = cost[0] if isinstance(cost, list | tuple) else cost

    def median_ms(fn: Any, n: int) -> float:
        times = []
        for _ in range(n):
            t = time.perf_counter()
            fn()
            times.append(time.perf_counter() - t)
        return 1e3 * statistics.median(times)

    device_ms = median_ms(lambda: jax.block_until_ready(compiled(*args)), calls)
    starts = np.zeros(n_envs, bool)
    holder = [state]

    def call_predict() -> None:
        _, holder[0] = model.predict(obs, state=holder[0], episode_start=starts)

    predict_ms = median_ms(call_predict, calls)
    seconds = harness.op_times(compiled, args, calls, part_of)
    by_part = {part: 1e3 * sec for part, sec in seconds.items()}
    param_bytes = sum(x.nbytes for x in jax.tree.leaves(params))
    # The memory floor: (8, K) @ (K, N) float32 with K * N * 4 = the step's bytes accessed.
    k = 2048
    cols = max(1, int(cost.get("bytes accessed", 0) / 4 / k))
    x = jnp.ones((n_envs, k), jnp.float32)
    w = jnp.ones((k, cols), jnp.float32)
    floor = jax.jit(jnp.matmul).lower(x, w).compile()
    floor_ms = median_ms(lambda: jax.block_until_ready(floor(x, w)), calls)
    model.env.close()
    return {
        "setting": setting, "sequence_model": model_name, "n_envs": n_envs, "calls": calls,
        "predict_ms": predict_ms, "device_ms": device_ms, "host_ms": predict_ms - device_ms,
        "op_ms_by_part": by_part, "op_ms_total": sum(by_part.values()),
        "flops": float(cost.get("flops", 0.0)),
        "bytes_accessed": float(cost.get("bytes accessed", 0.0)),
        "acting_param_bytes": param_bytes,
        "gflops_per_s": float(cost.get("flops", 0.0)) / device_ms / 1e6,
        "gbytes_per_s": float(cost.get("bytes accessed", 0.0)) / device_ms / 1e6,
        "memory_floor": {"shape": [n_envs, k, cols], "bytes": 4 * k * cols, "ms": floor_ms},
    }  # fmt: skip


def run(settings: list[str], repeats: int, calls: int, baseline: str | None, out: str,
        command: str) -> dict[str, Any]:  # fmt: skip
    """Time ``predict`` at every setting, model and ``n_envs`` (this tree against ``baseline``,
    if one is given), then profile this tree's policy step; write predict_latency.json (after
    every record) and .png; return the result."""
    header = {"settings": settings, "sizes": {s: harness.SIZES[s] for s in settings},
              "repeats": repeats, "calls": calls, "latency": [], "profile": []}  # fmt: skip
    with harness.SideBySide("predict_latency", out, header, baseline, plot, command) as run:
        result = run.result
        for setting in settings:
            for model_name in MODELS:
                for n in N_ENVS:
                    task = {"factory": "benchmarks.predict_latency:predict_worker",
                            "setting": setting, "model": model_name, "n_envs": n}  # fmt: skip
                    rec: dict[str, Any] = {"setting": setting, "sequence_model": model_name,
                                           "n_envs": n}  # fmt: skip
                    sides = run.compare(task, repeats, {"calls": calls})
                    for label, side in sides.items():
                        times = [t for reply in side["replies"] for t in reply["times_s"]]
                        rec[label] = {"median_ms": 1e3 * statistics.median(times),
                                      "repeat_median_ms": [1e3 * statistics.median(r["times_s"])
                                                           for r in side["replies"]],
                                      "build_s": side["ready"]["build_s"]}  # fmt: skip
                    if "baseline" in rec:
                        rec["baseline_over_current"] = (
                            rec["baseline"]["median_ms"] / rec["current"]["median_ms"]
                        )
                    result["latency"].append(rec)
                    print(json.dumps(rec), flush=True)
                    run.save()
        for setting in settings:
            for model_name in MODELS:
                result["profile"].append(profile(setting, model_name, max(N_ENVS), calls))
                run.save()
    return result


def markdown(result: dict[str, Any]) -> str:
    has_base = "baseline" in result
    rev = result.get("baseline", {}).get("rev", "baseline")
    head = "| setting | model | n_envs | current ms |"
    head += f" {rev} ms | {rev} / current |" if has_base else ""
    lines = [head, "|---|---|---|---|" + ("---|---|" if has_base else "")]
    for r in result["latency"]:
        row = (f"| {r['setting']} | {r['sequence_model']} | {r['n_envs']} | "
               f"{r['current']['median_ms']:.2f} |")  # fmt: skip
        if has_base:
            row += f" {r['baseline']['median_ms']:.2f} | {r['baseline_over_current']:.2f} |"
        lines.append(row)
    lines += ["", "| setting | model | predict ms | policy step on device ms | host ms | "
              "MFLOP | MB accessed | GB/s | floor: one matmul, same bytes, ms | largest op part |",
              "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for p in result["profile"]:
        part, ms = next(iter(p["op_ms_by_part"].items()), ("-", 0.0))
        lines.append(
            f"| {p['setting']} | {p['sequence_model']} | {p['predict_ms']:.2f} | "
            f"{p['device_ms']:.2f} | {p['host_ms']:.2f} | {p['flops'] / 1e6:.1f} | "
            f"{p['bytes_accessed'] / 1e6:.1f} | {p['gbytes_per_s']:.1f} | "
            f"{p['memory_floor']['ms']:.2f} | {part} ({ms:.2f} ms) |"
        )
    return "\n".join(lines)


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    plt = harness.pyplot()
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 3.4))
    recs = result["latency"]
    labels = [f"{r['setting']}\n{r['sequence_model']} x{r['n_envs']}" for r in recs]
    xs = range(len(recs))
    ax.bar([x - 0.2 for x in xs], [r["current"]["median_ms"] for r in recs], 0.4,
           label="current")  # fmt: skip
    if "baseline" in result:
        ax.bar([x + 0.2 for x in xs], [r["baseline"]["median_ms"] for r in recs], 0.4,
               label=result["baseline"].get("rev", "baseline"))  # fmt: skip
    ax.axhline(1.0, color="grey", ls=":", lw=1)
    ax.set_xticks(list(xs), labels, fontsize=6)
    ax.set_ylabel("R2I.predict median ms")
    ax.legend(fontsize=7)
    parts = sorted({k for p in result["profile"] for k in p["op_ms_by_part"]})
    bottoms = [0.0] * len(result["profile"])
    for part in parts:
        vals = [p["op_ms_by_part"].get(part, 0.0) for p in result["profile"]]
        bx.bar(range(len(vals)), vals, bottom=bottoms, label=part)
        bottoms = [b + v for b, v in zip(bottoms, vals)]
    bx.set_xticks(range(len(result["profile"])),
                  [f"{p['setting']}\n{p['sequence_model']} x{p['n_envs']}"
                   for p in result["profile"]], fontsize=7)  # fmt: skip
    bx.set_ylabel("XLA op ms per policy step")
    bx.legend(fontsize=5)
    fig.suptitle("predict_latency.py", fontsize=9)
    harness.save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    args_in = sys.argv[1:] if argv is None else argv
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--baseline", default=None, metavar="REV")
    parser.add_argument("--settings", default="cpu,width256")
    parser.add_argument("--repeats", type=int, default=6)
    parser.add_argument("--calls", type=int, default=50)
    parser.add_argument("--tiny", action="store_true", help="test-sized: setting tiny, 3 calls")
    parser.add_argument("--out", default=str(harness.study_dir("predict_latency")))
    args = parser.parse_args(args_in)
    settings = ["tiny"] if args.tiny else args.settings.split(",")
    repeats, calls = (1, 3) if args.tiny else (args.repeats, args.calls)
    command = harness.command_line("predict_latency", args_in)
    result = run(settings, repeats, calls, args.baseline, args.out, command)
    print(markdown(result))
    return result


if __name__ == "__main__":
    main()
