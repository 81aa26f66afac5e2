"""PettingZoo: the bundled two-agent memory task, the ParallelEnv → VecEnv adapter, per-agent
recurrent inference."""

from __future__ import annotations

import importlib
from typing import Any

import jax
import numpy as np
import pytest
from gymnasium import spaces as gym_spaces

pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv  # noqa: E402

from r2i_agent.envs.two_agent_memory import TwoAgentMemory  # noqa: E402
from r2i_agent.wrappers.pettingzoo import MultiAgentPredictor, ParallelEnvToVecEnv  # noqa: E402


def test_two_agent_memory_api() -> None:
    parallel_api_test(TwoAgentMemory(), num_cycles=200)


def test_oracle_scores_and_cue() -> None:
    env = TwoAgentMemory(delay=2, max_steps=10)
    obs, _ = env.reset(seed=0)
    cues = {a: int(o[0]) for a, o in obs.items()}
    total = {a: 0.0 for a in env.possible_agents}
    while env.agents:
        obs, rew, *_ = env.step({a: cues[a] for a in env.agents})
        for a, r in rew.items():
            total[a] += r
    assert total == {"agent_0": 1.0, "agent_1": 1.0}


def _run(venv: ParallelEnvToVecEnv, steps: int) -> list[tuple[Any, ...]]:
    out = []
    for _ in range(steps):
        out.append(venv.step(np.zeros(venv.num_envs, dtype=np.int64)))
    return out


def test_vecenv_contract_termination_and_padding() -> None:
    venv = ParallelEnvToVecEnv(TwoAgentMemory(delay=2, max_steps=10), seed=1)
    assert isinstance(venv, VecEnv) and venv.num_envs == 2
    obs = venv.reset()
    assert obs.shape == (2, 3) and obs.dtype == np.float32
    steps = _run(venv, 5)
    for o, r, d, infos in steps:
        assert o.shape == (2, 3) and r.shape == (2,) and d.dtype == np.bool_ and len(infos) == 2
    # agent_0 terminates after its query step (t=2), agent_1 at t=4; then autoreset.
    dones = np.array([s[2] for s in steps])
    assert dones[:, 0].tolist() == [False, False, True, False, True]
    assert dones[:, 1].tolist() == [False, False, False, False, True]
    info0 = steps[2][3][0]
    assert info0["TimeLimit.truncated"] is False and info0["terminal_observation"].shape == (3,)
    assert steps[3][3][0]["agent_active"] is False and steps[3][1][0] == 0.0
    last = steps[4][3]
    assert last[0]["padding"] is True and last[0]["TimeLimit.truncated"] is True
    assert last[1]["TimeLimit.truncated"] is False and "padding" not in last[1]
    assert last[1]["terminal_observation"].tolist() == [0.0, 0.0, 0.0]  # the final obs
    assert (steps[4][0][:, 1] == 1.0).all()  # SAME_STEP autoreset: cue-visible first obs
    venv.close()


def test_truncation_kept_apart() -> None:
    venv = ParallelEnvToVecEnv(TwoAgentMemory(delay=3, max_steps=3))
    venv.seed(0)
    venv.reset()
    steps = _run(venv, 3)
    assert steps[1][2].tolist() == [False, False]
    _, _, dones, infos = steps[2]
    assert dones.tolist() == [True, True]
    for info in infos:  # the time limit hit both before their query: truncated, not terminal
        assert info["TimeLimit.truncated"] is True and "terminal_observation" in info


def test_seeding_reproducible_and_attrs() -> None:
    def first_cues(seed: int) -> np.ndarray:
        venv = ParallelEnvToVecEnv(TwoAgentMemory())
        venv.seed(seed)
        return venv.reset()[:, 0]

    assert [first_cues(s).tolist() for s in range(6)] == [first_cues(s).tolist() for s in range(6)]
    assert len({tuple(first_cues(s)) for s in range(12)}) > 1
    venv = ParallelEnvToVecEnv(TwoAgentMemory(delay=5))
    assert venv.get_attr("delay") == [5, 5] and venv.get_attr("delay", 1) == [5]
    assert venv.env_method("render") == [None, None]
    assert venv.env_is_wrapped(object) == [False, False]


class _Mismatched(TwoAgentMemory):
    def observation_space(self, agent: str) -> gym_spaces.Space:
        return gym_spaces.Box(0.0, 1.0, (3 if agent == "agent_0" else 4,), np.float32)


def test_heterogeneous_spaces_rejected() -> None:
    with pytest.raises(ValueError, match="identical observation spaces"):
        ParallelEnvToVecEnv(_Mismatched())


class _CountingModel:
    """A stub recurrent model: state counts the steps since the episode start."""

    def __init__(self) -> None:
        self.calls: list[tuple[Any, bool]] = []

    def predict(
        self, obs: Any, state: Any = None, episode_start: Any = None, deterministic: bool = False
    ) -> tuple[np.ndarray, Any]:
        start = bool(np.asarray(episode_start).reshape(-1)[0])
        count = 0 if (state is None or start) else int(state[0])
        self.calls.append((state, start))
        return np.array([count % 2]), np.array([count + 1])


