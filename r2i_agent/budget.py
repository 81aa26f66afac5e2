"""How long to train, and how long it will take: default budgets, episode horizons, ETAs.

``R2I(...).learn()`` without ``total_timesteps`` trains for :func:`default_budget` env steps:
a budget measured to be enough for that task and preset where one was measured
(``MEASURED``), otherwise the paper's budget for the env's suite (``SUITES``). The
:class:`LearnClock` times a ``learn`` call's acting and train steps and turns them into an
estimate of the wall time left.
"""

from __future__ import annotations

import contextlib
import warnings
from collections.abc import Collection
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from r2i_agent.config import R2IConfig

# (preset, env id) -> env steps measured to reach the task's target on this project's 2-core
# CPU, with the command that showed it.
MEASURED: dict[tuple[str, str], tuple[int, str]] = {
    ("cpu", "r2i/MemoryLength-10-v0"): (
        5_000,
        "mean return 1.00 after 5000 env steps, seeds 0 and 1 "
        "(tests/test_algorithm.py::test_memory_length_10_cpu_preset_learns)",
    ),
    ("cpu", "r2i/MemoryLength-30-v0"): (
        16_384,
        "success by 4096 env steps in a 16,384-step run (benchmarks/results/memory)",
    ),
    ("cpu", "r2i/MemoryLength-60-v0"): (
        16_384,
        "success by 6144 env steps in a 16,384-step run (benchmarks/results/memory)",
    ),
    ("cpu", "r2i/RepeatPrevious-Medium-v0"): (
        32_768,
        "mean return 1.00 from 12,288 env steps on, to 32,768, seed 0, and 0.99 and 1.00 at "
        "20,480 for seeds 1 and 2, with the S3M sized for its memory "
        "(benchmarks/results/long_memory/README.md, sized runs)",
    ),
    ("cpu", "r2i/RepeatPrevious-Hard-v0"): (
        40_960,
        "mean return 0.97, 0.96 and 0.97 at 40,960 env steps, seeds 0, 1 and 2, with the S3M "
        "sized for its memory (benchmarks/results/long_memory/README.md, sized runs)",
    ),
    ("cpu", "r2i/RepeatPrevious-Easy-v0"): (
        30_000,
        "mean return >= 0.9 after 30k env steps (tests/test_algorithm.py::"
        "test_repeat_previous_easy_cpu_preset_learns)",
    ),
}

# (preset, env id) -> config fields measured to matter for that task beyond the sizing rule
# (``R2IConfig.fit_memory_steps``), and the run that showed it. ``R2I(...)`` applies them
# when the preset sizes itself (``fit_memory``) and the user did not set the field.
MEASURED_SETTINGS: dict[tuple[str, str], tuple[dict[str, float], str]] = {
    ("cpu", "r2i/Autoencode-Easy-v0"): (
        {"train_ratio": 16.0},
        "at the sized S3M's train_ratio of 64 its world model learnt its replay by heart and "
        "the agent stayed at chance; at 16 it learns (benchmarks/results/long_memory/README.md, "
        "sized runs; benchmarks/results/cap_diagnosis/README.md)",
    ),
}


def measured_settings(
    preset: str, env_id: str | None, keep: Collection[str] = ()
) -> tuple[dict[str, float], str | None]:
    """The :data:`MEASURED_SETTINGS` of ``(preset, env_id)`` less the fields in ``keep`` (the
    user's own), and why; ``({}, None)`` when there are none."""
    settings, why = MEASURED_SETTINGS.get((preset, env_id or ""), ({}, None))
    settings = {name: value for name, value in settings.items() if name not in keep}
    return settings, why if settings else None


def fit_task(
    config: R2IConfig, env_id: str | None, memory_steps: int | None, keep: Collection[str] = ()
) -> tuple[R2IConfig, str | None]:
    """``config`` fitted to one task as ``R2I(env)`` does it: the :data:`MEASURED_SETTINGS` of
    ``(config.preset, env_id)`` when the preset sizes itself (``fit_memory``), then the
    sizing rule (``R2IConfig.fit_memory_steps``) for ``memory_steps``; fields in ``keep`` (the
    user's own) stay as they are. Returns the config and what changed, in words (``None``
    when the sizing rule changed nothing)."""
    tuned: dict[str, float] = {}
    if config.fit_memory:
        tuned, _ = measured_settings(config.preset, env_id, keep)
        config = config.override(**tuned)
    config, sized = config.fit_memory_steps(memory_steps, keep=set(keep) | set(tuned))
    if sized is not None and tuned:
        sized += f" ({', '.join(tuned)} measured for {env_id})"
    return config, sized


@dataclass(frozen=True)
class Suite:
    """A benchmark suite: how to recognise its env ids, and the paper's budget for it."""

    name: str
    prefixes: tuple[str, ...]
    env_steps: int
    source: str


SUITES: tuple[Suite, ...] = (
    Suite(
        "BSuite",
        ("r2i/MemoryLength-", "r2i/MemorySize-", "r2i/DiscountingChain-"),
        5_000_000,
        "the official R2I bsuite config's run.steps (5e6)",
    ),
    Suite(
        "Memory Maze",
        ("r2i/MemoryMaze-", "memory_maze:", "MemoryMaze-"),
        400_000_000,
        "paper §4.2 and the official mmaze config (400M env steps)",
    ),
    Suite("Atari 100k", ("ALE/", "r2i/atari-"), 400_000, "paper Appendix F (400K env steps)"),
    Suite("DMC", ("dm_control/", "r2i/dmc-"), 1_000_000, "DreamerV3's DMC budget (1M env steps)"),
    # Every other bundled r2i/ id is a POPGym task.
    Suite("POPGym", ("r2i/",), 10_000_000, "paper Appendix E (10M env steps)"),
)


