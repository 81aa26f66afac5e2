"""Env workers and acting overlapped with training (issue 18 item 4, ``r2i_agent.workers``)."""

from __future__ import annotations

import concurrent.futures
import copy
from typing import Any

import gymnasium as gym
import jax
import numpy as np
import pytest
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

import r2i_agent.train as train_module
from r2i_agent import R2I
from r2i_agent.spaces import to_env_action
from r2i_agent.train import Learner
from r2i_agent.workers import resolve_overlap, resolve_vec_env_cls, steps_in_workers

ENV = "MemoryLength-10"
TINY: dict[str, Any] = dict(
    preset="cpu", units=32, deter=32, stoch=4, classes=4, n_layers=1, state_size=8,
    encoder_units=32, head_units=32, decoder_units=32, actor_units=32, batch_size=2,
    batch_length=8, learning_starts=32, train_ratio=32, imag_horizon=2, imag_starts=0,
)  # fmt: skip
STEPS = 96


def model(vec_env_cls: str, overlap: bool | None) -> tuple[R2I, list[str]]:
    """A tiny model on 2 envs whose VecEnv and train calls are logged in order."""
    m = R2I(ENV, n_envs=2, vec_env_cls=vec_env_cls, overlap=overlap, seed=0, **TINY)
    log: list[str] = []
    learner, venv = m.learner, m.learner.venv
    for name, tag in (("step_async", "async"), ("step_wait", "wait")):
        method = getattr(venv, name)
        setattr(venv, name, lambda *a, _m=method, _t=tag: (log.append(_t), _m(*a))[1])
    train = learner.train

    def logged_train(steps: int, batches: Any = None) -> dict:
        log.append("train")
        out = train(steps, batches)
        log.append("trained")
        return out

    learner.train = logged_train  # type: ignore[method-assign]
    return m, log


def leaves(m: R2I) -> list[np.ndarray]:
    return [np.asarray(x) for x in jax.tree.leaves(m.train_state)]


def replay(m: R2I) -> dict[str, np.ndarray]:
    """Windows sampled from a copy of the model's replay (its own RNG is left as it is)."""
    return copy.deepcopy(m.learner.replay).sample(4, 8)


def test_vec_env_cls_and_overlap_are_checked(tmp_path) -> None:
    assert resolve_vec_env_cls("subproc") is SubprocVecEnv
    assert resolve_vec_env_cls(DummyVecEnv) is DummyVecEnv and resolve_vec_env_cls(None) is None
    with pytest.raises(ValueError, match="'dummy', 'subproc' or a stable_baselines3 VecEnv"):
        resolve_vec_env_cls("threads")
    with pytest.raises(TypeError, match="overlap must be True, False or None"):
        resolve_overlap("yes", None)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="vec_env_cls only applies to env ids"):
        R2I(gym.make("CartPole-v1"), vec_env_cls="subproc", **TINY)
    with pytest.raises(TypeError, match="overlap must be"):
        R2I(ENV, overlap=1, **TINY)
    m = R2I(ENV, n_envs=2, **TINY)
    assert not steps_in_workers(m.env) and resolve_overlap(m.overlap, m.env) is False
    with pytest.raises(RuntimeError, match="without a step_async"):
        m.learner.step_wait()
    # overlap is an attribute: saved with the model, and set again by load's keywords
    R2I(ENV, overlap=True, **TINY).save(tmp_path / "m")
    assert R2I.load(tmp_path / "m").overlap is True
    assert R2I.load(tmp_path / "m", overlap=None).overlap is None


