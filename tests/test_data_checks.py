"""Bad data never silently stops training (issue 20, items 2, 3 and 5).

Non-finite or out-of-space observations and non-finite rewards are refused as they enter replay
and in ``predict``, with the env index and step; many skipped updates warn; a model file with
non-finite weights is refused; constructor arguments of the wrong type fail at once.
"""

from __future__ import annotations

import pathlib
import warnings
import zipfile
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import torch as th

from r2i_agent import R2I
from r2i_agent.checks import observation_problem
from r2i_agent.config import get_preset
from r2i_agent.train import SKIP_MIN_UPDATES, SKIP_WINDOW, Learner

TINY: dict[str, Any] = dict(
    preset="cpu", batch_size=2, batch_length=8, learning_starts=32, train_ratio=16
)


class Faulty(gym.Env):
    """Box(-1, 1, (3,)) observations and rewards of 0, with one bad value at step ``at``."""

    def __init__(self, at: int, obs: Any = None, reward: float = 0.0, discrete: bool = False):
        self.at, self.bad_obs, self.bad_reward = at, obs, reward
        self.discrete = discrete
        if discrete:
            self.observation_space = gym.spaces.Discrete(4)
        else:
            self.observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        self.action_space = gym.spaces.Discrete(2)
        self.t = 0

    def _obs(self) -> Any:
        if self.t == self.at and self.bad_obs is not None:
            return self.bad_obs
        return 1 if self.discrete else np.zeros(3, np.float32)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple:
        super().reset(seed=seed)
        self.t = 0
        return self._obs(), {}

    def step(self, action: Any) -> tuple:
        self.t += 1
        reward = self.bad_reward if self.t == self.at else 0.0
        return self._obs(), reward, False, self.t >= 20, {}


@pytest.mark.parametrize(
    "env, message",
    [
        (Faulty(12, obs=np.array([0.0, np.nan, 0.0], np.float32)), "is not finite"),
        (Faulty(12, obs=np.array([0.0, 3.0, 0.0], np.float32)), "outside the space's bounds"),
        (Faulty(12, reward=float("inf")), "the reward is not finite"),
        (Faulty(12, obs=7, discrete=True), "outside the space's range"),
        (Faulty(12, obs=-1, discrete=True), "outside the space's range"),
    ],
    ids=["nan-obs", "box-out-of-bounds", "inf-reward", "discrete-7", "discrete-minus-1"],
)
def test_bad_env_data_is_an_error_naming_env_and_step(env: gym.Env, message: str) -> None:
    model = R2I(env, seed=0, **TINY)
    with pytest.raises(ValueError, match=message) as err:
        model.learn(60)
    assert "vector step 12, env 0:" in str(err.value)  # its 12th step (the first is 1)
    assert len(model.learner.replay) == 11  # nothing of the bad step was stored


def test_the_error_names_the_env_index_of_a_vector_env() -> None:
    from stable_baselines3.common.vec_env import DummyVecEnv

    bad = np.array([np.inf, 0.0, 0.0], np.float32)
    venv = DummyVecEnv([lambda: Faulty(99), lambda: Faulty(5, obs=bad)])
    model = R2I(venv, seed=0, **TINY)
    with pytest.raises(ValueError, match="vector step 5, env 1:"):
        model.learn(40)


def test_predict_refuses_what_is_not_an_observation() -> None:
    model = R2I(Faulty(99, discrete=True), seed=0, **TINY)
    cases = {
        "a": "not numeric",
        7: "outside the space's range",
        -1: "outside the space's range",
        1.5: "not a whole number",
        float("nan"): "not finite",
    }
    for obs, message in cases.items():
        with pytest.raises(ValueError, match=message):
            model.predict(obs)
    with pytest.raises(ValueError, match="observation 2"):  # a batch names the bad row
        model.predict(np.array([0, 1, 9, 2]))
    action, _ = model.predict(np.array([0, 1, 3]))
    assert action.shape == (3,)
    box = R2I(Faulty(99), seed=0, **TINY)
    with pytest.raises(ValueError, match="Unexpected observation shape"):
        box.predict(np.zeros(5, np.float32))
    with pytest.raises(ValueError, match="not finite"):
        box.predict(np.array([0.0, np.nan, 0.0], np.float32))


def test_observation_problem_per_space() -> None:
    box = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
    assert observation_problem(box, np.zeros((4, 2), np.float32)) is None
    assert observation_problem(box, np.array([[0, 0], [0, 2.0]])) == (
        "is outside the space's bounds",
        1,
    )
    unbounded = gym.spaces.Box(-np.inf, np.inf, (2,), np.float32)
    assert observation_problem(unbounded, np.full((1, 2), 1e30)) is None
    assert observation_problem(unbounded, np.array([[0.0, np.inf]]))[0] == "is not finite"
    multi = gym.spaces.MultiDiscrete([2, 3])
    assert observation_problem(multi, np.array([[1, 2]])) is None
    assert observation_problem(multi, np.array([[1, 3]]))[0] == "is outside the space's range"
    image = gym.spaces.Box(0, 255, (16, 16, 3), np.uint8)
    assert observation_problem(image, np.zeros((2, 16, 16, 3), np.uint8)) is None


