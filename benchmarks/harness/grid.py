"""The one grid runner of the learning studies: every (task, agent, seed) of a plan.

A study (``memory``, ``popgym``, ``long_memory``) is a :class:`GridStudy`: its plan per mode
(``tasks``, ``seeds``, ``steps``, ``eval_every``, the ``r2i`` and ``ppo`` kwargs and the
evaluation ``episodes``), its agents, the fields it adds to each record, its markdown and its
plot. :meth:`GridStudy.run` is a whole run of one mode (:func:`run_benchmark`: the JSON header,
:func:`run_grid` over the grid, the plot), and :meth:`GridStudy.main` its command line,
``--merge`` included (:func:`merge_results`).
"""

from __future__ import annotations

import argparse
import json
import os
import pathlib
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

from . import output
from .agents import EVAL_SEED_OFFSET, AgentSpec, check_plan, checkpoints, run_agent
from .args import (
    PlanError,
    add_checkpoint_arguments,
    add_mode_flags,
    add_run_arguments,
    chosen_mode,
    select,
)
from .machine import code_version, limit_torch_threads, load_average, machine_info

Plot = Callable[[dict[str, Any], pathlib.Path], None]


def run_grid(
    tasks: Sequence[tuple[str, str]],
    agents: Sequence[AgentSpec],
    seeds: Sequence[int],
    budget: int,
    eval_every: int,
    episodes: Callable[[str], int],
    finish: Callable[[dict[str, Any]], dict[str, Any]],
    save: Callable[[list[dict[str, Any]]], None],
    eval_at_start: bool = False,
    adapt: Callable[[str, AgentSpec], AgentSpec] | None = None,
    checkpoint_dir: pathlib.Path | None = None,
) -> list[dict[str, Any]]:
    """:func:`run_agent` for every ``(task name, env id)`` x agent x seed.

    :param episodes: evaluation episodes for a task name.
    :param finish: adds the study's own fields (``task``, ``success``, ...) to a record.
    :param save: called with all records so far after every run (partial results survive).
    :param adapt: the spec to run on an env id (default: the spec as given); each record keeps
        the ``kwargs`` it ran with.
    :param checkpoint_dir: each R2I run checkpoints to (and resumes from)
        ``<checkpoint_dir>/<agent>-<task>-s<seed>`` (see :func:`run_agent`).

    ``save`` also runs after every evaluation, with the run in progress as its last record
    (``partial: true``), so a stopped benchmark keeps every curve point it measured.
    """
    check_plan(agents, budget, eval_every)
    records: list[dict[str, Any]] = []
    total = len(tasks) * len(agents) * len(seeds)
    for task, env_id in tasks:
        for base in agents:
            spec = adapt(env_id, base) if adapt else base
            for seed in seeds:

                def on_eval(
                    partial: dict[str, Any], task: str = task, spec: AgentSpec = spec
                ) -> None:
                    kwargs = dict(spec.kwargs)
                    save([*records, finish({"task": task, **partial, "kwargs": kwargs})])

                folder = None
                if checkpoint_dir is not None:
                    folder = pathlib.Path(checkpoint_dir) / f"{spec.name}-{task}-s{seed}"
                rec = run_agent(spec, env_id, seed, budget, eval_every, episodes(task),
                                eval_at_start, on_eval, folder)  # fmt: skip
                rec = finish({"task": task, **rec, "kwargs": dict(spec.kwargs)})
                rec["load_average_after"] = load_average()
                records.append(rec)
                save(records)
                print(f"[{len(records)}/{total}] {spec.name} {task} seed {seed}: final return "
                      f"{rec['final_return']:.3f} after {rec['env_steps']} env steps, "
                      f"{rec['wall_s']:.0f} s", flush=True)  # fmt: skip
    return records