class InlineExecutor:
    """A ``ThreadPoolExecutor`` stand-in that runs each task at once, in this thread: the
    overlapped loop in strict order (collect the next rollout, then train)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        pass

    def __enter__(self) -> InlineExecutor:
        return self

    def __exit__(self, *exc: Any) -> None:
        pass

    def submit(self, fn: Any, *args: Any) -> concurrent.futures.Future:
        future: concurrent.futures.Future = concurrent.futures.Future()
        future.set_result(fn(*args))
        return future


def assert_same_run(a: R2I, b: R2I) -> None:
    assert a.learner.train_steps == b.learner.train_steps > 0
    assert a.num_timesteps == b.num_timesteps == a.learner.env_steps == STEPS
    for x, y in zip(leaves(a), leaves(b), strict=True):
        np.testing.assert_array_equal(x, y)
    a_batch, b_batch = replay(a), replay(b)
    for k, v in a_batch.items():
        np.testing.assert_array_equal(v, b_batch[k], err_msg=k)


def test_overlap_runs_the_same_in_workers_threaded_and_inline(monkeypatch) -> None:
    """An overlapped run is exactly its strict-order reference (each rollout collected with
    the parameters from before the train phase, then the phase), whether the actor thread
    steps a SubprocVecEnv's workers or a DummyVecEnv, or runs inline: same parameters, same
    replay."""
    threaded_sub, _ = model("subproc", overlap=True)
    threaded_sub.learn(STEPS)
    threaded_dummy, _ = model("dummy", overlap=True)
    threaded_dummy.learn(STEPS)
    monkeypatch.setattr(train_module.concurrent.futures, "ThreadPoolExecutor", InlineExecutor)
    inline, _ = model("dummy", overlap=True)
    inline.learn(STEPS)
    assert steps_in_workers(threaded_sub.env) and not steps_in_workers(inline.env)
    assert_same_run(threaded_sub, inline)
    assert_same_run(threaded_dummy, inline)
    # and it is not the synchronous loop: there the rollout acts with the trained parameters
    sync, _ = model("dummy", overlap=False)
    sync.learn(STEPS)
    assert any(not np.array_equal(x, y) for x, y in zip(leaves(sync), leaves(inline)))
    threaded_sub.env.close()


def test_overlap_steps_the_envs_during_training_and_is_on_for_workers() -> None:
    """With overlap the envs step while train steps run (and the callbacks still see every
    vector step once); without it they never do. ``overlap=None`` is on exactly for a
    SubprocVecEnv."""
    for cls, expect in (("subproc", True), ("dummy", False)):
        m, log = model(cls, overlap=None)
        assert resolve_overlap(m.overlap, m.env) is expect
        seen: list[np.ndarray] = []
        m.learn(STEPS, callback=lambda local, _, seen=seen: seen.append(local["dones"]) or True)
        assert len(seen) == STEPS // 2 and log.count("wait") == STEPS // 2
        inside, depth = 0, 0
        for tag in log:
            depth += {"train": 1, "trained": -1}.get(tag, 0)
            inside += tag == "wait" and depth > 0
        assert (inside > 0) is expect
        m.env.close()


def _old_env_step(learner: Learner, random: bool) -> tuple:
    """``Learner.env_step`` as it was before step_async / step_wait (one ``venv.step``)."""
    action = learner.act(random)
    new_obs, rewards, dones, infos = learner.venv.step(
        to_env_action(learner.agent.act_spec, action)
    )
    learner.check(new_obs, rewards, dones, infos)
    out = learner.tracker.step(new_obs, rewards, dones, infos)
    dummy = np.zeros(learner.agent.action_shape, learner.agent.action_dtype)
    for i, env_records in enumerate(out.records):
        for record in env_records:
            learner.store(i, record, dummy if record.is_last else action[i])
    learner.obs, learner.episode_start = out.obs, out.episode_start
    learner.env_steps += learner.n_envs
    return new_obs, rewards, dones, infos


def test_without_overlap_learn_equals_the_old_single_step_path() -> None:
    """overlap=False is the loop as it was: same seed, same result as ``learn`` driven by the
    old one-call ``env_step`` (patched in for step_async + step_wait)."""
    new, _ = model("dummy", overlap=False)
    new.learn(STEPS)
    old, _ = model("dummy", overlap=False)
    learner, held = old.learner, {}

    def step_async(random: bool = False, params: Any = None) -> None:
        held["out"] = _old_env_step(learner, random)
        learner.pending_action = learner.last_action = learner.carry["action"]

    def step_wait() -> tuple:
        learner.pending_action = None
        return held.pop("out")

    learner.step_async, learner.step_wait = step_async, step_wait  # type: ignore[method-assign]
    old.learn(STEPS)
    assert new.learner.train_steps == old.learner.train_steps > 0
    for a, b in zip(leaves(new), leaves(old), strict=True):
        np.testing.assert_array_equal(a, b)


def test_an_interrupted_overlapped_learn_collects_its_step() -> None:
    """A train phase that raises while the actor collects leaves no step in flight: the
    rollout is stored and counted, and learn goes on from there."""
    m, _ = model("subproc", overlap=True)
    learner, train, calls = m.learner, m.learner.train, []

    def failing(steps: int, batches: Any = None) -> dict:
        calls.append(steps)
        if len(calls) == 3:
            raise KeyboardInterrupt
        return train(steps, batches)

    learner.train = failing  # type: ignore[method-assign]
    with pytest.raises(KeyboardInterrupt):
        m.learn(STEPS)
    assert learner.pending_action is None and m.num_timesteps == learner.env_steps > 0
    done = m.num_timesteps
    learner.train = train  # type: ignore[method-assign]
    m.learn(32, reset_num_timesteps=False)
    assert m.num_timesteps == learner.env_steps == done + 32
    m.env.close()


@pytest.mark.slow
@pytest.mark.learning
def test_memory_length_10_learns_with_env_workers_overlapped() -> None:
    """As ``test_algorithm.test_memory_length_10_cpu_preset_learns`` (>= 0.9 after 5000 env
    steps), with the env in a worker process and acting overlapped with training: the staler
    policy still learns the task in the same budget."""
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    m = R2I(ENV, preset="cpu", seed=0, vec_env_cls="subproc")
    assert resolve_overlap(m.overlap, m.env)
    m.learn(5_000)
    env = make_vec_env("r2i/MemoryLength-10-v0", n_envs=1, seed=100)
    mean, _ = evaluate_policy(m, env, n_eval_episodes=100)
    m.env.close()
    assert mean >= 0.9
