"""The generated parts of README.md and the docs, and the check that they are current.

    python tools/generated.py           # rewrite every block from its source
    python tools/generated.py --check   # exit 1, naming each stale block

A block is the text between the lines ``<!-- NAME:start -->`` and ``<!-- NAME:end -->`` of a
file. :data:`BLOCKS` lists each block with the function that writes it: the README's "what
works, on what hardware" table from the committed results in ``benchmarks/results/``, the
environments table of ``docs/environments.md`` from the registry
(``examples/make_env_table.py``), and the index of the studies (benchmarks/README.md and
docs/benchmarks.md) from the study folders' READMEs. The tests call :func:`stale_blocks`, so
a block that no longer matches its source fails them. A single number in running text is a
figure instead (``tools/figures.py``), which this command rewrites and checks too.

The studies' own markdown comes from their modules (``benchmarks.<study>``, imported by name: the
repository's root must be importable, as it is under pytest and with ``python -m``; run as a
script, :func:`main` puts it first on the path).
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import json
import re
import statistics
import sys
import warnings
from collections.abc import Callable
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"


def _block_pattern(name: str) -> re.Pattern[str]:
    return re.compile(
        rf"(<!-- {re.escape(name)}:start -->\n)(.*?)(<!-- {re.escape(name)}:end -->)", re.S
    )


def read_block(text: str, name: str) -> str:
    """The content of block ``name`` in ``text`` (without its marker lines)."""
    match = _block_pattern(name).search(text)
    if match is None:
        raise KeyError(f"no <!-- {name}:start --> ... <!-- {name}:end --> block")
    return match.group(2)


def replace_block(text: str, name: str, content: str) -> str:
    """``text`` with block ``name``'s content replaced by ``content``."""
    read_block(text, name)  # raises if the markers are missing
    body = content.rstrip("\n") + "\n"
    return _block_pattern(name).sub(lambda m: m.group(1) + body + m.group(3), text, count=1)


# ----------------------------------------------------------------------------- the env table


def _module(path: Path) -> Any:
    """A script of this repository, loaded as a module."""
    spec = importlib.util.spec_from_file_location(path.stem, path)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def env_table() -> str:
    """The bundled environments table, built from the registry by examples/make_env_table.py."""
    module = _module(ROOT / "examples" / "make_env_table.py")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return module.make_table()


# ------------------------------------------------------------------- the "what works" table


def _load(rel: str) -> dict[str, Any]:
    return json.loads((RESULTS / rel).read_text(encoding="utf-8"))


def _hardware(machine: dict[str, Any]) -> str:
    if machine.get("backend", "cpu") == "cpu":
        return f"{machine.get('cpu_count', '?')}-core CPU"
    return str(machine.get("device_kind") or machine.get("backend"))


def _solved(records: list[dict[str, Any]], agent: str, task: str) -> tuple[int, int]:
    runs = [r for r in records if r["agent"] == agent and r["task"] == task]
    return sum(bool(r["success"]) for r in runs), len(runs)


def _memory_rows() -> list[list[str]]:
    data = _load("memory/memory.json")
    records, hw = data["records"], _hardware(data["machine"])
    tasks = sorted({r["task"] for r in records}, key=lambda t: int(t.split("-")[-1]))
    steps = max(r["env_steps"] for r in records)
    rows = []
    for task in tasks:
        cells = []
        for agent, label in (("r2i", "R2I"), ("dreamerv3-gru", "GRU"), ("recurrent-ppo", "PPO")):
            won, runs = _solved(records, agent, task)
            cells.append(f"{label} {won}/{runs}")
        rows.append([task, hw, "seeds solved: " + ", ".join(cells), f"{steps:,}", "memory"])
    return rows


# A MemoryLength run without a target counts as solved at MemoryLength-200's target success.
SOLVED = 0.8


def _long_memory_rows() -> list[list[str]]:
    data = _load("long_memory/long_memory.json")
    records, hw, targets = data["records"], _hardware(data["machine"]), data["targets"]
    names = {"r2i": "R2I", "dreamerv3-gru": "GRU", "r2i-paper-loss": "paper-loss R2I",
             "recurrent-ppo": "PPO"}  # fmt: skip
    rows = []
    tasks = list(dict.fromkeys(r["task"] for r in records))
    for task in tasks:  # the plan's order, which long_memory.py --merge writes
        runs = [r for r in records if r["task"] == task]
        steps = "/".join(sorted({f"{r['env_steps']:,}" for r in runs}))
        cells = []
        for agent, label in names.items():
            mine = [r for r in runs if r["agent"] == agent]
            if not mine:
                continue
            if mine[0].get("success") is not None:
                won = sum(r["success"] >= targets.get(task, SOLVED) for r in mine)
                cells.append(f"{label} {won}/{len(mine)}")
            else:
                returns = ", ".join(f"{r['final_return']:.2f}" for r in mine)
                cells.append(f"{label} return {returns}")
        what = "seeds solved: " if runs[0].get("success") is not None else ""
        target = f" (target {targets[task]})" if task in targets else ""
        rows.append([task, hw, what + ", ".join(cells) + target, steps, "long_memory"])
    return rows


