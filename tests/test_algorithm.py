"""The SB3 face (``r2i_agent.algorithm.R2I``): SB3's ``BaseAlgorithm`` surface.

JAX compiles each new (config, spaces, n_envs) once per process and that takes tens of seconds
on a CPU, so every model here uses the same tiny config (``TINY``) and, where the test allows,
the ``Discrete(4)`` observations and actions of the RepeatPrevious family; models that share
them share one compiled agent.
"""

from __future__ import annotations

import io
import json
import os
import zipfile
from typing import Any

import gymnasium as gym
import jax
import jax.numpy as jnp
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3.common.callbacks import (
    BaseCallback,
    CheckpointCallback,
    EvalCallback,
    LogEveryNTimesteps,
    StopTrainingOnMaxEpisodes,
)
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.logger import KVWriter, Logger
from stable_baselines3.common.monitor import Monitor
from stable_baselines3.common.vec_env import (
    DummyVecEnv,
    VecMonitor,
    VecNormalize,
    VecTransposeImage,
    is_vecenv_wrapped,
)

import r2i_agent.algorithm as algorithm
from r2i_agent import R2I, build, file_format, model_file, safe_pickle
from r2i_agent.agent import Agent
from r2i_agent.algorithm import CnnPolicy, MlpPolicy, default_preset
from r2i_agent.file_format import tree_from_state_dict, tree_state_dict
from r2i_agent.learn_hooks import train_log_key
from r2i_agent.model_file import PARAM_GROUPS
from r2i_agent.replay import SequenceReplay
from r2i_agent.world_model import WorldModel

try:
    from pettingzoo import ParallelEnv
except ImportError:  # the SuperSuit test is skipped then
    ParallelEnv = object

# fit_memory=False: the cpu preset's S3M as it is, not sized for RepeatPrevious-Hard's 64 steps.
TINY: dict[str, Any] = dict(
    preset="cpu", batch_size=2, batch_length=8, learning_starts=32, train_ratio=16,
    fit_memory=False,
)  # fmt: skip
ENV_ID = "r2i/RepeatPrevious-Hard-v0"  # Discrete(4) observations and actions, 155-step episodes
EASY_ID = "r2i/RepeatPrevious-Easy-v0"  # the same spaces, 51-step episodes


def tiny(**extra: Any) -> dict[str, Any]:
    return {**TINY, **extra}


def obs_sequence(env_id: str, steps: int, seed: int) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Observations of a random-action run of a 1-env VecEnv, with the episode_start flags."""
    venv = make_vec_env(env_id, n_envs=1, seed=seed)
    venv.action_space.seed(seed)
    obs, starts = [venv.reset()], [np.ones(1, bool)]
    for _ in range(steps - 1):
        new_obs, _, dones, _ = venv.step(np.array([venv.action_space.sample()]))
        obs.append(new_obs)
        starts.append(np.asarray(dones, bool))
    return obs, starts


def rollout_actions(
    model: R2I, obs: list[np.ndarray], starts: list[np.ndarray]
) -> tuple[np.ndarray, tuple[np.ndarray, ...]]:
    """Deterministic actions along a fixed observation sequence, threading the state."""
    state, actions = None, []
    for o, start in zip(obs, starts):
        action, state = model.predict(o, state=state, episode_start=start, deterministic=True)
        actions.append(action)
    return np.concatenate(actions), state


def stream_records(model: R2I) -> list[dict[str, np.ndarray]]:
    """Each env's replay stream, in time order (the tests never fill a stream up)."""
    snapshot = model.replay_buffer.state_dict()
    assert (snapshot["count"] < model.replay_buffer.capacity_per_env).all()
    return [
        {key: values[i, : snapshot["count"][i]] for key, values in snapshot["data"].items()}
        for i in range(model.replay_buffer.n_envs)
    ]


# --------------------------------------------------------------------------- shared models


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory: pytest.TempPathFactory) -> Any:
    return tmp_path_factory.mktemp("r2i")


@pytest.fixture(scope="module")
def trained(run_dir: Any) -> dict[str, Any]:
    """Acceptance test 2: learn with EvalCallback, CheckpointCallback(save_replay_buffer=True),
    StopTrainingOnMaxEpisodes and the progress bar, on ``R2I("MlpPolicy", ENV_ID, seed=0)``."""
    model = R2I("MlpPolicy", ENV_ID, seed=0, **TINY)
    eval_callback = EvalCallback(
        make_vec_env(ENV_ID, n_envs=1, seed=1),
        eval_freq=48,
        n_eval_episodes=1,
        log_path=str(run_dir / "eval"),
        best_model_save_path=str(run_dir / "eval"),
        verbose=0,
    )
    checkpoint = CheckpointCallback(
        save_freq=48, save_path=str(run_dir / "checkpoints"), save_replay_buffer=True
    )
    stopper = StopTrainingOnMaxEpisodes(max_episodes=100)
    returned = model.learn(
        96, callback=[eval_callback, checkpoint, stopper], progress_bar=True, log_interval=1
    )
    path = run_dir / "trained.zip"
    model.save(path)
    return {
        "model": model,
        "returned": returned,
        "eval": eval_callback,
        "path": path,
        "saved_parameters": model.get_parameters(),
        "saved_counts": (model.num_timesteps, model._n_updates, model.learner.env_steps),
    }


# --------------------------------------------------------------------------- construction


def test_learn_with_sb3_callbacks_and_progress_bar(trained: dict[str, Any], run_dir: Any) -> None:
    model = trained["model"]
    assert trained["returned"] is model
    assert model.num_timesteps == 96
    assert model._n_updates > 0 and model.learner.train_steps == model._n_updates
    assert trained["eval"].evaluations_timesteps == [48, 96]
    assert np.isfinite(trained["eval"].last_mean_reward)
    assert (run_dir / "eval" / "evaluations.npz").is_file()
    assert (run_dir / "eval" / "best_model.zip").is_file()
    checkpoints = run_dir / "checkpoints"
    for steps in (48, 96):
        assert (checkpoints / f"rl_model_{steps}_steps.zip").is_file()
        assert (checkpoints / f"rl_model_replay_buffer_{steps}_steps.pkl").is_file()
    restored = R2I.load(checkpoints / "rl_model_48_steps.zip")
    assert restored.num_timesteps == 48


