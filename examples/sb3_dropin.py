"""R2I as a Stable-Baselines3 drop-in: one SB3-style script, run with R2I and with sb3-contrib's
RecurrentPPO side by side, with EvalCallback and CheckpointCallback.

    python examples/sb3_dropin.py           # RepeatPrevious-Easy, 30k env steps each
    python examples/sb3_dropin.py --quick   # a smoke run (what CI runs)

Both algorithms are recurrent, so EvalCallback (through evaluate_policy) threads their hidden
state; the only line that differs between them is the constructor.
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile
from collections.abc import Callable, Sequence

from sb3_contrib import RecurrentPPO
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.callbacks import CheckpointCallback, EvalCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecEnv

from r2i_agent import R2I

ENV_ID = "r2i/RepeatPrevious-Easy-v0"
QUICK = dict(batch_size=2, batch_length=8, learning_starts=32, train_ratio=16)


def algorithms(quick: bool) -> dict[str, Callable[[VecEnv], BaseAlgorithm]]:
    """Name -> constructor taking the training env."""
    r2i_kwargs = dict(preset="cpu", **(QUICK if quick else {}))
    ppo_kwargs = dict(n_steps=32, batch_size=32, n_epochs=2) if quick else dict(n_steps=256)
    return {
        "R2I": lambda env: R2I("MlpPolicy", env, seed=0, **r2i_kwargs),
        "RecurrentPPO": lambda env: RecurrentPPO("MlpLstmPolicy", env, seed=0, **ppo_kwargs),
    }


def main(argv: Sequence[str] | None = None) -> dict[str, tuple[float, float]]:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run for CI")
    parser.add_argument("--out", default=None, help="folder for checkpoints (default: temp dir)")
    args = parser.parse_args(argv)
    steps, eval_freq, episodes = (64, 32, 1) if args.quick else (30_000, 5_000, 10)

    results: dict[str, tuple[float, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(args.out or tmp)
        for name, make_model in algorithms(args.quick).items():
            # ----- the SB3-style script: identical for both algorithms -----
            env = make_vec_env(ENV_ID, n_envs=1, seed=0)
            eval_env = make_vec_env(ENV_ID, n_envs=1, seed=1)
            model = make_model(env)
            callbacks = [
                EvalCallback(
                    eval_env,
                    eval_freq=eval_freq,
                    n_eval_episodes=episodes,
                    best_model_save_path=str(out / name),
                    log_path=str(out / name),
                    deterministic=True,
                ),
                # R2I has a replay buffer, so it is checkpointed too; RecurrentPPO has none.
                CheckpointCallback(
                    save_freq=eval_freq,
                    save_path=str(out / name / "checkpoints"),
                    name_prefix=name.lower(),
                    save_replay_buffer=True,
                ),
            ]
            model.learn(total_timesteps=steps, callback=callbacks, progress_bar=not args.quick)
            best = type(model).load(out / name / "best_model.zip")
            results[name] = evaluate_policy(best, eval_env, n_eval_episodes=episodes)
            checkpoints = sorted(p.name for p in (out / name / "checkpoints").iterdir())
            print(f"{name}: checkpoints {checkpoints}")
            env.close()
            eval_env.close()

    print(f"\n{'algorithm':<14} mean return (best model, {episodes} episodes)")
    for name, (mean, std) in results.items():
        print(f"{name:<14} {mean:+.3f} +/- {std:.3f}")
    return results


if __name__ == "__main__":
    main()
