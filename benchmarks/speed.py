"""Speed benchmark: S3M against GRU at identical sizes (issue 6, item 1).

One command::

    python benchmarks/speed.py [--quick | --gpu] [--out benchmarks/results/speed]

For every (setting, batch shape) it builds three agents, ``s3m`` (parallel scan), ``gru`` and
``s3m`` with ``scan="sequential"``, compiles their functions, then times them *interleaved*
(repeat r runs every variant once before repeat r + 1), so each ratio comes from one run:

* ``train_step``: ``Agent.train_step`` (world model + imagination + actor-critic), all variants
  but the sequential one;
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
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import resource
import statistics
import sys
import time
from typing import Any

os.environ.setdefault("JAX_PLATFORMS", "cpu")
sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))

import gymnasium as gym  # noqa: E402
import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from common import machine_info, print_report, pyplot, save_figure, study_dir  # noqa: E402
from jax.extend import core as jcore  # noqa: E402

import r2i_agent  # noqa: E402,F401  (registers the r2i/ envs)
from r2i_agent.agent import Agent  # noqa: E402
from r2i_agent.config import get_preset  # noqa: E402
from r2i_agent.world_model import world_model_loss  # noqa: E402

ENV_ID = "r2i/RepeatPrevious-Easy-v0"

# Sizes: config field overrides on the "small-memory" preset.
SIZES: dict[str, dict[str, Any]] = {
    # The anchor: the reference's POPGym config shrunk to width 256.
    "width256": dict(
        units=256, deter=256, state_size=256, n_layers=3, encoder_units=256, head_units=256,
        actor_units=256, policy_features="hidden", imag_horizon=15,
    ),
    # The sizes the reference's POPGym config really produces (MLPs 512 wide).
    "popgym512": dict(
        units=512, deter=1024, state_size=128, n_layers=3, encoder_units=512, head_units=512,
        actor_units=512, policy_features="hidden", imag_horizon=15,
    ),
    # For the test only.
    "tiny": dict(
        units=16, deter=16, state_size=8, n_layers=1, n_blocks=1, stoch=4, classes=4,
        encoder_units=16, head_units=16, head_layers=1, actor_units=16, actor_layers=1,
        reward_bins=17, policy_features="hidden", imag_horizon=3,
    ),
}  # fmt: skip

# (setting, [(batch_size, batch_length), ...]) per mode.
PLANS: dict[str, list[tuple[str, list[tuple[int, int]]]]] = {
    "quick": [("width256", [(16, 64)])],
    "full": [("width256", [(16, 64), (4, 256), (4, 1024)]), ("popgym512", [(4, 1024)])],
    # The GPU recipe (benchmarks/README.md): the reference-matched and paper-size settings.
    "gpu": [("width256", [(16, 64), (4, 1024)]), ("popgym512", [(4, 1024)])],
    "tiny": [("tiny", [(2, 4)])],
}
REPEATS = {"quick": 2, "full": 5, "gpu": 5, "tiny": 1}
VARIANTS = (("s3m", "parallel"), ("gru", "parallel"), ("s3m", "sequential"))


# --------------------------------------------------------------------------- machine


def _timed(fn, *args) -> tuple[float, Any]:
    t = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    return time.perf_counter() - t, out


def matmul_peak(n: int, repeats: int) -> dict[str, Any]:
    """FLOP/s of one large float32 matmul, the machine's practical peak."""
    a = jax.random.normal(jax.random.key(0), (n, n), jnp.float32)
    b = jax.random.normal(jax.random.key(1), (n, n), jnp.float32)
    f = jax.jit(jnp.matmul).lower(a, b).compile()
    jax.block_until_ready(f(a, b))
    times = [_timed(f, a, b)[0] for _ in range(repeats)]
    return {"n": n, "times_s": times, "flops": 2.0 * n**3, "flops_per_s": 2.0 * n**3 / min(times)}


# --------------------------------------------------------------------------- FLOPs


def _cost_flops(compiled: Any) -> float:
    cost = compiled.cost_analysis()
    if isinstance(cost, list | tuple):  # older jax: one dict per computation
        cost = cost[0]
    return float(cost.get("flops", 0.0))


def xla_counts_loop_body_once() -> dict[str, Any]:
    """Does XLA's cost analysis count a ``lax.scan`` body once or per iteration? (toy check)"""
    x = jnp.ones((64, 64), jnp.float32)

    def looped(x):
        return jax.lax.scan(lambda c, _: (jnp.tanh(c @ c), None), x, None, length=8)[0]

    loop = _cost_flops(jax.jit(looped).lower(x).compile())
    body = _cost_flops(jax.jit(lambda c: jnp.tanh(c @ c)).lower(x).compile())
    ratio = loop / body
    return {"loop_length": 8, "loop_flops": loop, "body_flops": body, "counted_times": ratio,
            "counts_body_once": bool(ratio < 1.5)}  # fmt: skip


