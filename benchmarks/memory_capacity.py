"""How many things can the world model hold at once, at what cost? S3M against GRU (issue 30, 1).

The world model alone (no actor), trained with the cpu preset's loss on transitions of the
real bundled envs:

* ``repeat<K>``: POPGym's RepeatPrevious with k = K (name the suit dealt k - 1 steps ago, so
  the reward at step t pays a_{t-1} against o_{t-k}); ``num_decks`` is the smallest that deals
  at least 3k cards, so every episode holds many recalls (1 deck for k <= 16, 2 for 32, 4 for
  64);
* ``autoencode``: POPGym's Autoencode-Easy (watch 52 suits, name them back in reverse: up to
  52 held at once, recalled after 0 to 102 steps).

The behaviour policy is an oracle with a coin: at every step that pays, it names the right
suit with probability 1/2 and a uniform wrong one otherwise (uniform where nothing is paid),
so both reward signs are equally common and the reward depends on the memory and the action.
Train data: 8 envs x ``--train-steps`` (default 32768: 262,144 steps, so 3000 updates of 1024
replayed steps see each about 12 times; with 4096, about 94 times, and the world model learns
the train windows' rewards by heart rather than the recall: ``train_reward_accuracy``);
held-out data: 8 freshly seeded envs x ``--heldout-steps``; batches of 4 x 256 steps, the
1024 replayed steps of the cpu preset's agent on RepeatPrevious-Medium.

Scores after each count in ``--updates``:

* ``reward_accuracy``: balanced accuracy of the predicted reward's sign on held-out rewarded
  steps whose answer was shown inside the window (``harness.scores.balanced_accuracy``; 0.5
  is chance);
* ``probe_next_accuracy``: held-out linear-probe accuracy of the answer the *next* action
  a_t must name (o_{t-k+1} on RepeatPrevious) from each part of the posterior state s_t (z, h,
  and x per SSM layer), fitted on train windows (``harness.scores.ridge_probe``; 0.25 is
  chance). This is what the actor needs from s_t, and s_t holds nothing of a_t;
* ``probe_accuracy`` (records before this field existed have only it): the same for the answer
  paid at step t, which a_{t-1} names half the time under this behaviour policy. A part that
  holds a_{t-1} (h and x do; z does not) reads it at 0.5 without any memory, so 0.5, not 0.25,
  is its chance;
* ``train_reward_accuracy``: the balanced accuracy on train windows (memorising shows as a
  train score far above the held-out one);
* ``s_per_update`` (one core: run it under ``taskset -c N``) and ``flops_per_update`` (XLA's
  cost analysis of the compiled update).

    python -m benchmarks.memory_capacity [--tiny] [--configs C1,C2] [--tasks T1,T2]
        [--updates 1000,3000] [--seeds 0,1,2] [--train-steps N] [--out DIR] [--key NAME]
    python -m benchmarks.memory_capacity --merge A.json B.json ... --out DIR

writes ``<out>/<key>.json`` after every score (default key ``memory_capacity``), and with
``--merge`` the joined records, ``memory_capacity.png`` and the README verdict block.
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")

import gymnasium as gym  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks import harness  # noqa: E402
from r2i_agent.agent import Agent  # noqa: E402
from r2i_agent.config import R2IConfig, get_preset  # noqa: E402

# Named world models: overrides of the cpu preset. ``sizes`` in the records are read back
# from the resolved config, so a name is only a label.
CONFIGS: dict[str, dict[str, Any]] = {
    "s3m-cpu": {},
    "s3m-cpu-dt1": {"dt_min": 0.01, "dt_max": 1.0},  # the Delta range 10x faster
    "s3m-cpu-dt-slow": {"dt_min": 0.0001, "dt_max": 0.01},  # and 10x slower
    "s3m-l2-p64-h256": {"units": 256, "deter": 256},  # the cpu preset's P, wider H
    "s3m-l2-p128-h128": {"state_size": 128},
    "s3m-l2-p256-h128": {"state_size": 256},
    "s3m-l2-p128-h256": {"state_size": 128, "units": 256, "deter": 256},
    "s3m-l2-p256-h256": {"state_size": 256, "units": 256, "deter": 256},
    "s3m-l3-p256-h256": {"n_layers": 3, "state_size": 256, "units": 256, "deter": 256},
    "s3m-l3-p512-h512": {"n_layers": 3, "state_size": 512, "units": 512, "deter": 512},
    "gru-128": {"sequence_model": "gru"},
    "gru-256": {"sequence_model": "gru", "units": 256, "deter": 256},
    "gru-512": {"sequence_model": "gru", "units": 512, "deter": 512},
    "gru-1024": {"sequence_model": "gru", "units": 1024, "deter": 1024},
}
TASKS = ["repeat4", "repeat8", "repeat16", "repeat32", "repeat64", "autoencode"]
task_k = harness.memory_tasks.task_k  # things held at once
TARGET = 0.95  # balanced reward accuracy that counts as holding k (the threshold)


# ---------------------------------------------------------------- model


def build(
    config_name: str, batch: tuple[int, int], seed: int, env: gym.Env
) -> tuple[Agent, Any, dict]:
    """The world model of ``CONFIGS[config_name]`` on (batch_size, window) batches, its fresh
    parameters and optimiser state, and its sizes as the records keep them."""
    config: R2IConfig = get_preset("cpu").override(
        **CONFIGS[config_name], batch_size=batch[0], batch_length=batch[1]
    )
    agent = Agent(config, env.observation_space, env.action_space)
    state = agent.init(jax.random.key(seed))
    wm = config.world_model
    sizes = {"units": wm.units, "deter": wm.deter}
    if wm.sequence_model == "s3m":
        ssm = wm.ssm
        sizes.update(layers=ssm.n_layers, P=ssm.state_size, dt_min=ssm.dt_min, dt_max=ssm.dt_max)
    sizes["params"] = int(sum(x.size for x in jax.tree.leaves(state.wm_params)))
    return agent, state, sizes


def flops(compiled_fn, *args) -> float | None:
    """XLA's FLOP count of one call, from the compiled HLO's cost analysis."""
    cost = compiled_fn.lower(*args).compile().cost_analysis()
    if isinstance(cost, list | tuple):
        cost = cost[0] if cost else {}
    value = (cost or {}).get("flops")
    return float(value) if value is not None else None


def model_batch(batch: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The replay batch without the oracle's keys (the model never sees them)."""
    return {k: v for k, v in batch.items() if not k.startswith("answer")}


