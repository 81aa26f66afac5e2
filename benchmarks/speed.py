"""Speed benchmark: S3M against GRU at identical sizes (issue 6, item 1).

One command::

    python -m benchmarks.speed [--quick | --gpu | --cpu | --anchor] [--baseline REV] [--out DIR]

For every (setting, batch shape) it builds three agents, ``s3m`` (parallel scan), ``gru`` and
``s3m`` with ``scan="sequential"``, compiles their functions, then times them *interleaved*
(repeat r runs every variant once before repeat r + 1), so each ratio comes from one run:

* ``train_step``: ``Agent.train_step`` (world model + imagination + actor-critic), every
  variant (the sequential one is what ``scan="auto"``, the default, trains with on a CPU);
* ``wm_step``: jit of ``value_and_grad(world_model_loss)`` + the world-model optimiser update;
* ``imagine``: jit of ``Agent.imagine`` from all B*T posterior states (horizon from the config);
* ``predict``: ``R2I.predict()`` (the SB3 face, numpy in and out) for n_envs 1 and 8.

Compile time is ``lower`` + ``compile`` wall time, plus the first call's excess over the
steady-state median (0 when the first call was not slower). FLOPs come from XLA's
``cost_analysis()``; XLA counts a ``while`` (``lax.scan``) body once, not once per iteration
(checked in every run on a toy scan), so every ``lax.scan`` in the step's jaxpr is compiled
alone, costed and added ``length - 1`` more times (recursively for nested scans). Peak memory
is XLA's ``memory_analysis()`` of each compiled function (arguments + outputs + temporaries -
aliased), not a process RSS.

``--baseline REV`` also times another commit's train step in the same run: the revision is
checked out into a temporary folder (``git archive``) and installed apart (``pip install
--no-deps --target``); for every (setting, batch shape) of the plan one worker process per
version (this tree's and REV's, each importing its own ``r2i_agent``) builds the setting's
agent through that version's ``R2I(env, preset=..., **overrides)``, compiles its train step on
one random batch and then times ``--calls`` steps per repeat, the two workers taking turns
(ABBA order), so the ``baseline_over_current`` ratios come from one run. A setting the old
version cannot build (an unknown config field) is recorded as ``unsupported`` with its error.
The machinery (the installer, the workers, the FLOP counting) is the harness's
(:mod:`benchmarks.harness`); the studies ``throughput``, ``predict_latency`` and
``compile_time`` share it through the same side-by-side runner, ``harness.SideBySide``.
"""

from __future__ import annotations

import argparse
import os
import pathlib
import resource
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

if "--gpu" not in sys.argv:  # the GPU mode (gpu_check.sh) leaves JAX its default backend
    os.environ.setdefault("JAX_PLATFORMS", "cpu")
# Compile times are cold compiles: R2I's persistent compilation cache stays off here and in
# the --baseline workers (they inherit this environment).
os.environ.setdefault("R2I_XLA_CACHE", "off")

import gymnasium as gym  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402

import r2i_agent  # noqa: E402,F401  (registers the r2i/ envs)
from benchmarks import harness  # noqa: E402
from r2i_agent.agent import Agent  # noqa: E402
from r2i_agent.config import get_preset  # noqa: E402
from r2i_agent.world_model import world_model_loss  # noqa: E402

ENV_ID, SIZES, setting_preset = harness.ENV_ID, harness.SIZES, harness.setting_preset

