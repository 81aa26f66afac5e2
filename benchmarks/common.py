"""Helpers shared by the benchmark scripts: the machine description and agent runs.

The scripts import this module as ``common`` after putting their own folder first on
``sys.path``, so that works both for ``python benchmarks/x.py`` and for tests that load a
script with ``importlib.util.spec_from_file_location``.

Agent runs (used by ``memory.py`` and ``popgym.py``):

* :class:`AgentSpec` names an agent and how to build it: ``R2I`` (``algo="r2i"``) or
  sb3-contrib's ``RecurrentPPO("MlpLstmPolicy", env)`` (``algo="recurrent-ppo"``).
* :func:`run_agent` trains one agent on one env id for a budget of env steps, in chunks of
  ``eval_every`` steps, and after every chunk evaluates it with SB3's ``evaluate_policy``
  (deterministic, ``n_episodes`` episodes, on a fresh env with a fixed seed, so every agent and
  every evaluation point sees the same episodes).
* :func:`run_grid` does that for every (task, agent, seed) and saves the JSON after each run.
* :func:`run_benchmark` is a whole run of such a script: its JSON header, the grid, the plot.

Figures: :func:`pyplot` (matplotlib with the Agg backend) and :func:`save_figure`.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import pathlib
import platform
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any, TypeVar

EVAL_SEED_OFFSET = 10_000
"""Evaluation envs are seeded ``EVAL_SEED_OFFSET + seed``, apart from the training env."""
# One folder per study (``results/<study>/``, the script's name), each with a README.md saying
# what was asked, the command, the commit and the verdict; superseded runs go in its history/.
RESULTS = pathlib.Path(__file__).parent / "results"
T = TypeVar("T")


class PlanError(ValueError):
    """A run plan that cannot be carried out as asked (unknown task or agent, bad budget)."""


# --------------------------------------------------------------------------- machine


# DreamerV3's world-model loss on the cpu preset's sizes (the cpu preset's departures undone:
# heads on (z, h), a zero-initialised twohot reward head, KL_rep 0.1, KL_dyn into the model).
PAPER_LOSS = {
    "head_features": "output",
    "reward_head": "twohot",
    "reward_outscale": 0.0,
    "reward_norm_floor": 0.0,
    "rep_scale": 0.1,
    "prior_stop_grad": False,
}


def _cpu_model() -> str:
    cpu = platform.processor() or "unknown"
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return cpu


def load_average() -> list[float] | None:
    """The 1, 5 and 15 minute load averages, or ``None`` where the OS has none."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def machine_info() -> dict[str, Any]:
    """CPU, cores, load, platform, Python, the JAX stack and JAX's backend and device."""
    import flax
    import jax
    import optax

    device = jax.devices()[0]
    return {
        "cpu_model": _cpu_model(),
        "cpu_count": os.cpu_count(),
        "affinity_cores": len(os.sched_getaffinity(0)),
        "load_average": load_average(),
        "platform": platform.platform(),
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "jaxlib": getattr(jax.lib, "__version__", None),
        "flax": flax.__version__,
        "optax": optax.__version__,
        "backend": jax.default_backend(),
        "device": str(device),
        "device_kind": device.device_kind,
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
    }


def code_version() -> dict[str, Any]:
    """The git commit of the checkout and the tracked files modified in it (``git`` needed)."""
    import subprocess

    root = pathlib.Path(__file__).resolve().parents[1]

    def git(*args: str) -> str:
        return subprocess.run(["git", *args], cwd=root, capture_output=True, text=True,
                              check=True).stdout.strip()  # fmt: skip

    try:
        modified = git("status", "--porcelain", "--untracked-files=no").splitlines()
        return {"commit": git("rev-parse", "HEAD"), "modified": [m.split()[-1] for m in modified]}
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "modified": None}


def limit_torch_threads(n: int = 1) -> int:
    """Run torch (RecurrentPPO) on ``n`` intra-op threads; return the number set.

    On this project's shared 2-core machine torch's default (2 threads) made a 256-step
    ``RecurrentPPO.learn`` take 63 s instead of 1.3 s: the threads spin against other jobs.
    """
    import torch

    torch.set_num_threads(n)
    return torch.get_num_threads()


