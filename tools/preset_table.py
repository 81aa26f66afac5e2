"""The "Paper presets" table of the README, generated from the presets (issue 19).

Every value is read from :data:`r2i_agent.config.PRESETS`; :data:`SOURCES` says where each
comes from (a paper table or an official config), and the ``cpu`` column marks this project's
own, measured departures. ``tools/generated.py`` writes :func:`presets_table` into README.md,
and :func:`memory_sizes_table` (what the cpu preset's memory rule picks) and
:func:`presets_cost_table` (what each preset costs) into docs/presets.md.
"""

from __future__ import annotations

import dataclasses
import statistics
from collections.abc import Callable
from typing import Any

from r2i_agent.budget import fit_task
from r2i_agent.config import MEMORY_SIZES, PRESETS, R2IConfig, get_preset

# Source keys (the legend under the table).
LEGEND = {
    "T1": "paper Table 1",
    "T2": "paper Table 2",
    "§4": "paper §4 (policy per domain)",
    "pop": "official `popgym` config (PR #4 sizes)",
    "bs": "official `bsuite` config (configs_backup.yaml)",
    "dmc": "official `dmc_proprio` config",
    "mm": "official `mmaze` config",
    "code": "official code (configs.yaml defaults, mimo.py, nets.py)",
    "cpu": "ours, measured (benchmarks/results/, docs: R2I and the paper)",
}

Cell = Callable[[R2IConfig], object]


def _field(config: R2IConfig, name: str) -> object:
    """A config field by its (tree-unique) name."""
    for part in (config, config.world_model, config.world_model.ssm, config.actor_critic):
        if name in {f.name for f in dataclasses.fields(part)}:
            return getattr(part, name)
    raise KeyError(name)


def _join(*names: str, sep: str = " x ") -> Cell:
    """A cell showing the named fields joined by ``sep`` (numbers in their shortest form)."""

    def cell(config: R2IConfig) -> str:
        values = (_field(config, name) for name in names)
        return sep.join(f"{v:g}" if isinstance(v, float) else str(v) for v in values)

    return cell


# (row label, the value shown, the default source of the row).
ROWS: list[tuple[str, Cell, str]] = [
    ("S3M width H", _join("units"), "T1"),
    ("h_t size", _join("deter"), "T1"),
    ("x_t size per layer P", _join("state_size"), "T1"),
    ("SSM layers", _join("n_layers"), "T1"),
    ("HiPPO blocks, Δ min, max", _join("n_blocks", "dt_min", "dt_max", sep=", "), "T2"),
    ("discretisation", _join("discretization"), "T2"),
    ("C̃ init std", lambda c: {"r2i": "1/√(PH)", "s5": "1/√P"}[c.world_model.ssm.c_init], "code"),
    ("Re Λ clip", lambda c: "on" if c.world_model.ssm.clip_eigs else "off", "code"),
    ("latents", _join("stoch", "classes"), "T2"),
    ("encoder MLP", _join("encoder_layers", "encoder_units"), "pop"),
    ("decoder MLP", _join("decoder_layers", "decoder_units"), "pop"),
    ("reward, cont heads", _join("head_layers", "head_units"), "pop"),
    ("CNN depth", _join("cnn_depth"), "code"),
    ("symlog one-hots", lambda c: "yes" if c.world_model.symlog_onehot else "no", "code"),
    ("head inputs", _join("head_features"), "code"),
    ("reward head", _join("reward_head"), "code"),
    ("KL dyn / rep / free nats", _join("dyn_scale", "rep_scale", "free_nats", sep=" / "), "T2"),
    ("model lr / clip / wd",
     _join("model_lr", "model_clip", "model_weight_decay", sep=" / "), "T2"),
    ("batch", _join("batch_size", "batch_length"), "T2"),
    ("replay (FIFO)", lambda c: f"{c.buffer_size:.0e}".replace("e+0", "e"), "T2"),
    ("train_ratio", _join("train_ratio"), "pop"),
    ("policy input", _join("policy_features"), "§4"),
    ("actor, critic MLPs", _join("actor_layers", "actor_units"), "pop"),
    ("actor / critic lr", _join("actor_lr", "critic_lr", sep=" / "), "T2"),
    ("actor / critic clip", _join("actor_clip", "critic_clip", sep=" / "), "T2"),
    ("entropy", _join("entropy"), "T2"),
    ("γ, λ", _join("gamma", "lam", sep=", "), "code"),
    ("imagination horizon, starts",
     lambda c: f"{c.actor_critic.imag_horizon}, {c.actor_critic.imag_starts or 'all'}", "T2"),
]  # fmt: skip

