"""The studies memory and popgym in their tiny modes (JSON schema, plot, table), and smaller
checks of core_curve, compile_time, predict_latency and the harness's grid helpers.

Each tiny run trains every agent of its script for a few hundred env steps (most of the time is
R2I's compilation). No timing or learning checks.
"""

from __future__ import annotations

import importlib
import json
import pathlib
from types import ModuleType
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import r2i_agent  # noqa: F401  (registers the envs)
from benchmarks import harness

pytest.importorskip("sb3_contrib")

ROOT = pathlib.Path(__file__).resolve().parents[1]


def _load(name: str) -> ModuleType:
    """The study ``benchmarks.<name>``."""
    return importlib.import_module(f"benchmarks.{name}")


RECORD_TYPES: dict[str, type | tuple[type, ...]] = {
    "agent": str,
    "task": str,
    "seed": int,
    "env_steps": int,
    "final_return": float,
    "wall_s": float,
    "curve": list,
}


def _check_records(data: dict[str, Any], extra: dict[str, type]) -> None:
    for key in ("machine", "command", "mode", "records"):
        assert key in data
    for key in ("cpu_model", "cpu_count", "load_average", "jax", "backend", "device"):
        assert key in data["machine"]
    assert data["mode"] == "tiny"
    for rec in data["records"]:
        for key, kind in {**RECORD_TYPES, **extra}.items():
            assert isinstance(rec[key], kind), (key, rec[key])
        assert rec["env_steps"] == data["budget"]["env_steps"]
        assert rec["wall_s"] > 0
        points = [p["env_steps"] for p in rec["curve"]]
        assert points == sorted(points) and points[-1] == rec["env_steps"]
        assert rec["final_return"] == rec["curve"][-1]["mean_return"]
        for point in rec["curve"]:
            assert isinstance(point["mean_return"], float)
            assert len(point["returns"]) == rec["eval_episodes"]


@pytest.fixture(scope="module")
def memory_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[ModuleType, pathlib.Path, dict]:
    memory = _load("memory")
    out = tmp_path_factory.mktemp("memory")
    return memory, out, memory.run("tiny", out)


@pytest.fixture(scope="module")
def popgym_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[ModuleType, pathlib.Path, dict]:
    popgym = _load("popgym")
    out = tmp_path_factory.mktemp("popgym")
    return popgym, out, popgym.run("tiny", out)


def test_memory_json_png_and_table(memory_run: tuple[ModuleType, pathlib.Path, dict]) -> None:
    memory, out, result = memory_run
    assert (out / "memory.png").stat().st_size > 0
    data = json.loads((out / "memory.json").read_text())
    assert data["records"] == json.loads(json.dumps(result["records"]))
    assert data["budget"]["env_steps"] == memory.MODES["tiny"]["steps"]
    _check_records(data, {"success": bool})
    assert {r["agent"] for r in data["records"]} == {"r2i", "dreamerv3-gru", "recurrent-ppo"}
    assert len(data["records"]) == 3 and {r["task"] for r in data["records"]} == {"MemoryLength-10"}
    r2i = {a["name"]: a["kwargs"] for a in data["agents"]}
    assert r2i["r2i"]["sequence_model"] == "s3m" and r2i["dreamerv3-gru"]["sequence_model"] == "gru"
    for rec in data["records"]:  # the tiny mode keeps its own small windows
        assert rec["kwargs"] == r2i[rec["agent"]]
        if rec["algo"] == "r2i":  # what the preset resolved, recorded
            assert (rec["resolved"]["batch_size"], rec["resolved"]["batch_length"]) == (2, 8)
    table = memory.markdown(result)
    for agent in ("r2i", "dreamerv3-gru", "recurrent-ppo"):
        assert f"| {agent} | MemoryLength-10 | " in table