# --------------------------------------------------------------------------- agents


@dataclass(frozen=True)
class AgentSpec:
    """An agent of a benchmark: its reported ``name``, its ``algo`` and constructor kwargs.

    For ``algo="r2i"`` the kwargs go to ``R2I(env_id, seed=seed, **kwargs)`` (``preset``,
    ``sequence_model``, config overrides); for ``algo="recurrent-ppo"`` to
    ``RecurrentPPO("MlpLstmPolicy", env, seed=seed, **kwargs)`` (empty: the defaults).
    """

    name: str
    algo: str
    kwargs: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.algo not in ("r2i", "recurrent-ppo"):
            raise ValueError(f"algo must be 'r2i' or 'recurrent-ppo', got {self.algo!r}.")

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready description."""
        return asdict(self)


def needs_one_hot(env_id: str) -> bool:
    """Whether ``env_id`` observes ``Discrete``/``MultiDiscrete`` values.

    RecurrentPPO gets those one-hot encoded by ``OneHotObservation`` (the encoding SB3's own
    preprocessing applies): SB3 2.x sizes its flatten layer with ``sum(nvec)``, a numpy int
    that ``torch.nn.LSTM`` rejects for ``MultiDiscrete`` spaces. R2I one-hots them itself.
    """
    import gymnasium as gym
    from gymnasium import spaces

    import r2i_agent  # noqa: F401  (registers the r2i/ ids)

    env = gym.make(env_id)
    try:
        return isinstance(env.observation_space, spaces.Discrete | spaces.MultiDiscrete)
    finally:
        env.close()


def make_env(env_id: str, seed: int, one_hot: bool = False) -> Any:
    """A one-env SB3 ``DummyVecEnv`` of ``env_id`` (``Monitor``-wrapped), seeded ``seed``."""
    from stable_baselines3.common.env_util import make_vec_env

    import r2i_agent  # noqa: F401  (registers the r2i/ ids)

    wrapper = None
    if one_hot:
        from r2i_agent.wrappers.observation import OneHotObservation

        wrapper = OneHotObservation
    return make_vec_env(env_id, n_envs=1, seed=seed, wrapper_class=wrapper)


def build_agent(spec: AgentSpec, env_id: str, seed: int) -> Any:
    """The untrained model of ``spec`` on ``env_id`` with ``seed``."""
    if spec.algo == "r2i":
        from r2i_agent import R2I

        return R2I(env_id, seed=seed, **spec.kwargs)
    from sb3_contrib import RecurrentPPO

    env = make_env(env_id, seed, one_hot=needs_one_hot(env_id))
    return RecurrentPPO("MlpLstmPolicy", env, seed=seed, **spec.kwargs)


def evaluate(model: Any, env_id: str, seed: int, n_episodes: int, one_hot: bool) -> dict:
    """``evaluate_policy`` over ``n_episodes`` deterministic episodes on a fresh env.

    The recurrent state is carried by ``evaluate_policy`` (it passes ``state`` and
    ``episode_start`` to ``predict``). Returns the per-episode returns and lengths, their
    mean and standard deviation.
    """
    import numpy as np
    from stable_baselines3.common.evaluation import evaluate_policy

    env = make_env(env_id, EVAL_SEED_OFFSET + seed, one_hot=one_hot)
    try:
        returns, lengths = evaluate_policy(
            model, env, n_eval_episodes=n_episodes, deterministic=True,
            return_episode_rewards=True,
        )  # fmt: skip
    finally:
        env.close()
    returns = [float(r) for r in returns]
    return {
        "mean_return": float(np.mean(returns)),
        "std_return": float(np.std(returns)),
        "returns": returns,
        "lengths": [int(n) for n in lengths],
    }


def checkpoints(budget: int, eval_every: int) -> list[int]:
    """Env-step counts at which to evaluate: every ``eval_every`` steps, and at ``budget``."""
    if budget < 1 or eval_every < 1:
        raise ValueError(f"budget and eval_every must be positive, got {budget}, {eval_every}.")
    points = list(range(eval_every, budget, eval_every))
    return [*points, budget]


def ppo_rollout(spec: AgentSpec) -> int:
    """Env steps in one RecurrentPPO rollout (``n_steps``, SB3's default 2048, one env)."""
    return int(spec.kwargs.get("n_steps", 2048))


def check_plan(specs: Sequence[AgentSpec], budget: int, eval_every: int) -> None:
    """Raise :class:`PlanError` unless every RecurrentPPO chunk is a whole number of rollouts.

    RecurrentPPO collects whole ``n_steps`` rollouts, so an evaluation point that is not a
    multiple of ``n_steps`` would give it more env steps than the other agents.
    """
    for spec in specs:
        if spec.algo != "recurrent-ppo":
            continue
        rollout = ppo_rollout(spec)
        bad = [p for p in checkpoints(budget, eval_every) if p % rollout]
        if bad:
            raise PlanError(
                f"RecurrentPPO collects {rollout}-step rollouts; evaluation points {bad} are not "
                "multiples of it (choose --steps as a multiple of the evaluation interval "
                f"{eval_every})."
            )


def run_agent(
    spec: AgentSpec,
    env_id: str,
    seed: int,
    budget: int,
    eval_every: int,
    n_episodes: int,
    eval_at_start: bool = False,
    on_eval: Callable[[dict[str, Any]], None] | None = None,
    checkpoint: pathlib.Path | None = None,
) -> dict[str, Any]:
    """Train ``spec`` on ``env_id`` for ``budget`` env steps, evaluating along the way.

    Training runs in chunks (``learn(chunk, reset_num_timesteps=False)``) that end at
    :func:`checkpoints`; each is followed by :func:`evaluate`. RecurrentPPO collects whole
    rollouts, so for it every chunk must be a multiple of ``n_steps`` (checked), which keeps
    the env-step count the same for every agent.

    :param on_eval: called after every evaluation with the record so far (``partial``
        true until the budget is spent), so that a stopped run keeps its curve.
    :param checkpoint: (R2I) a folder: after every evaluation the model, its replay and the
        record so far are saved there, and a run that finds them there continues from them
        (``R2I.load``, ``load_replay_buffer``, ``learn(..., reset_num_timesteps=False)``) in
        a fresh env seeded apart; the record lists each ``resumed_at`` env step.
    :return: ``env_steps`` (the model's real ``num_timesteps``), ``final_return`` (the last
        evaluation's mean), ``curve`` (one point per evaluation), ``wall_s`` (build, training
        and evaluation), ``train_s``, ``eval_s``.
    """
    points = checkpoints(budget, eval_every)
    check_plan([spec], budget, eval_every)
    one_hot = spec.algo == "recurrent-ppo" and needs_one_hot(env_id)
    t_start = time.perf_counter()
    saved = _load_checkpoint(checkpoint, env_id, seed) if spec.algo == "r2i" else None
    model = build_agent(spec, env_id, seed) if saved is None else saved[0]
    build_s = time.perf_counter() - t_start
    # R2I's settings after its preset resolved them (the cpu preset sizes its windows per env).
    config = getattr(model, "config", None)
    resolved = None
    if config is not None and hasattr(config, "batch_length"):
        wm = config.world_model
        resolved = {"preset": config.preset, "batch_size": config.batch_size,
                    "batch_length": config.batch_length,
                    "train_ratio": config.train_ratio, "sequence_model": wm.sequence_model,
                    "units": wm.units, "deter": wm.deter}  # fmt: skip
        if wm.sequence_model == "s3m":
            resolved.update(n_layers=wm.ssm.n_layers, state_size=wm.ssm.state_size)
    train_s = eval_s = earlier_s = 0.0
    curve: list[dict[str, Any]] = []
    resumed: list[int] = []
    if saved is not None:  # the record so far of a run that stopped
        before = saved[1]
        curve, resumed = list(before["curve"]), [*before.get("resumed_at", []),
                                                 int(model.num_timesteps)]  # fmt: skip
        train_s, eval_s, earlier_s = before["train_s"], before["eval_s"], before["wall_s"]

    def record_eval() -> None:
        nonlocal eval_s
        t = time.perf_counter()
        ev = evaluate(model, env_id, seed, n_episodes, one_hot)
        eval_s += time.perf_counter() - t
        curve.append({"env_steps": int(model.num_timesteps),
                      "elapsed_s": earlier_s + time.perf_counter() - t_start, **ev})  # fmt: skip
        if checkpoint is not None and spec.algo == "r2i":
            _save_checkpoint(checkpoint, model, record())
        if on_eval is not None:
            on_eval({**record(), "partial": int(model.num_timesteps) < budget})

    def record() -> dict[str, Any]:
        return {
            "agent": spec.name,
            "algo": spec.algo,
            "env_id": env_id,
            "seed": seed,
            "env_steps": int(model.num_timesteps),
            "final_return": curve[-1]["mean_return"],
            "wall_s": earlier_s + time.perf_counter() - t_start,
            "resumed_at": resumed,
            "build_s": build_s,
            "train_s": train_s,
            "eval_s": eval_s,
            # gradient steps (SB3 counter; R2I: WM + actor + critic)
            "n_updates": int(getattr(model, "_n_updates", 0)),
            "eval_episodes": n_episodes,
            "budget_env_steps": budget,
            "one_hot_observations": one_hot,
            "resolved": resolved,
            "curve": list(curve),
        }

    done = int(model.num_timesteps) if saved is not None else 0
    if eval_at_start and saved is None:
        record_eval()
    for point in (p for p in points if p > done):
        t = time.perf_counter()
        model.learn(point - done, reset_num_timesteps=done == 0)
        train_s += time.perf_counter() - t
        done = point
        record_eval()
    model.env.close()
    return record()


def _checkpoint_files(folder: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path, pathlib.Path]:
    return folder / "model.zip", folder / "replay", folder / "record.json"


def _save_checkpoint(folder: pathlib.Path, model: Any, record: dict[str, Any]) -> None:
    """The model, its replay, then the record (last: a record names a complete save)."""
    folder.mkdir(parents=True, exist_ok=True)
    model_path, replay_path, record_path = _checkpoint_files(folder)
    model.save(model_path)
    model.save_replay_buffer(replay_path)
    write_json(record_path, record)


def _load_checkpoint(
    folder: pathlib.Path | None, env_id: str, seed: int
) -> tuple[Any, dict[str, Any]] | None:
    """(the saved model with its replay, on a fresh env, its record), or None if none."""
    if folder is None or not _checkpoint_files(folder)[2].exists():
        return None
    from r2i_agent import R2I

    model_path, replay_path, record_path = _checkpoint_files(folder)
    record = json.loads(record_path.read_text())
    # A fresh env seeded apart: re-seeding with ``seed`` would replay the run's first episodes.
    env = make_env(env_id, seed + 7919 * (1 + len(record.get("resumed_at", []))))
    model = R2I.load(model_path, env=env)
    model.load_replay_buffer(replay_path.with_suffix(".pkl"))
    print(f"resuming {record['agent']} on {env_id} seed {seed} from "
          f"{model.num_timesteps} env steps ({folder})", flush=True)  # fmt: skip
    return model, record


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
    :param finish: adds the script's own fields (``task``, ``success``, ...) to a record.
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


def write_json(path: pathlib.Path, result: dict[str, Any]) -> None:
    """Write ``result`` as indented JSON (atomically: a temporary file, then a rename)."""
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(result, indent=1, default=str) + "\n")
    tmp.replace(path)