def score(readout, params, rms, probe_train: list[dict], heldout: list[dict]) -> dict[str, Any]:
    """Balanced reward accuracy on ``heldout`` and probe accuracies fitted on ``probe_train``."""
    gathered = []
    for batches in (probe_train, heldout):
        keys = ("parts", "y", "pred", "reward", "lag", "next_parts", "next_y", "next_lag")
        rows: dict[str, list] = {k: [] for k in keys}
        for batch in batches:
            post, pred = jax.device_get(readout(params, rms, model_batch(batch)))
            state = harness.scores.state_parts(post)
            paid, valid, lag = harness.memory_tasks.paid_answer_lag(batch)
            rows["parts"].append({n: p[valid] for n, p in state.items()})
            rows["y"].append(paid[valid])
            rows["pred"].append(pred[valid])
            rows["reward"].append(batch["reward"][valid])
            rows["lag"].append(lag[valid])
            upcoming, counts, ahead = harness.memory_tasks.next_answer(batch)
            rows["next_parts"].append({n: p[counts] for n, p in state.items()})
            rows["next_y"].append(upcoming[counts])
            rows["next_lag"].append(ahead[counts])
        joined: dict[str, Any] = {}
        for key, values in rows.items():
            if key.endswith("parts"):
                joined[key] = {n: np.concatenate([v[n] for v in values]) for n in values[0]}
            else:
                joined[key] = np.concatenate(values)
        gathered.append(joined)
    train, test = gathered
    reward = test["reward"]
    return {
        "reward_accuracy": harness.scores.balanced_accuracy(
            test["pred"], reward, np.ones_like(reward, bool)
        ),
        # The same on windows of the train data: far above the held-out score is memorising.
        "train_reward_accuracy": harness.scores.balanced_accuracy(
            train["pred"], train["reward"], np.ones_like(train["reward"], bool)
        ),
        "probe_next_accuracy": harness.scores.probe_parts(
            train["next_parts"], train["next_y"], test["next_parts"], test["next_y"], 4
        ),
        "probe_accuracy": harness.scores.probe_parts(
            train["parts"], train["y"], test["parts"], test["y"], 4
        ),
        "by_lag": harness.scores.by_lag(
            test["lag"],
            test["pred"],
            reward,
            (train["next_lag"], test["next_lag"]),
            (train["next_parts"], test["next_parts"]),
            (train["next_y"], test["next_y"]),
        ),  # fmt: skip
        "scored_steps": int(len(reward)),
    }


