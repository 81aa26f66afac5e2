"""Where ``learn()``'s wall time goes on a CPU (issue 17, item 1).

One command::

    python -m benchmarks.learn_profile [--quick | --tiny | --sized] [--out DIR] [--steps N]

For each task (``r2i/RepeatPrevious-Easy-v0`` and ``r2i/MemoryLength-100-v0``) it builds
``R2I(task, preset="cpu")`` (the preset sizes the replay window from the episode: 8 x 128 and
4 x 256), runs ``learn`` past the prefill and the first train step (compiles excluded), then
times ``--steps`` more env steps of ``learn`` with every stage wrapped in a timer:

* ``env``: ``VecEnv.step`` (the env, ``Monitor``, ``DummyVecEnv``);
* ``policy_step``: the jitted acting step, to ``block_until_ready``;
* ``transfer``: device -> host copies of the action and the carry (``np.asarray``);
* ``replay_insert`` / ``replay_sample``: ``SequenceReplay.add_env`` / ``sample``;
* ``train_step``: the jitted train step, to ``block_until_ready``; split into world model,
  imagination and actor-critic by timing jitted copies of those three parts on one replay
  batch, interleaved, and sharing the measured ``train_step`` time out in their proportion;
* ``python``: the rest of the wall time (the episode tracker, SB3's callbacks and logger).

Each jitted function's achieved GFLOP/s (XLA ``cost_analysis``, ``lax.scan`` bodies counted
once per iteration by ``harness.count_flops``, as in the speed study) is reported against the
machine's matmul peak, measured in the same run. Writes ``<out>/learn_profile.json`` and
``.png`` and prints a table.

``--sized`` (issue 30) profiles instead ``long_memory``'s sized agents as its Autoencode-Easy runs
train them (``r2i-sized``, ``dreamerv3-gru-sized`` and ``dreamerv3-gru-384`` at ``train_ratio``
16, 4 x 256 windows), 4096 env steps each, to ``<out>/learn_profile_sized.json`` and ``.png``:
where the runs' wall times part although ``gru-256``'s train step was matched in cost to the
S3M's on another task's spaces, and which GRU width costs what the S3M does on this one.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import statistics
import time
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Cold compiles, as in every run of this study so far (it set this through speed.py's import).
os.environ.setdefault("R2I_XLA_CACHE", "off")

import jax  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402

from benchmarks import harness  # noqa: E402
from r2i_agent import R2I  # noqa: E402
from r2i_agent.agent import guarded_update  # noqa: E402
from r2i_agent.world_model import world_model_loss  # noqa: E402

TASKS = ("r2i/RepeatPrevious-Easy-v0", "r2i/MemoryLength-100-v0")
STAGES = ("env", "policy_step", "transfer", "replay_insert", "replay_sample", "train_step")
TINY = dict(batch_size=2, batch_length=8, learning_starts=32, train_ratio=16)
SIZED_TASK = "r2i/Autoencode-Easy-v0"


def sized_runs() -> list[tuple[str, str, dict[str, Any]]]:
    """Issue 30: long_memory's ``r2i-sized``, ``dreamerv3-gru-sized`` and ``dreamerv3-gru-384``
    agents as its Autoencode-Easy runs train them (``--r2i-train-ratio 16``), for where their
    wall times part and which GRU costs what the S3M does there."""
    from benchmarks import long_memory

    specs = {s.name: s.kwargs for s in long_memory.agents(long_memory.R2I_CPU, {})}
    return [
        (name, SIZED_TASK, {k: v for k, v in specs[name].items() if k != "preset"}
         | {"train_ratio": 16.0})
        for name in ("r2i-sized", "dreamerv3-gru-sized", "dreamerv3-gru-384")
    ]  # fmt: skip


# Each mode profiles runs of (label, env id, R2I overrides), and writes <out>/<stem>.json.
MODES: dict[str, dict[str, Any]] = {
    "full": dict(
        runs=lambda: [(t, t, {}) for t in TASKS], steps=2048, repeats=10, stem="learn_profile"
    ),
    "quick": dict(
        runs=lambda: [(TASKS[0], TASKS[0], {})], steps=512, repeats=5, stem="learn_profile"
    ),
    "tiny": dict(
        runs=lambda: [(TASKS[0], TASKS[0], TINY)], steps=64, repeats=2, stem="learn_profile"
    ),
    "sized": dict(runs=sized_runs, steps=4096, repeats=10, stem="learn_profile_sized"),
}


class Timers:
    """Seconds and calls per stage; ``wrap`` times a callable (to ``block_until_ready``)."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys((*STAGES, "act"), 0.0)
        self.calls = dict.fromkeys((*STAGES, "act"), 0)
        self.on = False

    def wrap(self, stage: str, fn: Any, block: bool = False) -> Any:
        def timed(*args: Any, **kwargs: Any) -> Any:
            if not self.on:
                return fn(*args, **kwargs)
            t = time.perf_counter()
            out = fn(*args, **kwargs)
            if block:
                out = jax.block_until_ready(out)
            self.seconds[stage] += time.perf_counter() - t
            self.calls[stage] += 1
            return out

        return timed