def study_dir(study: str) -> pathlib.Path:
    """``benchmarks/results/<study>``: where the script ``<study>.py`` writes by default."""
    return RESULTS / study


def variant_key(overrides: dict[str, Any], key: str | None, base: str) -> str:
    """The short file name of a run with config ``overrides``: ``key`` when one is given, else
    ``base`` for no overrides and ``base-<6 hex digits of the overrides>`` otherwise.

    The overrides themselves are recorded inside the JSON, never spelt out in the file name.
    """
    if key is not None:
        if not key or not all(c.isalnum() or c in "-_." for c in key) or key.startswith("."):
            raise ValueError(f"--key takes letters, digits, '-', '_' and '.', not {key!r}")
        return key
    if not overrides:
        return base
    digest = hashlib.sha1(json.dumps(overrides, sort_keys=True).encode()).hexdigest()[:6]
    return f"{base}-{digest}"


def command_line(script: str, argv: Sequence[str] | None) -> str:
    """The command for the JSON: ``python benchmarks/<script> <args>``."""
    args = list(sys.argv[1:] if argv is None else argv)
    return " ".join(["python", f"benchmarks/{script}", *args])


def mean_sd(values: Sequence[float]) -> str:
    """``"m ± s"`` (population sd) of ``values``, or ``"m"`` for a single one."""
    import numpy as np

    if len(values) == 1:
        return f"{values[0]:.2f}"
    return f"{np.mean(values):.2f} ± {np.std(values):.2f}"


