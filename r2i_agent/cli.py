"""The ``r2i`` command: train, evaluate, and list the bundled environments.

::

    r2i envs
    r2i train MemoryLength-10 --preset cpu --steps 20000 --out runs/ml10
    r2i eval runs/ml10/model.zip MemoryLength-10 --episodes 100

``r2i train`` shows a progress bar, and writes into ``--out`` the model (``model.zip``), the
logger's metrics (``metrics.csv``) and a learning curve (``learning_curve.png``); it ends by
evaluating the trained agent (with its memory) and printing the mean return.
"""

from __future__ import annotations

import argparse
import ast
import csv
import json
import os
import pathlib
import sys
from collections.abc import Sequence
from typing import Any

from r2i_agent.envs import bundled_envs, resolve_env_id

METRICS_FILE = "metrics.csv"
MODEL_FILE = "model.zip"
CURVE_FILE = "learning_curve.png"
RESULT_FILE = "result.json"


def parse_override(text: str) -> tuple[str, Any]:
    """``"batch_size=16"`` -> ``("batch_size", 16)``; values are Python literals or strings."""
    name, sep, value = text.partition("=")
    if not sep or not name:
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE, got {text!r}")
    try:
        parsed = ast.literal_eval(value)
    except (ValueError, SyntaxError):
        parsed = value
    return name.strip(), parsed


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="r2i",
        description="R2I (Recall to Imagine): train and evaluate memory agents.",
    )
    commands = parser.add_subparsers(dest="command", required=True)

    train = commands.add_parser("train", help="train an agent and save it with its metrics")
    train.add_argument("env", help="a bundled name (see `r2i envs`) or any gymnasium id")
    train.add_argument("--steps", type=int, default=20_000, help="env steps (default 20000)")
    train.add_argument(
        "--preset",
        default=None,
        help="small-memory, popgym, bsuite, small, medium-memory or cpu (default: cpu when JAX "
        "sees no GPU or TPU, else the paper's preset for the env's kind)",
    )
    train.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    train.add_argument("--n-envs", type=int, default=1, help="envs run side by side (default 1)")
    train.add_argument("--out", default="r2i-run", help="output folder (default ./r2i-run)")
    train.add_argument(
        "--eval-episodes", type=int, default=20, help="episodes of the final evaluation"
    )
    train.add_argument(
        "--set",
        dest="overrides",
        type=parse_override,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config field, e.g. --set train_ratio=128 (repeatable)",
    )
    train.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    train.add_argument(
        "--video",
        metavar="DIR",
        help="also record the final evaluation's first episode to DIR as MP4 (the video extra)",
    )

    evaluate = commands.add_parser("eval", help="evaluate a saved agent")
    evaluate.add_argument("model", help="a model.zip written by `r2i train` or R2I.save")
    evaluate.add_argument("env", help="a bundled name or gymnasium id with the model's spaces")
    evaluate.add_argument("--episodes", type=int, default=20, help="episodes (default 20)")
    evaluate.add_argument("--seed", type=int, default=0, help="seed of the eval env")
    evaluate.add_argument(
        "--stochastic", action="store_true", help="sample actions instead of the actor's mode"
    )
    evaluate.add_argument(
        "--video",
        metavar="DIR",
        help="record the episodes to DIR as MP4 (one file per episode; the video extra)",
    )

    commands.add_parser("envs", help="list the bundled environment ids")
    return parser


def envs_table() -> str:
    """The bundled ids as a text table: id, family and description."""
    rows = [(env.env_id, env.family, env.description) for env in bundled_envs()]
    widths = [max(len(row[i]) for row in [("id", "family", ""), *rows]) for i in range(2)]
    lines = [f"{'id':<{widths[0]}}  {'family':<{widths[1]}}  description"]
    lines.append(f"{'-' * widths[0]}  {'-' * widths[1]}  {'-' * 11}")
    lines += [f"{i:<{widths[0]}}  {f:<{widths[1]}}  {d}" for i, f, d in rows]
    lines.append(f"\n{len(rows)} environments. Short names work too: 'RepeatPrevious-Hard'.")
    return "\n".join(lines)


def make_eval_env(env_id: str, seed: int) -> Any:
    """One Monitor-wrapped copy of ``env_id`` in a DummyVecEnv, seeded."""
    from stable_baselines3.common.env_util import make_vec_env

    return make_vec_env(env_id, n_envs=1, seed=seed)


def evaluate_model(
    model: Any, venv: Any, episodes: int, deterministic: bool = True
) -> tuple[float, float]:
    """Mean and std of the episode returns, with the agent's memory threaded through."""
    from stable_baselines3.common.evaluation import evaluate_policy

    mean, std = evaluate_policy(model, venv, n_eval_episodes=episodes, deterministic=deterministic)
    return float(mean), float(std)


