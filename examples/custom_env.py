"""Train R2I on a memory environment of your own: a T-maze.

    python examples/custom_env.py           # 20k env steps with preset="cpu"
    python examples/custom_env.py --quick   # a smoke run (what CI runs)

The T-maze (Bakker, NIPS 2001): a sign at the start of a corridor says which arm of the T at
its end pays. The sign is visible only in the first cell, so the agent must remember it all the
way down the corridor. Any gymnasium env works with R2I; this file shows what a good one does:
declared spaces, ``reset(seed=...)`` through ``self.np_random``, ``terminated`` for a real
end and a ``TimeLimit`` (``truncated``) for running out of time, and a ``render`` method.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from typing import Any

import gymnasium as gym
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gymnasium_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from r2i_agent import R2I

SIGN_LEFT, SIGN_RIGHT, CORRIDOR, JUNCTION = 0, 1, 2, 3
FORWARD, LEFT, RIGHT, BACK = 0, 1, 2, 3
QUICK = dict(batch_size=2, batch_length=8, learning_starts=32, train_ratio=16)


class TMaze(gym.Env):
    """A corridor of ``length`` cells ending in a junction.

    Observations (``Discrete(4)``): the sign (0 = left pays, 1 = right pays) in the first
    cell, 2 in the corridor, 3 at the junction. Actions (``Discrete(4)``): forward, left,
    right, back. At the junction, left or right ends the episode (``terminated``) with reward
    +1 for the arm the sign named and -1 for the other; elsewhere they do nothing.
    """

    metadata = {"render_modes": ["ansi"], "render_fps": 4}
    observation_space = spaces.Discrete(4)
    action_space = spaces.Discrete(4)

    def __init__(self, length: int = 5, render_mode: str | None = None) -> None:
        if length < 1:
            raise ValueError(f"length must be >= 1, got {length}")
        self.length = length
        self.render_mode = render_mode
        self.position = 0
        self.sign = SIGN_LEFT

    def _observation(self) -> int:
        if self.position == 0:
            return self.sign
        return JUNCTION if self.position == self.length else CORRIDOR

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[int, dict]:
        super().reset(seed=seed)
        self.position = 0
        self.sign = int(self.np_random.integers(2))
        return self._observation(), {}

    def step(self, action: Any) -> tuple[int, float, bool, bool, dict]:
        action = int(action)
        if self.position == self.length and action in (LEFT, RIGHT):
            correct = (action == LEFT) == (self.sign == SIGN_LEFT)
            return self._observation(), 1.0 if correct else -1.0, True, False, {}
        if action == FORWARD:
            self.position = min(self.position + 1, self.length)
        elif action == BACK:
            self.position = max(self.position - 1, 0)
        return self._observation(), 0.0, False, False, {}

    def render(self) -> str | None:
        if self.render_mode != "ansi":
            return None
        cells = ["L" if self.sign == SIGN_LEFT else "R"] + ["."] * self.length
        cells[self.position] = "@"
        return "".join(cells) + "<"


ENV_ID = "TMaze-v0"
if ENV_ID not in gym.registry:
    # A TimeLimit ends episodes that never reach a decision: those end `truncated`, and R2I
    # learns not to treat them as terminal.
    gym.register(ENV_ID, entry_point=TMaze, max_episode_steps=40, kwargs={"length": 5})


def main(argv: Sequence[str] | None = None) -> float:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a smoke run for CI")
    args = parser.parse_args(argv)
    steps, episodes = (120, 3) if args.quick else (20_000, 50)

    # Check the env against both checkers before training on it.
    gymnasium_check_env(gym.make(ENV_ID, render_mode="ansi").unwrapped)
    sb3_check_env(TMaze())

    model = R2I(ENV_ID, preset="cpu", seed=0, **(QUICK if args.quick else {}))
    model.learn(steps, progress_bar=not args.quick)
    eval_env = make_vec_env(ENV_ID, n_envs=1, seed=1)
    mean, std = evaluate_policy(model, eval_env, n_eval_episodes=episodes)
    print(f"T-maze: mean return {mean:+.2f} +/- {std:.2f} over {episodes} episodes")
    print("(+1 always right; 0 on average for an agent that forgets the sign)")
    eval_env.close()
    return float(mean)


if __name__ == "__main__":
    main()
