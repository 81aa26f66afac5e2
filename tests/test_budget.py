"""``learn()`` without a budget, default budgets, episode-sized windows and the time estimate."""

from __future__ import annotations

import warnings
from typing import Any

import gymnasium as gym
import numpy as np
import pytest
import stable_baselines3.common.base_class as sb3_base
from stable_baselines3.common.callbacks import BaseCallback, ProgressBarCallback
from stable_baselines3.common.env_util import make_vec_env

from r2i_agent import R2I, bundled_ids
from r2i_agent import budget as budget_mod
from r2i_agent.config import get_preset

TINY: dict[str, Any] = dict(
    preset="cpu", batch_size=2, batch_length=8, learning_starts=32, train_ratio=16
)
EASY_ID = "r2i/RepeatPrevious-Easy-v0"


# --------------------------------------------------------------------------- default budgets


def test_default_budget_measured_then_suite_then_error() -> None:
    steps, why = budget_mod.default_budget("r2i/MemoryLength-10-v0", "cpu")
    assert steps == 5_000 and "measured" in why
    # The same task under a paper preset falls back to the suite's budget.
    assert budget_mod.default_budget("r2i/MemoryLength-10-v0", "small-memory")[0] == 5_000_000
    assert budget_mod.default_budget("r2i/RepeatPrevious-Hard-v0", "small-memory")[0] == 10**7
    # On a CPU the default preset is cpu, with a budget measured for the sized S3M.
    assert budget_mod.default_budget("r2i/RepeatPrevious-Hard-v0", "cpu")[0] == 40_960
    assert budget_mod.default_budget("r2i/MemoryMaze-9x9-v0", "medium-memory")[0] == 4 * 10**8
    assert budget_mod.default_budget("ALE/Pong-v5", "small")[0] == 400_000
    assert budget_mod.default_budget("dm_control/cartpole-swingup-v0", "small")[0] == 10**6
    # The bundled Atari and DMC ids are r2i/ ids too, but not POPGym's 10M-step budget.
    assert budget_mod.default_budget("r2i/atari-Pong-v0", "small")[0] == 400_000
    assert budget_mod.default_budget("r2i/dmc-cartpole-swingup-pixels-v0", "small")[0] == 10**6
    for unknown in ("CartPole-v1", None):
        with pytest.raises(ValueError, match="no default budget.*total_timesteps"):
            budget_mod.default_budget(unknown, "cpu")


def test_format_duration_and_clock_estimate() -> None:
    assert budget_mod.format_duration(45) == "45 s"
    assert budget_mod.format_duration(125) == "2 min 05 s"
    assert budget_mod.format_duration(3725) == "1 h 02 min"
    assert budget_mod.format_duration(5 * 86400) == "5.0 days"
    clock = budget_mod.LearnClock(n_envs=2, train_steps_per_env_step=0.25)
    assert not clock.ready()
    for _ in range(10):
        clock.acted(0.01)  # one vector step (2 env steps) per 10 ms
    clock.trained(1.0, 2)  # 0.5 s per train step
    assert clock.ready()
    # 1000 env steps: 500 vector steps x 10 ms + 250 train steps x 0.5 s.
    assert clock.remaining_s(1000) == pytest.approx(5.0 + 125.0)
    assert "2 min 10 s left for 1,000 env steps" in clock.summary(1000)


# --------------------------------------------------------------------------- windows


def episode_lengths(env_id: str, episodes: int = 3) -> list[int]:
    env = gym.make(env_id)
    lengths = []
    for seed in range(episodes):
        env.reset(seed=seed)
        env.action_space.seed(seed)
        steps, done = 0, False
        while not done:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            steps, done = steps + 1, terminated or truncated
        lengths.append(steps)
    env.close()
    return lengths


# Families whose episodes can end early (a fall, a mine, an exit): random play is shorter.
EARLY_ENDS = ("CartPole", "MineSweeper", "Labyrinth", "Battleship", "Concentration")