def _sized_rows() -> list[list[str]]:
    """long_memory's runs at the sized cpu preset (issue 30): one row per task."""
    rows: dict[str, list[dict[str, Any]]] = {}
    machine, targets = None, _benchmark("long_memory").TARGETS
    for path in sorted((RESULTS / "long_memory").glob("sized_*.json")):
        data = json.loads(path.read_text(encoding="utf-8"))
        machine = machine or data["machine"]
        for r in data["records"]:
            rows.setdefault(r["task"], []).append(r)
    out = []
    for task, runs in rows.items():
        cells = []
        for r in runs:
            size = r["resolved"]
            shape = (f"{size['n_layers']} x P {size['state_size']} x H {size['units']}"
                     if size["sequence_model"] == "s3m" else f"GRU {size['units']}")  # fmt: skip
            goal = targets.get(task, SOLVED)  # the task's own target
            first = next((p["env_steps"] for p in r["curve"] if p["mean_return"] >= goal), None)
            reached = f", first >= {goal:g} at {first:,}" if first else ""
            stop = ", stopped" if r.get("partial") else ""
            cells.append(f"{r['agent']} ({shape}, train_ratio {size['train_ratio']:g}) seed "
                         f"{r['seed']}: return {r['final_return']:.2f}{reached}{stop}")  # fmt: skip
        steps = "/".join(f"{r['env_steps']:,}" for r in runs)
        out.append([task, _hardware(machine), "; ".join(cells), steps, "long_memory"])
    return out


def sized_runs() -> str:
    """long_memory's sized runs (issue 30): each JSON's command and its curves."""
    long_memory = _benchmark("long_memory")
    lines = []
    for path in sorted((RESULTS / "long_memory").glob("sized_*.json")):
        data = json.loads(path.read_text(encoding="utf-8"))
        commits = ", ".join(sorted({(r.get("commit") or "?")[:7] for r in data["records"]}))
        command = _harness().module_command(data["command"])  # as it runs today
        lines += [f"`{path.name}`: `{command}` at {commits}, on "
                  f"{data['machine']['cpu_model']} (one core, `taskset`).", "",
                  long_memory.markdown(data), ""]  # fmt: skip
    return "\n".join(lines)


def _profiled_cost(run: dict[str, Any]) -> float | None:
    """A sized GRU run's train-step seconds over the sized S3M's, where ``learn_profile
    --sized`` profiled both on the run's env and train_ratio; else ``None``."""
    rel = "learn_profile/learn_profile_sized.json"
    tasks = _load(rel)["tasks"] if (RESULTS / rel).exists() else []
    key = (run["env_id"], run["resolved"]["train_ratio"])
    s = {t["label"]: t["jitted"]["train_step"]["median_s"] for t in tasks
         if (t["env_id"], t["train_ratio"]) == key}  # fmt: skip
    return s[run["agent"]] / s["r2i-sized"] if {run["agent"], "r2i-sized"} <= set(s) else None