def _body_cost(closed: Any) -> float:
    avals = [jax.ShapeDtypeStruct(v.aval.shape, v.aval.dtype) for v in closed.jaxpr.invars]
    return _cost_flops(jax.jit(jcore.jaxpr_as_fun(closed)).lower(*avals).compile())


def _loop_correction(jaxpr: Any, stats: dict[str, int]) -> float:
    """FLOPs XLA leaves out: (length - 1) more copies of every scan body, nested included."""
    extra = 0.0
    for eqn in jaxpr.eqns:
        name = eqn.primitive.name
        if name == "scan":
            body, length = eqn.params["jaxpr"], int(eqn.params["length"])
            inner = _loop_correction(body.jaxpr, stats)
            extra += length * inner + (length - 1) * _body_cost(body)
            stats["scans"] += 1
        elif name == "while":
            stats["uncorrected_whiles"] += 1  # trip count unknown statically
        elif name == "cond":
            extra += max(_loop_correction(b.jaxpr, stats) for b in eqn.params["branches"])
        else:
            for sub in jcore.jaxprs_in_params(eqn.params):
                extra += _loop_correction(sub, stats)
    return extra


def count_flops(fn: Any, compiled: Any, args: tuple, body_once: bool) -> dict[str, Any]:
    raw = _cost_flops(compiled)
    stats = {"scans": 0, "uncorrected_whiles": 0}
    extra = 0.0
    if body_once:
        extra = _loop_correction(jax.make_jaxpr(fn)(*args).jaxpr, stats)
    return {"xla_flops": raw, "loop_correction": extra, "flops": raw + extra, **stats}


def memory(compiled: Any) -> dict[str, Any]:
    m = compiled.memory_analysis()
    if m is None:
        return {}
    fields = ("argument", "output", "alias", "temp", "generated_code")
    out = {f"{f}_bytes": int(getattr(m, f"{f}_size_in_bytes", 0)) for f in fields}
    out["peak_bytes"] = (
        out["argument_bytes"] + out["output_bytes"] + out["temp_bytes"] - out["alias_bytes"]
    )
    return out


# --------------------------------------------------------------------------- one variant