# Where a preset's value has another source than its row's default: (preset, row) -> key.
SOURCES: dict[tuple[str, str], str] = {
    **{("bsuite", row): "bs" for row in ("encoder MLP", "decoder MLP", "train_ratio")},
    **{("small", row): "dmc" for row in (
        "encoder MLP", "decoder MLP", "reward, cont heads", "actor, critic MLPs", "train_ratio",
        "CNN depth",
    )},
    **{("medium-memory", row): "mm" for row in (
        "encoder MLP", "decoder MLP", "reward, cont heads", "actor, critic MLPs", "CNN depth",
        "KL dyn / rep / free nats", "model lr / clip / wd", "actor / critic lr",
        "actor / critic clip", "entropy",
    )},
    ("medium-memory", "train_ratio"): "mm",
    ("popgym", "SSM layers"): "pop",
}  # fmt: skip

# The suite each preset is for.
SUITES = {
    "small-memory": "BSuite, POPGym",
    "popgym": "POPGym",
    "bsuite": "BSuite",
    "small": "Atari, DMC",
    "medium-memory": "Memory Maze",
    "cpu": "any, on a CPU",
}


def source(preset: str, row: str, default: str, value: object, paper: object) -> str:
    """The source key of ``preset``'s value in ``row``: the cpu preset's own where it departs
    from ``small-memory`` (``paper``), otherwise the paper or official config it follows."""
    if preset == "cpu":
        return "cpu" if value != paper else default
    return SOURCES.get((preset, row), default)


def presets_table() -> str:
    """The markdown table: one row per setting, one column per preset, each cell the value and
    its source key, then the legend."""
    names = list(PRESETS)
    configs = {name: PRESETS[name]() for name in names}
    lines = [
        "| setting | " + " | ".join(f"`{name}`" for name in names) + " |",
        "|---" * (len(names) + 1) + "|",
        "| suite | " + " | ".join(SUITES[name] for name in names) + " |",
    ]
    for label, cell, default in ROWS:
        paper = cell(configs["small-memory"])
        cells = []
        for name in names:
            value = cell(configs[name])
            cells.append(f"{value} <sup>{source(name, label, default, value, paper)}</sup>")
        lines.append(f"| {label} | " + " | ".join(cells) + " |")
    legend = "; ".join(f"<sup>{key}</sup> {text}" for key, text in LEGEND.items())
    lines += ["", f"Sources: {legend}."]
    return "\n".join(lines)