def read_metrics(path: pathlib.Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with path.open(newline="") as file:
        return list(csv.DictReader(file))


def plot_learning_curve(rows: list[dict[str, str]], path: pathlib.Path, title: str) -> None:
    """``rollout/ep_rew_mean`` against ``time/total_timesteps``, as a PNG (Agg backend)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    points = [
        (float(row["time/total_timesteps"]), float(row["rollout/ep_rew_mean"]))
        for row in rows
        if row.get("rollout/ep_rew_mean") and row.get("time/total_timesteps")
    ]
    figure, axes = plt.subplots(figsize=(6, 4))
    if points:
        steps, returns = zip(*points)
        axes.plot(steps, returns, marker="." if len(points) < 30 else None)
    else:
        axes.text(0.5, 0.5, "no episode finished yet", ha="center", va="center")
    axes.set_xlabel("env steps")
    axes.set_ylabel("mean episode return")
    axes.set_title(title)
    axes.grid(alpha=0.3)
    figure.tight_layout()
    figure.savefig(path, dpi=100)
    plt.close(figure)


def train_command(args: argparse.Namespace) -> int:
    from stable_baselines3.common.callbacks import LogEveryNTimesteps
    from stable_baselines3.common.logger import CSVOutputFormat, Logger

    from r2i_agent.algorithm import R2I
    from r2i_agent.build import cpu_preset_note

    env_id = resolve_env_id(args.env)
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    overrides = dict(args.overrides)
    model = R2I(
        env_id, preset=args.preset, seed=args.seed, n_envs=args.n_envs, verbose=0, **overrides
    )
    cpu_preset_note(model.preset, model.jax_device)
    print(
        f"Training R2I (preset {model.preset}) on {env_id} for {args.steps} env steps "
        f"with {model.n_envs} env(s); writing to {out}/"
    )
    metrics_path = out / METRICS_FILE
    model.set_logger(Logger(folder=str(out), output_formats=[CSVOutputFormat(str(metrics_path))]))
    every = max(args.steps // 100, model.n_envs)
    model.learn(
        args.steps,
        callback=LogEveryNTimesteps(n_steps=every),
        log_interval=None,
        progress_bar=not args.no_progress,
    )
    model.dump_logs()
    model.save(out / MODEL_FILE)
    plot_learning_curve(read_metrics(metrics_path), out / CURVE_FILE, f"R2I on {env_id}")
    eval_env = make_eval_env(env_id, args.seed + 10_000)
    mean, std = evaluate_model(model, eval_env, args.eval_episodes)
    eval_env.close()
    result = {
        "env": env_id,
        "preset": model.preset,
        "steps": model.num_timesteps,
        "eval_episodes": args.eval_episodes,
        "mean_return": float(mean),
        "std_return": float(std),
    }
    if args.video:
        result["videos"] = [str(p) for p in model.record_video(args.video, env_id, seed=args.seed)]
    (out / RESULT_FILE).write_text(json.dumps(result, indent=2) + "\n")
    print(f"Saved {out / MODEL_FILE}, {metrics_path} and {out / CURVE_FILE}.")
    print(
        f"Evaluation on {env_id}: mean return {mean:.3f} +/- {std:.3f} over "
        f"{args.eval_episodes} episodes."
    )
    return 0


def eval_command(args: argparse.Namespace) -> int:
    from r2i_agent.algorithm import R2I

    env_id = resolve_env_id(args.env)
    venv = make_eval_env(env_id, args.seed)
    model = R2I.load(args.model, env=venv)  # checks that the env has the model's spaces
    mean, std = evaluate_model(model, venv, args.episodes, deterministic=not args.stochastic)
    venv.close()
    print(
        f"Evaluation of {args.model} on {env_id}: mean return {mean:.3f} +/- {std:.3f} over "
        f"{args.episodes} episodes."
    )
    if args.video:
        files = model.record_video(
            args.video, env_id, args.episodes, seed=args.seed, deterministic=not args.stochastic
        )
        print(f"Recorded {len(files)} episode(s): {', '.join(str(f) for f in files)}")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the ``r2i`` command; returns the exit status (2 for a usage or input error)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command == "envs":
        try:
            print(envs_table())
        except BrokenPipeError:  # `r2i envs | head`
            os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    try:
        if args.command == "train":
            return train_command(args)
        return eval_command(args)
    except (ValueError, TypeError, FileNotFoundError, ImportError) as error:
        print(f"r2i {args.command}: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