class Variant:
    """One agent (sequence model, scan mode) at one batch shape, with its compiled steps."""

    def __init__(self, setting: str, shape: tuple[int, int], model: str, scan: str, body_once):
        self.name = f"{model}" + ("-sequential" if scan == "sequential" else "")
        self.model, self.scan, self.shape = model, scan, shape
        env = gym.make(ENV_ID)
        batch_size, batch_length = shape
        self.config = get_preset("small-memory").override(
            **SIZES[setting], sequence_model=model, scan=scan, batch_size=batch_size,
            batch_length=batch_length,
        )  # fmt: skip
        agent = self.agent = Agent(self.config, env.observation_space, env.action_space)
        env.close()
        key = jax.random.key(0)
        rng = np.random.default_rng(0)
        batch = agent.dummy_batch(batch_size, batch_length)
        batch["action"] = rng.integers(0, 4, batch["action"].shape).astype(batch["action"].dtype)
        for k in agent.obs_spec.keys:
            batch[k.name] = rng.random(batch[k.name].shape).astype(k.dtype)
        batch["reward"] = rng.random(batch["reward"].shape).astype(np.float32)
        self.batch = jax.device_put(batch)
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
        self._fns = {"wm_step": (wm_step, (wm_state.wm_params, wm_state.wm_opt, self.batch, key))}
        if scan == "parallel":
            self._fns["train_step"] = (agent._train_step, (init, self.batch, key))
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
            info["memory"] = memory(compiled)
            if with_flops:
                info["flops"] = count_flops(fn, compiled, args, body_once)
            self.compiled[name] = compiled
            self.args[name] = args
            first = self.call(name)
            info["first_call_s"] = first
            self.funcs[name] = info
            self.times[name] = []

    def call(self, name: str) -> float:
        dt, out = _timed(self.compiled[name], *self.args[name])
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
            r2i = R2I(ENV_ID, n_envs=n_envs, seed=0, preset="small-memory",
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

    wm = get_preset("small-memory").override(**SIZES[setting]).world_model
    logits = jax.random.normal(jax.random.key(0), (starts, wm.stoch, wm.classes), jnp.float32)
    fns = {"categorical": jax.jit(lambda k, lg: jax.random.categorical(k, lg, -1)),
           "inverse_cdf": jax.jit(dists.sample_index)}  # fmt: skip
    keys = jax.random.split(jax.random.key(1), repeats + 1)
    times: dict[str, list[float]] = {name: [] for name in fns}
    for fn in fns.values():
        jax.block_until_ready(fn(keys[0], logits))
    for key in keys[1:]:
        for name, fn in fns.items():
            times[name].append(_timed(fn, key, logits)[0])
    med = {name: statistics.median(t) for name, t in times.items()}
    return {"setting": setting, "shape": list(logits.shape), "times_s": times,
            "categorical_ms": 1e3 * med["categorical"], "inverse_cdf_ms": 1e3 * med["inverse_cdf"],
            "categorical_over_inverse_cdf": med["categorical"] / med["inverse_cdf"]}  # fmt: skip


# --------------------------------------------------------------------------- run


def run(mode: str, out_dir: str | os.PathLike[str], repeats: int | None = None) -> dict[str, Any]:
    """Run plan ``mode`` ("quick", "full", "gpu", "tiny"); write speed.json + speed.png."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    repeats = repeats or REPEATS[mode]
    t_start = time.perf_counter()
    tiny = mode == "tiny"
    result: dict[str, Any] = {
        "script": "benchmarks/speed.py",
        "mode": mode,
        "repeats": repeats,
        "env": ENV_ID,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "machine": machine_info(),
        "memory_method": "XLA compiled.memory_analysis(): argument + output + temp - alias bytes",
        "flops_method": (
            "XLA compiled.cost_analysis()['flops'] plus (length - 1) x the XLA cost of every "
            "lax.scan body compiled alone (XLA counts a while body once; see xla_loop_check)"
        ),
        "plan": PLANS[mode],
        "sizes": {s: SIZES[s] for s, _ in PLANS[mode]},
    }
    peak_n = 256 if tiny else 2048
    peaks = [matmul_peak(peak_n, 5)]
    loop_check = xla_counts_loop_body_once()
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
                    "flops_per_step": s["train_step"]["flops"]["flops"] if "train_step" in s
                    else None,
                    "train_peak_bytes": ms.get("peak_bytes"),
                    "wm_peak_bytes": s["wm_step"]["memory"].get("peak_bytes"),
                    "device": result["machine"]["device"],
                    "functions": s,
                })  # fmt: skip
                configs.append({"name": v.name, "setting": setting, "shape": shape,
                                "config": v.config.to_dict()})  # fmt: skip
            del variants
    peaks.append(matmul_peak(peak_n, 5))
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
    result["wall_s"] = time.perf_counter() - t_start
    (out / "speed.json").write_text(json.dumps(result, indent=1, default=str))
    plot(result, out / "speed.png")
    return result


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
        })  # fmt: skip
    return out


# --------------------------------------------------------------------------- report


def plot(result: dict[str, Any], path: pathlib.Path) -> None:
    plt = pyplot()
    recs = result["records"]
    labels = sorted({(r["setting"], r["batch_size"], r["batch_length"]) for r in recs},
                    key=lambda k: (k[0], k[2]))  # fmt: skip
    get = {(r["setting"], r["batch_size"], r["batch_length"], r["sequence_model"], r["scan"]): r
           for r in recs}  # fmt: skip
    x = np.arange(len(labels))
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    panels = [
        ("train_step_ms", "full train step (WM + imagination + AC)",
         [("s3m", "parallel"), ("gru", "parallel")]),
        ("wm_step_ms", "world-model step only",
         [("s3m", "parallel"), ("s3m", "sequential"), ("gru", "parallel")]),
        ("imagine_ms", "imagination only (Agent.imagine)",
         [("s3m", "parallel"), ("gru", "parallel")]),
    ]  # fmt: skip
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
    save_figure(fig, path)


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
    lines += ["", "| setting | B x T | gru/s3m train | gru/s3m WM | sequential/parallel WM |",
              "|---|---|---|---|---|"]  # fmt: skip
    for q in result["ratios"]:
        lines.append(
            f"| {q['setting']} | {q['batch_size']} x {q['batch_length']} | "
            f"{q['gru_over_s3m_train']:.2f} | {q['gru_over_s3m_wm']:.2f} | "
            f"{q['sequential_over_parallel_wm']:.2f} |"
        )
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


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    mode = parser.add_mutually_exclusive_group()
    mode.add_argument("--quick", action="store_true", help="reduced set, at most 5 minutes")
    mode.add_argument("--gpu", action="store_true", help="the GPU recipe (paper-size settings)")
    parser.add_argument("--out", default=str(study_dir("speed")))
    parser.add_argument("--repeats", type=int, default=None)
    args = parser.parse_args(argv)
    result = run("quick" if args.quick else "gpu" if args.gpu else "full", args.out, args.repeats)
    print_report(result, markdown(result), args.out, "speed")


if __name__ == "__main__":
    main()