def memory_sizes_table(records: list[dict]) -> str:
    """Markdown: what the cpu preset's memory rule (``R2IConfig.fit_memory_steps``) picks for
    every bundled env that declares its memory demand, and what that world model costs (the
    mean seconds per update of ``records``, the memory_capacity study's, with the same sizes,
    one core). ``tools/generated.py`` writes it into docs/presets.md."""
    import gymnasium as gym
    import numpy as np

    import r2i_agent  # noqa: F401  (registers the envs)
    from r2i_agent import bundled_ids

    cpu = get_preset("cpu")
    rows = ["| envs | past observations held at once (`memory_steps`) | S3M: layers x P x H | "
            "world-model s per update (this study) | train_ratio | world-model s per env step |",
            "|---|---|---|---|---|---|"]  # fmt: skip
    groups: dict[tuple, list[tuple[str, int]]] = {}
    others = []
    for env_id in bundled_ids():
        env = gym.make(env_id)
        steps = getattr(env.unwrapped, "memory_steps", None)
        env.close()
        name = env_id.removeprefix("r2i/").removesuffix("-v0")
        if steps is None:
            others.append(name)
            continue
        fitted, _ = fit_task(cpu, env_id, steps)  # as R2I(env_id) does it
        wm = fitted.world_model
        sizes = (wm.ssm.n_layers, wm.ssm.state_size, wm.units)
        times = [r["s_per_update"] for r in records if r["model"] == "s3m"
                 and (r["sizes"]["layers"], r["sizes"]["P"], r["sizes"]["units"]) == sizes
                 and r["sizes"].get("dt_max") == wm.ssm.dt_max]  # fmt: skip
        cost = f"{np.mean(times):.3f}" if times else "not measured"
        ratio = fitted.train_ratio / (fitted.batch_size * fitted.batch_length)
        per_step = f"{fitted.train_ratio:g} | {np.mean(times) * ratio:.3f}" if times else "- | -"
        family = name.rstrip("0123456789").rstrip("-").removesuffix("-Easy")
        family = family.removesuffix("-Medium").removesuffix("-Hard")
        groups.setdefault((family, sizes, cost, per_step), []).append((name, steps))
    for (_, sizes, cost, per_step), members in groups.items():
        names = members[0][0] if len(members) == 1 else f"{members[0][0]} ... {members[-1][0]}"
        low, high = min(s for _, s in members), max(s for _, s in members)
        demand = f"{low}" if low == high else f"{low}-{high}"
        if high > MEMORY_SIZES[-1][0]:
            demand += f" (past the measured {MEMORY_SIZES[-1][0]}: the largest sizes)"
        rows.append(f"| {names} ({len(members)}) | {demand} | {' x '.join(map(str, sizes))} | "
                    f"{cost} | {per_step} |")  # fmt: skip
    rows += ["", f"The other {len(others)} bundled ids ({', '.join(others[:3])}, ...) declare "
             "no demand and keep the cpu preset's 2 x 64 x 128."]  # fmt: skip
    return "\n".join(rows)


def presets_cost_table(
    profile: dict[str, Any], speed: dict[str, Any], built: dict[str, Any]
) -> str:
    """What each preset costs on this project's CPU (docs/presets.md), from the learn_profile,
    speed and construction JSONs and the presets' own batch shapes and train ratios."""
    task = profile["tasks"][0]
    step = task["jitted"]["train_step"]
    popgym = next(r for r in speed["records"] if (r["setting"], r["sequence_model"], r["scan"],
                  r["batch_length"]) == ("popgym512", "s3m", "parallel", 1024))  # fmt: skip

    def build_s(preset: str) -> str:
        runs = [r for r in built["records"] if r["preset"] == preset]
        if not runs:
            return "not measured"
        cold, warm = (
            statistics.median(r["construct_s"] for r in runs if r["cache"] == cache)
            for cache in ("cold", "warm")
        )
        link = "[construction](benchmarks/construction/README.md)"
        return f"{cold:.1f} s / {warm:.1f} s ({built['machine']['cpu_model']}, {link})"

    lines = [
        "| preset | train step on a 2-core CPU | env steps per train step | CPU time per million "
        "env steps | build (cold / warm XLA cache) | GPU |",
        "|---|---|---|---|---|---|",
    ]
    for name in PRESETS:
        config = get_preset(name)
        per_step = config.batch_size * config.batch_length / config.train_ratio
        shape = f"{config.batch_size} x {config.batch_length} at train_ratio {config.train_ratio:g}"
        train, million = "not measured", "not measured"
        if name == "cpu":
            where = f"{task['env_id']} at {task['batch_size']} x {task['batch_length']}"
            link = "[learn_profile](benchmarks/learn_profile/README.md)"
            train = f"{step['median_s']:.2f} s, {step['flops'] / 1e9:.1f} GFLOP ({where}, {link})"
            days = 1e6 / task["env_steps_per_s"] / 86400
            million = f"{days:.1f} days ({task['env_steps_per_s']:.1f} env steps/s in learn())"
        elif name == "small-memory":
            seconds = popgym["train_step_ms"] / 1e3
            train = (f"not measured at its exact sizes; {seconds:.1f} s at the nearest size timed "
                     "(popgym512, 4 x 1024; [speed](benchmarks/speed/README.md))")  # fmt: skip
            million = f"at least {seconds / per_step * 1e6 / 86400:.1f} days (train steps alone)"
        lines.append(f"| `{name}` | {train} | {per_step:g} ({shape}) | {million} | "
                     f"{build_s(name)} | not measured |")  # fmt: skip
    return "\n".join(lines)