def run(
    config_name: str,
    task: str,
    updates: list[int],
    seed: int,
    plan: dict[str, Any],
    emit,
) -> None:
    """Train one world model on one task; ``emit(record)`` at every count in ``updates``."""
    env = harness.memory_tasks.make_env(task)
    window = plan["window"]
    agent, state, sizes = build(config_name, (plan["batch_size"], window), seed, env)
    cfg = agent.config
    train = harness.memory_tasks.collect(task, plan["train_steps"], seed=1 + seed)
    heldout = harness.memory_tasks.collect(task, plan["heldout_steps"], seed=10_000 + seed)
    probe_train = [train.sample(cfg.batch_size, window) for _ in range(plan["probe_batches"])]
    held = [heldout.sample(cfg.batch_size, window) for _ in range(plan["heldout_batches"])]
    update, readout = harness.wm.make_update(agent), harness.wm.make_readout(agent)
    params, opt = state.wm_params, state.wm_opt
    rms = jnp.zeros((), jnp.float32)
    first = model_batch(train.sample(cfg.batch_size, window))
    flop_count = flops(update, params, opt, rms, first, jax.random.key(0))
    done, train_s, curve = 0, 0.0, []
    for target in sorted(updates):
        # Time only the updates (the compile is the first call's: it is timed apart).
        for step in range(done, target):
            batch = model_batch(train.sample(cfg.batch_size, window))
            start = time.perf_counter()
            params, opt, rms, metrics = update(params, opt, rms, batch, jax.random.key(step))
            jax.block_until_ready(params)
            elapsed = time.perf_counter() - start
            if step > 0:
                train_s += elapsed
        done = target
        scores = score(readout, params, rms, probe_train, held)
        curve.append({"updates": target, "reward_accuracy": scores["reward_accuracy"]})
        emit({
            "model": cfg.world_model.sequence_model,
            "config": config_name,
            "task": task,
            "k": task_k(task),
            "sizes": sizes,
            "window": window,
            "batch": [cfg.batch_size, window],
            "updates": target,
            **scores,
            "s_per_update": train_s / max(1, target - 1),
            "flops_per_update": flop_count,
            "train_env_steps": plan["train_steps"] * harness.memory_tasks.N_ENVS,
            "seed": seed,
            "curve": list(curve),
        })  # fmt: skip


MODES: dict[str, dict[str, Any]] = {
    "full": dict(configs=list(CONFIGS), tasks=TASKS, updates=[1000, 3000], seeds=[0],
                 window=256, batch_size=4, train_steps=32768, heldout_steps=1024, probe_batches=32,
                 heldout_batches=16),
    "tiny": dict(configs=["s3m-cpu", "gru-128"], tasks=["repeat4"], updates=[2, 4], seeds=[0],
                 window=32, batch_size=2, train_steps=128, heldout_steps=96, probe_batches=4,
                 heldout_batches=2),
}  # fmt: skip


# ---------------------------------------------------------------- report


def final(records: list[dict]) -> list[dict]:
    """Each (config, task, seed)'s record at its largest update count."""
    last: dict[tuple, dict] = {}
    for rec in records:
        ident = (rec["config"], rec["task"], rec["seed"])
        if ident not in last or rec["updates"] > last[ident]["updates"]:
            last[ident] = rec
    return list(last.values())