def test_memory_merge_combines_runs_of_one_plan(
    memory_run: tuple[ModuleType, pathlib.Path, dict],
    tmp_path: pathlib.Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    """``--merge`` joins runs of one plan (here seed 0 and a copy relabelled seed 1) and refuses
    duplicates, other budgets and files that are not results."""
    memory, out, result = memory_run
    other = json.loads(json.dumps(result))
    other["budget"]["seeds"] = [1]
    for rec in other["records"]:
        rec["seed"] = 1
    paths = {"a": out / "memory.json", "b": tmp_path / "b.json", "c": tmp_path / "c.json"}
    paths["b"].write_text(json.dumps(other))
    longer = json.loads(json.dumps(other))
    longer["budget"]["env_steps"] *= 2
    paths["c"].write_text(json.dumps(longer))
    (tmp_path / "junk.json").write_text("{not json")
    (tmp_path / "foreign.json").write_text('{"records": []}')
    merged = memory.main(["--merge", str(paths["a"]), str(paths["b"]), "--out", str(tmp_path)])
    saved = json.loads((tmp_path / "memory.json").read_text())
    assert (tmp_path / "memory.png").stat().st_size > 0
    assert saved["records"] == json.loads(json.dumps(merged["records"]))
    assert [(r["agent"], r["seed"]) for r in saved["records"]] == [
        (a, s) for a in ("r2i", "dreamerv3-gru", "recurrent-ppo") for s in (0, 1)
    ]  # by task, agent, seed
    assert saved["budget"]["seeds"] == [0, 1] and len(saved["merged_from"]) == 2
    assert saved["merge_command"].startswith("python -m benchmarks.memory --merge ")
    assert "| r2i | MemoryLength-10 | " in memory.markdown(merged)
    bad = {"duplicate": ("a", "a"), "env_steps": ("a", "c"), "cannot read": ("a", "junk"),
           "not a benchmark result": ("foreign", "a")}  # fmt: skip
    for message, (x, y) in bad.items():
        files = [str(paths.get(k, tmp_path / f"{k}.json")) for k in (x, y)]
        with pytest.raises(SystemExit):
            memory.main(["--merge", *files, "--out", str(tmp_path / "never")])
        assert message in capsys.readouterr().err
    assert not (tmp_path / "never").exists()


def test_memory_r2i_windows_hold_whole_episodes() -> None:
    """Tasks longer than the cpu preset's 64-step window get a longer one, same steps per batch."""
    memory = _load("memory")
    base = memory.agents(memory.R2I_CPU, {})
    lengths = {"MemoryLength-10": 11, "MemoryLength-100": 101, "DiscountingChain-30": 100}
    for task, env_id in memory.task_list(memory.MEMORY_LENGTHS, memory.DELAYS):
        if task in lengths:
            assert memory.episode_length(env_id) == lengths[task]
        for spec in base:
            adapted = memory.cover_episodes(env_id, spec)
            if spec.algo != "r2i":
                assert adapted == spec
                continue
            window = adapted.kwargs.get("batch_length", 64)
            assert window >= 2 * memory.episode_length(env_id) or window == 64 < 2 * 11
            assert window & (window - 1) == 0
            assert adapted.kwargs.get("batch_size", 16) * window == 16 * 64
            assert {k: v for k, v in adapted.kwargs.items() if not k.startswith("batch")} == (
                spec.kwargs
            )
    windows = {t: memory.cover_episodes(e, base[0]).kwargs.get("batch_length", 64)
               for t, e in memory.task_list(memory.MEMORY_LENGTHS, memory.DELAYS)}  # fmt: skip
    assert windows == {"MemoryLength-10": 64, "MemoryLength-30": 64, "MemoryLength-60": 128,
                       "MemoryLength-100": 256, "DiscountingChain-10": 256,
                       "DiscountingChain-30": 256, "DiscountingChain-100": 256}  # fmt: skip


def test_popgym_json_png_and_table(popgym_run: tuple[ModuleType, pathlib.Path, dict]) -> None:
    popgym, out, result = popgym_run
    assert (out / "popgym.png").stat().st_size > 0
    data = json.loads((out / "popgym.json").read_text())
    _check_records(data, {"best_return": float})
    assert {r["agent"] for r in data["records"]} == {"r2i", "recurrent-ppo"}
    for rec in data["records"]:  # evaluated before training too
        assert [p["env_steps"] for p in rec["curve"]] == data["budget"]["eval_points"]
    table = popgym.markdown(result)
    for agent in ("r2i", "recurrent-ppo"):
        assert f"| {agent} | RepeatPrevious-Easy | 1 | " in table


def test_memory_success_rules() -> None:
    memory = _load("memory")
    assert memory.success("MemoryLength-30", [1.0] * 19 + [-1.0])  # mean 0.9
    assert not memory.success("MemoryLength-30", [1.0] * 18 + [-1.0] * 2)
    bonus = 1.0 + 0.1  # the env's own float sum
    assert memory.success("DiscountingChain-10", [bonus] * 5)
    assert not memory.success("DiscountingChain-10", [1.0] * 5)
    assert memory.bonus_fraction([bonus, 1.0, 1.0, bonus]) == 0.5
    assert memory.MODES["quick"]["seeds"] == 1 and memory.MODES["full"]["seeds"] >= 3
    assert len(memory.MODES["full"]["tasks"]) == 7


def test_ppo_budget_must_be_whole_rollouts() -> None:
    common = harness
    assert common.checkpoints(4096, 2048) == [2048, 4096]
    assert common.checkpoints(5000, 2048) == [2048, 4096, 5000]
    ppo = common.AgentSpec("recurrent-ppo", "recurrent-ppo", {})
    common.check_plan([ppo], 4096, 2048)
    with pytest.raises(common.PlanError, match="rollouts"):
        common.check_plan([ppo], 5000, 2048)


def test_tasks_and_agents_flags_restrict_the_grid(
    tmp_path: pathlib.Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--tasks`` / ``--agents`` run a subset of a mode; unknown names stop before any run."""
    memory = _load("memory")
    result = memory.run("tiny", tmp_path, only_agents=["recurrent-ppo"])
    assert [r["agent"] for r in result["records"]] == ["recurrent-ppo"]
    assert [a["name"] for a in result["agents"]] == ["recurrent-ppo"]
    assert result["budget"]["tasks"] == ["MemoryLength-10"]
    items = ["a", "b", "c"]
    assert harness.select("task", items, ["c", "a"], str) == ["a", "c"]
    assert harness.select("task", items, None, str) == items
    assert harness.comma_list(" MemoryLength-10, MemoryLength-30,") == [
        "MemoryLength-10",
        "MemoryLength-30",
    ]
    for flag, bad in (("--tasks", "MemoryLength-7"), ("--agents", "dqn")):
        with pytest.raises(SystemExit) as exit_info:
            memory.main(["--quick", flag, bad, "--out", str(tmp_path / "never")])
        assert exit_info.value.code == 2
        err = capsys.readouterr().err
        assert bad in err and ("MemoryLength-10" in err if flag == "--tasks" else "r2i" in err)
    assert not (tmp_path / "never").exists()


def test_core_curve_repeat_previous_rule_matches_the_env() -> None:
    """The probe's rule, fed a real episode, names exactly the actions the env rewards."""
    core_curve = _load("core_curve")
    env = gym.make("r2i/RepeatPrevious-Easy-v0")
    obs, _ = env.reset(seed=3)
    rng = np.random.default_rng(0)
    steps = {"obs": [obs], "reward": [0.0], "is_first": [True], "is_last": [False]}
    actions = []
    for _ in range(40):
        action = int(rng.integers(4))
        obs, reward, terminated, truncated, _ = env.step(action)
        actions.append(action)
        for key, value in zip(steps, (obs, reward, False, terminated or truncated), strict=True):
            steps[key].append(value)
    batch = {key: np.asarray(value)[None] for key, value in steps.items()}
    correct, scored = core_curve.repeat_previous_rule(batch, env.unwrapped.k)
    paid = np.asarray(steps["reward"][1:]) != 0  # reward of the action taken at step t
    np.testing.assert_array_equal(scored[0, :40], paid)
    right = np.asarray(steps["reward"][1:]) > 0
    np.testing.assert_array_equal((np.asarray(actions) == correct[0, :40])[paid], right[paid])


def test_core_curve_json_png_and_probe_records(tmp_path: pathlib.Path) -> None:
    """The core_curve study on a tiny budget: one evaluation per ``--every`` env steps, each
    with the world-model/actor split of ``--probe``, and the JSON and PNG named by ``--key``
    with the overrides recorded inside."""
    core_curve = _load("core_curve")
    overrides = '{"batch_size": 2, "batch_length": 8, "learning_starts": 64, "train_ratio": 16}'
    args = ["r2i/RepeatPrevious-Easy-v0", overrides, "--steps", "128", "--every", "64"]
    report = core_curve.main([*args, "--probe", "--key", "tiny", "--out", str(tmp_path)])
    assert [c["env_steps"] for c in report["curve"]] == [64, 128]
    assert all(-1.0 <= c["mean_return"] <= 1.0 for c in report["curve"])
    assert report["curve"][-1]["train_steps"] > 0
    names = ("policy_wm_agreement", "policy_accuracy", "wm_greedy_accuracy", "taken_accuracy",
             "policy_errors_on_neighbour_lag", "policy_errors_on_far_lag")  # fmt: skip
    for record in report["curve"]:
        for name in names:
            assert 0.0 <= record[name] <= 1.0, name
    # At the first evaluation the replay holds only the prefill, which acts at random: 1 in 4.
    assert 0.15 < report["curve"][0]["taken_accuracy"] < 0.35
    saved = json.loads((tmp_path / "tiny.json").read_text())
    assert saved["command"].startswith("python -m benchmarks.core_curve r2i/RepeatPrevious-Easy")
    assert saved["overrides"] == json.loads(overrides)
    assert saved["curve"] == report["curve"]
    assert (tmp_path / "tiny.png").stat().st_size > 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.json", "tiny.png"]


def test_variant_keys_are_short_and_the_default_folders_are_the_studies() -> None:
    """A variant's file name is its ``--key`` or a short digest of its overrides, never the
    overrides spelt out; every study writes to ``benchmarks/results/<its name>`` by default."""
    common = harness
    overrides = {"actor_layers": 2, "policy_features": "full", "imag_horizon": 3}
    assert common.variant_key({}, None, "RepeatPrevious-Easy-v0") == "RepeatPrevious-Easy-v0"
    key = common.variant_key(overrides, None, "xor10")
    assert key.startswith("xor10-") and len(key) == len("xor10-") + 6
    assert key == common.variant_key(dict(reversed(overrides.items())), None, "xor10")
    assert common.variant_key(overrides, "A", "xor10") == "A"
    for bad in ("", "../x", "a/b", ".hidden"):
        with pytest.raises(ValueError):
            common.variant_key(overrides, bad, "xor10")
    assert common.study_dir("soak") == ROOT / "benchmarks" / "results" / "soak"


def test_compile_time_child_and_report(tmp_path: pathlib.Path) -> None:
    """compile_time.py: a fresh child process times the cold train step of this tree's face
    (scan="auto" is the sequential scan on this CPU); JSON, PNG and table."""
    ct = _load("compile_time")
    result = ct.main(["--tiny", "--repeats", "1", "--out", str(tmp_path)])
    (rec,) = result["records"]
    assert rec["version"] == "current" and rec["scan"] == "auto"
    assert rec["scan_resolved"] == "sequential"
    assert rec["jax_backend"] == "cpu"
    assert rec["to_first_step_s"] >= rec["lower_s"] + rec["compile_s"] > 0
    assert json.loads((tmp_path / "compile_time.json").read_text())["summary"]["current"] > 0
    assert (tmp_path / "compile_time.png").stat().st_size > 0
    assert "to first step s" in ct.markdown(result)


def test_predict_latency_report(tmp_path: pathlib.Path) -> None:
    """predict_latency.py: predict timed for both models at n_envs 1 and 8, and the 8-env
    policy step profiled (device time, ops by part, FLOPs, bytes, memory floor); JSON, PNG and
    tables."""
    pl = _load("predict_latency")
    result = pl.main(["--tiny", "--out", str(tmp_path)])
    keys = {(r["sequence_model"], r["n_envs"]) for r in result["latency"]}
    assert keys == {(m, n) for m in ("s3m", "gru") for n in (1, 8)}
    assert all(r["current"]["median_ms"] > 0 for r in result["latency"])
    for p in result["profile"]:
        assert p["n_envs"] == 8 and p["flops"] > 0 and p["bytes_accessed"] > 0
        assert p["device_ms"] > 0 and p["op_ms_total"] > 0 and p["memory_floor"]["ms"] > 0
        assert p["op_ms_by_part"] and "random numbers (threefry)" in p["op_ms_by_part"]
    s3m = next(p for p in result["profile"] if p["sequence_model"] == "s3m")
    assert "SSM layers: B̄u, C̃x and the recurrence" in s3m["op_ms_by_part"]
    assert not json.loads((tmp_path / "predict_latency.json").read_text())["partial"]
    assert (tmp_path / "predict_latency.png").stat().st_size > 0
    assert "policy step on device ms" in pl.markdown(result)