def instrument(model: R2I, timers: Timers) -> None:
    """Put timers around every stage of ``model.learn`` (instance attributes only)."""
    learner, agent = model.learner, model._agent
    # Learner steps the VecEnv as step_async + step_wait; a DummyVecEnv steps in step_wait
    learner.venv.step_wait = timers.wrap("env", learner.venv.step_wait)
    learner.replay.add_env = timers.wrap("replay_insert", learner.replay.add_env)
    learner.replay.sample = timers.wrap("replay_sample", learner.replay.sample)
    policy = agent.policy_step
    train = agent.train_step

    class Proxy:  # the learner calls agent.policy_step / train_step: time them, then copies
        def __getattr__(self, name: str) -> Any:
            return getattr(agent, name)

    proxy = Proxy()
    proxy.policy_step = timers.wrap("policy_step", policy, block=True)  # type: ignore[attr-defined]
    proxy.train_step = timers.wrap("train_step", train, block=True)  # type: ignore[attr-defined]
    learner.agent = proxy  # type: ignore[assignment]
    # Learner.act = policy_step + device -> host copies of the action and carry: time the
    # whole call; ``transfer`` is what the policy step itself does not account for.
    learner.act = timers.wrap("act", learner.act)


def part_functions(model: R2I) -> dict[str, tuple[Any, tuple]]:
    """Jitted copies of the train step's three parts, with arguments from one replay batch."""
    agent, state = model._agent, model.train_state
    cfg = model.config
    batch = jax.device_put(model.learner.replay.sample(cfg.batch_size, cfg.batch_length))
    key = jax.random.key(0)

    def world_model(params: Any, opt: Any, batch: dict, key: jax.Array) -> Any:
        (loss, (_, post)), grads = jax.value_and_grad(world_model_loss, has_aux=True)(
            params, agent.wm, batch, key
        )
        return guarded_update(agent.wm_tx, grads, opt, params, loss), post

    (_, post) = jax.jit(world_model)(state.wm_params, state.wm_opt, batch, key)
    start = jax.tree.map(lambda x: x.reshape((-1, *x.shape[2:])), post)
    n = cfg.actor_critic.imag_starts
    if 0 < n < cfg.batch_size * cfg.batch_length:
        start = jax.tree.map(lambda x: x[:n], start)
    cont = np.ones(jax.tree.leaves(start)[0].shape[0], np.float32)

    def imagination(wm_params: Any, actor_params: Any, start: Any, key: jax.Array) -> Any:
        return agent.imagine(wm_params, actor_params, start, key)

    traj = jax.jit(imagination)(state.wm_params, state.actor_params, start, key)

    def actor_critic(state: Any, start: Any, cont: Any, key: jax.Array, traj: Any) -> Any:
        (loss, aux), grads = jax.value_and_grad(agent._actor_loss, has_aux=True)(
            state.actor_params, state, state.wm_params, start, cont, key, traj
        )
        feat, returns, weight = aux[0], aux[1], aux[2]
        closs, cgrads = jax.value_and_grad(agent._critic_loss)(
            state.critic_params, state.slow_critic_params, feat, returns, weight
        )
        return optax.tree.norm(grads) + closs + optax.tree.norm(cgrads)

    return {
        "world_model": (world_model, (state.wm_params, state.wm_opt, batch, key)),
        "imagination": (imagination, (state.wm_params, state.actor_params, start, key)),
        "actor_critic": (actor_critic, (state, start, cont, key, traj)),
        "train_step": (agent._train_step, (state, batch, key)),
    }