def env_id(venv: Any) -> str | None:
    """The gymnasium id of a VecEnv's first env (``env.spec.id``), where it has one."""
    if venv is None:
        return None
    with contextlib.suppress(AttributeError, NotImplementedError, IndexError):
        return getattr(venv.get_attr("spec")[0], "id", None)
    return None


def default_budget(env_id: str | None, preset: str) -> tuple[int, str]:
    """The env steps ``learn()`` trains for without ``total_timesteps``, and why.

    :param env_id: the env's gymnasium id (``env.spec.id``); ``None`` for an env without one.
    :param preset: the config's preset name.
    :raises ValueError: when the env belongs to no known suite: there is nothing to default to.
    """
    if env_id is not None:
        if (preset, env_id) in MEASURED:
            steps, why = MEASURED[preset, env_id]
            return steps, f"measured for preset {preset!r}: {why}"
        for suite in SUITES:
            if env_id.startswith(suite.prefixes):
                return suite.env_steps, f"the paper's {suite.name} budget: {suite.source}"
    raise ValueError(
        f"R2I has no default budget for env {env_id!r} (not a bundled, Atari, DMC or Memory "
        "Maze id). Pass one: model.learn(total_timesteps=100_000)."
    )


def episode_steps(venv: Any) -> int | None:
    """The longest episode of ``venv``'s envs, or ``None`` when they do not say.

    Bundled envs declare ``max_episode_steps``; other envs are read from their registration's
    ``TimeLimit`` (``env.spec.max_episode_steps``).
    """
    for attr, read in (
        ("max_episode_steps", lambda value: value),
        ("spec", lambda spec: getattr(spec, "max_episode_steps", None)),
    ):
        try:
            values = [read(v) for v in venv.get_attr(attr)]
        except (AttributeError, NotImplementedError, TypeError):
            continue
        lengths = [int(v) for v in values if isinstance(v, int | float) and v and v > 0]
        if lengths:
            return max(lengths)
    return None


def memory_steps(venv: Any) -> int | None:
    """The most past observations ``venv``'s envs need at once (their ``memory_steps``: k for
    RepeatPrevious, the deck for Autoencode, the context bits for MemoryLength), or ``None``
    when they do not say."""
    try:
        # has_attr first: a SubprocVecEnv's worker dies on a get_attr it cannot answer.
        if not venv.has_attr("memory_steps"):
            return None
        values = venv.get_attr("memory_steps")
    except (AttributeError, NotImplementedError, TypeError):
        return None
    steps = [int(v) for v in values if isinstance(v, int) and not isinstance(v, bool) and v > 0]
    return max(steps) if steps else None


def format_duration(seconds: float) -> str:
    """``3725`` -> ``"1 h 02 min"``; ``"4.5 days"`` past two days; ``"45 s"`` under a minute."""
    if seconds >= 2 * 86400:
        return f"{seconds / 86400:.1f} days"
    if seconds >= 3600:
        return f"{int(seconds // 3600)} h {int(seconds % 3600 // 60):02d} min"
    if seconds >= 60:
        return f"{int(seconds // 60)} min {int(seconds % 60):02d} s"
    return f"{seconds:.0f} s"


class LearnClock:
    """Times one ``learn`` call's vector steps and train steps; estimates the time left.

    The first train step of a process compiles it, so its time is left out (``compiled``).
    """

    def __init__(self, n_envs: int, train_steps_per_env_step: float) -> None:
        self.n_envs = n_envs
        self.train_per_env_step = train_steps_per_env_step
        self.act_s = 0.0
        self.act_steps = 0
        self.train_s = 0.0
        self.train_steps = 0

    def acted(self, seconds: float, vector_steps: int = 1) -> None:
        self.act_s += seconds
        self.act_steps += vector_steps

    def trained(self, seconds: float, steps: int) -> None:
        self.train_s += seconds
        self.train_steps += steps

    def ready(self, min_train_steps: int = 2) -> bool:
        """Whether enough train steps are timed for an estimate."""
        return self.train_steps >= min_train_steps and self.act_steps > 0

    def remaining_s(self, env_steps_left: int) -> float:
        """Seconds for ``env_steps_left`` more env steps, acting and training."""
        vector_steps = env_steps_left / self.n_envs
        per_act = self.act_s / max(self.act_steps, 1)
        per_train = self.train_s / max(self.train_steps, 1)
        return vector_steps * per_act + env_steps_left * self.train_per_env_step * per_train

    def summary(self, env_steps_left: int) -> str:
        per_train = self.train_s / max(self.train_steps, 1)
        per_act = self.act_s / max(self.act_steps, 1)
        return (
            f"about {format_duration(self.remaining_s(env_steps_left))} left for "
            f"{env_steps_left:,} env steps ({per_train:.3g} s per train step, "
            f"{1e3 * per_act:.3g} ms per vector step)"
        )

    def report(
        self, env_steps_left: int, preset: str, on_cpu: bool, verbose: int, stacklevel: int = 2
    ) -> None:
        """Print the time left (``verbose >= 1``); warn, whatever ``verbose`` is, when a paper
        preset on a CPU needs more than an hour (``stacklevel`` points at the caller's call)."""
        text = self.summary(env_steps_left)
        if verbose >= 1:
            print(f"R2I: {text}.", flush=True)
        if preset != "cpu" and on_cpu and self.remaining_s(env_steps_left) > 3600:
            warnings.warn(
                f"R2I preset {preset!r} is the paper's, sized for a GPU, and JAX runs on a "
                f"CPU here: {text}. On a CPU use preset='cpu' (R2I(env, preset='cpu')).",
                UserWarning,
                stacklevel=stacklevel,
            )