def run_benchmark(
    name: str,
    mode: str,
    plan: dict[str, Any],
    out: str | os.PathLike[str],
    agents: Callable[[dict[str, Any], dict[str, Any]], list[AgentSpec]],
    finish: Callable[[dict[str, Any]], dict[str, Any]],
    plot: Callable[[dict[str, Any], pathlib.Path], None],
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
    :param finish: adds the script's own fields to each record.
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
        write_json(out / f"{name}.json", result)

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
    plot: Callable[[dict[str, Any], pathlib.Path], None], command: str | None = None,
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
    write_json(out / f"{name}.json", result)
    plot(result, out / f"{name}.png")
    return result


def select(
    kind: str, items: list[T], names: Sequence[str] | None, name: Callable[[T], str]
) -> list[T]:
    """The ``items`` whose ``name`` is in ``names`` (all of them if ``names`` is None), in order.

    Raises :class:`PlanError` naming the unknown ones and the choices.
    """
    if names is None:
        return items
    known = [name(item) for item in items]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        raise PlanError(f"unknown {kind} name(s) {unknown or list(names)}; this mode has: "
                         f"{', '.join(known)}.")  # fmt: skip
    return [item for item in items if name(item) in names]


def comma_list(text: str) -> list[str]:
    """``"a,b"`` -> ``["a", "b"]`` (an argparse type)."""
    return [part.strip() for part in text.split(",") if part.strip()]


def seed_arg(text: str) -> int | list[int]:
    """``--seeds``: ``"3"`` is a count (seeds 0, 1, 2); ``"1,2"`` names the seeds, and ``"2,"``
    names seed 2 alone."""
    try:
        return [int(s) for s in text.split(",") if s] if "," in text else int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--seeds takes a count or a list like 1,2, not {text!r}"
        ) from None