def time_parts(model: R2I, repeats: int) -> dict[str, dict[str, Any]]:
    """Median seconds and GFLOP/s of each part and of the whole train step, interleaved."""
    fns = part_functions(model)
    body_once = harness.xla_counts_loop_body_once()["counts_body_once"]
    compiled, out = {}, {}
    for name, (fn, args) in fns.items():
        c = jax.jit(fn).lower(*args).compile()
        compiled[name] = c
        out[name] = {"flops": harness.count_flops(fn, c, args, body_once)["flops"], "times": []}
        jax.block_until_ready(c(*args))
    for _ in range(repeats):
        for name, (_, args) in fns.items():
            out[name]["times"].append(harness.timed(compiled[name], *args)[0])
    for info in out.values():
        info["median_s"] = statistics.median(info["times"])
        info["gflops_per_s"] = info["flops"] / info["median_s"] / 1e9
    return out


def profile_task(
    env_id: str, steps: int, repeats: int, overrides: dict[str, Any], label: str | None = None
) -> dict:
    model = R2I(env_id, preset="cpu", seed=0, **overrides)
    cfg = model.config
    timers = Timers()
    instrument(model, timers)
    warm = cfg.prefill + 2 * max(1, int(cfg.batch_size * cfg.batch_length / cfg.train_ratio))
    t = time.perf_counter()
    model.learn(warm)  # prefill and the first (compiling) train steps, not profiled
    warm_s = time.perf_counter() - t
    timers.on = True
    t = time.perf_counter()
    model.learn(steps, reset_num_timesteps=False)
    wall = time.perf_counter() - t
    timers.on = False
    timers.seconds["transfer"] = timers.seconds.pop("act") - timers.seconds["policy_step"]
    timers.calls["transfer"] = timers.calls.pop("act")
    stages = {s: {"s": timers.seconds[s], "calls": timers.calls[s]} for s in STAGES}
    python = wall - sum(timers.seconds.values())
    parts = time_parts(model, repeats)
    split = {k: parts[k]["median_s"] for k in ("world_model", "imagination", "actor_critic")}
    total_parts = sum(split.values())
    train_s = timers.seconds["train_step"]
    fractions = {s: timers.seconds[s] / wall for s in STAGES if s != "train_step"}
    for k, v in split.items():
        fractions[f"train_step/{k}"] = train_s * v / total_parts / wall
    fractions["python"] = python / wall
    model.env.close()
    return {
        "label": label or env_id,
        "env_id": env_id,
        "sequence_model": cfg.world_model.sequence_model,
        "batch_size": cfg.batch_size,
        "batch_length": cfg.batch_length,
        "train_ratio": cfg.train_ratio,
        "overrides": overrides,
        "warmup_env_steps": warm,
        "warmup_s": warm_s,
        "env_steps": steps,
        "wall_s": wall,
        "env_steps_per_s": steps / wall,
        "stages": stages,
        "python_s": python,
        "fractions": fractions,
        "jitted": {
            k: {kk: vv for kk, vv in v.items() if kk != "times"} | {"times": v["times"]}
            for k, v in parts.items()
        },  # fmt: skip
    }


