"""The "Paper presets" table of the README, generated from the presets (issue 19).

Every value is read from :data:`r2i_agent.config.PRESETS`; :data:`SOURCES` says where each
comes from (a paper table or an official config), and the ``cpu`` column marks this project's
own, measured departures. ``tools/generated.py`` writes :func:`presets_table` into README.md.
"""

from __future__ import annotations

from collections.abc import Callable

from r2i_agent.config import PRESETS, R2IConfig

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

# (row label, the value shown, the default source of the row).
ROWS: list[tuple[str, Cell, str]] = [
    ("S3M width H", lambda c: c.world_model.units, "T1"),
    ("h_t size", lambda c: c.world_model.deter, "T1"),
    ("x_t size per layer P", lambda c: c.world_model.ssm.state_size, "T1"),
    ("SSM layers", lambda c: c.world_model.ssm.n_layers, "T1"),
    ("HiPPO blocks, Δ range", lambda c: f"{c.world_model.ssm.n_blocks}, "
     f"[{c.world_model.ssm.dt_min:g}, {c.world_model.ssm.dt_max:g}]", "T2"),
    ("discretisation", lambda c: c.world_model.ssm.discretization, "T2"),
    ("C̃ init std", lambda c: {"r2i": "1/√(PH)", "s5": "1/√P"}[c.world_model.ssm.c_init], "code"),
    ("Re Λ clip", lambda c: "on" if c.world_model.ssm.clip_eigs else "off", "code"),
    ("latents", lambda c: f"{c.world_model.stoch} x {c.world_model.classes}", "T2"),
    ("encoder MLP", lambda c: f"{c.world_model.encoder_layers} x "
     f"{c.world_model.encoder_units}", "pop"),
    ("decoder MLP", lambda c: f"{c.world_model.decoder_layers} x "
     f"{c.world_model.decoder_units}", "pop"),
    ("reward, cont heads", lambda c: f"{c.world_model.head_layers} x "
     f"{c.world_model.head_units}", "pop"),
    ("CNN depth", lambda c: c.world_model.cnn_depth, "code"),
    ("symlog one-hots", lambda c: "yes" if c.world_model.symlog_onehot else "no", "code"),
    ("head inputs", lambda c: c.world_model.head_features, "code"),
    ("reward head", lambda c: c.world_model.reward_head, "code"),
    ("KL dyn / rep, free nats", lambda c: f"{c.world_model.dyn_scale} / "
     f"{c.world_model.rep_scale}, {c.world_model.free_nats:g}", "T2"),
    ("model lr / clip / wd", lambda c: f"{c.world_model.model_lr:g} / "
     f"{c.world_model.model_clip:g} / {c.world_model.model_weight_decay:g}", "T2"),
    ("batch", lambda c: f"{c.batch_size} x {c.batch_length}", "T2"),
    ("replay (FIFO)", lambda c: f"{c.buffer_size:.0e}".replace("e+0", "e"), "T2"),
    ("train_ratio", lambda c: f"{c.train_ratio:g}", "pop"),
    ("policy input", lambda c: c.actor_critic.policy_features, "§4"),
    ("actor, critic MLPs", lambda c: f"{c.actor_critic.actor_layers} x "
     f"{c.actor_critic.actor_units}", "pop"),
    ("actor / critic lr", lambda c: f"{c.actor_critic.actor_lr:g} / "
     f"{c.actor_critic.critic_lr:g}", "T2"),
    ("actor / critic clip", lambda c: f"{c.actor_critic.actor_clip:g} / "
     f"{c.actor_critic.critic_clip:g}", "T2"),
    ("entropy", lambda c: f"{c.actor_critic.entropy:g}", "T2"),
    ("γ, λ", lambda c: f"{c.actor_critic.gamma:.6g}, {c.actor_critic.lam:g}", "code"),
    ("imagination horizon, starts", lambda c: f"{c.actor_critic.imag_horizon}, "
     f"{c.actor_critic.imag_starts or 'all'}", "T2"),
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
        "KL dyn / rep, free nats", "model lr / clip / wd", "actor / critic lr",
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