def summary(records: list[dict]) -> dict[tuple[str, str, int], dict[str, Any]]:
    """(config, task, updates) -> mean reward accuracy over seeds, seeds, s/update, model."""
    groups: dict[tuple[str, str, int], list[dict]] = {}
    for rec in records:
        groups.setdefault((rec["config"], rec["task"], rec["updates"]), []).append(rec)
    return {
        key: {
            "model": recs[0]["model"],
            "reward_accuracy": [r["reward_accuracy"] for r in recs],
            "best_probe": float(np.mean([max(probe_of(r)[:2]) for r in recs])),
            "probe_next": all("probe_next_accuracy" in r for r in recs),
            "s_per_update": float(np.mean([r["s_per_update"] for r in recs])),
            "gflop": float(np.mean([r["flops_per_update"] or 0.0 for r in recs])) / 1e9,
            "seeds": len(recs),
        }
        for key, recs in groups.items()
    }


def cheapest(records: list[dict], task: str, model: str, threshold: float = TARGET):
    """The config of ``model`` that holds ``task`` (every seed's last record >= ``threshold``)
    at the lowest seconds per update: (config, s/update, updates by which every seed got
    there, seeds), or None."""
    held = []
    for config in dict.fromkeys(r["config"] for r in records):
        runs = [r for r in records if r["config"] == config and r["task"] == task]
        if not runs or runs[0]["model"] != model:
            continue
        last = final(runs)
        if min(r["reward_accuracy"] for r in last) < threshold:
            continue
        by = max(min(r["updates"] for r in runs if r["seed"] == seed
                     and r["reward_accuracy"] >= threshold)
                 for seed in {r["seed"] for r in last})  # fmt: skip
        held.append((float(np.mean([r["s_per_update"] for r in last])), by, config, len(last)))
    if not held:
        return None
    s, by, config, seeds = min(held)
    return config, s, by, seeds


def capacity(records: list[dict]) -> dict[str, str]:
    """config -> which RepeatPrevious k it holds and where it gives out, in words: every k
    tried, held (every seed's last record >= TARGET) or the best seed's score."""
    out = {}
    for config in dict.fromkeys(r["config"] for r in records):
        last = [r for r in final(records) if r["config"] == config and r["task"] != "autoencode"]
        by_k: dict[int, list[float]] = {}
        for r in last:
            by_k.setdefault(task_k(r["task"]), []).append(r["reward_accuracy"])
        if not by_k:
            continue
        parts = [f"k = {k} " + ("held" if min(a) >= TARGET else f"not ({max(a):.3f})")
                 for k, a in sorted(by_k.items())]  # fmt: skip
        out[config] = ", ".join(parts)
    return out


def timescales(records: list[dict]) -> list[str]:
    """A sentence per k on which S3Ms of one size were run at more than one Delta range; each
    range's lowest final accuracy over its seeds (the "every seed" reading of the verdict)."""
    lines = []
    groups: dict[tuple, dict[tuple[float, float], list[dict]]] = {}
    for r in final(records):
        z = r["sizes"]
        if r["model"] == "s3m" and r["task"] != "autoencode" and "dt_min" in z:
            size = (z["layers"], z["P"], z["units"], r["task"])
            groups.setdefault(size, {}).setdefault((z["dt_min"], z["dt_max"]), []).append(r)
    for (layers, p, h, task), by_dt in groups.items():
        if len(by_dt) < 2:
            continue
        parts = []
        for (lo, hi), runs in sorted(by_dt.items()):
            low = min(runs, key=lambda r: r["reward_accuracy"])
            seeds = "" if len(runs) == 1 else f" (the lowest of {len(runs)} seeds)"
            parts.append(f"[{lo:g}, {hi:g}] {low['reward_accuracy']:.3f}{seeds} after "
                         f"{low['updates']}")  # fmt: skip
        where = f"{layers} x P {p} x H {h}, k = {task_k(task)}"
        lines.append(f"The Delta range at {where} (balanced accuracy; the paper's range is "
                     f"[0.001, 0.1]): {', '.join(parts)}.")  # fmt: skip
    return lines