@pytest.mark.parametrize(
    "env_id", [i for i in bundled_ids() if "MemoryMaze" not in i], ids=lambda i: i[4:-3]
)
def test_cpu_windows_hold_two_longest_episodes_of_every_bundled_env(env_id: str) -> None:
    venv = make_vec_env(env_id, n_envs=1)
    declared = budget_mod.episode_steps(venv)
    venv.close()
    lengths = episode_lengths(env_id)
    assert declared is not None and max(lengths) <= declared
    if not any(f in env_id for f in EARLY_ENDS):
        assert lengths == [declared] * len(lengths)  # fixed-length tasks: exactly declared
    cpu = get_preset("cpu")
    fitted = cpu.fit_window(declared)
    assert fitted.batch_length >= 2 * declared and fitted.batch_length >= cpu.batch_length
    assert fitted.batch_length & (fitted.batch_length - 1) == 0  # a power of two
    rows = cpu.batch_size * cpu.batch_length
    assert fitted.batch_size * fitted.batch_length == max(rows, fitted.batch_length)


def test_memory_maze_declares_its_time_limit() -> None:
    from r2i_agent.envs.memory_maze import SIZES

    assert min(SIZES.values()) >= 1000  # 250 s at 4 Hz, Memory Maze's smallest maze
    assert get_preset("cpu").fit_window(SIZES["9x9"]).batch_length >= 2 * SIZES["9x9"]


def test_fit_window_rules() -> None:
    cpu = get_preset("cpu")
    assert cpu.fit_window(None) is cpu and cpu.fit_window(20) is cpu  # unknown, or short
    hard = cpu.fit_window(155)  # RepeatPrevious-Hard
    assert (hard.batch_size, hard.batch_length) == (2, 512)
    assert cpu.fit_window(103).batch_length == 256  # RepeatPrevious-Medium, Autoencode-Easy
    paper = get_preset("small-memory")
    assert paper.window_episodes == 0 and paper.fit_window(5000) is paper


def test_face_fits_windows_unless_batch_length_is_given() -> None:
    auto = R2I("MemoryLength-200", preset="cpu", _init_setup_model=False)
    assert (auto._config_data["batch_size"], auto._config_data["batch_length"]) == (2, 512)
    mine = R2I("MemoryLength-200", preset="cpu", batch_length=64, _init_setup_model=False)
    assert mine._config_data["batch_length"] == 64
    paper = R2I("MemoryLength-200", _init_setup_model=False)
    assert paper._config_data["batch_length"] == 1024


# --------------------------------------------------------------------------- learn()


class StopAt(BaseCallback):
    """Returns False once ``num_timesteps`` reaches ``limit``."""

    def __init__(self, limit: int) -> None:
        super().__init__()
        self.limit = limit

    def _on_step(self) -> bool:
        return self.num_timesteps < self.limit


@pytest.fixture()
def progress_bars(monkeypatch: pytest.MonkeyPatch) -> list[ProgressBarCallback]:
    """The ProgressBarCallbacks SB3 creates in ``learn``, recorded."""
    made: list[ProgressBarCallback] = []

    class Recording(ProgressBarCallback):
        def __init__(self) -> None:
            super().__init__()
            made.append(self)

    monkeypatch.setattr(sb3_base, "ProgressBarCallback", Recording)
    return made


def test_learn_without_budget_shows_progress_and_stops_on_callback(
    progress_bars: list[ProgressBarCallback], capsys: Any
) -> None:
    model = R2I("MemoryLength-10", seed=0, verbose=1, **TINY)
    assert model.default_budget == 5_000
    model.learn(callback=StopAt(200))
    assert model.num_timesteps == 200  # stopped by the callback, far short of the budget
    assert model._total_timesteps == 5_000
    assert len(progress_bars) == 1 and progress_bars[0].pbar is not None
    out = capsys.readouterr().out
    assert "training for 5,000 env steps" in out and "measured" in out
    assert "left for" in out and "per train step" in out  # the time-left estimate
    assert model.learner.train_steps > 2


def test_learn_with_budget_keeps_sb3_semantics(progress_bars: list[ProgressBarCallback]) -> None:
    model = R2I(EASY_ID, seed=0, **TINY)
    model.learn(64)
    assert model.num_timesteps == 64 and not progress_bars
    model.learn(total_timesteps=32, reset_num_timesteps=False, progress_bar=True)
    assert model.num_timesteps == 96 and len(progress_bars) == 1
    with pytest.raises(TypeError, match="total_timesteps"):
        model.learn(1.5)  # type: ignore[arg-type]