def test_three_construction_styles_and_env_kinds(tmp_path: Any) -> None:
    # rl_zoo3: everything by keyword, policy inside the hyperparameters; the same callbacks.
    hyperparams = dict(policy="MlpPolicy", **TINY)
    zoo = R2I(env=ENV_ID, tensorboard_log=None, seed=1, verbose=0, device="cpu", **hyperparams)
    assert zoo.policy_class is MlpPolicy
    assert zoo.config.batch_size == 2 and zoo.config.learning_starts == 32
    callbacks = [
        EvalCallback(make_vec_env(EASY_ID, n_envs=1), eval_freq=20, n_eval_episodes=1),
        CheckpointCallback(save_freq=20, save_path=str(tmp_path), save_replay_buffer=True),
        StopTrainingOnMaxEpisodes(max_episodes=5),
    ]
    assert zoo.learn(40, callback=callbacks, progress_bar=True).num_timesteps == 40
    assert callbacks[0].last_mean_reward > -np.inf
    assert (tmp_path / "rl_model_replay_buffer_40_steps.pkl").is_file()
    # env first, with a bundled short name.
    short = R2I("RepeatPrevious-Hard", **TINY)
    assert short.env.envs[0].spec.id == ENV_ID
    assert isinstance(short.env.envs[0], Monitor)
    assert short.policy_class is MlpPolicy
    # SB3's (policy, env) with a gymnasium env instance and with a VecEnv.
    from_env = R2I("auto", gym.make(EASY_ID), **TINY)
    assert from_env.n_envs == 1 and isinstance(from_env.env, DummyVecEnv)
    from_vec = R2I("MlpPolicy", make_vec_env(EASY_ID, n_envs=3), **TINY)
    assert from_vec.n_envs == 3 and not is_vecenv_wrapped(from_vec.env, VecMonitor)


def test_default_preset_by_env_kind() -> None:
    vector = spaces.Box(-1, 1, (3,), np.float32)
    image = spaces.Box(0, 255, (64, 64, 3), np.uint8)
    assert default_preset(vector, spaces.Discrete(2)) == "small-memory"
    assert default_preset(spaces.Discrete(4), spaces.Discrete(4)) == "small-memory"
    assert default_preset(image, spaces.Discrete(4)) == "medium-memory"
    assert default_preset(spaces.Dict({"a": vector, "b": image}), spaces.Discrete(4)) == (
        "medium-memory"
    )
    assert default_preset(vector, spaces.Box(-1, 1, (2,), np.float32)) == "small"
    unbuilt = R2I(EASY_ID, _init_setup_model=False)
    assert unbuilt.preset == "small-memory"
    assert unbuilt._config_data["world_model"]["units"] == 1024
    # Issue 19: the BSuite ports declare their suite, and get the paper's BSuite agent.
    assert default_preset(spaces.Discrete(4), spaces.Discrete(2), suite="bsuite") == "bsuite"
    bsuite = R2I("MemoryLength-10", _init_setup_model=False)
    assert bsuite.preset == "bsuite"
    assert bsuite._config_data["actor_critic"]["policy_features"] == "output"


def test_cpu_preset_note_is_shown_once(monkeypatch: pytest.MonkeyPatch, capsys: Any) -> None:
    monkeypatch.setattr(build, "_cpu_note_shown", False)
    cpu = jax.devices("cpu")[0]

    class Gpu:
        platform = "gpu"

    assert not algorithm.cpu_preset_note("cpu", cpu)
    assert not algorithm.cpu_preset_note("small-memory", Gpu())  # type: ignore[arg-type]
    assert algorithm.cpu_preset_note("small-memory", cpu)
    assert 'preset="cpu"' in capsys.readouterr().out
    assert not algorithm.cpu_preset_note("medium-memory", cpu)
    assert capsys.readouterr().out == ""


def test_verbose_construction_prints_device(capsys: Any) -> None:
    R2I(EASY_ID, verbose=1, device="cpu", **TINY)
    out = capsys.readouterr().out
    assert "R2I runs JAX on cpu" in out


def test_device_mapping() -> None:
    assert build.jax_device("cpu").platform == "cpu"
    assert build.jax_device("auto") == jax.devices()[0]
    if not any(d.platform == "gpu" for d in jax.devices()):
        assert build.jax_device("cuda").platform == "cpu"  # SB3's fallback
    with pytest.raises(ValueError, match="runs on 'auto', 'cpu' or 'cuda"):
        build.jax_device("tpu")


def test_moved_names_are_still_importable_from_algorithm() -> None:
    """Issues 21 and 31 split algorithm.py; its public names stay, and so does the policy
    aliases' module path, which format-1 files pickle and ``safe_pickle.ALLOWED`` lists."""
    assert algorithm.SAVE_FORMAT is model_file.SAVE_FORMAT
    assert algorithm.PARAM_GROUPS is model_file.PARAM_GROUPS
    assert algorithm.cpu_preset_note is build.cpu_preset_note
    assert algorithm.default_preset is build.default_preset
    for alias in (algorithm.R2IPolicy, MlpPolicy, CnnPolicy, algorithm.MultiInputPolicy):
        assert alias.__module__ == "r2i_agent.algorithm"
        assert getattr(algorithm, alias.__name__) is alias
        assert ("r2i_agent.algorithm", alias.__name__) in safe_pickle.ALLOWED


# --------------------------------------------------------------------------- bad input


class MultiBinaryObsEnv(gym.Env):
    observation_space = spaces.MultiBinary(3)
    action_space = spaces.Discrete(2)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        super().reset(seed=seed)
        return np.zeros(3, np.int8), {}

    def step(self, action: Any) -> Any:
        return np.zeros(3, np.int8), 0.0, True, False, {}


class MultiBinaryActionEnv(MultiBinaryObsEnv):
    observation_space = spaces.Discrete(4)
    action_space = spaces.MultiBinary(2)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        return 0, {}

    def step(self, action: Any) -> Any:
        return 0, 0.0, True, False, {}