def memory_summary() -> str:
    """The README's sentences on how much R2I remembers on a CPU (issue 30), from the JSONs."""
    capacity = _benchmark("memory_capacity")
    records = _load("memory_capacity/memory_capacity.json")["records"]
    parts = [f"**How much R2I remembers on a CPU, at what cost against the GRU.** The world "
             f"model alone, scored on held-out RepeatPrevious-k sequences "
             f"([memory_capacity](benchmarks/results/memory_capacity/README.md)): "
             f"{capacity.verdict(records)}"]  # fmt: skip
    by_run: dict[tuple[str, str, float], list[dict[str, Any]]] = {}  # task, agent, ratio
    for path in sorted((RESULTS / "long_memory").glob("sized_*.json")):
        for r in json.loads(path.read_text(encoding="utf-8"))["records"]:
            by_run.setdefault((r["task"], r["agent"], -r["resolved"]["train_ratio"]), []).append(r)
    for (task, *_), runs in sorted(
        by_run.items(), key=lambda kv: (kv[0][0], kv[0][1] != "r2i-sized", kv[0][2])
    ):
        runs.sort(key=lambda r: r["seed"])
        size = runs[0]["resolved"]
        goal = _benchmark("long_memory").TARGETS[task]  # the target for the task
        firsts = [next((p["env_steps"] for p in r["curve"] if p["mean_return"] >= goal), None)
                  for r in runs]  # fmt: skip
        seeds = ", ".join(str(r["seed"]) for r in runs)
        returns = ", ".join(f"{r['final_return']:.2f}" for r in runs)
        steps = ", ".join(f"{r['env_steps']:,}{' (stopped)' * bool(r.get('partial'))}"
                          for r in runs)  # fmt: skip
        first = ", ".join(f"at {f:,}" if f else "never" for f in firsts)
        minutes = ", ".join(f"{r['wall_s'] / 60:.0f}" for r in runs)
        if size["sequence_model"] == "s3m":
            who = (f"The full agent with that S3M ({size['n_layers']} x P {size['state_size']} x "
                   f"H {size['units']}, train_ratio {size['train_ratio']:g})")  # fmt: skip
        elif (ratio := _profiled_cost(runs[0])) is not None:
            who = (f"The GRU at units = deter = {size['units']} (train_ratio "
                   f"{size['train_ratio']:g}; its train step {ratio:.2f}x the S3M's on this "
                   "task's spaces, "
                   "[learn_profile](benchmarks/results/learn_profile/README.md))")  # fmt: skip
        else:
            who = (f"The GRU of equal train-step cost (units = deter = {size['units']}, "
                   f"[agent_cost](benchmarks/results/agent_cost/README.md))")  # fmt: skip
        mean = ""
        if len(runs) > 1 and not any(r.get("partial") for r in runs):
            mean = f" (mean {statistics.fmean(r['final_return'] for r in runs):.2f})"
        parts.append(
            f"{who} on {task}, seed{'s' if len(runs) > 1 else ''} {seeds}: return {returns}"
            f"{mean} after {steps} env steps, first at its target {goal:g} or above: {first}; "
            f"{minutes} min on one core each."
        )
    ae, tr16 = (_load(f"cap_diagnosis/autoencode_{k}.json") for k in ("131k", "tr16"))
    parts.append(
        f"On Autoencode-Easy at train_ratio 64 its world model learnt its replay by heart: "
        f"balanced reward accuracy {ae['replay']['wm_reward_balanced']:.2f} on its own replay, "
        f"{ae['heldout_policy']['wm_reward_balanced']:.2f} on fresh sequences of its policy; "
        f"at 16, {tr16['heldout_policy']['wm_reward_balanced']:.2f} on fresh sequences "
        "([cap_diagnosis](benchmarks/results/cap_diagnosis/README.md))."
    )
    parts.append(
        "Rows below without a size are the unsized cpu preset (2 x P64 x H128, "
        "train_ratio 256; [cap_diagnosis](benchmarks/results/cap_diagnosis/README.md))."
    )
    return " ".join(parts)


def _capacity_row() -> list[str]:
    """memory_capacity's frontier in one row (issue 30)."""
    data = _load("memory_capacity/memory_capacity.json")
    best: dict[tuple[str, str, int], float] = {}
    for r in data["records"]:
        key = (r["config"], r["task"], r["seed"])
        best[key] = max(best.get(key, 0.0), r["reward_accuracy"])
    seeds: dict[tuple[str, str], list[float]] = {}
    for (config, task, _), value in best.items():
        seeds.setdefault((config, task), []).append(value)
    cells = []
    for (config, task), values in seeds.items():
        if task in ("repeat32", "repeat64"):
            span = f"{min(values):.3f}" if len(values) == 1 else (
                f"{min(values):.3f}-{max(values):.3f} over {len(values)} seeds")  # fmt: skip
            cells.append(f"{config} k={task.removeprefix('repeat')} {span}")
    result = "world model alone, held-out balanced reward accuracy (each seed's best): "
    return ["RepeatPrevious-k memory", "2-core CPU", result + ", ".join(cells), "-",
            "memory_capacity"]  # fmt: skip


def _core_curve_row() -> list[str]:
    data = _load("core_curve/A.json")
    last = data["curve"][-1]
    task = data["env_id"].split("/")[-1].removesuffix("-v0")
    result = f"R2I mean return {last['mean_return']:.2f} (target 0.9; 1 seed)"
    return [task, _hardware(data["machine"]), result, f"{last['env_steps']:,}", "core_curve"]


