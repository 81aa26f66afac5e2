"""Issue 3 "Learning": the core loop (``Learner``) with the ``cpu`` preset solves a POPGym task.

MemoryLength-10 runs in the default suite through the R2I face
(``tests/test_algorithm.py::test_memory_length_10_cpu_preset_learns``). RepeatPrevious-Easy
takes longer on 2 CPU cores and is marked slow: ``pytest -m slow tests/test_learning.py``
(it reached 0.910 at the evaluation after 20k env steps, in 18 minutes on 2 shared cores).
"""

from __future__ import annotations

import gymnasium as gym
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv

import r2i_agent  # noqa: F401  (registers the envs)
from r2i_agent.config import get_preset
from r2i_agent.train import Learner, evaluate

EVAL_EVERY = 5_000  # env steps between evaluations
BUDGET = 60_000  # env steps; the test fails if no evaluation reaches the target by then


@pytest.mark.slow
@pytest.mark.learning
def test_core_loop_solves_repeat_previous_easy_with_the_cpu_preset() -> None:
    """A mean deterministic return >= 0.9 over 100 evaluation episodes (seed 100) at one of the
    evaluations every 5000 env steps, within 60000 env steps (1 env, seed 0)."""
    env_id = "r2i/RepeatPrevious-Easy-v0"
    venv = DummyVecEnv([lambda: gym.make(env_id)])
    venv.seed(0)
    eval_env = DummyVecEnv([lambda: gym.make(env_id) for _ in range(10)])
    learner = Learner(get_preset("cpu"), venv, seed=0)
    history = []
    while learner.env_steps < BUDGET:
        learner.learn(EVAL_EVERY)
        mean = float(evaluate(learner.agent, learner.state, eval_env, 100, seed=100).mean())
        history.append((learner.env_steps, round(mean, 3)))
        print(f"env steps {learner.env_steps}: mean return {mean:.3f}", flush=True)
        if mean >= 0.9:
            break
    assert history[-1][1] >= 0.9, f"(env steps, mean return) per evaluation: {history}"