def test_unknown_env_without_budget_is_a_clear_error() -> None:
    model = R2I(gym.make("CartPole-v1"), seed=0, **TINY)
    with pytest.raises(ValueError, match="no default budget.*total_timesteps"):
        model.learn()


def test_paper_preset_on_cpu_warns_with_its_time() -> None:
    small = dict(units=16, deter=16, stoch=4, classes=4, state_size=8, n_blocks=2,
                 n_layers=1, encoder_units=16, head_units=16, actor_units=16, batch_size=2,
                 batch_length=8)  # fmt: skip
    model = R2I(EASY_ID, preset="small-memory", seed=0, _init_setup_model=False, **small)
    clock = budget_mod.LearnClock(1, 1 / 16)
    clock.acted(0.01)
    clock.trained(30.0, 1)
    with pytest.warns(UserWarning, match=r"sized for a GPU.*days left.*preset='cpu'"):
        clock.report(10_000_000, model.preset, True, 0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        clock.report(16, model.preset, True, 0)  # 30 s left: no warning
    assert np.isfinite(clock.remaining_s(16))


def test_fit_memory_steps_picks_the_measured_sizes() -> None:
    from r2i_agent.config import MEMORY_SIZES

    cpu = get_preset("cpu")
    for steps in (None, 0, 1, 4):
        assert cpu.fit_memory_steps(steps) == (cpu, None)
    large = MEMORY_SIZES[-1][1]
    for steps in (5, 8, 16, 32, 52, 64):
        fitted, note = cpu.fit_memory_steps(steps)
        ssm = fitted.world_model.ssm
        assert (ssm.n_layers, ssm.state_size, fitted.world_model.units) == (
            large["n_layers"], large["state_size"], large["units"])  # fmt: skip
        assert note is not None and f"{steps} past observations" in note
        assert "largest measured" not in note
    fitted, note = cpu.fit_memory_steps(400)
    assert fitted.world_model.ssm.state_size == large["state_size"]
    assert note is not None and "the largest measured (for 64)" in note
    # The user's own sizes stay; a GRU and a preset without fit_memory are never resized.
    mine, _ = cpu.fit_memory_steps(64, keep={"state_size"})
    assert mine.world_model.ssm.state_size == 64 and mine.world_model.units == large["units"]
    gru = cpu.override(sequence_model="gru")
    assert gru.fit_memory_steps(64) == (gru, None)
    assert get_preset("popgym").fit_memory_steps(64) == (get_preset("popgym"), None)
    assert cpu.override(fit_memory=False).fit_memory_steps(64)[1] is None


@pytest.mark.cpu_default
def test_no_preset_on_a_cpu_picks_the_cpu_preset_and_says_so_in_one_line(
    capsys: pytest.CaptureFixture,
) -> None:
    import jax

    assert jax.default_backend() == "cpu"
    model = R2I("RepeatPrevious-Hard", _init_setup_model=False)
    lines = capsys.readouterr().out.strip().splitlines()
    assert len(lines) == 1, lines
    assert 'preset "cpu"' in lines[0] and 'preset="small-memory"' in lines[0]
    assert "64 past observations held at once" in lines[0]
    assert model.preset == "cpu"
    assert model._config_data["world_model"]["ssm"]["state_size"] == 256
    # The paper presets stay one argument away, and say nothing.
    paper = R2I("RepeatPrevious-Hard", preset="small-memory", _init_setup_model=False)
    assert paper.preset == "small-memory" and capsys.readouterr().out == ""
    # No memory demand to size for: the preset alone.
    R2I("MemoryLength-10", _init_setup_model=False)
    assert capsys.readouterr().out.strip().splitlines() == [
        'R2I: no GPU or TPU found: preset "cpu" (preset="bsuite" gives the paper\'s GPU sizes).'
    ]


@pytest.mark.cpu_default
def test_settings_measured_for_a_task_apply_unless_the_user_sets_them(
    capsys: pytest.CaptureFixture,
) -> None:
    from r2i_agent.budget import MEASURED_SETTINGS, measured_settings

    settings, why = MEASURED_SETTINGS["cpu", "r2i/Autoencode-Easy-v0"]
    assert settings == {"train_ratio": 16.0} and "long_memory" in why
    assert measured_settings("cpu", "r2i/Autoencode-Easy-v0", keep={"train_ratio"}) == ({}, None)
    assert measured_settings("cpu", None) == ({}, None)
    model = R2I("Autoencode-Easy", _init_setup_model=False)
    assert model._config_data["train_ratio"] == 16.0
    assert model._config_data["world_model"]["ssm"]["state_size"] == 256  # still sized
    line = capsys.readouterr().out
    assert "train_ratio 16 (train_ratio measured for r2i/Autoencode-Easy-v0)" in line
    # The user's own value, another task, another preset or no sizing: not applied.
    assert R2I("Autoencode-Easy", train_ratio=32, _init_setup_model=False)._config_data[
        "train_ratio"] == 32.0  # fmt: skip
    assert R2I("RepeatPrevious-Hard", _init_setup_model=False)._config_data["train_ratio"] == 64
    paper = R2I("Autoencode-Easy", preset="small-memory", _init_setup_model=False)
    assert paper._config_data["train_ratio"] == get_preset("small-memory").train_ratio
    unsized = R2I("Autoencode-Easy", preset="cpu", fit_memory=False, _init_setup_model=False)
    assert unsized._config_data["train_ratio"] == get_preset("cpu").train_ratio


def test_fit_task_is_the_measured_settings_then_the_sizing_rule() -> None:
    """One path fits a config to a task, for ``R2I(env)`` and the docs' sizes table alike:
    the same result as composing its two steps by hand, for every (preset, keep) case."""
    from r2i_agent.budget import fit_task, measured_settings

    env_id = "r2i/Autoencode-Easy-v0"
    for preset, keep in (("cpu", ()), ("cpu", {"train_ratio"}), ("cpu", {"state_size"}),
                         ("small-memory", ())):  # fmt: skip
        config = get_preset(preset)
        tuned = measured_settings(preset, env_id, keep)[0] if config.fit_memory else {}
        expected, sized = config.override(**tuned).fit_memory_steps(52, set(keep) | set(tuned))
        fitted, note = fit_task(config, env_id, 52, keep)
        assert fitted == expected
        if sized is None:
            assert note is None
        else:
            assert note is not None and note.startswith(sized)
            assert note.endswith("(train_ratio measured for r2i/Autoencode-Easy-v0)") == bool(
                tuned)  # fmt: skip
    cpu = get_preset("cpu")
    assert fit_task(cpu, env_id, 52)[0].train_ratio == 16.0
    mine = cpu.override(train_ratio=32.0)  # the user's own value stays
    assert fit_task(mine, env_id, 52, keep={"train_ratio"})[0].train_ratio == 32.0
    assert fit_task(cpu, "r2i/RepeatPrevious-Hard-v0", 64)[0].train_ratio == 64.0
    assert fit_task(cpu, None, None) == (cpu, None)
    # A preset that does not size itself takes no measured settings either.
    unsized = cpu.override(fit_memory=False)
    assert fit_task(unsized, env_id, 52) == (unsized, None)


def test_a_gpu_machine_keeps_the_paper_default() -> None:
    # (the suite's autouse fixture makes has_accelerator() True here)
    assert R2I("RepeatPrevious-Hard", _init_setup_model=False).preset == "small-memory"


@pytest.mark.cpu_default
def test_load_announces_no_default(tmp_path, capsys: pytest.CaptureFixture) -> None:
    small = dict(units=16, deter=16, state_size=8, n_layers=1, stoch=4, classes=4,
                 encoder_units=16, decoder_units=16, head_units=16, actor_units=16)  # fmt: skip
    model = R2I("RepeatPrevious-Hard", seed=0, **small)
    assert 'preset "cpu"' in capsys.readouterr().out  # built here: announced once
    model.save(tmp_path / "m.zip")
    loaded = R2I.load(tmp_path / "m.zip")
    assert capsys.readouterr().out == ""  # the file's own config: nothing to announce
    assert loaded.config == model.config
