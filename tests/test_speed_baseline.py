"""speed --baseline and throughput: another commit installed apart and timed in turns.

The baseline here is HEAD itself (any commit would do; HEAD keeps the test independent of the
history), installed into a temporary folder, so no timing or ratio is checked: only that each
worker imports its own copy and that the records, tables and plot come out. The two tests
that compile a train step in two worker processes each are ``slow`` (minutes on 2 cores):
``pytest -m slow tests/test_speed_baseline.py``.
"""

from __future__ import annotations

import importlib
import json
import pathlib
import subprocess
from collections.abc import Iterator
from typing import Any

import pytest

from benchmarks import harness

ROOT = pathlib.Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def speed() -> Any:
    return importlib.import_module("benchmarks.speed")


@pytest.fixture(scope="module")
def head() -> Iterator[dict[str, Any]]:
    with harness.installed_revision("HEAD") as inst:
        yield inst


def test_installed_head_is_imported_from_its_site_folder(head: dict) -> None:
    commit = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                            text=True, check=True).stdout.strip()  # fmt: skip
    assert head["commit"] == commit
    site = pathlib.Path(head["site"])
    assert pathlib.Path(head["module_file"]) == site / "r2i_agent" / "__init__.py"
    # The envs and wrappers subpackages are installed inside the copy too.
    assert (site / "r2i_agent" / "envs" / "__init__.py").is_file()
    assert (site / "r2i_agent" / "wrappers" / "__init__.py").is_file()
    # Without the site folder a worker imports this checkout.
    here = pathlib.Path(harness.module_file(None, site.parent)).resolve()
    assert here == (ROOT / "r2i_agent" / "__init__.py").resolve()


@pytest.mark.slow
def test_train_step_against_the_baseline(speed: Any, head: dict) -> None:
    (rec,) = speed.baseline_train_steps("tiny", head, repeats=2, calls=1)
    assert (rec["setting"], rec["batch_size"], rec["batch_length"]) == ("tiny", 2, 4)
    for label in ("current", "baseline"):
        side = rec[label]
        assert len(side["times_s"]) == 2 and side["train_step_ms"] > 0
        assert side["compile_s"] > 0
    assert pathlib.Path(rec["baseline"]["module_file"]).is_relative_to(head["site"])
    assert not pathlib.Path(rec["current"]["module_file"]).is_relative_to(head["site"])
    assert rec["baseline_over_current"] == pytest.approx(
        rec["baseline"]["train_step_ms"] / rec["current"]["train_step_ms"]
    )
    table = speed.baseline_markdown({"commit": head["commit"], "records": [rec]})
    assert f"| tiny | 2 x 4 | {rec['current']['train_step_ms']:.0f} |" in table


def test_a_task_a_version_cannot_build_is_unsupported(head: dict) -> None:
    task = {"factory": "benchmarks.harness.settings:train_step_worker", "env_id": harness.ENV_ID,
            "preset": "cpu", "overrides": {"no_such_field": 1}, "batch_size": 2,
            "batch_length": 4}  # fmt: skip
    sides = harness.compare_versions(task, head, repeats=1, request={"calls": 1})
    for label in ("current", "baseline"):
        assert "no_such_field" in sides[label]["unsupported"]


@pytest.mark.slow
def test_throughput_tiny(tmp_path: pathlib.Path) -> None:
    throughput = importlib.import_module("benchmarks.throughput")
    result = throughput.run("tiny", tmp_path, baseline="HEAD")
    saved = json.loads((tmp_path / "throughput.json").read_text())
    assert (tmp_path / "throughput.png").stat().st_size > 0
    assert saved["partial"] is False and saved["mode"] == "tiny"
    (rec,) = saved["tasks"]
    assert rec["env_id"] == "r2i/RepeatPrevious-Easy-v0"
    for label in ("current", "baseline"):
        side = rec[label]
        assert (side["batch_size"], side["batch_length"]) == (2, 8)
        assert len(side["env_steps_per_s_per_repeat"]) == 2 and side["env_steps_per_s"] > 0
        assert [r["env_steps"] for r in side["repeats"]] == [16, 16]
        assert side["warm_env_steps"] >= 32
    assert rec["current_over_baseline"] > 0
    table = throughput.markdown(result)
    assert "| r2i/RepeatPrevious-Easy-v0 | current | 2 x 8 |" in table