def test_bad_inputs_raise_helpful_errors() -> None:
    with pytest.raises(TypeError, match=r"unexpected keyword argument\(s\) \['batchsize'\].*"):
        R2I(EASY_ID, batchsize=4)
    with pytest.raises(TypeError, match="train_ratio"):  # the message lists the valid fields
        R2I(EASY_ID, learning_rate=1e-3)
    with pytest.raises(TypeError, match="given both as keywords and in policy_kwargs"):
        R2I(EASY_ID, units=64, policy_kwargs={"units": 32})
    with pytest.raises(ValueError, match="Unknown preset 'huge'"):
        R2I(EASY_ID, preset="huge")
    with pytest.raises(ValueError, match="Unknown environment 'RepeatPrevious-Hardest'"):
        R2I("RepeatPrevious-Hardest")
    with pytest.raises(TypeError, match="Unsupported observation space .*R2I supports Box"):
        R2I(MultiBinaryObsEnv())
    with pytest.raises(TypeError, match="Unsupported action space .*R2I supports Discrete"):
        R2I(MultiBinaryActionEnv())
    with pytest.raises(TypeError, match="two environments"):
        R2I(EASY_ID, EASY_ID)
    with pytest.raises(TypeError, match="builds its own networks"):
        R2I(DummyVecEnv, EASY_ID)
    with pytest.raises(ValueError, match="n_envs=2 only applies to env ids"):
        R2I(gym.make(EASY_ID), n_envs=2)
    with pytest.raises(ValueError, match="n_envs must be a positive integer"):
        R2I(EASY_ID, n_envs=0)
    with pytest.raises(TypeError, match="gymnasium.vector.VectorEnv is not supported"):
        R2I(gym.make_vec(EASY_ID, num_envs=2))
    with pytest.raises(TypeError, match="env must be a gymnasium env id"):
        R2I(env=42)
    with pytest.raises(ValueError, match="Invalid batch_size=0"):
        R2I(EASY_ID, batch_size=0)
    with pytest.raises(ValueError, match="fewer than batch_length"):
        R2I(EASY_ID, **tiny(buffer_size=20, batch_length=8), n_envs=3)
    with pytest.raises(ValueError, match="CnnPolicy needs uint8 image observations"):
        R2I("CnnPolicy", EASY_ID)
    with pytest.raises(ValueError, match="MultiInputPolicy is for Dict observation spaces"):
        R2I("MultiInputPolicy", EASY_ID)
    with pytest.raises(ValueError, match="VecNormalize"):
        R2I(VecNormalize(make_vec_env("r2i/MemoryLength-10-v0")))


def test_dict_observations_need_multi_input_policy() -> None:
    env = gym.wrappers.TransformObservation(
        gym.make("r2i/MemoryLength-10-v0"),
        lambda o: {"x": o},
        spaces.Dict({"x": spaces.Box(-np.inf, np.inf, (3,), np.float32)}),
    )
    with pytest.raises(ValueError, match="You must use `MultiInputPolicy`"):
        R2I("MlpPolicy", env, _init_setup_model=False)
    assert R2I(env, _init_setup_model=False).policy_class is algorithm.MultiInputPolicy


# --------------------------------------------------------------------------- learn protocol


class Recorder(BaseCallback):
    """Records the callback events and what ``locals`` holds on each step."""

    def __init__(self, stop_after: int | None = None) -> None:
        super().__init__()
        self.events: list[str] = []
        self.step_locals: list[set[str]] = []
        self.total_timesteps: int | None = None
        self.stop_after = stop_after

    def _on_training_start(self) -> None:
        self.events.append("training_start")
        self.total_timesteps = self.locals["total_timesteps"]

    def _on_rollout_start(self) -> None:
        self.events.append("rollout_start")

    def _on_step(self) -> bool:
        self.events.append("step")
        self.step_locals.append(set(self.locals))
        return self.stop_after is None or self.n_calls < self.stop_after

    def _on_rollout_end(self) -> None:
        self.events.append("rollout_end")

    def _on_training_end(self) -> None:
        self.events.append("training_end")


class Capture(KVWriter):
    def __init__(self) -> None:
        self.rows: list[dict[str, Any]] = []

    def write(self, key_values: dict, key_excluded: dict, step: int = 0) -> None:
        self.rows.append({**key_values, "_step": step})


def test_callback_protocol_logger_keys_and_stop(capsys: Any) -> None:
    model = R2I(EASY_ID, seed=0, **TINY)
    capture = Capture()
    model.set_logger(Logger(folder=None, output_formats=[capture]))
    recorder = Recorder()
    model.learn(60, callback=[recorder, LogEveryNTimesteps(n_steps=20)], log_interval=1)

    assert recorder.total_timesteps == 60
    assert recorder.events[0] == "training_start" and recorder.events[-1] == "training_end"
    assert recorder.events.count("step") == 60
    assert recorder.events.count("rollout_start") == recorder.events.count("rollout_end") > 1
    # Steps only happen inside rollouts.
    depth = 0
    for event in recorder.events[1:-1]:
        depth += {"rollout_start": 1, "rollout_end": -1}.get(event, 0)
        assert depth in (0, 1) and (event != "step" or depth == 1)
    for names in recorder.step_locals:
        assert {"new_obs", "rewards", "dones", "infos", "actions", "tb_log_name"} <= names

    keys = set().union(*capture.rows)
    assert {"time/fps", "time/total_timesteps", "time/episodes"} <= keys
    assert {"rollout/ep_rew_mean", "rollout/ep_len_mean"} <= keys  # an episode ended at 51
    losses = [k for k in model.learner.last_metrics if k.startswith("loss/")]
    assert {"loss/world_model", "loss/actor", "loss/critic", "loss/dyn", "loss/rep"} <= set(losses)
    for metric in model.learner.last_metrics:
        assert train_log_key(metric) in keys
    episode_row = next(row for row in capture.rows if "rollout/ep_len_mean" in row)
    assert episode_row["rollout/ep_len_mean"] == 51
    assert [row["_step"] for row in capture.rows if "time/fps" in row][:3] == [20, 40, 51]

    # StopTrainingOnMaxEpisodes: training ends with the first episode (51 steps).
    model.learn(10_000, callback=StopTrainingOnMaxEpisodes(max_episodes=1))
    assert model.num_timesteps == 51
    # A callback returning False stops at once; None does not.
    stopper = Recorder(stop_after=5)
    model.learn(100, callback=stopper)
    assert model.num_timesteps == 5 and stopper.events.count("step") == 5
    model.learn(7, callback=lambda _locals, _globals: None)
    assert model.num_timesteps == 7