def test_multi_agent_predictor_separate_states() -> None:
    model = _CountingModel()
    env = TwoAgentMemory(delay=2, max_steps=10)
    runner = MultiAgentPredictor(model, env.possible_agents)
    obs, _ = env.reset(seed=0)
    steps = 0
    while env.agents:
        obs, *_ = env.step(runner.predict({a: obs[a] for a in env.agents}))
        steps += 1
    assert steps == 5
    # agent_0 acted 3 times, agent_1 5 times; each counts its own steps
    assert int(runner.states["agent_0"][0]) == 3 and int(runner.states["agent_1"][0]) == 5
    assert runner.states["agent_0"] is not runner.states["agent_1"]
    assert [s for _, s in model.calls[:2]] == [True, True]
    runner.reset(["agent_1"])
    assert runner.states["agent_1"] is None and runner.episode_start["agent_1"]
    assert not runner.episode_start["agent_0"]
    with pytest.raises(KeyError):
        runner.predict({"nobody": np.zeros(3)})


# --------------------------------------------------------------- a built-in PettingZoo env
def _pursuit(max_cycles: int) -> Any:
    pytest.importorskip("pygame", reason="SISL Pursuit needs pygame (the pettingzoo extra)")
    # pettingzoo 1.28 ships pursuit_v6 and no pursuit_v5 (older ones the reverse); an
    # importorskip of one name skipped these tests silently there, so the first that imports.
    for name in ("pursuit_v6", "pursuit_v5"):
        try:
            pursuit = importlib.import_module(f"pettingzoo.sisl.{name}")
            break
        except ImportError:
            continue
    else:
        raise AssertionError("pettingzoo.sisl has neither pursuit_v6 nor pursuit_v5")
    return pursuit.parallel_env(max_cycles=max_cycles, n_pursuers=4, n_evaders=6)


def test_pursuit_adapter_truncates_at_max_cycles() -> None:
    """pettingzoo's Pursuit ends every episode by truncation at max_cycles, never termination."""
    venv = ParallelEnvToVecEnv(_pursuit(max_cycles=12), seed=3)
    assert venv.num_envs == 4 and venv.observation_space.shape == (7, 7, 3)
    obs = venv.reset()
    assert obs.shape == (4, 7, 7, 3)
    rng = np.random.default_rng(0)
    done_steps = []
    for t in range(30):
        obs, rew, dones, infos = venv.step(rng.integers(0, 5, venv.num_envs))
        assert obs.shape == (4, 7, 7, 3) and rew.shape == (4,) and np.isfinite(rew).all()
        if dones.any():
            assert dones.all()
            done_steps.append(t)
            for info in infos:
                assert info["TimeLimit.truncated"] is True
                assert info["terminal_observation"].shape == (7, 7, 3)
    assert done_steps == [11, 23]
    # the same seed replays the same episode
    first = ParallelEnvToVecEnv(_pursuit(max_cycles=12), seed=5).reset()
    again = ParallelEnvToVecEnv(_pursuit(max_cycles=12), seed=5).reset()
    np.testing.assert_array_equal(first, again)


def test_r2i_learns_and_acts_on_pursuit() -> None:
    """R2I trains with parameter sharing on Pursuit, and acts for each agent with its own memory."""
    from r2i_agent import R2I

    venv = ParallelEnvToVecEnv(_pursuit(max_cycles=20), seed=0)
    model = R2I(
        venv, preset="cpu", batch_size=2, batch_length=8, learning_starts=64, train_ratio=16,
        seed=0,
    )  # fmt: skip
    model.learn(total_timesteps=160)
    assert model.num_timesteps == 160
    # 40 vector steps x 4 agents, plus each agent's last observation of its 2 episodes
    assert len(model.replay_buffer) == 160 + 2 * 4
    env = _pursuit(max_cycles=20)
    runner = MultiAgentPredictor(model, env.possible_agents)
    obs, _ = env.reset(seed=1)
    steps = 0
    while env.agents:
        actions = runner.predict({a: obs[a] for a in env.agents}, deterministic=True)
        assert set(actions) == set(env.agents)
        assert all(env.action_space(a).contains(int(v)) for a, v in actions.items())
        obs, *_ = env.step({a: int(v) for a, v in actions.items()})
        steps += 1
    assert steps == 20
    states = [runner.states[a] for a in env.possible_agents]
    assert all(s is not None for s in states)
    # every agent carries its own memory: different observations, different states
    leaves = [jax.tree.leaves(s) for s in states]
    assert any(
        not np.allclose(a, b) for other in leaves[1:] for a, b in zip(leaves[0], other, strict=True)
    )