# (setting, [(batch_size, batch_length), ...]) per mode.
PLANS: dict[str, list[tuple[str, list[tuple[int, int]]]]] = {
    "quick": [("width256", [(16, 64)])],
    "full": [("width256", [(16, 64), (4, 256), (4, 1024)]), ("popgym512", [(4, 1024)])],
    # The GPU recipe (benchmarks/README.md): the reference-matched and paper-size settings.
    "gpu": [("width256", [(16, 64), (4, 1024)]), ("popgym512", [(4, 1024)])],
    # The cpu preset at the windows the face fits to RepeatPrevious-Easy (8 x 128) and
    # MemoryLength-100 (4 x 256); its floor, 16 x 64, was a6c955b's window for every task.
    "cpu": [("cpu", [(8, 128), (4, 256)])],
    # Issue 17's anchor shape alone: width256 at 4 x 1024 (its full-step, world-model-step
    # and compile targets).
    "anchor": [("width256", [(4, 1024)])],
    "tiny": [("tiny", [(2, 4)])],
}
REPEATS = {"quick": 2, "full": 5, "gpu": 5, "cpu": 4, "anchor": 3, "tiny": 1}
# Train steps per repeat of the --baseline part.
BASELINE_CALLS = {"quick": 3, "full": 3, "gpu": 3, "cpu": 5, "anchor": 2, "tiny": 2}
VARIANTS = (("s3m", "parallel"), ("gru", "parallel"), ("s3m", "sequential"))
MODE_FLAGS = (("quick", "reduced set, at most 5 minutes"),
              ("gpu", "the GPU recipe (paper-size settings)"),
              ("cpu", "the cpu preset at its three windows"),
              ("anchor", "width256 at 4 x 1024 alone"), ("tiny", "test-sized run"))  # fmt: skip


# --------------------------------------------------------------------------- one variant