def test_reset_num_timesteps_semantics() -> None:
    model = R2I(EASY_ID, seed=0, **TINY)
    model.learn(8)
    carry_before = model.learner.carry
    model.learn(8, reset_num_timesteps=False)
    assert model.num_timesteps == 16
    assert model.learner.env_steps == 16
    assert model.learner.carry is not carry_before
    model.learn(8)  # resets the counter and the env, not the agent's experience
    assert model.num_timesteps == 8
    assert model.learner.env_steps == 24
    assert model._episode_num == 0


# --------------------------------------------------------------------------- predict


def test_predict_forms_and_recurrent_semantics(trained: dict[str, Any]) -> None:
    model = trained["model"]
    learner = model.learner
    before = (learner.state, learner.key, learner.obs, learner.carry, learner.env_steps)

    # Un-batched observation (python int, numpy scalar) -> un-batched action.
    action, state = model.predict(2, deterministic=True)
    assert np.asarray(action).shape == () and 0 <= int(action) < 4
    action2, _ = model.predict(np.int64(2), deterministic=True)
    assert action2 == action
    hidden, deter, stoch, logit, prev_action = state
    assert hidden.dtype == np.complex64 and hidden.shape == (1, 2, 64)
    assert deter.shape == (1, 128) and stoch.shape == logit.shape == (1, 16, 16)
    assert prev_action.shape == (1,) and prev_action[0] == action

    # episode_start: scalar bool, uint8, float, list; True resets to the initial state.
    obs = np.array([1, 3, 0])
    fresh_actions, fresh_state = model.predict(obs, deterministic=True)
    assert fresh_actions.shape == (3,)
    _, carried = model.predict(obs, state=fresh_state, episode_start=False, deterministic=True)
    reset_actions, reset_state = model.predict(
        obs, state=carried, episode_start=True, deterministic=True
    )
    np.testing.assert_array_equal(reset_actions, fresh_actions)
    for a, b in zip(reset_state, fresh_state):
        np.testing.assert_array_equal(a, b)
    assert not np.array_equal(carried[1], fresh_state[1])  # memory: the state moved on
    for starts in (np.ones(3, np.uint8), np.ones(3, np.float32), [1, 1, 1], np.uint8(1)):
        acts, st = model.predict(obs, state=carried, episode_start=starts, deterministic=True)
        np.testing.assert_array_equal(acts, fresh_actions)
        np.testing.assert_array_equal(st[1], fresh_state[1])
    partial = model.predict(obs, state=carried, episode_start=np.array([1, 0, 0], np.uint8))
    assert partial[1][1].shape == (3, 128)
    np.testing.assert_array_equal(
        model.predict(obs, state=carried, episode_start=[1, 0, 0], deterministic=True)[1][1][0],
        fresh_state[1][0],
    )
    # Sampling (deterministic=False) uses its own key and still leaves training alone.
    model.predict(obs, state=carried)

    # Bad state / episode_start / observation.
    with pytest.raises(ValueError, match="state must be the tuple predict"):
        model.predict(obs, state=(np.zeros(3),))
    with pytest.raises(ValueError, match="state entry 'hidden' has shape"):
        model.predict(obs, state=state)
    with pytest.raises(ValueError, match="episode_start has 2 entries for 3"):
        model.predict(obs, state=carried, episode_start=[True, False])
    with pytest.raises(ValueError, match="Unexpected observation shape"):
        model.predict(np.zeros((2, 2), np.int64))

    after = (learner.state, learner.key, learner.obs, learner.carry, learner.env_steps)
    assert all(a is b for a, b in zip(before, after))


def test_evaluate_policy_threads_state(trained: dict[str, Any]) -> None:
    model = trained["model"]
    calls: list[tuple[bool, Any]] = []
    original = model.predict

    def spy(observation: Any, state: Any = None, episode_start: Any = None, **kw: Any) -> Any:
        calls.append((state is None, np.array(episode_start)))  # evaluate_policy reuses it
        return original(observation, state=state, episode_start=episode_start, **kw)

    model.predict = spy  # an instance attribute, removed below
    try:
        check_evaluate_policy(model, calls)
    finally:
        del model.predict


def check_evaluate_policy(model: R2I, calls: list[tuple[bool, Any]]) -> None:
    mean, std = evaluate_policy(model, Monitor(gym.make(ENV_ID)), n_eval_episodes=1)
    assert -1.0 <= mean <= 1.0 and std == 0.0
    assert len(calls) == 155 and calls[0][0] and not any(first for first, _ in calls[1:])
    assert calls[0][1].all() and not calls[1][1].any()

    calls.clear()
    rewards, lengths = evaluate_policy(
        model, DummyVecEnv([lambda: Monitor(gym.make(EASY_ID))] * 3), n_eval_episodes=3,
        return_episode_rewards=True,
    )  # fmt: skip
    assert lengths == [51, 51, 51] and len(rewards) == 3
    assert calls[0][0] and not any(first for first, _ in calls[1:])


# --------------------------------------------------------------------------- persistence


