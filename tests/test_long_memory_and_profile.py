"""The studies long_memory and learn_profile: records, partial saves, tables.

The long-memory run here trains RecurrentPPO only (seconds); R2I's path through
``harness.run_agent`` is the one the memory study's tiny run covers. The profile's pieces are
checked on their own; its whole tiny run is behind the ``slow`` marker (minutes of compiles).
"""

from __future__ import annotations

import importlib
import json
import pathlib
from types import ModuleType
from typing import Any

import numpy as np
import pytest

from benchmarks import harness
from benchmarks.harness import grid

pytest.importorskip("sb3_contrib")


def _load(name: str) -> ModuleType:
    """The study ``benchmarks.<name>``."""
    return importlib.import_module(f"benchmarks.{name}")


@pytest.fixture(scope="module")
def long_memory() -> ModuleType:
    return _load("long_memory")


def test_long_memory_records_and_saves_after_every_evaluation(
    long_memory: ModuleType, tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    saved: list[list[dict[str, Any]]] = []
    write = grid.output.write_json

    def spy(path: pathlib.Path, result: dict[str, Any]) -> None:
        saved.append(json.loads(json.dumps(result["records"], default=str)))
        write(path, result)

    monkeypatch.setattr(grid.output, "write_json", spy)
    result = long_memory.run("tiny", tmp_path, only_agents=["recurrent-ppo"])
    # Two evaluations (128 and 256 env steps): each saved the run in progress.
    in_progress = [s[-1] for s in saved if s and s[-1].get("partial") is not None]
    assert [r["partial"] for r in in_progress] == [True, False]
    assert [len(r["curve"]) for r in in_progress] == [1, 2]
    (rec,) = result["records"]
    for key in ("agent", "task", "seed", "env_steps", "final_return", "success", "wall_s",
                "kwargs", "commit"):  # fmt: skip
        assert key in rec, key
    assert rec["task"] == "MemoryLength-100" and rec["env_steps"] == 256
    assert 0.0 <= rec["success"] <= 1.0
    assert rec["success"] == rec["curve"][-1]["success"]
    on_disk = json.loads((tmp_path / "long_memory.json").read_text())
    assert on_disk["records"][0]["final_return"] == rec["final_return"]
    assert (tmp_path / "long_memory.png").stat().st_size > 0
    table = long_memory.markdown(result)
    assert "| MemoryLength-100 | recurrent-ppo | 1 | 256 |" in table


def test_long_memory_table_marks_stopped_runs_and_targets(long_memory: ModuleType) -> None:
    record = {"task": "RepeatPrevious-Medium", "agent": "r2i", "final_return": 0.25,
              "success": None, "env_steps": 16384, "wall_s": 100.0, "partial": True,
              "seed": 0, "curve": [{"env_steps": 16384, "mean_return": 0.25}]}  # fmt: skip
    table = long_memory.markdown({"records": [record]})
    assert "| RepeatPrevious-Medium | r2i | 1 (1 stopped early) | 16384 | 0.25 | - | >= 0.8 |" in (
        table
    )
    assert "  - r2i on RepeatPrevious-Medium (seed 0, stopped): 0.25 at 16384." in table
    rising = [{"env_steps": n * 8192, "mean_return": -0.5 + 0.01 * n} for n in (1, 2, 3, 4)]
    assert long_memory.trend(rising) == pytest.approx(0.04)  # 0.01 per 8192 steps
    table = long_memory.markdown({"records": [{**record, "curve": rising}]})
    assert "-0.47 at 24576, -0.46 at 32768. Trend +0.040 per 32k env steps." in table
    assert long_memory.trend(rising[:2]) is None
    ml = long_memory.finish({"task": "MemoryLength-200", "agent": "gru", "seed": 2, "curve": [
        {"env_steps": 8, "mean_return": 0.5, "returns": [1.0, -1.0, 1.0, 1.0]}]})  # fmt: skip
    assert ml["success"] == 0.75
    assert "  - gru on MemoryLength-200 (seed 2): 0.50 (0.75) at 8." in long_memory.markdown(
        {"records": [{**ml, "final_return": 0.5, "env_steps": 8, "wall_s": 1.0}]}
    )


def _part(task: str, agent: str, steps: int = 16384) -> dict[str, Any]:
    """A one-record long_memory result, as ``run`` writes it."""
    rec = {"task": task, "agent": agent, "seed": 0, "final_return": 1.0, "success": 1.0,
           "env_steps": steps, "wall_s": 1.0, "budget_env_steps": steps,
           "curve": [{"env_steps": steps, "mean_return": 1.0, "returns": [1.0]}]}  # fmt: skip
    return {"benchmark": "long_memory", "mode": "full", "command": f"run {task}",
            "code": {}, "wall_s": 1.0, "machine": {"cpu_model": "x", "cpu_count": 2},
            "agents": [{"name": agent, "algo": "r2i", "kwargs": {}}],
            "budget": {"env_steps": steps, "eval_every": 8192, "eval_points": [steps],
                       "eval_episodes": 20, "seeds": [0], "tasks": [task]},
            "records": [rec]}  # fmt: skip


def test_long_memory_merge_writes_the_plan_order(
    long_memory: ModuleType, tmp_path: pathlib.Path
) -> None:
    """Parts arrive in any order; ``--merge`` writes tasks, then agents, as the plan does, so
    the table, the plot and the status rows can keep the file's order."""
    parts = [_part("MemoryLength-100", "recurrent-ppo"), _part("MemoryLength-100", "r2i"),
             _part("RepeatPrevious-Hard", "dreamerv3-gru"),
             _part("RepeatPrevious-Medium", "r2i")]  # fmt: skip
    files = []
    for i, part in enumerate(parts):
        files.append(tmp_path / f"{i}.json")
        files[-1].write_text(json.dumps(part))
    merged = long_memory.main(["--merge", *map(str, files), "--out", str(tmp_path / "m")])
    plan = [
        ("RepeatPrevious-Medium", "r2i"),
        ("RepeatPrevious-Hard", "dreamerv3-gru"),
        ("MemoryLength-100", "r2i"),
        ("MemoryLength-100", "recurrent-ppo"),
    ]
    assert [(r["task"], r["agent"]) for r in merged["records"]] == plan
    assert [(row["task"], row["agent"]) for row in long_memory.summary(merged)] == plan
    assert merged["budget"]["tasks"] == list(dict.fromkeys(t for t, _ in plan))
    assert [a["name"] for a in merged["agents"]] == ["r2i", "dreamerv3-gru", "recurrent-ppo"]
    # Merging the merge with one more run keeps every run's machine (a nested merge flattens).
    later = _part("MemoryLength-400", "r2i")
    later["machine"] = {"cpu_model": "y", "cpu_count": 2}
    files.append(tmp_path / "later.json")
    files[-1].write_text(json.dumps(later))
    again = long_memory.main(["--merge", str(tmp_path / "m" / "long_memory.json"),
                              str(files[-1]), "--out", str(tmp_path / "m2")])  # fmt: skip
    assert [m["machine"]["cpu_model"] for m in again["merged_from"]] == ["x"] * 4 + ["y"]
    assert [m["command"] for m in again["merged_from"]][-1] == "run MemoryLength-400"


def test_long_memory_tasks_are_registered(long_memory: ModuleType) -> None:
    import gymnasium as gym

    import r2i_agent  # noqa: F401

    for _, env_id in long_memory.TASKS:
        gym.make(env_id).close()
    assert set(long_memory.TARGETS) <= {t for t, _ in long_memory.TASKS}


def test_profile_timers_and_table() -> None:
    profile = _load("learn_profile")
    timers = profile.Timers()
    calls: list[int] = []
    fn = timers.wrap("env", lambda x: calls.append(x) or x)
    assert fn(1) == 1 and timers.calls["env"] == 0  # off: not counted
    timers.on = True
    assert fn(2) == 2 and timers.calls["env"] == 1 and timers.seconds["env"] >= 0
    fractions = {"env": 0.1, "train_step/world_model": 0.6, "python": 0.3}
    rec = {"env_id": "r2i/X-v0", "batch_size": 8, "batch_length": 128, "env_steps_per_s": 20.0,
           "fractions": fractions,
           "jitted": {"train_step": {"median_s": 0.2, "flops": 5e9, "gflops_per_s": 25.0,
                                     "fraction_of_peak": 0.5}}}  # fmt: skip
    result = {"matmul_peak": {"n": 2048, "flops_per_s": 5e10}, "tasks": [rec]}
    table = profile.markdown(result)
    assert "| r2i/X-v0 | 8 x 128 | 20.0 | 10.0 % | 60.0 % | 30.0 % |" in table
    assert "| r2i/X-v0 | train_step | 200.0 | 5.00 | 25.0 | 50 % |" in table
    assert profile.largest(rec, 1) == [("train_step/world_model", 0.6)]


@pytest.mark.slow
def test_profile_tiny_run(tmp_path: pathlib.Path) -> None:
    profile = _load("learn_profile")
    result = profile.run("tiny", tmp_path)
    (rec,) = result["tasks"]
    assert abs(sum(rec["fractions"].values()) - 1.0) < 1e-6
    assert rec["stages"]["train_step"]["calls"] > 0 and rec["stages"]["env"]["calls"] == 64
    for info in rec["jitted"].values():
        assert info["flops"] > 0 and info["gflops_per_s"] > 0
    assert (tmp_path / "learn_profile.png").stat().st_size > 0


def test_long_memory_merges_runs_of_other_budgets(
    long_memory: ModuleType, tmp_path: pathlib.Path
) -> None:
    common = harness
    parts = [_part("MemoryLength-200", "r2i", 16384), _part("RepeatPrevious-Medium", "r2i", 65536)]
    with pytest.raises(common.PlanError, match="env_steps"):
        common.merge_results("long_memory", parts, tmp_path, long_memory.plot)
    merged = common.merge_results(
        "long_memory", parts, tmp_path, long_memory.plot, free=("env_steps", "eval_points")
    )
    assert merged["budget"]["env_steps"] == [16384, 65536]
    assert [r["task"] for r in merged["records"]] == ["MemoryLength-200", "RepeatPrevious-Medium"]
    assert (tmp_path / "long_memory.png").stat().st_size > 0


def test_construction_table_groups_runs_by_preset_and_cache(tmp_path: pathlib.Path) -> None:
    construction = _load("construction")
    rows = [
        {"preset": "small-memory", "cache": "cold", "construct_s": 13.3, "import_s": 6.5},
        {"preset": "small-memory", "cache": "warm", "construct_s": 5.3, "import_s": 6.9},
        {"preset": "cpu", "cache": "cold", "construct_s": 9.0, "import_s": 6.6},
    ]
    result = {"records": rows, "target_s": 15.0, "env": "RepeatPrevious-Hard",
              "machine": {"cpu_model": "x"}}  # fmt: skip
    table = construction.markdown(result)
    assert "| small-memory | cold | 13.3 | 6.5 | < 15 s |" in table
    assert "| small-memory | warm | 5.3 | 6.9 | < 15 s |" in table
    assert "| cpu | cold | 9.0 | 6.6 | - |" in table
    construction.plot(result, tmp_path / "c.png")
    assert (tmp_path / "c.png").stat().st_size > 0


def test_seeds_argument_takes_a_count_or_a_list(long_memory: ModuleType) -> None:
    """``--seeds 3`` is seeds 0-2; ``1,2`` names seeds; ``2,`` names seed 2 alone."""
    common = harness
    assert common.seed_arg("3") == 3
    assert common.seed_arg("1,2") == [1, 2]
    assert common.seed_arg("2,") == [2]
    with pytest.raises(Exception, match="count or a list"):
        common.seed_arg("two")


def test_run_agent_checkpoints_and_resumes_an_r2i_run(
    long_memory: ModuleType, tmp_path: pathlib.Path
) -> None:
    """A run stopped after its first evaluation continues from its saved model and replay."""
    common = harness
    tiny = dict(preset="cpu", batch_size=2, batch_length=8, learning_starts=32, train_ratio=16,
                units=32, deter=32, state_size=16, n_layers=1, stoch=4, classes=4,
                encoder_units=32, decoder_units=32, head_units=32, actor_units=32)  # fmt: skip
    spec = common.AgentSpec("r2i", "r2i", tiny)
    folder = tmp_path / "ckpt"
    env_id = "r2i/MemoryLength-10-v0"
    first = common.run_agent(spec, env_id, 0, 64, 64, 1, checkpoint=folder)
    assert first["env_steps"] == 64 and first["resumed_at"] == []
    assert {p.name for p in folder.iterdir()} == {"model.zip", "replay.pkl", "record.json"}
    updates = first["n_updates"]
    second = common.run_agent(spec, env_id, 0, 128, 64, 1, checkpoint=folder)
    assert second["resumed_at"] == [64]
    assert [p["env_steps"] for p in second["curve"]] == [64, 128]
    assert second["curve"][0] == first["curve"][0]
    assert second["env_steps"] == 128 and second["n_updates"] > updates
    assert second["wall_s"] > first["wall_s"]


def test_quickstart_reports_the_readme_command_from_its_json(tmp_path: pathlib.Path) -> None:
    """The quickstart study (issue 31, item 4): the README's first command line, what it cost
    and what it learned, from a made-up report."""
    quickstart = _load("quickstart")
    argv = quickstart.train_argv(tmp_path / "ml10", 5000, tiny=False)
    assert argv[3:7] == ["train", "MemoryLength-10", "--preset", "cpu"]
    assert argv[-2:] == ["--steps", "5000"]
    metrics = tmp_path / "metrics.csv"
    metrics.write_text("time/total_timesteps,rollout/ep_rew_mean\n1000,\n2000,0.1\n3300,0.95\n")
    points = quickstart.curve(metrics)
    assert points == [{"env_steps": 2000.0, "mean_return": 0.1},
                      {"env_steps": 3300.0, "mean_return": 0.95}]  # fmt: skip
    report = {
        "train_command": "r2i train MemoryLength-10 --preset cpu --steps 5000",
        "machine": {"cpu_model": "AMD EPYC", "cpu_count": 2},
        "load_average_start": [1.5, 1.0, 1.0], "wall_s": 600.0, "cpu_s": 433.2,
        "env_steps": 5000, "eval_episodes": 20, "mean_return": 1.0, "curve": points,
        "first_at_or_above_0.9": 3300.0,
    }  # fmt: skip
    text = quickstart.markdown(report)
    assert "10.0 min of wall time, 433 s of CPU time, at a load average of 1.50" in text
    assert "mean return 1.000 over 20 episodes after 5,000 env steps" in text
    assert "first at or above 0.9 at 3,300 env steps" in text
    quickstart.plot(report, tmp_path / "q.png")
    assert (tmp_path / "q.png").stat().st_size > 0


def test_cap_diagnosis_scores_a_task_without_a_lag_from_rewards_alone() -> None:
    """Autoencode has no fixed lag: the diagnosis scores the world model's reward sign on every
    rewarded step and the actor's agreement with the world model's best action, by hand here."""
    diagnosis = _load("cap_diagnosis")
    reward = np.array([[0.0, 0.1, -0.1, 0.1, 0.0]])
    predicted = np.array([[9.0, 0.2, -0.3, -0.1, 9.0]])  # right, right, wrong on rewarded steps
    is_first = np.array([[True, False, False, False, False]])
    imagined = np.zeros((1, 5, 4))
    imagined[0, :, 2] = 1.0  # the world model's best action is 2 everywhere
    mode = np.array([[2, 2, 0, 9, 9]])  # agrees before steps 1 and 3, not before 2 (paid 1-3)
    arrays = [{"imagined": imagined, "mode": mode, "entropy": np.full((1, 5), 0.5)}]
    cat = lambda f: np.concatenate([f(a, None) for a in arrays], 0)  # noqa: E731
    result = diagnosis.score_without_lag(arrays, cat, reward, predicted, is_first)
    assert result["wm_reward_balanced"] == pytest.approx((1 / 2 + 1) / 2)  # + half, - all right
    assert result["actor_agrees_wm"] == pytest.approx(2 / 3)
    assert result["scored_reward_steps"] == 3 and result["scored_actor_steps"] == 3
    assert result["imagined_reward_best"] == 1.0 and result["imagined_reward_rest"] == 0.0
    assert result["reward_right_share"] == pytest.approx(2 / 3)


def test_profile_sized_mode_profiles_long_memorys_sized_agents() -> None:
    profile = _load("learn_profile")
    lm = _load("long_memory")
    runs = profile.sized_runs()
    specs = {s.name: s.kwargs for s in lm.agents(lm.R2I_CPU, {})}
    assert [label for label, _, _ in runs] == [
        "r2i-sized", "dreamerv3-gru-sized", "dreamerv3-gru-384"
    ]  # fmt: skip
    for label, env_id, overrides in runs:
        assert env_id == "r2i/Autoencode-Easy-v0"
        # The long_memory agent's kwargs, at the --r2i-train-ratio 16 of its Autoencode runs.
        expected = {k: v for k, v in specs[label].items() if k != "preset"}
        assert overrides == expected | {"train_ratio": 16.0}
    assert runs[1][2]["sequence_model"] == "gru" and runs[1][2]["deter"] == 256
    assert runs[2][2]["sequence_model"] == "gru" and runs[2][2]["units"] == 384
    rec = {"label": "r2i-sized", "env_id": "r2i/X-v0", "batch_size": 4, "batch_length": 256,
           "env_steps_per_s": 9.0, "fractions": {"env": 1.0}, "jitted": {}}  # fmt: skip
    table = profile.markdown({"matmul_peak": {"n": 2048, "flops_per_s": 5e10}, "tasks": [rec]})
    assert "| r2i-sized on r2i/X-v0 | 4 x 256 | 9.0 | 100.0 % |" in table


@pytest.mark.parametrize(("flag", "stem"), [("--sized", "learn_profile_sized"),
                                            ("--quick", "learn_profile")])  # fmt: skip
def test_profile_main_names_the_files_its_mode_wrote(
    flag: str, stem: str, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str],
    tmp_path: pathlib.Path,
) -> None:  # fmt: skip
    profile = _load("learn_profile")
    fake = {"wall_s": 1.0, "matmul_peak": {"n": 2048, "flops_per_s": 5e10}, "tasks": []}
    monkeypatch.setattr(profile, "run", lambda mode, out, steps: fake)
    profile.main([flag, "--out", str(tmp_path)])
    assert f"wrote {tmp_path}/{stem}.json and {stem}.png" in capsys.readouterr().out
