"""The soak study (issue 20, item 7): its growth measure, table and plot, and (slow) a whole
tiny run with its SIGKILL and resume."""

from __future__ import annotations

import importlib
import json
import pathlib
from typing import Any

import pytest


@pytest.fixture(scope="module")
def soak() -> Any:
    return importlib.import_module("benchmarks.soak")


def _samples(phase: str, points: list[tuple[int, float]]) -> list[dict]:
    return [{"phase": phase, "wall_s": float(i), "env_steps": s, "rss_mb": mb}
            for i, (s, mb) in enumerate(points)]  # fmt: skip


def test_growth_compares_chunk_peaks_once_replay_is_full(soak: Any) -> None:
    samples = _samples("first", [(0, 500.0), (100, 900.0), (200, 1000.0), (200, 1100.0),
                                 (300, 1050.0), (300, 1144.0), (400, 1020.0)])  # fmt: skip
    samples += _samples("resumed", [(400, 2000.0)])
    g = soak.growth(samples, "first", full_at=200)
    assert g["chunk_peaks_mb"] == [1100.0, 1144.0, 1020.0]
    assert g["base_mb"] == 1100.0 and g["peak_mb"] == 1144.0
    assert g["growth"] == pytest.approx(0.04)  # peaks against peaks: the swing inside a chunk
    assert g["first_sample_growth"] == pytest.approx(0.144)  # is not growth
    assert soak.growth(samples, "resumed", full_at=0)["growth"] is None  # one chunk only


def test_rss_of_this_process_is_read(soak: Any) -> None:
    import os

    mb = soak.rss_mb(os.getpid())
    assert mb is not None and 10 < mb < 100_000
    assert soak.rss_mb(2**22 + 12345) is None  # no such process


@pytest.mark.slow
def test_tiny_soak_kills_resumes_and_leaves_no_temp_files(soak: Any, tmp_path: pathlib.Path):
    result = soak.run("tiny", tmp_path)
    assert json.loads((tmp_path / "soak.json").read_text())["final_env_steps"] == 1200
    assert (tmp_path / "soak.png").stat().st_size > 0
    kill = result["kill"]
    assert kill["resumed_from_env_steps"] == kill["after_checkpoint_env_steps"] >= 600
    assert kill["resumed_replay_steps"] == 400  # the saved replay came back, full
    assert result["temp_files_at_end"] == []
    assert all(g["growth"] is not None for g in result["growth"])
    assert "SIGKILL" in soak.markdown(result)


def test_xla_options_names_the_train_step_parts() -> None:
    xla = importlib.import_module("benchmarks.xla_options")
    cases = {
        "jit(_train_step)/world_model/jvp(WorldModel.encode)/vector_encoder/Dense_0/dot_general":
            "world model: encoder",
        "jit(_train_step)/world_model/transpose(jvp(WorldModel.observe_parallel))/dynamics."
        "observe/stack/layer_1/ssm/mul": "world model: SSM layers (bwd)",
        "jit(_train_step)/transpose(jvp(world_model))/WorldModel.heads/reward_head/dot":
            "world model: reward head (bwd)",
        "jit(_train_step)/world_model/reduce_sum": "world model: loss",
        "jit(_train_step)/imagination/while/body/WorldModel.img_step/dot": "imagination",
        "jit(_train_step)/actor/transpose(jvp(Actor))/Dense_0/dot": "actor (bwd)",
        "jit(_train_step)/update/add": "update",
        "jit(_train_step)/concatenate": "other",
    }  # fmt: skip
    for name, part in cases.items():
        assert xla.scope_of(name) == part, name


def test_steady_state_starts_once_replay_is_full_and_the_first_load_is_done(soak: Any) -> None:
    chunk = lambda steps, replay, **kw: {"event": "chunk", "env_steps": steps,  # noqa: E731
                                         "replay": replay, **kw}  # fmt: skip
    first = [chunk(5, 5, load_check=True), chunk(10, 10), chunk(15, 20), chunk(20, 20)]
    assert soak.steady_from(first, capacity=20) == 15  # full at 15, loaded at 5
    resumed = [{"event": "start", "env_steps": 50, "replay": 20}, chunk(55, 20), chunk(60, 20),
               chunk(70, 20, load_check=True)]  # fmt: skip
    assert soak.steady_from(resumed, capacity=20) == 70
    assert soak.steady_from([chunk(5, 5)], capacity=20) == 10**12  # never steady