def run_benchmark(
    name: str,
    mode: str,
    plan: dict[str, Any],
    out: str | os.PathLike[str],
    agents: Callable[[dict[str, Any], dict[str, Any]], list[AgentSpec]],
    finish: Callable[[dict[str, Any]], dict[str, Any]],
    plot: Plot,
    steps: int | None = None,
    seeds: int | list[int] | None = None,
    r2i_train_ratio: float | None = None,
    command: str | None = None,
    extra: dict[str, Any] | None = None,
    eval_at_start: bool = False,
    adapt: Callable[[str, AgentSpec], AgentSpec] | None = None,
    only_tasks: Sequence[str] | None = None,
    only_agents: Sequence[str] | None = None,
    checkpoint_dir: pathlib.Path | None = None,
    eval_every: int | None = None,
) -> dict[str, Any]:
    """Run the agent benchmark ``name`` in ``mode``; write ``<out>/<name>.json`` and ``.png``.

    :param plan: the mode's ``tasks``, ``seeds``, ``steps``, ``eval_every``, ``r2i`` and
        ``ppo`` kwargs and ``episodes`` (a number, or a dict keyed by the task family, the
        task name before its last ``-``).
    :param agents: the agent specs from the R2I and RecurrentPPO kwargs.
    :param finish: adds the study's own fields to each record.
    :param extra: more header fields (before ``records``), such as a success rule.
    :param eval_at_start: evaluate before training too (an evaluation point at 0 steps).
    :param adapt: per env id, the spec to run (see :func:`run_grid`).
    :param only_tasks: run only these of the mode's task names (``--tasks``).
    :param only_agents: run only these of the agents (``--agents``).
    :param checkpoint_dir: where R2I runs checkpoint and resume (see :func:`run_grid`).
    :param eval_every: env steps between evaluations instead of the mode's.
    :return: the result written to the JSON.
    """
    t0 = time.perf_counter()
    if eval_every:
        plan = {**plan, "eval_every": int(eval_every)}
    budget = int(steps or plan["steps"])
    r2i = dict(plan["r2i"])
    if r2i_train_ratio is not None:
        r2i["train_ratio"] = float(r2i_train_ratio)
    tasks = select("task", list(plan["tasks"]), only_tasks, lambda t: t[0])
    specs = select("agent", agents(r2i, plan["ppo"]), only_agents, lambda a: a.name)
    out = pathlib.Path(out)  # only once the plan's names are known good
    out.mkdir(parents=True, exist_ok=True)
    torch_threads = limit_torch_threads(1)
    seed_list = list(seeds) if isinstance(seeds, list) else list(range(seeds or plan["seeds"]))
    points = checkpoints(budget, plan["eval_every"])
    result: dict[str, Any] = {
        "benchmark": name,
        "command": command or f"{name}.run({mode!r})",
        "mode": mode,
        "started": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        "machine": machine_info(),
        "code": code_version(),
        "torch_threads": torch_threads,
        "budget": {
            "env_steps": budget,
            "eval_every": plan["eval_every"],
            "eval_points": [0, *points] if eval_at_start else points,
            "eval_episodes": plan["episodes"],
            "eval": "stable_baselines3 evaluate_policy, deterministic=True, fresh env seeded "
            f"{EVAL_SEED_OFFSET} + seed",
            "seeds": seed_list,
            "tasks": [t for t, _ in tasks],
        },
        "agents": [s.to_dict() for s in specs],
        **(extra or {}),
        "records": [],
    }

    def save(records: list[dict[str, Any]]) -> None:
        result["records"] = records
        result["wall_s"] = time.perf_counter() - t0
        output.write_json(out / f"{name}.json", result)

    def episodes(task: str) -> int:
        per_task = plan["episodes"]
        return per_task[task.rsplit("-", 1)[0]] if isinstance(per_task, dict) else per_task

    records = run_grid(tasks, specs, seed_list, budget, plan["eval_every"],
                       episodes=episodes, finish=finish, save=save,
                       eval_at_start=eval_at_start, adapt=adapt,
                       checkpoint_dir=checkpoint_dir)  # fmt: skip
    result["load_average_end"] = load_average()
    save(records)
    plot(result, out / f"{name}.png")
    return result