def run(mode: str, out: str | os.PathLike[str], steps: int | None = None) -> dict[str, Any]:
    plan = MODES[mode]
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    peak = harness.matmul_peak(1024 if mode == "tiny" else 2048, plan["repeats"])
    result: dict[str, Any] = {
        "benchmark": "learn_profile",
        "mode": mode,
        "command": harness.command_line("learn_profile", None),
        "machine": harness.machine_info(),
        "code": harness.code_version(),
        "matmul_peak": {k: v for k, v in peak.items() if k != "times_s"},
        "tasks": [],
    }
    stem = plan["stem"]
    for label, env_id, overrides in plan["runs"]():
        n = int(steps or plan["steps"])
        rec = profile_task(env_id, n, plan["repeats"], overrides, label)
        for info in rec["jitted"].values():
            info["fraction_of_peak"] = info["gflops_per_s"] * 1e9 / peak["flops_per_s"]
        result["tasks"].append(rec)
        result["wall_s"] = time.perf_counter() - t0
        harness.write_json(out / f"{stem}.json", result)
    result["load_average_end"] = harness.load_average()
    harness.write_json(out / f"{stem}.json", result)
    plot(result, out / f"{stem}.png")
    return result


def _label(rec: dict[str, Any]) -> str:
    """A run's name in tables: its env id, or for the sized mode its agent on its env id."""
    label = rec.get("label", rec["env_id"])
    return label if label == rec["env_id"] else f"{label} on {rec['env_id']}"


def largest(rec: dict[str, Any], n: int = 3) -> list[tuple[str, float]]:
    return sorted(rec["fractions"].items(), key=lambda kv: -kv[1])[:n]


def markdown(result: dict[str, Any]) -> str:
    peak = result["matmul_peak"]["flops_per_s"] / 1e9
    lines = [f"Matmul peak (float32 {result['matmul_peak']['n']}^2): {peak:.1f} GFLOP/s.", ""]
    names = list(result["tasks"][0]["fractions"]) if result["tasks"] else []
    head = "| run | B x T | env steps/s | " + " | ".join(names) + " |"
    lines += [head, "|" + "---|" * (3 + len(names))]
    for rec in result["tasks"]:
        cells = " | ".join(f"{100 * rec['fractions'][k]:.1f} %" for k in names)
        lines.append(f"| {_label(rec)} | {rec['batch_size']} x {rec['batch_length']} | "
                     f"{rec['env_steps_per_s']:.1f} | {cells} |")  # fmt: skip
    lines += ["", "| run | jitted function | ms | GFLOP | GFLOP/s | of peak |"]
    lines += ["|---|---|---|---|---|---|"]
    for rec in result["tasks"]:
        for name, info in rec["jitted"].items():
            lines.append(
                f"| {_label(rec)} | {name} | {1e3 * info['median_s']:.1f} | "
                f"{info['flops'] / 1e9:.2f} | {info['gflops_per_s']:.1f} | "
                f"{100 * info['fraction_of_peak']:.0f} % |"
            )
    return "\n".join(lines)


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    plt = harness.pyplot()
    fig, ax = plt.subplots(figsize=(9, 1.2 + 0.9 * len(result["tasks"])))
    for i, rec in enumerate(result["tasks"]):
        left = 0.0
        for j, (name, frac) in enumerate(rec["fractions"].items()):
            ax.barh(i, frac, left=left, color=f"C{j}", label=name if i == 0 else None)
            left += frac
    ax.set_yticks(range(len(result["tasks"])), [_label(r) for r in result["tasks"]])
    ax.set_xlabel("share of learn() wall time")
    ax.set_xlim(0, 1)
    ax.legend(fontsize=7, ncol=4, loc="upper center", bbox_to_anchor=(0.5, -0.35))
    ax.set_title(f"learn_profile.py ({result['mode']}), cpu preset; "
                 f"{result['machine']['cpu_model']}", fontsize=9)  # fmt: skip
    harness.save_figure(fig, path)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="RepeatPrevious-Easy, 512 steps")
    parser.add_argument("--tiny", action="store_true", help="test-sized run")
    help = "long_memory's sized agents on Autoencode-Easy at train_ratio 16 (issue 30)"
    parser.add_argument("--sized", action="store_true", help=help)
    parser.add_argument("--out", default=str(harness.study_dir("learn_profile")))
    parser.add_argument("--steps", type=int, default=None, help="profiled env steps per task")
    args = parser.parse_args(argv)
    mode = "tiny" if args.tiny else "quick" if args.quick else "sized" if args.sized else "full"
    result = run(mode, args.out, args.steps)
    harness.print_report(result, markdown(result), args.out, MODES[mode]["stem"])
    return result


if __name__ == "__main__":
    main()