def test_save_load_gives_identical_deterministic_actions(trained: dict[str, Any]) -> None:
    path = trained["path"]
    with zipfile.ZipFile(path) as archive:
        members = archive.namelist()
        assert {f"{group}.pth" for group in PARAM_GROUPS} <= set(members)
        for member in members:
            if member.endswith(".pth"):
                with archive.open(member) as file:
                    loaded = th.load(file, weights_only=True)
                assert all(isinstance(v, th.Tensor) for v in loaded.values())
        data = json.loads(archive.read("data"))
    assert data["_r2i_format"] == model_file.SAVE_FORMAT
    assert data["_config_data"]["batch_size"] == 2  # the config is plain JSON

    loaded = R2I.load(path)
    assert loaded.get_env() is None and loaded.num_timesteps == 96
    obs, starts = obs_sequence(ENV_ID, 30, seed=3)
    original_actions, original_state = rollout_actions(trained["model"], obs, starts)
    loaded_actions, loaded_state = rollout_actions(loaded, obs, starts)
    np.testing.assert_array_equal(original_actions, loaded_actions)
    for a, b in zip(original_state, loaded_state):
        np.testing.assert_array_equal(a, b)
    # Every saved tensor (params, optimiser moments, return norm, key, counters) round-trips.
    for group, tensors in trained["saved_parameters"].items():
        restored = loaded.get_parameters()[group]
        assert restored.keys() == tensors.keys()
        for name, tensor in tensors.items():
            assert th.equal(restored[name], tensor), f"{group}.{name}"


def test_load_with_more_envs_and_resume(trained: dict[str, Any]) -> None:
    saved_steps, saved_updates, saved_env_steps = trained["saved_counts"]
    venv = make_vec_env(ENV_ID, n_envs=4, seed=5)
    model = R2I.load(trained["path"], env=venv)
    assert model.n_envs == 4 and model.get_env() is venv
    assert not model.learner.prefilling  # no second random prefill
    adam_count = model.get_parameters()["optimizer"]["actor.1.count"].item()
    assert adam_count == saved_updates
    # The fresh 4-stream replay needs batch_length (8) records per stream before training.
    model.learn(48, reset_num_timesteps=False)
    assert model.num_timesteps == saved_steps + 48
    assert model.learner.env_steps == saved_env_steps + 48
    new_updates = model._n_updates - saved_updates
    assert new_updates > 0
    assert model.get_parameters()["optimizer"]["actor.1.count"].item() == adam_count + new_updates
    assert model.learner.replay.n_envs == 4


def test_get_and_set_parameters(trained: dict[str, Any]) -> None:
    params = trained["model"].get_parameters()
    assert set(params) == set(PARAM_GROUPS)
    assert all(len(group) > 0 for group in params.values())
    other = R2I(ENV_ID, seed=123, **TINY)
    obs, starts = obs_sequence(ENV_ID, 12, seed=4)
    reference, _ = rollout_actions(trained["model"], obs, starts)
    other.set_parameters({"actor": params["actor"]}, exact_match=False)
    assert th.equal(
        other.get_parameters()["actor"]["params.MLP_0.Dense_0.Dense_0.kernel"],
        params["actor"]["params.MLP_0.Dense_0.Dense_0.kernel"],
    )
    other.set_parameters(trained["path"])
    np.testing.assert_array_equal(rollout_actions(other, obs, starts)[0], reference)

    with pytest.raises(ValueError, match=r"missing group\(s\) \['critic'"):
        other.set_parameters({k: v for k, v in params.items() if k != "critic"})
    with pytest.raises(ValueError, match=r"unknown group\(s\) \['policy'\]"):
        other.set_parameters({**params, "policy": {}})
    broken = {k: dict(v) for k, v in params.items()}
    name = "params.MLP_0.Dense_0.Dense_0.kernel"
    broken["actor"][name] = th.zeros(3, 3)
    with pytest.raises(ValueError, match=rf"actor: '{name}' has shape \(3, 3\)"):
        other.set_parameters(broken)
    del broken["actor"][name]
    with pytest.raises(ValueError, match="parameter names do not match"):
        other.set_parameters(broken)