def probe_of(rec: dict) -> tuple[float, float, str]:
    """(best part's probe, all parts', how to read them) of a record: the next answer's probe
    where the record has it (chance 0.25), else the paid answer's (h and x hold a_{t-1}, which
    names it half the time, so their chance is 0.5)."""
    if "probe_next_accuracy" in rec:
        probes, text = rec["probe_next_accuracy"], "of the answer a_t must name (chance 0.25)"
    else:
        probes = rec["probe_accuracy"]
        text = ("of the answer paid at t (chance 0.5 for h and x, which hold a_(t-1); this "
                "record predates the next-answer probe)")  # fmt: skip
    return max(v for n, v in probes.items() if n != "all"), probes.get("all", 0.0), text


def verdict(records: list[dict]) -> str:
    """The README's verdict, from the records alone."""
    lines = []
    for task in ("repeat32", "repeat64"):
        s3m, gru = cheapest(records, task, "s3m"), cheapest(records, task, "gru")
        tried = sorted({r["config"] for r in records if r["task"] == task})
        if not tried:
            continue
        text = f"k = {task_k(task)}: "
        if s3m:
            text += (f"the cheapest S3M holding {TARGET} balanced reward accuracy on every "
                     f"seed ({s3m[3]}) is `{s3m[0]}` ({s3m[1]:.3f} s per update; every seed "
                     f"there by {s3m[2]} updates); ")  # fmt: skip
        else:
            text += f"no S3M tried holds {TARGET}; "
        if gru:
            text += f"the cheapest GRU is `{gru[0]}` ({gru[1]:.3f} s per update"
            text += f", {gru[1] / s3m[1]:.2f}x the S3M's)." if s3m else ")."
        else:
            grus = [c for c in tried if c.startswith("gru")]
            text += f"no GRU tried ({', '.join(grus) or 'none'}) holds it"
            costs = [(row["s_per_update"], c) for (c, t, _), row in summary(records).items()
                     if t == task and row["model"] == "gru"]  # fmt: skip
            if costs and s3m:
                most = max(costs)
                text += (f", the costliest (`{most[1]}`) at {most[0]:.3f} s per update, "
                         f"{most[0] / s3m[1]:.2f}x the S3M's")  # fmt: skip
            text += "."
        lines.append(text)
    held = capacity(records)
    if held:
        lines.append("How many past observations each world model holds at once (RepeatPrevious-k, "
                     f"{TARGET} balanced on every seed at its last update count): "
                     + "; ".join(f"`{c}` {text}" for c, text in held.items()) + ".")  # fmt: skip
    lines += timescales(records)
    cpu = [r for r in final(records) if r["config"] == "s3m-cpu" and r["task"] == "repeat32"]
    if cpu:
        r = cpu[0]
        best, every, text = probe_of(r)
        state = "the state (no part of it holds the answer either)" if best < 0.9 else (
            "the read-out (the probe succeeds where the reward head fails)")  # fmt: skip
        lines.append(
            f"The cpu preset's S3M at k = 32 after {r['updates']} updates: balanced accuracy "
            f"{r['reward_accuracy']:.3f}, best linear probe {text} {best:.3f} "
            f"(all parts: {every:.3f}), so its cap is {state}."
        )
    for r in final(records):
        if r["task"] != "autoencode":
            continue
        best, _, text = probe_of(r)
        where = "the read-out" if best >= 0.9 else "the state and its read-out"
        lines.append(
            f"Autoencode-Easy (52 suits held, named back in reverse, so the lag to the answer "
            f"grows by 2 at every playback step): `{r['config']}` after {r['updates']} updates "
            f"scores {r['reward_accuracy']:.3f} balanced on held-out and "
            f"{r['train_reward_accuracy']:.3f} on its train windows; its best part's probe "
            f"{text} is {best:.3f}: "
            + (
                f"the world model does not learn the reward, so the cap there is {where}, "
                "before the actor."
                if r["reward_accuracy"] < TARGET
                else "the world model learns the reward."
            )
        )
        if r.get("by_lag"):
            bins = "; ".join(
                f"lag {b['lags'][0]}" + (f"-{b['lags'][1]}" if b["lags"][1] > b["lags"][0] else "")
                + f": {b['reward_accuracy']:.2f} (probe of h {b['probe_h']:.2f})"
                for b in r["by_lag"]
            )  # fmt: skip
            probe = ("the next answer at that lag, chance 0.25" if "probe_next_accuracy" in r
                     else "the answer paid at that lag, chance 0.5")  # fmt: skip
            lines.append(f"By the answer's lag, balanced accuracy after {r['updates']} updates "
                         f"(and the probe from h of {probe}): {bins}.")  # fmt: skip
    seeds = sorted({len(v["reward_accuracy"]) for v in summary(records).values()})
    lines.append(f"Seeds per row: {', '.join(map(str, seeds))} (the table lists each).")
    return " ".join(lines) or "No k = 32 or k = 64 record yet."


