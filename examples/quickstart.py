"""Quickstart: train R2I on a bundled memory task, save it, load it back and evaluate it.

    python examples/quickstart.py           # MemoryLength-10 with preset="cpu"
    python examples/quickstart.py --quick   # a seconds-long smoke run (what CI runs)

MemoryLength-10 (bsuite memory_len): the first observation shows a context bit, the agent
must report it 10 steps later; +1 if right, -1 if wrong. An agent without memory scores 0.
"""

from __future__ import annotations

import argparse
import pathlib
import tempfile
from collections.abc import Sequence

import numpy as np
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from r2i_agent import R2I, resolve_env_id

# --quick: a tiny replay batch and an early start of training, so that the run takes seconds.
QUICK = dict(batch_size=2, batch_length=8, learning_starts=32, train_ratio=16)


def main(argv: Sequence[str] | None = None) -> float:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run for CI")
    parser.add_argument("--out", default=None, help="folder for the model (default: a temp dir)")
    args = parser.parse_args(argv)

    if args.quick:
        env_name, steps, episodes, overrides = "RepeatPrevious-Easy", 120, 2, QUICK
    else:
        env_name, steps, episodes, overrides = "MemoryLength-10", 20_000, 100, {}

    # 1. Train. Any config field can be passed as a keyword (see r2i_agent.config).
    model = R2I(env_name, preset="cpu", seed=0, verbose=0 if args.quick else 1, **overrides)
    model.learn(total_timesteps=steps, progress_bar=not args.quick)

    # 2. Save and load (SB3's zip format; the weights are torch tensors).
    with tempfile.TemporaryDirectory() as tmp:
        out = pathlib.Path(args.out or tmp)
        model.save(out / "r2i_quickstart.zip")
        loaded = R2I.load(out / "r2i_quickstart.zip")
        print(f"Saved and reloaded {out / 'r2i_quickstart.zip'}")

    # 3. Evaluate: evaluate_policy passes the recurrent state, so the agent keeps its memory.
    eval_env = make_vec_env(resolve_env_id(env_name), n_envs=1, seed=1)
    mean, std = evaluate_policy(loaded, eval_env, n_eval_episodes=episodes, deterministic=True)
    print(f"{env_name}: mean return {mean:.2f} +/- {std:.2f} over {episodes} episodes")

    # 4. The same loop by hand: thread `state`, and pass the previous `dones` as episode_start.
    obs = eval_env.reset()
    state, episode_start, episode_return = None, np.ones(eval_env.num_envs, bool), 0.0
    while True:
        action, state = loaded.predict(
            obs, state=state, episode_start=episode_start, deterministic=True
        )
        obs, rewards, dones, _ = eval_env.step(action)
        episode_start = dones
        episode_return += float(rewards[0])
        if dones[0]:
            break
    print(f"One episode by hand: return {episode_return:.2f}")
    eval_env.close()
    return float(mean)


if __name__ == "__main__":
    main()