def test_many_skipped_updates_warn_once_with_the_likely_cause() -> None:
    learner = Learner.__new__(Learner)  # only the watch's own state
    learner.recent_skips, learner.skip_warned = __import__("collections").deque(), False
    learner.first_skip_warned = True  # the once-per-run note has its own test
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        for _ in range(SKIP_MIN_UPDATES - 1):
            learner._watch_skips(1, np.array([1, 1, 1]))
        assert caught == []  # too few updates to judge
        for _ in range(10):
            learner._watch_skips(1, np.array([1, 0, 0]))
        assert len(caught) == 1 and "not finite" in str(caught[0].message)
        for _ in range(SKIP_WINDOW):
            learner._watch_skips(1, np.zeros(3, int))
        assert not learner.skip_warned  # healthy again; a later burst warns again
        for _ in range(SKIP_WINDOW // 5):
            learner._watch_skips(1, np.array([0, 0, 1]))
    assert len(caught) == 2
    assert sum(n for n, _ in learner.recent_skips) <= SKIP_WINDOW


def test_the_first_skipped_update_is_reported_once_with_the_eigenvalue_clip() -> None:
    """Issue 19: with the paper's unconstrained Λ the first skip names ``clip_eigs``."""
    learner = Learner.__new__(Learner)
    learner.recent_skips, learner.skip_warned = __import__("collections").deque(), False
    learner.first_skip_warned = False
    learner.config = get_preset("small-memory")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        learner._watch_skips(4, np.zeros(3, int))
        assert caught == []
        learner._watch_skips(4, np.array([1, 0, 0]))
        learner._watch_skips(4, np.array([2, 0, 0]))
    assert len(caught) == 1
    message = str(caught[0].message)
    assert "skipped 1 of 4 updates (the first this run)" in message and "clip_eigs=True" in message
    learner = Learner.__new__(Learner)
    learner.recent_skips, learner.skip_warned = __import__("collections").deque(), False
    learner.first_skip_warned = False
    learner.config = get_preset("small-memory").override(clip_eigs=True)
    with pytest.warns(RuntimeWarning, match="the first this run") as record:
        learner._watch_skips(1, np.array([0, 1, 0]))
    assert "clip_eigs" not in str(record[0].message)


def test_skipped_updates_during_learn_warn(monkeypatch: pytest.MonkeyPatch) -> None:
    model = R2I(Faulty(99), seed=0, **TINY)
    agent = model.learner.agent
    real = agent.train_step

    def always_skipping(state: Any, batch: Any, key: Any) -> Any:
        state, metrics = real(state, batch, key)
        return state._replace(skipped=state.skipped + 1), metrics

    monkeypatch.setattr(agent, "train_step", always_skipping)
    with pytest.warns(RuntimeWarning, match=r"skipped \d+ of its last \d+ updates") as record:
        model.learn(32 + 4 * SKIP_MIN_UPDATES)
    messages = [str(w.message) for w in record]
    assert sum("(the first this run)" in m for m in messages) == 1  # the once-per-run note


def test_a_file_with_non_finite_weights_is_refused(tmp_path: pathlib.Path) -> None:
    model = R2I(Faulty(99), seed=0, **TINY)
    path = tmp_path / "model.zip"
    model.save(path)
    params = model.get_parameters()
    group = next(iter(params))
    name = next(iter(params[group]))
    params[group][name] = params[group][name].clone().fill_(float("nan"))
    with pytest.raises(ValueError, match=f"{group}/{name} holds .* non-finite"):
        model.set_parameters(params)
    bad = tmp_path / "nan.zip"
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            raw = src.read(item.filename)
            if item.filename == f"{group}.pth":
                buffer = __import__("io").BytesIO()
                th.save(params[group], buffer)
                raw = buffer.getvalue()
            dst.writestr(item, raw)
    for load in (lambda: R2I.load(bad), lambda: model.set_parameters(str(bad))):
        with pytest.raises(ValueError, match="non-finite value"):
            load()
    R2I.load(path)  # the intact file still loads


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(batch_size=2.5), "batch_size must be an int, got 2.5"),
        (dict(learning_starts=70.5), "learning_starts must be an int"),
        (dict(batch_size="16"), "batch_size must be an int, got '16'"),
        (dict(units=True), "units must be an int, got True"),
        (dict(train_ratio="8"), "train_ratio must be a number"),
        (dict(seed="x"), "seed must be None or an int"),
        (dict(verbose=None), "verbose must be an int"),
        (dict(preset=3), "preset must be None or a preset name"),
    ],
)
def test_wrong_argument_types_fail_at_construction(kwargs: dict, message: str) -> None:
    with pytest.raises(TypeError, match=message):
        R2I("r2i/RepeatPrevious-Easy-v0", **{"preset": "cpu", **kwargs})


@pytest.mark.parametrize("device", ["tpu", "cuda:x", "mps", "gpu:"])
def test_unknown_devices_get_our_message(device: str) -> None:
    with pytest.raises(ValueError, match="R2I runs on 'auto', 'cpu' or 'cuda"):
        R2I("r2i/RepeatPrevious-Easy-v0", preset="cpu", device=device)


def test_learn_budget_types() -> None:
    model = R2I(Faulty(99), seed=0, **TINY)
    for bad in ("10", 10.5, True, -1):
        with pytest.raises(TypeError, match="total_timesteps must be a non-negative int"):
            model.learn(bad)
    model.learn(np.int64(8))
    assert model.num_timesteps == 8