def test_corrupt_truncated_and_foreign_files(trained: dict[str, Any], tmp_path: Any) -> None:
    blob = trained["path"].read_bytes()
    truncated = tmp_path / "truncated.zip"
    truncated.write_bytes(blob[: len(blob) // 2])
    with pytest.raises(ValueError, match=r"truncated\.zip: it is not a zip archive, or it is trun"):
        R2I.load(truncated)

    foreign = tmp_path / "foreign.zip"
    with zipfile.ZipFile(foreign, "w") as archive:
        archive.writestr("hello.txt", "not a model")
    with pytest.raises(ValueError, match="foreign.zip: it has no 'data' member"):
        R2I.load(foreign)

    other_algo = tmp_path / "ppo.zip"
    from stable_baselines3 import PPO

    PPO("MlpPolicy", "CartPole-v1", n_steps=8, batch_size=8).save(other_algo)
    with pytest.raises(ValueError, match="ppo.zip: it is not an R2I model"):
        R2I.load(other_algo)

    def rewrite(name: str, change: Any) -> Any:
        out = tmp_path / name
        with zipfile.ZipFile(trained["path"]) as src, zipfile.ZipFile(out, "w") as dst:
            for item in src.infolist():
                content = change(item.filename, src.read(item.filename))
                if content is not None:
                    dst.writestr(item, content)
        return out

    no_actor = rewrite("no_actor.zip", lambda n, c: None if n == "actor.pth" else c)
    with pytest.raises(ValueError, match=r"no_actor.zip: members \['actor.pth'\] are missing"):
        R2I.load(no_actor)
    garbage = rewrite("garbage.zip", lambda n, c: b"\x00junk" if n == "critic.pth" else c)
    with pytest.raises(ValueError, match="garbage.zip: a member could not be read"):
        R2I.load(garbage)
    with pytest.raises(ValueError, match="garbage.zip: a member could not be read"):
        trained["model"].set_parameters(garbage)

    flipped = bytearray(blob)
    with zipfile.ZipFile(trained["path"]) as archive:
        offset = archive.getinfo("training_state.pth").header_offset
    name_length, extra_length = (
        int(n) for n in np.frombuffer(blob[offset + 26 : offset + 30], "<u2")
    )
    flipped[offset + 30 + name_length + extra_length + 5] ^= 0xFF  # a byte of the member's data
    corrupt = tmp_path / "corrupt.zip"
    corrupt.write_bytes(bytes(flipped))
    with pytest.raises(ValueError, match="corrupt.zip: member 'training_state.pth' is corrupt"):
        R2I.load(corrupt)
    with pytest.raises(FileNotFoundError, match="No R2I model at"):
        R2I.load(tmp_path / "missing.zip")
    # A file object works too.
    assert R2I.load(io.BytesIO(blob)).num_timesteps == 96


def test_load_onto_env_with_other_spaces(trained: dict[str, Any]) -> None:
    with pytest.raises(ValueError, match="onto this env: Observation spaces do not match"):
        R2I.load(trained["path"], env=make_vec_env("r2i/MemoryLength-10-v0"))
    with pytest.raises(TypeError, match=r"unexpected keyword argument\(s\) \['colour'\]"):
        R2I.load(trained["path"], colour="blue")
    tuned = R2I.load(trained["path"], train_ratio=32, verbose=0)
    assert tuned.config.train_ratio == 32


def test_set_env(trained: dict[str, Any]) -> None:
    model = R2I.load(trained["path"])
    with pytest.raises(AssertionError, match="number of environments"):
        model.set_env(make_vec_env(ENV_ID, n_envs=2))
    with pytest.raises(ValueError, match="Observation spaces do not match"):
        model.set_env(make_vec_env("r2i/MemoryLength-10-v0"))
    with pytest.raises(ValueError, match="needs an environment"):
        model.learn(4)
    env = make_vec_env(EASY_ID, n_envs=1)
    model.set_env(env)
    assert model.get_env() is env and model.learner.venv is env
    model.learn(4, reset_num_timesteps=False)
    assert model.num_timesteps == 100


def test_replay_buffer_save_and_load(trained: dict[str, Any], tmp_path: Any) -> None:
    source = trained["model"]
    source.save_replay_buffer(tmp_path / "replay")
    assert (tmp_path / "replay.pkl").is_file()
    model = R2I(ENV_ID, seed=9, **TINY)
    assert model.learner.prefilling
    model.load_replay_buffer(tmp_path / "replay")
    expected, got = source.replay_buffer.state_dict(), model.replay_buffer.state_dict()
    np.testing.assert_array_equal(expected["count"], got["count"])
    for key in expected["data"]:
        np.testing.assert_array_equal(expected["data"][key], got["data"][key])
    assert not model.learner.prefilling  # the loaded buffer is the prefill
    model.learn(4)
    assert model._n_updates == 4  # trains from the first step
    records = stream_records(model)[0]
    first_new = int(expected["count"][0])
    assert records["is_first"][first_new]  # the env was reset: a fresh episode after the buffer

    with pytest.raises(ValueError, match="holds 1 env streams but the model runs 3"):
        R2I(ENV_ID, n_envs=3, **TINY).load_replay_buffer(tmp_path / "replay.pkl")
    other = SequenceReplay(100, 1)
    other.add_env(0, {"obs": np.zeros(3, np.float32), "action": np.int64(0)})
    other.save(tmp_path / "other.pkl")
    with pytest.raises(ValueError, match="was recorded with other spaces"):
        model.load_replay_buffer(tmp_path / "other.pkl")
    (tmp_path / "junk.pkl").write_bytes(b"junk")
    with pytest.raises(ValueError, match="junk.pkl"):
        model.load_replay_buffer(tmp_path / "junk.pkl")


def test_save_is_atomic(
    trained: dict[str, Any], tmp_path: Any, monkeypatch: pytest.MonkeyPatch
) -> None:
    model = trained["model"]
    target = tmp_path / "model.zip"
    model.save(target)
    before = target.read_bytes()
    real_save, calls = th.save, []

    def flaky_save(obj: Any, file: Any, *args: Any, **kwargs: Any) -> None:
        calls.append(1)
        if len(calls) == 3:  # the third .pth member: the zip is half written
            file.write(b"partial")
            raise OSError("disk full")
        real_save(obj, file, *args, **kwargs)

    monkeypatch.setattr(th, "save", flaky_save)
    with pytest.raises(OSError, match="disk full"):
        model.save(target)
    monkeypatch.undo()
    assert len(calls) == 3
    assert target.read_bytes() == before
    assert sorted(os.listdir(tmp_path)) == ["model.zip"]  # no temp file left behind
    model.save(tmp_path / "no_suffix")
    assert (tmp_path / "no_suffix.zip").is_file()  # ".zip" appended, as SB3 does


def test_pytree_tensor_round_trip_is_exact() -> None:
    key = jax.random.key(7)
    tree = {
        "complex": (np.arange(6, dtype=np.float32) * (1 + 2j)).astype(np.complex64),
        "bf16": jnp.asarray([1.5, -2.25, 3e-3], jnp.bfloat16),
        "uint32": np.array([0, 2**32 - 1], np.uint32),
        "key": jax.random.key_data(key),
        "nested": [np.float64(0.1), {"count": np.int32(3)}],
    }
    state_dict = tree_state_dict(tree)
    buffer = io.BytesIO()
    th.save(state_dict, buffer)
    buffer.seek(0)
    restored = tree_from_state_dict(tree, th.load(buffer, weights_only=True))
    for (name, a), b in zip(file_format.tree_names(tree), jax.tree.leaves(restored)):
        a, b = np.asarray(a), np.asarray(b)
        assert a.dtype == b.dtype and a.shape == b.shape, name
        assert a.tobytes() == b.tobytes(), name
    assert set(state_dict) == {"complex", "bf16", "uint32", "key", "nested.0", "nested.1.count"}
    with pytest.raises(ValueError, match="'uint32' has shape"):
        tree_from_state_dict(tree, {**state_dict, "uint32": th.zeros(3, dtype=th.int32)})
    with pytest.raises(ValueError, match="'complex' has dtype"):
        tree_from_state_dict(tree, {**state_dict, "complex": th.zeros(6, dtype=th.int64)})


# --------------------------------------------------------------------------- episode boundaries


class Countdown(gym.Env):
    """Observes ``t % 3`` and, at ``t == length``, the marker 3. With ``terminate`` the episode
    ends there (``terminated``); without it the env runs on and only a ``TimeLimit`` ends it."""

    observation_space = spaces.Discrete(4)
    action_space = spaces.Discrete(4)

    def __init__(self, length: int, terminate: bool) -> None:
        self.length, self.terminate, self.t = length, terminate, 0

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        super().reset(seed=seed)
        self.t = 0
        return 0, {}

    def step(self, action: Any) -> Any:
        self.t += 1
        obs = 3 if self.t == self.length else self.t % 3
        reward = float(self.t == self.length)
        return obs, reward, self.terminate and self.t == self.length, False, {}


def countdown_venv(n_envs: int, terminate: bool) -> DummyVecEnv:
    def make(length: int) -> Any:
        def build() -> gym.Env:
            env = Countdown(length, terminate)
            return env if terminate else gym.wrappers.TimeLimit(env, max_episode_steps=length)

        return build

    return DummyVecEnv([make(5 + i) for i in range(n_envs)])


@pytest.mark.parametrize("n_envs", [1, 3])
@pytest.mark.parametrize("terminate", [True, False], ids=["terminated", "truncated"])
def test_episode_boundaries_reach_replay(n_envs: int, terminate: bool) -> None:
    model = R2I(countdown_venv(n_envs, terminate), seed=0, **TINY)
    assert is_vecenv_wrapped(model.env, VecMonitor)  # a bare VecEnv gets episode statistics
    model.learn(36 * n_envs)
    assert model.num_timesteps == 36 * n_envs
    episodes = 0
    for i, stream in enumerate(stream_records(model)):
        length = 5 + i
        last = np.flatnonzero(stream["is_last"])
        first = np.flatnonzero(stream["is_first"])
        assert len(last) == 36 // length  # one episode end per `length` env steps
        # Every episode end is followed by the first record of the next episode.
        after_last = last + 1
        np.testing.assert_array_equal(first, [0, *after_last[after_last < len(stream["obs"])]])
        # The last record holds terminal_observation (3), not the next episode's first obs (0).
        np.testing.assert_array_equal(stream["obs"][last], 3)
        np.testing.assert_array_equal(stream["reward"][last], 1.0)
        np.testing.assert_array_equal(stream["is_terminal"][last], terminate)
        assert not stream["is_terminal"][~stream["is_last"]].any()
        np.testing.assert_array_equal(stream["obs"][first], 0)
        np.testing.assert_array_equal(stream["reward"][first], 0.0)
        # One record per env step plus one per episode end.
        assert len(stream["obs"]) == 36 + len(last)
        episodes += len(last)
    assert len(model.ep_info_buffer) == episodes
    assert model._episode_num == episodes


def test_n_envs_from_an_env_id() -> None:
    model = R2I(EASY_ID, n_envs=3, seed=0, **TINY)
    assert model.env.num_envs == 3 and model.replay_buffer.n_envs == 3
    model.learn(9)
    assert model.num_timesteps == 9 and model.replay_buffer.stream_lengths().tolist() == [3] * 3
    actions, state = model.predict(model.env.reset(), deterministic=True)
    assert actions.shape == (3,) and state[0].shape[0] == 3


# --------------------------------------------------------------------------- SuperSuit quirks


class ConcatLikeVecEnv(DummyVecEnv):
    """What SuperSuit's ``concat_vec_envs_v1(..., base_class="stable_baselines3")`` gives with
    ``num_cpus=0``: no ``seed``, ``get_attr`` or ``env_is_wrapped``, uint8
    ``dones`` and no ``TimeLimit.truncated`` in the infos."""

    def seed(self, seed: int | None = None) -> Any:
        raise AttributeError("'ConcatVecEnv' object has no attribute 'seed'")

    def get_attr(self, attr_name: str, indices: Any = None) -> Any:
        raise AttributeError("'ConcatVecEnv' object has no attribute 'get_attr'")

    def env_is_wrapped(self, wrapper_class: type, indices: Any = None) -> Any:
        raise AttributeError("'ConcatVecEnv' object has no attribute 'env_is_wrapped'")

    def step_wait(self) -> Any:
        obs, rewards, dones, infos = super().step_wait()
        for info in infos:
            info.pop("TimeLimit.truncated", None)
        return obs, rewards, dones.astype(np.uint8), infos


@pytest.mark.filterwarnings("ignore:The `render_mode` attribute is not defined")
def test_supersuit_style_vecenv_quirks() -> None:
    venv = ConcatLikeVecEnv([lambda: gym.make(EASY_ID)] * 3)
    model = R2I(venv, seed=0, **TINY)
    assert is_vecenv_wrapped(model.env, VecMonitor)
    dones_seen: list[np.ndarray] = []

    class Dones(BaseCallback):
        def _on_step(self) -> bool:
            dones_seen.append(self.locals["dones"])
            return True

    model.learn(3 * 60, callback=[Dones(), StopTrainingOnMaxEpisodes(max_episodes=10)])
    assert all(d.dtype == bool for d in dones_seen)
    assert len(model.ep_info_buffer) == 3  # one 51-step episode per env
    for stream in stream_records(model):
        assert stream["is_last"].sum() == 1 and stream["is_terminal"].sum() == 1


class TwoAgentRecall(ParallelEnv):  # type: ignore[misc, valid-type]
    """A PettingZoo ParallelEnv: both agents must repeat the first symbol they were shown."""

    metadata = {"name": "two_agent_recall_v0", "render_modes": []}
    possible_agents = ["a0", "a1"]

    def __init__(self, length: int = 6) -> None:
        self.length = length
        self.agents: list[str] = []
        self.render_mode = None

    def observation_space(self, agent: str) -> spaces.Space:
        return spaces.Discrete(4)

    def action_space(self, agent: str) -> spaces.Space:
        return spaces.Discrete(4)

    def reset(self, seed: int | None = None, options: dict | None = None) -> Any:
        self.rng = np.random.default_rng(seed)
        self.agents, self.t = list(self.possible_agents), 0
        self.cue = {a: int(self.rng.integers(4)) for a in self.agents}
        return dict(self.cue), {a: {} for a in self.agents}

    def step(self, actions: dict[str, Any]) -> Any:
        self.t += 1
        done = self.t >= self.length
        obs = {a: int(self.rng.integers(4)) for a in self.agents}
        rewards = {a: float(int(actions[a]) == self.cue[a]) for a in self.agents}
        terminations = {a: done for a in self.agents}
        truncations = {a: False for a in self.agents}
        infos: dict[str, dict] = {a: {} for a in self.agents}
        if done:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def close(self) -> None:
        pass


@pytest.mark.filterwarnings("ignore::UserWarning")
@pytest.mark.parametrize("num_cpus", [0, 2])
def test_supersuit_concat_vec_env(num_cpus: int) -> None:
    ss = pytest.importorskip("supersuit")
    pettingzoo = pytest.importorskip("pettingzoo")
    assert issubclass(TwoAgentRecall, pettingzoo.ParallelEnv)
    parallel_env = TwoAgentRecall()
    parallel_env.reset(seed=0)  # seed here, not through R2I(seed=...)
    venv = ss.pettingzoo_env_to_vec_env_v1(parallel_env)
    venv = ss.concat_vec_envs_v1(venv, 2, num_cpus=num_cpus, base_class="stable_baselines3")
    model = R2I(venv, seed=0, **TINY)  # ConcatVecEnv has no seed(): tolerated
    assert model.n_envs == 4
    model.learn(4 * 20)
    assert model.num_timesteps == 80
    for stream in stream_records(model):
        assert stream["is_last"].sum() >= 2


# --------------------------------------------------------------------------- image observations


class ImageRecall(gym.Env):
    """64x64x3 uint8 frames: a coloured first frame, then grey ones; repeat the colour."""

    observation_space = spaces.Box(0, 255, (64, 64, 3), np.uint8)
    action_space = spaces.Discrete(3)

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> Any:
        super().reset(seed=seed)
        self.t, self.cue = 0, int(self.np_random.integers(3))
        frame = np.zeros((64, 64, 3), np.uint8)
        frame[:32, :, self.cue] = 255  # the top half only: the layout matters
        return frame, {}

    def step(self, action: Any) -> Any:
        self.t += 1
        frame = np.full((64, 64, 3), 128, np.uint8)
        return frame, float(int(action) == self.cue), self.t >= 4, False, {}


def test_image_observations_are_transposed_and_encoded_right() -> None:
    model = R2I(ImageRecall(), seed=0, **tiny(learning_starts=1000))
    assert model.policy_class is CnnPolicy
    assert is_vecenv_wrapped(model.env, VecTransposeImage)
    assert model.observation_space.shape == (3, 64, 64)
    (key,) = model._agent.obs_spec.keys
    assert key.channels_first and key.image_hwc == (64, 64, 3)

    model.learn(12)
    stream = stream_records(model)[0]
    assert stream["obs"].shape[1:] == (3, 64, 64)
    first = stream["obs"][stream["is_first"]][0]
    assert first[:, :32].max() == 255 and first[:, 32:].max() == 0  # CHW of the top-half frame

    # The encoder sees the same HWC image whether the env's frame came CHW or HWC.
    raw_env = ImageRecall()
    frame, _ = raw_env.reset(seed=1)
    hwc_agent = Agent(model.config, raw_env.observation_space, model.action_space)
    params = model.train_state.wm_params
    chw_embed = model._agent.wm.apply(
        params, {"obs": frame.transpose(2, 0, 1)[None]}, 1, method=WorldModel.encode
    )
    hwc_embed = hwc_agent.wm.apply(params, {"obs": frame[None]}, 1, method=WorldModel.encode)
    np.testing.assert_allclose(np.asarray(chw_embed), np.asarray(hwc_embed), rtol=1e-5, atol=1e-5)
    flipped = model._agent.wm.apply(
        params, {"obs": frame[::-1].transpose(2, 0, 1)[None].copy()}, 1, method=WorldModel.encode
    )
    assert not np.allclose(np.asarray(flipped), np.asarray(chw_embed))

    # predict accepts the raw HWC frame (un-batched) as well as the transposed one.
    hwc_action, hwc_state = model.predict(frame, deterministic=True)
    chw_action, chw_state = model.predict(frame.transpose(2, 0, 1), deterministic=True)
    assert hwc_action == chw_action
    np.testing.assert_array_equal(hwc_state[1], chw_state[1])
    with pytest.raises(ValueError, match="uint8 images, which R2I encodes with a CNN"):
        R2I("MlpPolicy", ImageRecall(), _init_setup_model=False)


# --------------------------------------------------------------------------- learning quality

# MemoryLength-10 with the "cpu" preset runs in the default suite (issues 3 and 4: the R2I
# face drives the core ``Learner``). RepeatPrevious-Easy is marked slow: with the cpu preset it
# took 1401 s on 2 CPU cores shared with a CI run, with the paper's small-memory preset days.


@pytest.mark.learning
def test_memory_length_10_cpu_preset_learns() -> None:
    """R2I("MemoryLength-10", preset="cpu") reaches a mean return >= 0.9 over 100 evaluation
    episodes after 5000 env steps (about 1000 train steps; about 5 minutes on 2 CPU cores)."""
    model = R2I("MemoryLength-10", preset="cpu", seed=0)
    model.learn(5_000)  # the README quickstart budget
    mean, _ = evaluate_policy(
        model, make_vec_env("r2i/MemoryLength-10-v0", n_envs=1, seed=100), n_eval_episodes=100
    )
    assert mean >= 0.9


@pytest.mark.learning
@pytest.mark.slow
def test_repeat_previous_easy_cpu_preset_learns() -> None:
    """R2I("RepeatPrevious-Easy", preset="cpu") reaches >= 0.9 over 100 evaluation episodes
    after 30000 env steps (the core loop of tests/test_learning.py reached 0.91 at 20000)."""
    model = R2I("RepeatPrevious-Easy", preset="cpu", seed=0)
    model.learn(30_000)
    mean, _ = evaluate_policy(model, make_vec_env(EASY_ID, n_envs=1, seed=100), n_eval_episodes=100)
    assert mean >= 0.9


@pytest.mark.learning
@pytest.mark.slow
def test_repeat_previous_easy_default_preset_learns() -> None:
    model = R2I("RepeatPrevious-Easy", seed=0)
    assert model.preset == "small-memory"
    model.learn(500_000)
    mean, _ = evaluate_policy(model, make_vec_env(EASY_ID, n_envs=1, seed=100), n_eval_episodes=20)
    assert mean >= 0.9
