"""Does an XLA:CPU option speed up the train step, and where inside it does the time go?
(issue 17, item 2: "XLA flags").

One command::

    python -m benchmarks.xla_options [--quick | --tiny] [--repeats K] [--out DIR]

For each task, ``R2I(task, preset="cpu")`` (its episode-sized window) gives one train state and
one replay-shaped batch. The jitted train step is compiled once per option set with
``.lower(...).compile(compiler_options=...)`` in this one process, every compiled copy is
checked to give the same losses, and the copies are timed in alternation (``--repeats``
rounds), so the ratios are side by side. Option sets:

* ``default``: jaxlib's own (XLA:CPU with its YNNPACK and XNNPACK fusions);
* ``no_ynn``: ``xla_cpu_experimental_ynn_fusion_type=""`` (no YNNPACK fusions);
* ``no_xnn``: ``xla_cpu_use_xnnpack=False``;
* ``no_ynn_no_xnn``: both.

Then one profile of the default copy (``jax.profiler`` trace) is split by the source scope of
each XLA operation (the train step's named scopes: world model, imagination, actor, critic and
the optimiser updates; world-model ops further by module: encoder, SSM layers, posterior,
prior, decoder, reward and continue heads; forward and backward apart): the largest costs by
name. Writes ``xla_options.json`` and ``.png`` to ``--out`` and prints a table.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import statistics
import time
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks import harness  # noqa: E402
from r2i_agent import R2I  # noqa: E402

OPTIONS: dict[str, dict[str, Any]] = {
    "default": {},
    "no_ynn": {"xla_cpu_experimental_ynn_fusion_type": ""},
    "no_xnn": {"xla_cpu_use_xnnpack": False},
    "no_ynn_no_xnn": {"xla_cpu_experimental_ynn_fusion_type": "", "xla_cpu_use_xnnpack": False},
}
TASKS = ("r2i/RepeatPrevious-Easy-v0", "r2i/MemoryLength-200-v0")
MODES: dict[str, dict[str, Any]] = {
    "full": dict(tasks=TASKS, repeats=9, overrides={}),
    "quick": dict(tasks=TASKS[:1], repeats=5, overrides={}),
    "tiny": dict(tasks=TASKS[:1], repeats=2, overrides=dict(batch_size=2, batch_length=8)),
}
# Parts of the train step (its jax.named_scope labels) and, inside the world model, the flax
# module paths that name a part of it.
PARTS = ("world_model", "imagination", "actor", "critic", "update")
WORLD_MODEL_SCOPES = (
    ("WorldModel.encode", "encoder"),
    ("/stack/layer", "SSM layers"),
    ("dynamics._input", "SSM input"),
    ("posterior", "posterior"),
    ("prior_logits", "prior head"),
    ("WorldModel.decode", "decoder"),
    ("reward_head", "reward head"),
    ("cont_head", "continue head"),
)


def setup(env_id: str, overrides: dict[str, Any]) -> tuple[Any, tuple]:
    """The train step (un-jitted) and its arguments: a fresh cpu-preset model's state and a
    batch with the replay's dtypes and about one episode start per 100 steps."""
    model = R2I(env_id, preset="cpu", seed=0, **overrides)
    agent, cfg = model._agent, model.config
    batch = agent.dummy_batch(cfg.batch_size, cfg.batch_length)
    batch["is_first"] = np.random.default_rng(0).random(batch["is_first"].shape) < 0.01
    state = jax.tree.map(np.asarray, model.train_state)
    shape = (cfg.batch_size, cfg.batch_length)
    return agent._train_step, (state, batch, jax.random.key(0)), shape


def time_options(fn: Any, args: tuple, repeats: int) -> dict[str, dict[str, Any]]:
    """Compile ``fn`` per option set, check equal losses, time them alternately."""
    jitted, out = jax.jit(fn), {}
    compiled = {}
    for name, options in OPTIONS.items():
        t = time.perf_counter()
        compiled[name] = jitted.lower(*args).compile(compiler_options=options)
        _, metrics = jax.block_until_ready(compiled[name](*args))
        losses = {k: float(v) for k, v in metrics.items() if "loss" in k}
        out[name] = {"options": {k: repr(v) for k, v in options.items()}, "losses": losses,
                     "compile_s": time.perf_counter() - t, "times": []}  # fmt: skip
    for _ in range(repeats):
        for name, c in compiled.items():
            t = time.perf_counter()
            jax.block_until_ready(c(*args))
            out[name]["times"].append(time.perf_counter() - t)
    base = statistics.median(out["default"]["times"])
    for info in out.values():
        info["median_s"] = statistics.median(info["times"])
        info["speedup_vs_default"] = base / info["median_s"]
        info["same_losses"] = all(
            np.isclose(v, out["default"]["losses"][k], rtol=1e-5, atol=1e-6)
            for k, v in info["losses"].items()
        )
    return out