def _dmc_row() -> list[str]:
    data = _load("dmc_learning/dmc_learning.json")
    curve = ", ".join(f"{c['return']:.0f}" for c in data["curve"])
    steps = "/".join(f"{c['agent_steps']:,}" for c in data["curve"])
    result = f"R2I return {curve} (random actions: about 13)"
    return ["DMC cartpole-swingup", "2-core CPU", result, steps, "dmc_learning"]


def _speed_rows() -> list[list[str]]:
    rows = []
    for rel in ("speed/speed.json", "speed/gpu/speed.json"):
        if not (RESULTS / rel).exists():
            continue
        data = _load(rel)
        ratio = next(r for r in data["ratios"] if r["setting"] == "popgym512")
        train = {
            r["sequence_model"]: r["train_step_ms"] / 1000
            for r in data["records"]
            if r["setting"] == "popgym512" and r.get("scan", "parallel") == "parallel"
            and r.get("train_step_ms")
        }  # fmt: skip
        result = (
            f"train step {train['s3m']:.1f} s (GRU {train['gru']:.1f} s); world-model step "
            f"{ratio['gru_over_s3m_wm']:.1f}x the GRU's speed"
        )
        rows.append(
            ["POPGym sizes, 4 x 1024 batch", _hardware(data["machine"]), result, "-", "speed"]
        )
    return rows


def _soak_row() -> list[str]:
    data = _load("soak/soak.json")
    growth = " / ".join(f"{g['growth']:.1%}" for g in data["growth"])
    checks = data["load_checks"]
    result = (
        f"RSS growth {growth} (target <= {data['growth_target']:.0%}); "
        f"{sum(map(bool, checks))}/{len(checks)} save/load checks equal; SIGKILL and resume"
    )
    return [
        "100k-step soak",
        _hardware(data["machine"]),
        result,
        f"{data['final_env_steps']:,}",
        "soak",
    ]


# Studies whose committed runs predate the cpu preset's current actor-critic (core_curve's A).
EARLIER_PRESET = {"memory", "dmc_learning", "popgym"}


def status_table() -> str:
    """The README's "what works, on what hardware" table, from the committed results."""
    rows = [*_memory_rows(), *_long_memory_rows(), *_sized_rows(), _capacity_row(),
            _core_curve_row(), _dmc_row(), *_speed_rows(), _soak_row()]  # fmt: skip
    if not (RESULTS / "speed" / "gpu").exists():
        rows.append(["anything", "GPU", "not measured: no GPU run is committed", "-", "-"])
    for row in rows:
        if row[-1] in EARLIER_PRESET:
            row[2] += " \\*"
    lines = [
        "| task | hardware | result (cpu preset unless named) | env steps | results |",
        "|---|---|---|---|---|",
    ]
    by_task: dict[str, list[list[str]]] = {}
    for row in rows:  # one line per task, in first-seen order
        by_task.setdefault(row[0], []).append(row)
    for task, group in by_task.items():
        hw = ", ".join(dict.fromkeys(row[1] for row in group))
        steps = "; ".join(dict.fromkeys(row[3] for row in group))
        links = ", ".join(
            f"[{row[4]}](benchmarks/results/{row[4]}/README.md)" if row[4] != "-" else "-"
            for row in dict((row[4], row) for row in group).values()
        )
        if len({row[4] for row in group}) == 1:  # one study (its rows name their configs)
            result = "; ".join(row[2] for row in group)
        else:  # runs of several studies: each named
            result = "; ".join(f"{row[4]}: {row[2]}" for row in group)
        lines.append(f"| {task} | {hw} | {result} | {steps} | {links} |")
    lines += ["", "\\* measured with the cpu preset's earlier actor-critic (see the study)."]
    return "\n".join(lines)


# ------------------------------------------------------------------------ the study index

# The order of the study pages; a study not named here comes after these, alphabetically.
STUDY_ORDER = [
    "long_memory", "memory", "popgym", "core_curve", "memory_diagnosis", "xor_probe",
    "dmc_learning", "speed", "learn_profile", "predict_latency", "construction",
    "env_throughput", "soak",
]  # fmt: skip


def studies() -> list[str]:
    """The study folders of benchmarks/results that have a README.md, in page order."""
    found = [p.name for p in RESULTS.iterdir() if (p / "README.md").is_file()]
    rank = {name: i for i, name in enumerate(STUDY_ORDER)}
    return sorted(found, key=lambda name: (rank.get(name, len(rank)), name))