def table(records: list[dict]) -> str:
    """Markdown: one row per (config, task, updates)."""
    rows = ["| config | model | task | k | updates | seeds | balanced reward accuracy | best "
            "probe | s per update | GFLOP per update |",
            "|---|---|---|---|---|---|---|---|---|---|"]  # fmt: skip
    for (config, task, updates), row in summary(records).items():
        accs = ", ".join(f"{a:.3f}" for a in row["reward_accuracy"])
        mark = "" if row["probe_next"] else " *"
        rows.append(f"| {config} | {row['model']} | {task} | {task_k(task)} | {updates} | "
                    f"{row['seeds']} | {accs} | {row['best_probe']:.3f}{mark} | "
                    f"{row['s_per_update']:.3f} | {row['gflop']:.1f} |")  # fmt: skip
    if any(not row["probe_next"] for row in summary(records).values()):
        rows += ["", "Best probe: of the answer a_t must name (chance 0.25); * of the answer paid "
                 "at t, in records before that probe existed: h and x hold a_(t-1), which names "
                 "it half the time under the behaviour policy, so 0.5 is chance."]  # fmt: skip
    return "\n".join(rows)


def table_with_train(records: list[dict]) -> str:
    """Markdown, one row per record: held-out and train balanced accuracy (memorising)."""
    rows = ["| config | task | train env steps | updates | held-out | train windows |",
            "|---|---|---|---|---|---|"]  # fmt: skip
    for r in records:
        rows.append(f"| {r['config']} | {r['task']} | {r.get('train_env_steps', 32768):,} | "
                    f"{r['updates']} | {r['reward_accuracy']:.3f} | "
                    f"{r['train_reward_accuracy']:.3f} |")  # fmt: skip
    return "\n".join(rows)


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    """Left: balanced accuracy against k, a line per config (largest update count). Right: the
    frontier, accuracy at k = 32 and 64 against seconds per update, S3M and GRU."""
    plt = harness.pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(12, 4.5))
    rows = summary(final(result["records"]))
    for config in dict.fromkeys(c for c, _, _ in rows):
        mine = [(t, r) for (c, t, _), r in rows.items() if c == config and t != "autoencode"]
        points = sorted((task_k(t), np.mean(r["reward_accuracy"])) for t, r in mine)
        if points:
            left.plot(*zip(*points), "o-" if config.startswith("s3m") else "s--", label=config)
    left.set_xscale("log", base=2)
    left.set(xlabel="k (RepeatPrevious)", ylabel="balanced reward accuracy",
             ylim=(0.4, 1.02), title="held-out, at each run's last update count")  # fmt: skip
    left.axhline(TARGET, color="grey", lw=0.8, ls=":")
    for (config, task, _), row in rows.items():
        if task not in ("repeat32", "repeat64"):
            continue
        marker = "o" if row["model"] == "s3m" else "s"
        color = "C0" if task == "repeat32" else "C3"
        point = (row["s_per_update"], np.mean(row["reward_accuracy"]))
        right.scatter(*point, marker=marker, color=color,
                      facecolors=color if row["model"] == "s3m" else "none")  # fmt: skip
        right.annotate(config, point, fontsize=6)
    right.scatter([], [], marker="o", color="k", label="S3M")
    right.scatter([], [], marker="s", facecolors="none", color="k", label="GRU")
    right.scatter([], [], color="C0", label="k = 32")
    right.scatter([], [], color="C3", label="k = 64")
    right.axhline(TARGET, color="grey", lw=0.8, ls=":")
    if any(t in ("repeat32", "repeat64") for _, t, _ in rows):
        right.set_xscale("log")
    right.set(xlabel="seconds per update (one core)", ylabel="balanced reward accuracy",
              ylim=(0.4, 1.02), title="the frontier")  # fmt: skip
    left.legend(fontsize=6)
    right.legend(fontsize=7)
    harness.save_figure(fig, path, dpi=110)


