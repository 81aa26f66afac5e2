"""R2I through rl_zoo3's own train, enjoy and --optimize (issue 32, item 1), end to end on tiny
budgets: each step reads the zoo's output folder (the saved model, ``evaluations.npz``, the
checkpoints, the Optuna study) and checks what it holds."""

from __future__ import annotations

import contextlib
import importlib.util
import io
import os
import pathlib
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
import yaml

pytest.importorskip("rl_zoo3")
optuna = pytest.importorskip("optuna")

from r2i_agent import R2I  # noqa: E402
from r2i_agent.zoo import HYPERPARAMS, SIZES, convert_r2i_params, sample_r2i_params  # noqa: E402
from r2i_agent.zoo.__main__ import main as zoo  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parents[1]
ENV = "r2i/RepeatPrevious-Easy-v0"
RUN = "r2i-RepeatPrevious-Easy-v0"  # the zoo's folder name for ENV (slashes become dashes)
TINY = ["-params", "batch_size:2", "batch_length:8", "learning_starts:32", "train_ratio:16"]


@contextlib.contextmanager
def _in(folder: pathlib.Path) -> Iterator[io.StringIO]:
    """Run in ``folder`` (the zoo writes relative paths), capturing what the zoo prints."""
    out, cwd = io.StringIO(), os.getcwd()
    os.chdir(folder)
    try:
        with contextlib.redirect_stdout(out):
            yield out
    finally:
        os.chdir(cwd)