class Variant:
    """One agent (sequence model, scan mode) at one batch shape, with its compiled steps."""

    def __init__(self, setting: str, shape: tuple[int, int], model: str, scan: str, body_once):
        self.name = f"{model}" + ("-sequential" if scan == "sequential" else "")
        self.model, self.scan, self.shape = model, scan, shape
        env = gym.make(ENV_ID)
        batch_size, batch_length = shape
        self.config = get_preset(setting_preset(setting)).override(
            **SIZES[setting], sequence_model=model, scan=scan, batch_size=batch_size,
            batch_length=batch_length,
        )  # fmt: skip
        agent = self.agent = Agent(self.config, env.observation_space, env.action_space)
        env.close()
        key = jax.random.key(0)
        self.batch = jax.device_put(harness.random_batch(agent, batch_size, batch_length))
        self.key = key
        self.funcs: dict[str, dict[str, Any]] = {}
        self.args: dict[str, tuple] = {}
        self.compiled: dict[str, Any] = {}
        self.times: dict[str, list[float]] = {}
        init = agent.init(key)
        wm_state = agent.init(key)

        def wm_step(params, opt, batch, key):
            (loss, _), grads = jax.value_and_grad(world_model_loss, has_aux=True)(
                params, agent.wm, batch, key
            )
            updates, opt = agent.wm_tx.update(grads, opt, params)
            return optax.apply_updates(params, updates), opt, loss

        post = jax.eval_shape(
            lambda p: world_model_loss(p, agent.wm, self.batch, key)[1][1], wm_state.wm_params
        )
        start = {k: jnp.zeros((batch_size * batch_length, *v.shape[2:]), v.dtype)
                 for k, v in post.items()}  # fmt: skip
        self._fns = {"wm_step": (wm_step, (wm_state.wm_params, wm_state.wm_opt, self.batch, key)),
                     "train_step": (agent._train_step, (init, self.batch, key))}  # fmt: skip
        if scan == "parallel":  # imagination steps the SSM one step at a time in either mode
            self._fns["imagine"] = (
                agent.imagine, (wm_state.wm_params, wm_state.actor_params, start, key)
            )  # fmt: skip
        self._jitted = {"train_step": agent.train_step, "wm_step": jax.jit(wm_step),
                        "imagine": jax.jit(agent.imagine)}  # fmt: skip

    def compile(self, body_once: bool, with_flops: bool) -> None:
        for name, (fn, args) in self._fns.items():
            t0 = time.perf_counter()
            lowered = self._jitted[name].lower(*args)
            t1 = time.perf_counter()
            compiled = lowered.compile()
            t2 = time.perf_counter()
            info: dict[str, Any] = {"lower_s": t1 - t0, "compile_s": t2 - t1}
            info["memory"] = harness.compiled_memory(compiled)
            if with_flops:
                info["flops"] = harness.count_flops(fn, compiled, args, body_once)
            self.compiled[name] = compiled
            self.args[name] = args
            first = self.call(name)
            info["first_call_s"] = first
            self.funcs[name] = info
            self.times[name] = []

    def call(self, name: str) -> float:
        dt, out = harness.timed(self.compiled[name], *self.args[name])
        if name == "train_step":  # the state is donated: thread it through
            self.args[name] = (out[0], *self.args[name][1:])
        elif name == "wm_step":
            self.args[name] = (out[0], out[1], *self.args[name][2:])
        return dt

    def summary(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for name, info in self.funcs.items():
            med = statistics.median(self.times[name])
            info = dict(info, times_s=self.times[name], median_s=med)
            info["compile_total_s"] = compile_total(info, med)
            if "flops" in info:
                info["flops_per_s"] = info["flops"]["flops"] / med
            out[name] = info
        return out


def compile_total(info: dict[str, Any], median_s: float) -> float:
    """``lower`` + ``compile`` + the first call's warm-up over the steady median (never < 0:
    under load the first call can be faster than the median)."""
    return info["lower_s"] + info["compile_s"] + max(0.0, info["first_call_s"] - median_s)


# --------------------------------------------------------------------------- predict


def predict_latency(setting: str, repeats: int) -> list[dict[str, Any]]:
    """Median latency of ``R2I.predict`` (obs + state in, numpy action + state out)."""
    from r2i_agent.algorithm import R2I

    models = {}
    for model in ("s3m", "gru"):
        for n_envs in (1, 8):
            r2i = R2I(ENV_ID, n_envs=n_envs, seed=0, preset=setting_preset(setting),
                      sequence_model=model, buffer_size=4096, batch_size=2, batch_length=64,
                      **SIZES[setting])  # fmt: skip
            obs = r2i.env.reset()
            t = time.perf_counter()
            _, state = r2i.predict(obs, state=None, episode_start=np.ones(n_envs, bool))
            first = time.perf_counter() - t
            models[(model, n_envs)] = [r2i, obs, state, first, []]
    starts = {k: np.zeros(k[1], bool) for k in models}
    for _ in range(repeats):  # interleaved over the four (model, n_envs)
        for k, entry in models.items():
            r2i, obs, state, _, times = entry
            t = time.perf_counter()
            _, entry[2] = r2i.predict(obs, state=state, episode_start=starts[k])
            times.append(time.perf_counter() - t)
    records = []
    for (model, n_envs), (r2i, _, _, first, times) in models.items():
        med = statistics.median(times)
        records.append({"setting": setting, "sequence_model": model, "n_envs": n_envs,
                        "times_s": times, "median_ms": 1e3 * med,
                        "first_call_minus_median_s": first - med,
                        "what": "R2I.predict: numpy obs/state -> numpy action/state"})  # fmt: skip
        r2i.env.close()
    return records


def sampler_comparison(setting: str, starts: int, repeats: int) -> dict[str, Any]:
    """One imagination step's latent draw, (starts, stoch, classes): ``jax.random.categorical``
    (K Gumbels per latent, what the agent used before) against ``dists.sample_index`` (one
    uniform per latent, inverse CDF), timed interleaved."""
    from r2i_agent import distributions as dists

    wm = get_preset(setting_preset(setting)).override(**SIZES[setting]).world_model
    logits = jax.random.normal(jax.random.key(0), (starts, wm.stoch, wm.classes), jnp.float32)
    fns = {"categorical": jax.jit(lambda k, lg: jax.random.categorical(k, lg, -1)),
           "inverse_cdf": jax.jit(dists.sample_index)}  # fmt: skip
    keys = jax.random.split(jax.random.key(1), repeats + 1)
    times: dict[str, list[float]] = {name: [] for name in fns}
    for fn in fns.values():
        jax.block_until_ready(fn(keys[0], logits))
    for key in keys[1:]:
        for name, fn in fns.items():
            times[name].append(harness.timed(fn, key, logits)[0])
    med = {name: statistics.median(t) for name, t in times.items()}
    return {"setting": setting, "shape": list(logits.shape), "times_s": times,
            "categorical_ms": 1e3 * med["categorical"], "inverse_cdf_ms": 1e3 * med["inverse_cdf"],
            "categorical_over_inverse_cdf": med["categorical"] / med["inverse_cdf"]}  # fmt: skip


# --------------------------------------------------------------------------- --baseline


def baseline_train_steps(
    mode: str, baseline: dict[str, Any], repeats: int, calls: int,
    save: Callable[[list[dict[str, Any]]], None] | None = None,
) -> list[dict[str, Any]]:  # fmt: skip
    """The s3m train step of every (setting, shape) of plan ``mode``, this tree against the
    installed ``baseline`` (``harness.train_steps_side_by_side``)."""
    return harness.train_steps_side_by_side(PLANS[mode], baseline, repeats, calls, save)


# --------------------------------------------------------------------------- run


def run(
    mode: str,
    out_dir: str | os.PathLike[str],
    repeats: int | None = None,
    baseline: str | None = None,
    calls: int | None = None,
    command: str | None = None,
    stem: str = "speed",
) -> dict[str, Any]:
    """Run plan ``mode`` ("quick", "full", "gpu", "cpu", "anchor", "tiny"); write
    ``<stem>.json`` and ``<stem>.png`` (speed.json and speed.png by default).

    ``baseline``: a git revision whose train step is timed against this tree's first
    (:func:`baseline_train_steps`, ``calls`` steps per repeat); speed.json is written after
    every shape of that part (``"partial": true`` until the whole run is done)."""
    repeats = repeats or REPEATS[mode]
    header: dict[str, Any] = {
        "script": "benchmarks/speed.py",
        "mode": mode,
        "repeats": repeats,
        "env": ENV_ID,
        "memory_method": "XLA compiled.memory_analysis(): argument + output + temp - alias bytes",
        "flops_method": (
            "XLA compiled.cost_analysis()['flops'] plus (length - 1) x the XLA cost of every "
            "lax.scan body compiled alone (XLA counts a while body once; see xla_loop_check)"
        ),
        "plan": PLANS[mode],
        "sizes": {s: SIZES[s] for s, _ in PLANS[mode]},
    }
    with harness.SideBySide("speed", out_dir, header, baseline, plot, command, stem) as versions:
        result = versions.result
        if versions.installed is not None:
            calls = calls or BASELINE_CALLS[mode]
            result["baseline"]["method"] = (
                "train_step_worker: R2I(env, preset, **overrides) of each version in its own "
                f"process, its jitted train step on one random batch; {repeats} repeats of "
                f"{calls} steps, the versions alternating (ABBA); ratio = median baseline ms / "
                "median current ms over all timed steps"
            )

            def save(recs: list[dict[str, Any]]) -> None:
                result["baseline"]["records"] = recs
                versions.save()

            recs = baseline_train_steps(mode, versions.installed, repeats, calls, save)
            result["baseline"]["records"] = recs
        measure(result, mode, repeats)
    return result


def measure(result: dict[str, Any], mode: str, repeats: int) -> None:
    """This tree's part of a run: the matmul peak, every (setting, shape, variant) compiled
    and timed interleaved, ``predict`` and the latent sampler; into ``result``."""
    tiny = mode == "tiny"
    peak_n = 256 if tiny else 2048
    peaks = [harness.matmul_peak(peak_n, 5)]
    loop_check = harness.xla_counts_loop_body_once()
    result["xla_loop_check"] = loop_check
    body_once = loop_check["counts_body_once"]
    records, configs = [], []
    for setting, shapes in PLANS[mode]:
        for shape in shapes:
            variants = [Variant(setting, shape, m, s, body_once) for m, s in VARIANTS]
            for v in variants:
                v.compile(body_once, with_flops=v.scan == "parallel")
            for _ in range(repeats):  # interleaved: every variant once per repeat
                for v in variants:
                    for name in v.compiled:
                        v.times[name].append(v.call(name))
            for v in variants:
                s = v.summary()
                med = lambda n, s=s: 1e3 * s[n]["median_s"] if n in s else None  # noqa: E731
                ms = s.get("train_step", {}).get("memory", {})
                records.append({
                    "setting": setting, "sequence_model": v.model, "scan": v.scan,
                    "batch_size": shape[0], "batch_length": shape[1],
                    "units": v.config.world_model.units, "deter": v.config.world_model.deter,
                    "state_size": v.config.world_model.ssm.state_size,
                    "ssm_layers": v.config.world_model.ssm.n_layers,
                    "policy_features": v.config.actor_critic.policy_features,
                    "imag_horizon": v.config.actor_critic.imag_horizon,
                    "train_step_ms": med("train_step"), "wm_step_ms": med("wm_step"),
                    "imagine_ms": med("imagine"),
                    "flops_per_step": s["train_step"]["flops"]["flops"]
                    if "flops" in s.get("train_step", {}) else None,
                    "train_peak_bytes": ms.get("peak_bytes"),
                    "wm_peak_bytes": s["wm_step"]["memory"].get("peak_bytes"),
                    "device": result["machine"]["device"],
                    "functions": s,
                })  # fmt: skip
                configs.append({"name": v.name, "setting": setting, "shape": shape,
                                "config": v.config.to_dict()})  # fmt: skip
            del variants
    peaks.append(harness.matmul_peak(peak_n, 5))
    peak = max(p["flops_per_s"] for p in peaks)
    result["matmul_peak"] = {"runs": peaks, "flops_per_s": peak}
    for r in records:
        imag = r["functions"].get("imagine")
        if imag:
            r["imagine_flops_per_s"] = imag["flops_per_s"]
            r["imagine_fraction_of_peak"] = imag["flops_per_s"] / peak
    result["records"] = records
    predict_setting = PLANS[mode][0][0]
    result["predict"] = predict_latency(predict_setting, 5 if tiny else 20)
    starts = max(b * t for _, shapes in PLANS[mode] for b, t in shapes)
    result["sampler"] = [sampler_comparison(setting, starts, 5 if tiny else 20)
                         for setting in dict.fromkeys(s for s, _ in PLANS[mode])]  # fmt: skip
    result["configs"] = configs
    result["ratios"] = ratios(records)
    result["process_maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


def ratios(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    out = []
    keyed = {(r["setting"], r["batch_size"], r["batch_length"], r["sequence_model"], r["scan"]): r
             for r in records}  # fmt: skip
    for (setting, b, t, model, scan), r in keyed.items():
        if model != "s3m" or scan != "parallel":
            continue
        gru = keyed[(setting, b, t, "gru", "parallel")]
        seq = keyed[(setting, b, t, "s3m", "sequential")]
        out.append({
            "setting": setting, "batch_size": b, "batch_length": t,
            "gru_over_s3m_train": gru["train_step_ms"] / r["train_step_ms"],
            "gru_over_s3m_wm": gru["wm_step_ms"] / r["wm_step_ms"],
            "sequential_over_parallel_wm": seq["wm_step_ms"] / r["wm_step_ms"],
            # The S3M as scan="auto" trains it on a CPU (None in runs before it was timed).
            "gru_over_s3m_sequential_train": (gru["train_step_ms"] / seq["train_step_ms"]
                                              if seq.get("train_step_ms") else None),
        })  # fmt: skip
    return out


# --------------------------------------------------------------------------- report


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    plt = harness.pyplot()
    recs = result["records"]
    labels = sorted({(r["setting"], r["batch_size"], r["batch_length"]) for r in recs},
                    key=lambda k: (k[0], k[2]))  # fmt: skip
    get = {(r["setting"], r["batch_size"], r["batch_length"], r["sequence_model"], r["scan"]): r
           for r in recs}  # fmt: skip
    x = np.arange(len(labels))
    base = (result.get("baseline") or {}).get("records", [])
    fig, axes = plt.subplots(1, 3 + bool(base), figsize=(15 + 5 * bool(base), 4.5))
    panels = [
        ("train_step_ms", "full train step (WM + imagination + AC)",
         [("s3m", "parallel"), ("gru", "parallel")]),
        ("wm_step_ms", "world-model step only",
         [("s3m", "parallel"), ("s3m", "sequential"), ("gru", "parallel")]),
        ("imagine_ms", "imagination only (Agent.imagine)",
         [("s3m", "parallel"), ("gru", "parallel")]),
    ]  # fmt: skip
    if base:  # this tree's train step against --baseline's, timed in alternating workers
        ax, bx = axes[3], np.arange(len(base))
        for i, label in enumerate(harness.VERSIONS):
            vals = [r[label].get("train_step_ms") or 0.0 for r in base]
            name = "current" if label == "current" else result["baseline"]["commit"][:7]
            ax.bar(bx + (i - 0.5) * 0.4, vals, 0.4, label=name)
        ax.set_xticks(bx, [f"{r['setting']}\n{r['batch_size']}x{r['batch_length']}" for r in base])
        ax.set_ylabel("median ms")
        ax.set_title("train step, this tree against --baseline", fontsize=10)
        ax.legend(fontsize=8)
    for ax, (field, title, series) in zip(axes, panels):
        width = 0.8 / len(series)
        for i, (model, scan) in enumerate(series):
            vals = [get[(*lab, model, scan)][field] or 0.0 for lab in labels]
            name = model + (" (sequential scan)" if scan == "sequential" else "")
            ax.bar(x + (i - (len(series) - 1) / 2) * width, vals, width, label=name)
        ax.set_xticks(x, [f"{s}\n{b}x{t}" for s, b, t in labels])
        ax.set_ylabel("median ms")
        ax.set_title(title, fontsize=10)
        ax.legend(fontsize=8)
    m = result["machine"]
    fig.suptitle(f"speed.py --{result['mode']}: {m['cpu_model']} ({m['cpu_count']} cores), "
                 f"jax {m['jax']} {m['backend']}", fontsize=10)  # fmt: skip
    harness.save_figure(fig, path)


def verdict(full: dict[str, Any], cpu: dict[str, Any]) -> str:
    """The README's verdict on issue 17's targets, from the full run's JSON (``full``) and the
    ``--cpu --baseline`` run's (``cpu``); ``tools/generated.py`` writes it."""

    def rec(result: dict, setting: str, model: str, b: int, t: int, scan: str = "parallel"):
        want = (setting, model, scan, b, t)
        keys = ("setting", "sequence_model", "scan", "batch_size", "batch_length")
        return next(r for r in result["records"] if tuple(r[k] for k in keys) == want)

    def ratio(result: dict, setting: str, b: int, t: int, key: str) -> float:
        keys = ("setting", "batch_size", "batch_length")
        return next(
            r[key] for r in result["ratios"] if tuple(r[k] for k in keys) == (setting, b, t)
        )

    def predict_ms(result: dict, setting: str) -> float:
        keys, want = ("setting", "sequence_model", "n_envs"), (setting, "s3m", 8)
        return next(r["median_ms"] for r in result["predict"] if tuple(r[k] for k in keys) == want)

    shapes = [(r["setting"], r["batch_size"], r["batch_length"]) for r in
              cpu["ratios"] + full["ratios"]]  # fmt: skip
    train = {shape: ratio(cpu if shape[0] == "cpu" else full, *shape, "gru_over_s3m_train")
             for shape in shapes}  # fmt: skip
    met = [f"{x:.2f}x at {n} {b} x {t}" for (n, b, t), x in train.items() if x >= 1]
    missed = [f"{x:.2f}x at {n} {b} x {t}" for (n, b, t), x in train.items() if x < 1]
    s3m, gru = rec(full, "width256", "s3m", 4, 1024), rec(full, "width256", "gru", 4, 1024)
    seq = rec(full, "width256", "s3m", 4, 1024, "sequential")
    peak = full["matmul_peak"]["flops_per_s"] / 1e9
    train_flops_per_s = s3m["flops_per_step"] / (s3m["train_step_ms"] / 1e3) / 1e9
    width256 = ("width256", "parallel", "s3m")
    steps = [r["functions"]["train_step"] for r in full["records"]
             if (r["setting"], r["scan"], r["sequence_model"]) == width256]  # fmt: skip
    compiles = [compile_total(info, info["median_s"]) for info in steps]
    base = {(r["batch_size"], r["batch_length"]): r["baseline_over_current"]
            for r in cpu["baseline"]["records"]}  # fmt: skip
    rev = cpu["baseline"]["rev"]
    lines = [
        "**Verdict.** Issue 17's targets, each from one run side by side (generated from "
        "`speed.json` and `cpu-a6c955b.json`):",
        "",
        f"- **S3M train step no slower than the GRU's** (GRU time over S3M time). Met: "
        f"{', '.join(met) or 'nowhere'}. Missed: {', '.join(missed) or 'nowhere'}.",
        f"- **Where it misses, the FLOPs say why.** At width256 4 x 1024 the S3M train step does "
        f"{s3m['flops_per_step'] / 1e9:.0f} GFLOP against the GRU's "
        f"{gru['flops_per_step'] / 1e9:.0f}, and both imagine at "
        f"{100 * s3m['imagine_fraction_of_peak']:.0f} % and "
        f"{100 * gru['imagine_fraction_of_peak']:.0f} % of the matmul peak: the paper's three "
        "SSM layers of P = 256 complex states, stepped from every posterior state, and a policy "
        "and critic that read the SSM state.",
        f"- **The width256 4 x 1024 full step: {s3m['train_step_ms'] / 1e3:.1f} s** (parallel "
        f'scan; {seq["train_step_ms"] / 1e3:.1f} s with the sequential scan that `"auto"` '
        f"picks on a CPU), at {train_flops_per_s:.0f} GFLOP/s against this run's "
        f"{peak:.0f} GFLOP/s matmul peak. No figure of the official code was measured on this "
        "machine in this run, so no ratio to it is quoted here.",
        f"- **World-model step against the GRU's at T = 1024:** "
        f"{ratio(full, 'width256', 4, 1024, 'gru_over_s3m_wm'):.2f}x at width256 and "
        f"{ratio(full, 'popgym512', 4, 1024, 'gru_over_s3m_wm'):.2f}x at popgym512 "
        "(target 3x).",
        f"- **The cpu preset's train step against `{rev}`** (its time over ours): "
        + ", ".join(f"{x:.2f}x at {b} x {t}" for (b, t), x in base.items())
        + ".",
        f"- **`predict` for 8 envs:** {predict_ms(cpu, 'cpu'):.2f} ms at the cpu preset and "
        f"{predict_ms(full, 'width256'):.2f} ms at width256 (target <= 1 ms).",
        f"- **Train-step compile** at width256: {min(compiles):.0f}-{max(compiles):.0f} s in this "
        "run (`compile_time/` measures the cold start).",
        "",
        "CPU only: no GPU run (`--gpu`) has been made.",
    ]
    return "\n".join(lines)


def markdown(result: dict[str, Any]) -> str:
    peak = result["matmul_peak"]["flops_per_s"]
    lines = [
        f"Matmul peak (float32 {result['matmul_peak']['runs'][0]['n']}^2): {peak / 1e9:.1f} "
        "GFLOP/s",
        "",
        "| setting | B x T | model | train step ms | WM step ms | imagine ms | imagine GFLOP/s "
        "(% peak) | train GFLOP | train compile s | train peak MB |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    fmt = lambda v, f="{:.0f}": "-" if v is None else f.format(v)  # noqa: E731
    for r in result["records"]:
        name = r["sequence_model"] + (" seq-scan" if r["scan"] == "sequential" else "")
        fn = r["functions"]
        imag = r.get("imagine_flops_per_s")
        imag_s = "-" if imag is None else f"{imag / 1e9:.1f} ({100 * imag / peak:.0f} %)"
        comp = fn["train_step"]["compile_total_s"] if "train_step" in fn else None
        mem = r["train_peak_bytes"]
        lines.append(
            f"| {r['setting']} | {r['batch_size']} x {r['batch_length']} | {name} | "
            f"{fmt(r['train_step_ms'])} | {fmt(r['wm_step_ms'])} | {fmt(r['imagine_ms'])} | "
            f"{imag_s} | {fmt(r['flops_per_step'] and r['flops_per_step'] / 1e9, '{:.1f}')} | "
            f"{fmt(comp, '{:.1f}')} | {fmt(mem and mem / 2**20)} |"
        )
    lines += ["", "| setting | B x T | gru/s3m train | gru/s3m seq-scan train | gru/s3m WM | "
              "sequential/parallel WM |", "|---|---|---|---|---|---|"]  # fmt: skip
    for q in result["ratios"]:
        lines.append(
            f"| {q['setting']} | {q['batch_size']} x {q['batch_length']} | "
            f"{q['gru_over_s3m_train']:.2f} | "
            f"{fmt(q.get('gru_over_s3m_sequential_train'), '{:.2f}')} | "
            f"{q['gru_over_s3m_wm']:.2f} | {q['sequential_over_parallel_wm']:.2f} |"
        )
    if result.get("baseline"):
        lines += ["", baseline_markdown(result["baseline"])]
    lines += ["", "| predict (R2I.predict) | n_envs | median ms |", "|---|---|---|"]
    for p in result["predict"]:
        lines.append(f"| {p['sequence_model']} | {p['n_envs']} | {p['median_ms']:.2f} |")
    lines += ["", "| latent draw (one imagination step) | categorical ms | inverse CDF ms "
              "| ratio |", "|---|---|---|---|"]  # fmt: skip
    for q in result.get("sampler", []):
        lines.append(f"| {q['setting']} {' x '.join(map(str, q['shape']))} | "
                     f"{q['categorical_ms']:.1f} | {q['inverse_cdf_ms']:.1f} | "
                     f"{q['categorical_over_inverse_cdf']:.1f} |")  # fmt: skip
    return "\n".join(lines)


def baseline_markdown(baseline: dict[str, Any]) -> str:
    """The train step of this tree against ``--baseline``'s, from speed.json's ``baseline``."""
    rev = baseline["commit"][:7]
    lines = [f"| setting | B x T | current train step ms | {rev} train step ms | "
             f"{rev} / current |", "|---|---|---|---|---|"]  # fmt: skip
    for r in baseline.get("records", []):
        cells = []
        for label in harness.VERSIONS:
            side = r[label]
            cells.append("unsupported" if "unsupported" in side else f"{side['train_step_ms']:.0f}")
        ratio = r["baseline_over_current"]
        lines.append(
            f"| {r['setting']} | {r['batch_size']} x {r['batch_length']} | "
            f"{cells[0]} | {cells[1]} | {'-' if ratio is None else f'{ratio:.2f}'} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    harness.add_mode_flags(parser, MODE_FLAGS, exclusive=True)
    parser.add_argument("--out", default=str(harness.study_dir("speed")))
    parser.add_argument("--repeats", type=int, default=None)
    parser.add_argument("--baseline", default=None, metavar="REV",
                        help="also time this git revision's train step, alternating")  # fmt: skip
    parser.add_argument("--calls", type=int, default=None,
                        help="train steps per repeat of the --baseline part")  # fmt: skip
    parser.add_argument("--name", default="speed", help="file stem: <out>/<name>.json, .png")
    args = parser.parse_args(argv)
    mode_name = harness.chosen_mode(args, MODE_FLAGS, "full")
    command = harness.command_line("speed", argv)
    result = run(mode_name, args.out, args.repeats, args.baseline, args.calls, command, args.name)
    harness.print_report(result, markdown(result), args.out, args.name)
    return result


if __name__ == "__main__":
    main()