def merge(paths: list[str], out: pathlib.Path, command: str) -> dict[str, Any]:
    """Join result files: records keyed by (config, task, seed, updates), the latest kept;
    ``merged_from`` lists every run behind them (a merged part's runs, not the part)."""
    parts = [json.loads(pathlib.Path(p).read_text()) for p in paths]
    records: dict[tuple, dict] = {}
    for part in parts:
        for rec in part["records"]:
            records[(rec["config"], rec["task"], rec["seed"], rec["updates"])] = rec
    order = {name: i for i, name in enumerate(CONFIGS)}
    ordered = sorted(records.values(), key=lambda r: (order.get(r["config"], 99), r["config"],
                                                       TASKS.index(r["task"]), r["seed"],
                                                       r["updates"]))  # fmt: skip
    result = {
        "benchmark": "memory_capacity",
        "merge_command": command,
        # every run's own fields; a part that is itself a merge brings its own entries
        "merged_from": [
            run
            for p in parts
            for run in p.get("merged_from")
            or [{k: p.get(k) for k in ("command", "commit", "machine", "plan")}]
        ],  # fmt: skip
        "records": ordered,
    }
    write(result, out, "memory_capacity")
    return result


def write(result: dict[str, Any], out: pathlib.Path, key: str) -> None:
    out.mkdir(parents=True, exist_ok=True)
    result["verdict"] = verdict(result["records"])
    harness.write_json(out / f"{key}.json", result)
    if result["records"]:
        plot(result, out / f"{key}.png")


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--tiny", action="store_true", help="2 configs, repeat4, 4 updates")
    parser.add_argument("--configs", type=harness.comma_list, default=None)
    parser.add_argument("--tasks", type=harness.comma_list, default=None)
    parser.add_argument("--updates", type=harness.comma_list, default=None)
    parser.add_argument("--seeds", type=harness.comma_list, default=None)
    parser.add_argument("--train-steps", type=int, default=None, help="train steps per env")
    parser.add_argument("--out", default=str(harness.study_dir("memory_capacity")))
    parser.add_argument("--key", default="memory_capacity")
    parser.add_argument("--merge", nargs="+", default=None, metavar="JSON")
    args = parser.parse_args(argv)
    out = pathlib.Path(args.out)
    command = harness.command_line("memory_capacity", argv)
    if args.merge:
        return merge(args.merge, out, command)
    plan = dict(MODES["tiny" if args.tiny else "full"])
    for name, known in (("configs", CONFIGS), ("tasks", TASKS)):
        chosen = getattr(args, name)
        if chosen is not None:
            unknown = [c for c in chosen if c not in known]
            if unknown:
                raise SystemExit(f"unknown {name} {unknown}; choose from {', '.join(known)}")
            plan[name] = chosen
    if args.updates:
        plan["updates"] = [int(u) for u in args.updates]
    if args.seeds:
        plan["seeds"] = [int(s) for s in args.seeds]
    if args.train_steps:
        plan["train_steps"] = args.train_steps
    result: dict[str, Any] = {
        "benchmark": "memory_capacity",
        "command": command,
        **harness.code_version(),
        "machine": harness.machine_info(),
        "plan": plan,
        "records": [],
    }

    def emit(rec: dict[str, Any]) -> None:
        rec["commit"] = result.get("commit")
        result["records"].append(rec)
        print(f"{rec['config']} {rec['task']} seed {rec['seed']} @ {rec['updates']}: "
              f"balanced {rec['reward_accuracy']:.3f} (train {rec['train_reward_accuracy']:.3f}), "
              f"probe {rec['probe_accuracy']}, "
              f"{rec['s_per_update']:.3f} s/update", flush=True)  # fmt: skip
        write(result, out, args.key)

    for config in plan["configs"]:
        for task in plan["tasks"]:
            for seed in plan["seeds"]:
                run(config, task, plan["updates"], seed, plan, emit)
    write(result, out, args.key)
    return result


if __name__ == "__main__":
    main()