def add_run_arguments(parser: argparse.ArgumentParser, train_ratio_default: str) -> None:
    """Add ``--out``, ``--steps``, ``--seeds``, ``--r2i-train-ratio``, ``--tasks`` and
    ``--agents`` (agent benchmarks)."""
    parser.add_argument("--out", default=None, help="default: benchmarks/results/<script name>")
    parser.add_argument("--steps", type=int, default=None, help="env-step budget per run")
    help = "K: seeds 0 .. K-1; or a comma-separated list of seeds, such as 1,2 (or 2, alone)"
    parser.add_argument("--seeds", type=seed_arg, default=None, help=help)
    help = f"R2I replayed steps per env step ({train_ratio_default})"
    parser.add_argument("--r2i-train-ratio", type=float, default=None, help=help)
    only = "comma-separated {} names: run only these of the mode's {}s"
    parser.add_argument("--tasks", type=comma_list, help=only.format("task", "task"))
    parser.add_argument("--agents", type=comma_list, help=only.format("agent", "agent"))
    merge = "instead of running, combine earlier runs of one plan (other tasks or seeds)"
    parser.add_argument("--merge", nargs="+", metavar="JSON", help=merge)


def run_main(
    name: str,
    parser: argparse.ArgumentParser,
    argv: Sequence[str] | None,
    mode: Callable[[argparse.Namespace], str],
    run: Callable[..., dict[str, Any]],
    markdown: Callable[[dict[str, Any]], str],
    plot: Callable[[dict[str, Any], pathlib.Path], None],
    merge_free: Sequence[str] = (),
    merge_order: tuple[Sequence[str], Sequence[str]] = ((), ()),
    options: Sequence[str] = (),
) -> dict[str, Any]:
    """Parse ``argv``, call ``run`` in the mode ``mode(args)`` picks (or, with ``--merge``,
    :func:`merge_results`), print its report.

    ``parser`` has the options of :func:`add_run_arguments`; ``run`` takes ``(mode, out, steps,
    seeds, r2i_train_ratio, command, only_tasks, only_agents)``; ``merge_free`` and
    ``merge_order`` go to :func:`merge_results` as ``free`` and ``order``; ``options`` names
    further parsed arguments passed to ``run`` as keywords. Returns the result.
    """
    args = parser.parse_args(argv)
    args.out = args.out or str(study_dir(name))
    command = command_line(f"{name}.py", argv)
    try:
        if args.merge:
            parts = [load_result(path) for path in args.merge]
            result = merge_results(name, parts, args.out, plot, command, merge_free, merge_order)
        else:
            result = run(mode(args), args.out, args.steps, args.seeds, args.r2i_train_ratio,
                         command, args.tasks, args.agents,
                         **{name: getattr(args, name) for name in options})  # fmt: skip
    except PlanError as err:  # an unknown --tasks / --agents name, a budget PPO cannot keep
        parser.error(str(err))
    print_report(result, markdown(result), args.out, name)
    return result