def _study_title(study: str) -> str:
    first = (RESULTS / study / "README.md").read_text(encoding="utf-8").splitlines()[0]
    return first.removeprefix("# ").split(": ", 1)[-1]


def studies_table(for_docs: bool = False) -> str:
    """The index of the studies: benchmarks/README.md's (with their modules) or the docs'."""
    if for_docs:
        lines = ["| study | what it measures |", "|---|---|"]
        for s in studies():
            lines.append(f"| [{s}](benchmarks/{s}/README.md) | {_study_title(s)} |")
    else:
        lines = ["| study (`python -m benchmarks.<study>`) | results | what it measures |",
                 "|---|---|---|"]  # fmt: skip
        for s in studies():
            link = f"[`results/{s}/`](results/{s}/README.md)"
            lines.append(f"| [`{s}`]({s}.py) | {link} | {_study_title(s)} |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------ the blocks


def presets_table() -> str:
    """The README's "Paper presets" table, from ``r2i_agent.config.PRESETS`` (issue 19), built
    by ``tools/preset_table.py``."""
    return _module(ROOT / "tools" / "preset_table.py").presets_table()


def _benchmark(name: str) -> Any:
    """The study ``benchmarks.<name>``, imported."""
    return importlib.import_module(f"benchmarks.{name}")


def _harness() -> Any:
    return importlib.import_module("benchmarks.harness")


def capacity_verdict() -> str:
    """The memory_capacity study's verdict and table, from its JSON (issue 30)."""
    capacity = _benchmark("memory_capacity")
    records = _load("memory_capacity/memory_capacity.json")["records"]
    limited = _load("memory_capacity/limited_data.json")["records"]
    return "\n".join([
        f"**Verdict.** {capacity.verdict(records)}", "",
        "Every run (held-out balanced reward accuracy; chance 0.5; a constant guess 0.5):", "",
        capacity.table(records), "",
        "With 32,768 train steps (each replayed about 94 times in 3000 updates) the cpu "
        "preset's world model scores its train windows far above held-out ones:", "",
        capacity.table_with_train(limited),
    ])  # fmt: skip


def cap_diagnosis_table() -> str:
    """The cap_diagnosis study's table, from its JSON files (issue 30, step 0)."""
    diagnosis = _benchmark("cap_diagnosis")
    reports = [json.loads(p.read_text(encoding="utf-8"))
               for p in sorted((RESULTS / "cap_diagnosis").glob("*.json"))]  # fmt: skip
    reports = [r for r in reports if r["k"] is not None]  # RepeatPrevious (Autoencode apart)
    baseline = [r for r in reports if r["key"] == "medium_8k"]
    others = sorted(
        (r for r in reports if r["key"] != "medium_8k"),
        key=lambda r: r["key"].startswith("medium_sized"),
    )  # the fix last
    return "\n".join([f"**Verdict.** {diagnosis.verdict(baseline + others)}", "",
                      diagnosis.table(baseline + others)])  # fmt: skip


def agent_cost_verdict() -> str:
    """The agent_cost study's verdict and table, from its JSON (issue 30, item 4)."""
    return _benchmark("agent_cost").verdict(_load("agent_cost/agent_cost.json"))


def fuzz_table() -> str:
    """The fuzz_files study's table, from its JSON (issue 33, item 3)."""
    return _benchmark("fuzz_files").markdown(_load("fuzz_files/fuzz_files.json"))


def speed_verdict() -> str:
    """The speed study's verdict, from its full run's and its cpu baseline run's JSON."""
    return _benchmark("speed").verdict(_load("speed/speed.json"), _load("speed/cpu-a6c955b.json"))


def presets_cost_table() -> str:
    """What each preset costs on this project's CPU (docs/presets.md), from the learn_profile,
    speed and construction JSONs and the presets' own batch shapes and train ratios."""
    return _module(ROOT / "tools" / "preset_table.py").presets_cost_table(
        _load("learn_profile/learn_profile.json"), _load("speed/speed.json"),
        _load("construction/construction.json"),
    )  # fmt: skip


def memory_sizes_table() -> str:
    """What the cpu preset's memory rule picks for every bundled family (docs/presets.md)."""
    records = _load("memory_capacity/memory_capacity.json")["records"]
    return _module(ROOT / "tools" / "preset_table.py").memory_sizes_table(records)


def blocks_table() -> str:
    """The table of every generated block (docs/development.md), from :data:`BLOCKS`."""
    lines = ["| block | file | written by |", "|---|---|---|"]
    for file, name, make in BLOCKS:
        doc = " ".join((make.__doc__ or "").split()).split(" (")[0].rstrip(".")
        lines.append(f"| `{name}` | `{file}` | `{make.__name__}`: {doc} |")
    return "\n".join(lines)


def overlap_table() -> str:
    """docs/scaling.md: learn()'s env steps per second with the acting/training overlap off and
    on, by worker count, from the env_throughput JSON."""
    runs = _load("env_throughput/env_throughput.json")["learn"]
    rate = {(r["n_envs"], r["overlap"]): r["env_steps_per_s"] for r in runs}
    lines = ["| n_envs (workers) | overlap off | overlap on |", "|---|---|---|"]
    for n in sorted({n for n, _ in rate}):
        off, on = rate[n, False], rate[n, True]
        lines.append(f"| {n} | {off:.1f} env steps/s | {on:.1f} ({on / off:.2f}x) |")
    return "\n".join(lines)


def tensorboard_tags() -> str:
    """docs/ecosystem.md: the TensorBoard tags ``tests/test_tensorboard.py`` reads back."""
    tags = _module(ROOT / "tests" / "test_tensorboard.py").TAGS
    return "\n".join(["| tag | what it is |", "|---|---|",
                      *(f"| `{tag}` | {meaning} |" for tag, meaning in tags.items())])  # fmt: skip


def docs_studies_table() -> str:
    """The index of the studies, for the docs site (links to its Benchmarks pages)."""
    return studies_table(for_docs=True)


BLOCKS: list[tuple[str, str, Callable[[], str]]] = [
    ("README.md", "status", status_table),
    ("README.md", "presets", presets_table),
    ("README.md", "memory-summary", memory_summary),
    ("docs/environments.md", "envs", env_table),
    ("benchmarks/README.md", "studies", studies_table),
    ("docs/benchmarks.md", "studies", docs_studies_table),
    ("benchmarks/results/memory_capacity/README.md", "verdict", capacity_verdict),
    ("benchmarks/results/cap_diagnosis/README.md", "table", cap_diagnosis_table),
    ("docs/presets.md", "memory", memory_sizes_table),
    ("docs/presets.md", "costs", presets_cost_table),
    ("benchmarks/results/speed/README.md", "verdict", speed_verdict),
    ("benchmarks/results/agent_cost/README.md", "verdict", agent_cost_verdict),
    ("benchmarks/results/fuzz_files/README.md", "table", fuzz_table),
    ("docs/development.md", "blocks", blocks_table),
    ("benchmarks/results/long_memory/README.md", "sized", sized_runs),
    ("docs/scaling.md", "overlap", overlap_table),
    ("docs/ecosystem.md", "tensorboard-tags", tensorboard_tags),
]
"""(file relative to the repository root, block name, the function that writes its content)."""


def stale_blocks(only: str | None = None) -> list[str]:
    """``"file: block"`` for each block (or only the block named ``only``) that differs from
    what its function writes now."""
    stale = []
    for rel, name, make in BLOCKS:
        if only is not None and name != only:
            continue
        text = (ROOT / rel).read_text(encoding="utf-8")
        if read_block(text, name).rstrip("\n") != make().rstrip("\n"):
            stale.append(f"{rel}: {name}")
    return stale


def write_blocks() -> list[str]:
    """Rewrite every block; return the ones that changed."""
    changed = []
    for rel, name, make in BLOCKS:
        path = ROOT / rel
        text = path.read_text(encoding="utf-8")
        new = replace_block(text, name, make())
        if new != text:
            path.write_text(new, encoding="utf-8")
            changed.append(f"{rel}: {name}")
    return changed


def main(argv: list[str] | None = None) -> int:
    if str(ROOT) not in sys.path:  # ``python tools/generated.py``: import the studies by name
        sys.path.insert(0, str(ROOT))
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="only report stale blocks")
    args = parser.parse_args(argv)
    figures = _module(ROOT / "tools" / "figures.py")  # the figures quoted in prose
    if args.check:
        stale = stale_blocks()
        for block in stale:
            print(f"stale: {block} (run python tools/generated.py)", file=sys.stderr)
        return max(1 if stale else 0, figures.main(["--check"]))
    for block in write_blocks():
        print(f"rewrote {block}")
    return figures.main([])


if __name__ == "__main__":
    sys.exit(main())
