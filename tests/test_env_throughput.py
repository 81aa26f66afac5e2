"""The env_throughput study on its tiny plan (n_envs=1, a handful of steps): the JSON schema
and the plot exist. No timing checks."""

import importlib
import importlib.util
import json

import pytest

pytest.importorskip("dm_control")
if importlib.util.find_spec("memory_maze") is None:
    pytest.skip("memory-maze is not installed", allow_module_level=True)


def _load():
    return importlib.import_module("benchmarks.env_throughput")


def test_tiny_run_writes_json_and_png(tmp_path):
    bench = _load()
    result = bench.run("tiny", tmp_path)
    assert (tmp_path / "env_throughput.png").stat().st_size > 0
    data = json.loads((tmp_path / "env_throughput.json").read_text())
    assert data == json.loads(json.dumps(result))
    assert data["mode"] == "tiny" and data["env_id"] == "r2i/MemoryMaze-9x9-v0"
    for key in ("cpu_model", "cpu_count", "load_average", "mujoco_gl"):
        assert key in data["machine"]
    (rec,) = data["throughput"]
    for key in ("n_envs", "vector_steps", "env_steps", "elapsed_s", "env_steps_per_s",
                "vector_steps_per_s", "reset_s", "start_workers_s"):  # fmt: skip
        assert key in rec
    assert rec["n_envs"] == 1 and rec["env_steps"] == bench.PLANS["tiny"]["steps"]
    assert rec["env_steps_per_s"] > 0
    rep = data["replay"]
    assert rep["obs_dtype"] == "uint8" and rep["obs_shape"] == [64, 64, 3]
    assert rep["frame_bytes_per_step"] == 64 * 64 * 3
    assert rep["bytes_per_step"] == 64 * 64 * 3 + 8 + 4 + 3  # frame, int64 action, reward, flags
    assert rep["bytes_per_million_steps"] == rep["bytes_per_step"] * 1_000_000
    assert rep["nbytes"] == rep["bytes_per_step"] * rep["capacity"] == rep["nbytes_expected"]
    assert "| n_envs |" in bench.markdown(result)
    # beside learn(): overlap off and on, each past its first train step, then timed
    assert [r["overlap"] for r in data["learn"]] == [False, True]
    for r in data["learn"]:
        assert r["n_envs"] == 1 and r["env_steps"] == bench.PLANS["tiny"]["learn_steps"]
        assert r["env_steps_per_s"] > 0 and 0 <= r["train_s"] <= r["elapsed_s"]
        assert r["train_steps"] > 0