def print_report(result: dict[str, Any], table: str, out: str, name: str) -> None:
    """Print a run's markdown ``table``, its wall time and the files it wrote."""
    print(table)
    print(f"\nwall {result['wall_s']:.0f} s; wrote {out}/{name}.json and {name}.png")


def op_times(
    compiled: Any, args: tuple, calls: int, part_of: Callable[[str], str]
) -> dict[str, float]:
    """Seconds per call of a compiled JAX function's XLA ops, summed by ``part_of(op_name)``
    (the ``op_name`` metadata, i.e. the jitted function's named scopes and modules), from one
    ``jax.profiler`` trace of ``calls`` calls after a warm-up call."""
    import collections
    import glob
    import gzip
    import re
    import tempfile

    import jax

    pattern = r"^\s+%([\w.\-]+) = .*?metadata=\{op_name=\"([^\"]+)\""
    names = {m.group(1): m.group(2) for m in re.finditer(pattern, compiled.as_text(), re.M)}
    jax.block_until_ready(compiled(*args))
    with tempfile.TemporaryDirectory() as folder:
        jax.profiler.start_trace(folder)
        for _ in range(calls):
            jax.block_until_ready(compiled(*args))
        jax.profiler.stop_trace()
        trace = sorted(glob.glob(f"{folder}/plugins/profile/*/*.trace.json.gz"))[-1]
        with gzip.open(trace) as file:
            events = json.load(file)["traceEvents"]
    seconds: collections.Counter[str] = collections.Counter()
    for event in events:
        if event.get("ph") == "X" and event.get("name") in names:
            seconds[part_of(names[event["name"]])] += event["dur"] / 1e6 / calls
    return dict(seconds.most_common())


def pyplot() -> Any:
    """``matplotlib.pyplot`` with the non-interactive Agg backend selected."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def save_figure(fig: Any, path: str | os.PathLike[str], dpi: int = 100) -> None:
    """Lay ``fig`` out tightly, save it to ``path`` at ``dpi`` and close it."""
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    pyplot().close(fig)