def scope_of(op_name: str) -> str:
    """The reported part of an XLA op (its named scope; world-model ops by module), with
    ``(bwd)`` for the backward pass."""
    backward = "transpose(" in op_name
    part = next((p for p in PARTS if f"/{p}/" in f"/{op_name}/" or f"({p})" in op_name), None)
    if part == "world_model":
        part = next((f"world model: {name}" for key, name in WORLD_MODEL_SCOPES
                     if key in op_name), "world model: loss")  # fmt: skip
    part = part or "other"
    return f"{part} (bwd)" if backward and part not in ("update", "other") else part


def breakdown(fn: Any, args: tuple, calls: int = 3) -> dict[str, float]:
    """Seconds per call of the default compiled copy, by :func:`scope_of` (profiler trace)."""
    compiled = jax.jit(fn).lower(*args).compile()
    return harness.op_times(compiled, args, calls, scope_of)


def run(mode: str, out: str | os.PathLike[str], repeats: int | None = None) -> dict[str, Any]:
    plan = MODES[mode]
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    result: dict[str, Any] = {
        "benchmark": "xla_options", "mode": mode, "command": f"xla_options.run({mode!r})",
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"), "machine": harness.machine_info(),
        "code": harness.code_version(), "jax": jax.__version__, "records": [],
    }  # fmt: skip
    for env_id in plan["tasks"]:
        fn, args, shape = setup(env_id, plan["overrides"])
        times = time_options(fn, args, int(repeats or plan["repeats"]))
        parts = breakdown(fn, args)
        result["records"].append({"task": env_id, "batch": list(shape), "options": times,
                                  "op_seconds_by_scope": parts})  # fmt: skip
    result["wall_s"] = time.perf_counter() - t0
    result["load_average_end"] = os.getloadavg()
    (out / "xla_options.json").write_text(json.dumps(result, indent=1) + "\n")
    plot(result, out / "xla_options.png")
    return result


def markdown(result: dict[str, Any]) -> str:
    lines = ["| task (B x T) | options | train step s | vs default | same losses | compile s |",
             "|---|---|---|---|---|---|"]  # fmt: skip
    for rec in result["records"]:
        label = f"{rec['task'].split('/')[-1]} ({rec['batch'][0]} x {rec['batch'][1]})"
        for name, info in rec["options"].items():
            lines.append(f"| {label} | {name} | {info['median_s']:.3f} | "
                         f"{info['speedup_vs_default']:.2f}x | {info['same_losses']} | "
                         f"{info['compile_s']:.0f} |")  # fmt: skip
    for rec in result["records"]:
        total = sum(rec["op_seconds_by_scope"].values())
        top = ", ".join(f"{k} {100 * v / total:.0f} %"
                        for k, v in list(rec["op_seconds_by_scope"].items())[:8])  # fmt: skip
        lines.append(f"\n{rec['task']}: op time by scope (of {total:.3f} s per step): {top}.")
    return "\n".join(lines)


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    plt = harness.pyplot()
    recs = result["records"]
    fig, axes = plt.subplots(len(recs), 2, figsize=(11, 3.2 * len(recs)), squeeze=False)
    for row, rec in zip(axes, recs):
        names = list(rec["options"])
        row[0].bar(names, [rec["options"][n]["median_s"] for n in names], color="tab:blue")
        row[0].set_ylabel("train step (s)")
        row[0].set_title(f"{rec['task']} {rec['batch'][0]}x{rec['batch'][1]}", fontsize=9)
        parts = rec["op_seconds_by_scope"]
        row[1].barh(list(parts)[::-1], list(parts.values())[::-1], color="tab:orange")
        row[1].set_xlabel("op seconds per step (both threads)")
        row[1].tick_params(axis="y", labelsize=7)
    m = result["machine"]
    fig.suptitle(f"xla_options.py ({result['mode']}): {m['cpu_model']} ({m['cpu_count']} "
                 "cores, shared)", fontsize=9)  # fmt: skip
    harness.save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="RepeatPrevious-Easy only")
    parser.add_argument("--tiny", action="store_true", help="test-sized run")
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--out", default=str(harness.study_dir("xla_options")))
    args = parser.parse_args(argv)
    mode = "tiny" if args.tiny else "quick" if args.quick else "full"
    result = run(mode, args.out, args.repeats)
    result["command"] = harness.command_line("xla_options", argv)
    (pathlib.Path(args.out) / "xla_options.json").write_text(json.dumps(result, indent=1) + "\n")
    harness.print_report(result, markdown(result), args.out, "xla_options")
    return result


if __name__ == "__main__":
    main()
