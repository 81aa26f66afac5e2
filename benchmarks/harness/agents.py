"""One agent's run of a grid study: build it, train it for a budget, evaluate it on the way.

* :class:`AgentSpec` names an agent and how to build it: ``R2I`` (``algo="r2i"``) or
  sb3-contrib's ``RecurrentPPO("MlpLstmPolicy", env)`` (``algo="recurrent-ppo"``).
* :func:`run_agent` trains one agent on one env id for a budget of env steps, in chunks of
  ``eval_every`` steps, and after every chunk evaluates it with SB3's ``evaluate_policy``
  (deterministic, ``n_episodes`` episodes, on a fresh env with a fixed seed, so every agent and
  every evaluation point sees the same episodes). An R2I run can checkpoint after every
  evaluation and resume from it.
"""

from __future__ import annotations

import json
import pathlib
import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

from .args import PlanError
from .output import write_json

EVAL_SEED_OFFSET = 10_000
"""Evaluation envs are seeded ``EVAL_SEED_OFFSET + seed``, apart from the training env."""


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