@pytest.fixture(scope="module")
def trained(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """``train`` for 96 env steps, evaluating and checkpointing every 48, with TensorBoard."""
    folder = tmp_path_factory.mktemp("zoo")
    argv = ["train", "--algo", "r2i", "--env", ENV, "-n", "96", "--eval-freq", "48",
            "--eval-episodes", "2", "--save-freq", "48", "-f", "logs", "-tb", "tb", "--seed", "0",
            *TINY]  # fmt: skip
    with _in(folder) as out:
        assert zoo(argv) == 0
    return {"folder": folder, "run": folder / "logs" / "r2i" / f"{RUN}_1", "out": out.getvalue()}


def test_train_runs_the_zoos_experiment_manager_with_our_hyperparams(
    trained: dict[str, Any],
) -> None:
    run = trained["run"]
    assert f"Loading hyperparameters from: {HYPERPARAMS}" in trained["out"]
    model = R2I.load(run / f"{RUN}.zip")
    assert model.num_timesteps == 96 and model.preset == "cpu"
    evaluations = np.load(run / "evaluations.npz")
    assert list(evaluations["timesteps"]) == [48, 96]
    assert evaluations["results"].shape == (2, 2)  # 2 evaluations of 2 episodes
    assert np.all(np.abs(evaluations["results"]) <= 1.0)  # RepeatPrevious returns lie in [-1, 1]
    assert sorted(p.name for p in run.glob("rl_model_*_steps.zip")) == [
        "rl_model_48_steps.zip", "rl_model_96_steps.zip"]  # fmt: skip
    # The zoo's own record of the hyperparameters, an OrderedDict it writes and reads unsafely.
    config = yaml.load((run / RUN / "config.yml").read_text(), Loader=yaml.UnsafeLoader)  # noqa: S506
    config = list(map(list, config.items()))
    assert ["preset", "cpu"] in config and ["batch_length", 8] in config
    assert list((trained["folder"] / "tb" / RUN).glob("R2I_1/events.out.tfevents.*"))


def test_enjoy_plays_the_saved_model_through_the_zoos_loop(trained: dict[str, Any]) -> None:
    argv = ["enjoy", "--algo", "r2i", "--env", ENV, "-f", "logs", "--exp-id", "1", "-n", "60",
            "--no-render", "--seed", "0"]  # fmt: skip
    with _in(trained["folder"]) as out:
        assert zoo(argv) == 0
    text = out.getvalue()
    assert f"Loading logs/r2i/{RUN}_1/{RUN}.zip" in text
    # One 51-step episode of RepeatPrevious-Easy in 60 steps, with the agent's memory carried.
    assert "1 Episodes" in text and "Mean episode length: 51.00" in text


USER_ENV = """
import gymnasium as gym
gym.register("UserRepeat-v0", entry_point="r2i_agent.envs.popgym.repeat_previous:RepeatPrevious",
             kwargs={"num_decks": 1, "k": 4})
"""


def test_optimize_runs_two_trials_of_our_sampler_on_a_users_env(
    tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Two trials on an env of the user's own, registered by ``--gym-packages`` (so the
    config's ``default`` entry applies). No train step: the budget is within the prefill, so
    this checks the sampler, the construction of each sampled config and the zoo's eval
    callback and study."""
    (tmp_path / "user_envs.py").write_text(USER_ENV, encoding="utf-8")
    monkeypatch.syspath_prepend(str(tmp_path))
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    argv = ["train", "--algo", "r2i", "--env", "UserRepeat-v0", "--gym-packages", "user_envs",
            "-n", "64", "--optimize", "--n-trials", "2", "--n-evaluations", "1",
            "--eval-episodes", "1", "--sampler", "random", "--pruner", "median",
            "--n-startup-trials", "1", "--storage", storage, "--study-name", "r2i", "--seed", "0",
            "-f", "logs", "-params", "learning_starts:64"]  # fmt: skip
    with _in(tmp_path) as out:
        assert zoo(argv) == 0
    assert "Using 'default' hyperparameters" in out.getvalue()
    study = optuna.load_study(study_name="r2i", storage=storage)
    states = optuna.trial.TrialState
    assert len(study.trials) == 2  # --n-trials
    # The zoo's median pruner may stop the second (one startup trial): it is respected.
    assert {t.state for t in study.trials} <= {states.COMPLETE, states.PRUNED}
    assert study.trials[0].state == states.COMPLETE and -1.0 <= study.trials[0].value <= 1.0
    for trial in study.trials:
        assert set(trial.params) == {"batch_length", "sizes", "train_ratio", "model_lr", "entropy"}
    assert list((tmp_path / "logs" / "r2i").glob("report_*"))  # the zoo's report


def test_the_sampler_keeps_replayed_steps_and_turns_the_sizing_rules_off() -> None:
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    for _ in range(6):
        trial = study.ask()
        params = sample_r2i_params(trial, 1, 1, {})
        assert params["batch_size"] * params["batch_length"] == 1024
        assert params["fit_memory"] is False and params["window_episodes"] == 0
        assert {k: params[k] for k in SIZES["cpu"]} in SIZES.values()
        assert convert_r2i_params(trial.params) == params  # --trial-id gives the same keywords


def _generator() -> Any:
    spec = importlib.util.spec_from_file_location(
        "zoo_hyperparams", ROOT / "tools" / "zoo_hyperparams.py"
    )
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_shipped_hyperparams_name_every_bundled_id_with_its_budget() -> None:
    from r2i_agent.budget import default_budget
    from r2i_agent.envs import bundled_ids
    from r2i_agent.wrappers.atari import atari_id

    atari_id("Tetris")  # a game registered on demand (as tests/test_atari.py does) is not listed
    generator = _generator()
    assert HYPERPARAMS.read_text(encoding="utf-8") == generator.render(), (
        "stale: python tools/zoo_hyperparams.py"
    )
    entries = yaml.safe_load(HYPERPARAMS.read_text(encoding="utf-8"))
    assert set(bundled_ids()) <= set(entries) and "default" in entries
    for env_id in bundled_ids():
        entry = entries[env_id]
        assert entry["n_timesteps"] == default_budget(env_id, entry["preset"])[0]
    assert entries["r2i/RepeatPrevious-Hard-v0"] == {
        "policy": "auto", "preset": "cpu", "n_timesteps": 40_960}  # fmt: skip
    assert entries["r2i/MemoryMaze-9x9-v0"]["preset"] == "medium-memory"


def test_the_zoo_command_says_how_to_use_it() -> None:
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        assert zoo([]) == 2
    assert "python -m r2i_agent.zoo {train,enjoy}" in err.getvalue()