def load_result(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A result JSON written by :func:`run_benchmark`; :class:`PlanError` if it is not one."""
    try:
        result = json.loads(pathlib.Path(path).read_text())
        keys = ("benchmark", "budget", "agents", "records")
        if not isinstance(result, dict) or any(key not in result for key in keys):
            raise ValueError(f"not a benchmark result (it needs the keys {', '.join(keys)})")
        return result
    except (OSError, ValueError) as err:
        raise PlanError(f"cannot read benchmark result {str(path)!r}: {err}") from None


RUN_FIELDS = ("command", "code", "started", "wall_s", "machine", "load_average_end")


def merge_results(
    name: str, parts: Sequence[dict[str, Any]], out: str | os.PathLike[str],
    plot: Plot, command: str | None = None,
    free: Sequence[str] = (), order: tuple[Sequence[str], Sequence[str]] = ((), ()),
) -> dict[str, Any]:  # fmt: skip
    """Combine runs of one plan (same mode and budget; other tasks, seeds or agents) into one.

    ``free`` names budget fields the parts may differ in (``long_memory.py``: ``env_steps``
    and ``eval_points``, since each record keeps its own ``budget_env_steps``); the merged
    header then lists every value seen.

    An agent in several parts must have the same kwargs in each. Each part's run fields
    (command, code, machine, wall time) go to ``merged_from``; a part that is itself a merge
    brings its own entries. The records, each (agent, task, seed) at most once, are ordered by
    task, agent and seed: the names in ``order`` (the plan's tasks, then its agents) first, in
    that order, then the others as first seen, so readers can keep the file's order. Writes
    ``<out>/<name>.json`` and ``.png``. Raises :class:`PlanError` if the parts are not runs of
    one plan.
    """
    if len(parts) < 2:
        raise PlanError("--merge needs at least two result files.")
    first = parts[0]

    def plan(result: dict[str, Any]) -> dict[str, Any]:
        budget = {k: v for k, v in result["budget"].items()
                  if k not in ("seeds", "tasks", *free)}  # fmt: skip
        return {"benchmark": result.get("benchmark"), "mode": result.get("mode"), **budget}

    agents: dict[str, dict[str, Any]] = {}
    for i, part in enumerate(parts):
        mine, ref = plan(part), {**plan(first), "benchmark": name}
        if mine != ref:
            diff = ", ".join(k for k in {**ref, **mine} if mine.get(k) != ref.get(k))
            raise PlanError(f"result {i} is not a run of the same {name} plan as the first "
                            f"(they differ in: {diff}).")  # fmt: skip
        for agent in part["agents"]:
            if agents.setdefault(agent["name"], agent) != agent:
                raise PlanError(f"agent {agent['name']!r} has other settings in result {i}.")
    records, seen = [], set()
    for part in parts:
        for rec in part["records"]:
            ident = (rec["agent"], rec["task"], rec["seed"])
            if ident in seen:
                raise PlanError(f"{ident} is in more than one of the merged results "
                                "(a duplicate run).")  # fmt: skip
            seen.add(ident)
            records.append(rec)

    def planned(names: Sequence[str], plan_names: Sequence[str]) -> list[str]:
        return sorted(dict.fromkeys(names), key=lambda n: (
            plan_names.index(n) if n in plan_names else len(plan_names)))  # fmt: skip

    tasks = planned([t for part in parts for t in part["budget"]["tasks"]], order[0])
    agents = {n: agents[n] for n in planned(list(agents), order[1])}
    seeds = sorted({s for part in parts for s in part["budget"]["seeds"]})
    rank = {agent_name: i for i, agent_name in enumerate(agents)}
    records.sort(key=lambda r: (tasks.index(r["task"]), rank[r["agent"]], r["seed"]))
    extra = {k: v for k, v in first.items() if k not in (*RUN_FIELDS, "budget", "records")}
    result = {
        **extra,
        "command": " + ".join(part["command"] for part in parts),
        "merge_command": command,
        "machine": first["machine"],
        "merged_from": [
            run
            for part in parts
            for run in part.get("merged_from") or [{k: part.get(k) for k in RUN_FIELDS}]
        ],
        "wall_s": sum(part["wall_s"] for part in parts),
        "budget": {
            **first["budget"],
            "tasks": tasks,
            "seeds": seeds,
            **{k: [part["budget"].get(k) for part in parts] for k in free},
        },
        "agents": list(agents.values()),
        "records": records,
    }
    out = pathlib.Path(out)
    out.mkdir(parents=True, exist_ok=True)
    output.write_json(out / f"{name}.json", result)
    plot(result, out / f"{name}.png")
    return result


@dataclass(frozen=True)
class GridStudy:
    """A learning study over a (task, agent, seed) grid: what is particular to it, and its run.

    :param name: the study (its module, its results folder, its JSON's and plot's stem).
    :param doc: the study's module docstring (its first line is the ``--help`` description).
    :param modes: per mode, the plan :func:`run_benchmark` runs.
    :param agents: the agent specs from a plan's R2I and RecurrentPPO kwargs.
    :param finish: adds the study's own fields to each record.
    :param markdown: the printed table of a result.
    :param plot: writes a result's figure.
    :param flags: ``(mode, help)`` per command-line switch; the first one given wins.
    :param default_mode: the mode without a switch.
    :param exclusive_flags: whether the switches exclude one another.
    :param train_ratio_default: ``--r2i-train-ratio``'s default, for its help.
    :param extra: more header fields, such as a success rule.
    :param eval_at_start: evaluate before training too (an evaluation point at 0 steps).
    :param adapt: per env id, the R2I spec to run (see :func:`run_grid`) ...
    :param plain_modes: ... except in these modes, which run the specs as given.
    :param long_runs: add ``--eval-every`` and ``--checkpoint-dir`` to the command line.
    :param merge_free: budget fields that merged runs may differ in (see :func:`merge_results`).
    :param merge_in_plan_order: ``--merge`` orders the records by the default mode's tasks and
        the agents, not as first seen.
    """

    name: str
    doc: str
    modes: dict[str, dict[str, Any]]
    agents: Callable[[dict[str, Any], dict[str, Any]], list[AgentSpec]]
    finish: Callable[[dict[str, Any]], dict[str, Any]]
    markdown: Callable[[dict[str, Any]], str]
    plot: Plot
    flags: tuple[tuple[str, str], ...]
    default_mode: str
    exclusive_flags: bool = False
    train_ratio_default: str = "default 8"
    extra: dict[str, Any] = field(default_factory=dict)
    eval_at_start: bool = False
    adapt: Callable[[str, AgentSpec], AgentSpec] | None = None
    plain_modes: tuple[str, ...] = ()
    long_runs: bool = False
    merge_free: tuple[str, ...] = ()
    merge_in_plan_order: bool = False

    def run(
        self,
        mode: str,
        out: str | os.PathLike[str],
        steps: int | None = None,
        seeds: int | list[int] | None = None,
        r2i_train_ratio: float | None = None,
        command: str | None = None,
        only_tasks: Sequence[str] | None = None,
        only_agents: Sequence[str] | None = None,
        checkpoint_dir: str | os.PathLike[str] | None = None,
        eval_every: int | None = None,
    ) -> dict[str, Any]:
        """Run ``mode``; write ``<out>/<name>.json`` and ``.png``; return the result.

        ``only_tasks`` / ``only_agents`` restrict the mode's grid to those task / agent names;
        the rest are :func:`run_benchmark`'s.
        """
        return run_benchmark(
            self.name, mode, self.modes[mode], out, self.agents, self.finish, self.plot, steps,
            seeds, r2i_train_ratio, command, extra=dict(self.extra),
            eval_at_start=self.eval_at_start,
            adapt=None if mode in self.plain_modes else self.adapt,
            only_tasks=only_tasks, only_agents=only_agents,
            checkpoint_dir=None if checkpoint_dir is None else pathlib.Path(checkpoint_dir),
            eval_every=eval_every,
        )  # fmt: skip

    def merge_order(self) -> tuple[list[str], list[str]]:
        """The task and agent names ``--merge`` orders the records by (none: as first seen)."""
        if not self.merge_in_plan_order:
            return [], []
        tasks = [t for t, _ in self.modes[self.default_mode]["tasks"]]
        return tasks, [a.name for a in self.agents({}, {})]

    def parser(self) -> argparse.ArgumentParser:
        """The study's command line: its mode switches, then the grid's options."""
        parser = argparse.ArgumentParser(description=self.doc.splitlines()[0])
        add_mode_flags(parser, self.flags, self.exclusive_flags)
        add_run_arguments(parser, self.train_ratio_default)
        if self.long_runs:
            add_checkpoint_arguments(parser)
        return parser

    def main(self, argv: Sequence[str] | None = None) -> dict[str, Any]:
        """Parse ``argv``, run the mode its switches pick (or, with ``--merge``, combine earlier
        runs), print the report; return the result. A plan that cannot run (an unknown
        ``--tasks`` or ``--agents`` name, a budget RecurrentPPO cannot keep) is a usage error."""
        parser = self.parser()
        args = parser.parse_args(argv)
        args.out = args.out or str(output.study_dir(self.name))
        command = output.command_line(self.name, argv)
        try:
            if args.merge:
                parts = [load_result(path) for path in args.merge]
                result = merge_results(self.name, parts, args.out, self.plot, command,
                                       self.merge_free, self.merge_order())  # fmt: skip
            else:
                options = {}
                if self.long_runs:
                    options = {"checkpoint_dir": args.checkpoint_dir, "eval_every": args.eval_every}
                result = self.run(chosen_mode(args, self.flags, self.default_mode), args.out,
                                  args.steps, args.seeds, args.r2i_train_ratio, command,
                                  args.tasks, args.agents, **options)  # fmt: skip
        except PlanError as err:
            parser.error(str(err))
        output.print_report(result, self.markdown(result), args.out, self.name)
        return result
