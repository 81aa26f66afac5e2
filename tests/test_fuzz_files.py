"""The loaders fuzzed (issue 33, item 3): hypothesis mutates a valid model file and a valid
replay file (``tests/_file_mutations.py``), and ``R2I.load``, ``set_parameters`` and
``load_replay_buffer`` must end every mutation in a clean ``ValueError`` that names the file's
problem, or in a clean load where the mutation is harmless: no other exception, no crash, no
hang. The memory-watching run is a child process, so a failure cannot take the test run down.

``R2I_FUZZ_EXAMPLES`` sets the examples per strategy and target (default 12, seeds fixed by
``derandomize``); ``R2I_FUZZ_REPORT=path.json`` writes every outcome, which the longer run in
``benchmarks/results/fuzz_files/`` records (``python benchmarks/fuzz_files.py``).
"""

from __future__ import annotations

import json
import os
import pathlib
import resource
import signal
import subprocess
import sys
import warnings
from collections.abc import Callable, Iterator
from typing import Any

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from r2i_agent import R2I
from tests import _file_mutations as mutations

EXAMPLES = int(os.environ.get("R2I_FUZZ_EXAMPLES", "12"))
HANG_S = 120  # one load of these tiny files takes well under a second once compiled
SMALL = dict(units=16, deter=16, state_size=8, n_layers=1, stoch=4, classes=4,
             encoder_units=16, decoder_units=16, head_units=16, actor_units=16)  # fmt: skip
OUTCOMES: list[dict[str, Any]] = []


@pytest.fixture(scope="module")
def files(tmp_path_factory: pytest.TempPathFactory) -> Iterator[dict[str, Any]]:
    """A model (never trained: its train step is not compiled) with 48 env steps in its
    replay, saved, its replay saved, and a model to load parameters and replays into."""
    folder = tmp_path_factory.mktemp("fuzz")
    model = R2I("MemoryLength-10", preset="cpu", seed=0, learning_starts=64, batch_length=8,
                **SMALL)  # fmt: skip
    model.learn(48)
    model.save(folder / "model.zip")
    model.save_replay_buffer(folder / "replay.pkl")
    yield {
        "folder": folder,
        "model": (folder / "model.zip").read_bytes(),
        "replay": (folder / "replay.pkl").read_bytes(),
        "host": model,
    }
    report = os.environ.get("R2I_FUZZ_REPORT")
    if report:
        pathlib.Path(report).write_text(json.dumps(OUTCOMES, indent=1))


def _alarm(signum: int, frame: Any) -> None:
    raise TimeoutError(f"a load ran past {HANG_S} s: a hang")


def attempt(
    strategy: str, target: str, label: str, load: Callable[[], Any], file_name: str
) -> None:
    """Run ``load``: a clean load, or a ValueError naming ``file_name``, passes; anything else
    fails the test."""
    previous = signal.signal(signal.SIGALRM, _alarm)
    signal.alarm(HANG_S)
    outcome, message = "loaded", ""
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # ignored entries warn; that is a clean load
            load()
    except ValueError as error:
        outcome, message = "ValueError", str(error)
    except Exception as error:
        outcome, message = type(error).__name__, str(error)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)
    if outcome == "ValueError" and file_name not in message:  # a refusal names its file
        outcome = "ValueError not naming the file"
    rss_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    OUTCOMES.append({"strategy": strategy, "target": target, "mutation": label,
                     "outcome": outcome, "message": message[:300],
                     "max_rss_mb": rss_mb})  # fmt: skip
    assert outcome in ("loaded", "ValueError"), f"{label}: {outcome}: {message}"


def _fuzz(strategies: dict[str, Any], target: str, blob_key: str, load_kind: str) -> Any:
    @pytest.mark.parametrize("strategy", sorted(strategies))
    @settings(max_examples=EXAMPLES, deadline=None, derandomize=True, database=None,
              suppress_health_check=[HealthCheck.function_scoped_fixture,
                                     HealthCheck.too_slow, HealthCheck.data_too_large])  # fmt: skip
    @given(data=st.data())
    def test(files: dict[str, Any], strategy: str, data: st.DataObject) -> None:
        label, blob = data.draw(strategies[strategy](files[blob_key]), label="mutation")
        path = files["folder"] / f"mutated-{target}.zip"
        path.write_bytes(blob)
        host = files["host"]
        load = {
            "load": lambda: R2I.load(path),
            "set_parameters": lambda: host.set_parameters(str(path)),
            "load_replay_buffer": lambda: host.load_replay_buffer(path),
        }[load_kind]
        attempt(strategy, target, label, load, path.name)

    return test


test_a_mutated_model_file_loads_or_is_refused = _fuzz(
    mutations.MODEL_STRATEGIES, "R2I.load", "model", "load"
)
test_set_parameters_from_a_mutated_file_works_or_is_refused = _fuzz(
    {k: v for k, v in mutations.MODEL_STRATEGIES.items() if k != "data_json"},
    "set_parameters", "model", "set_parameters",
)  # fmt: skip
test_a_mutated_replay_file_loads_or_is_refused = _fuzz(
    mutations.REPLAY_STRATEGIES, "load_replay_buffer", "replay", "load_replay_buffer"
)


def test_the_fuzzed_loads_stay_within_a_memory_bound(tmp_path: pathlib.Path) -> None:
    """In a child process, the size, shape and dtype mutations of both files (the ones that
    could make a loader allocate) run after one clean load; peak RSS may not grow by more than
    500 MB over that warm interpreter's, the issue's bound."""
    script = tmp_path / "watch.py"
    script.write_text(WATCH)
    root = pathlib.Path(__file__).resolve().parents[1]
    path = os.pathsep.join(p for p in (str(root), os.environ.get("PYTHONPATH")) if p)
    env = {**os.environ, "R2I_FUZZ_EXAMPLES": str(max(4, EXAMPLES // 2)), "PYTHONPATH": path}
    done = subprocess.run([sys.executable, str(script), str(tmp_path)], capture_output=True,
                          text=True, timeout=1200, env=env, cwd=root)  # fmt: skip
    assert done.returncode == 0, done.stdout[-2000:] + done.stderr[-3000:]
    line = [x for x in done.stdout.splitlines() if x.startswith("GREW_MB")][-1]
    grew, count = float(line.split()[1]), int(line.split()[2])
    assert count >= 4 * 4, done.stdout[-2000:]
    assert grew < 500, done.stdout[-2000:]


WATCH = r"""
import os, pathlib, resource, sys, warnings
from hypothesis import HealthCheck, given, settings, strategies as st
from r2i_agent import R2I
from tests import _file_mutations as mutations
from tests.test_fuzz_files import SMALL, attempt, OUTCOMES

folder = pathlib.Path(sys.argv[1])
model = R2I("MemoryLength-10", preset="cpu", seed=0, learning_starts=64, batch_length=8, **SMALL)
model.learn(48)
model.save(folder / "model.zip")
model.save_replay_buffer(folder / "replay.pkl")
blobs = {"model": (folder / "model.zip").read_bytes(),
         "replay": (folder / "replay.pkl").read_bytes()}
with warnings.catch_warnings():
    warnings.simplefilter("ignore")
    R2I.load(folder / "model.zip")  # warm: the model code is imported and compiled once
    model.load_replay_buffer(folder / "replay.pkl")
before = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
cases = [("model", "tensors"), ("model", "data_json"), ("model", "declared_sizes"),
         ("replay", "npy_headers"), ("replay", "declared_sizes")]
strategies = {**mutations.MODEL_STRATEGIES, **mutations.REPLAY_STRATEGIES}
def watched(kind, name):
    @settings(max_examples=int(os.environ["R2I_FUZZ_EXAMPLES"]), deadline=None, derandomize=True,
              database=None, suppress_health_check=list(HealthCheck))
    @given(data=st.data())
    def run(data):
        label, blob = data.draw(strategies[name](blobs[kind]))
        path = folder / f"watched-{kind}.zip"
        path.write_bytes(blob)
        if kind == "model":
            load = lambda: R2I.load(path)
        else:
            load = lambda: model.load_replay_buffer(path)
        attempt(name, kind, label, load, path.name)
    return run


for kind, name in cases:
    watched(kind, name)()
grew = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - before) / 1024
print("GREW_MB", grew, len(OUTCOMES))
"""


def test_the_fuzz_study_counts_and_plots_a_report(tmp_path: pathlib.Path) -> None:
    """benchmarks/fuzz_files.py's table, verdict and plot from a made-up report."""
    import importlib

    study = importlib.import_module("benchmarks.fuzz_files")
    result = {
        "counts": [{"target": "R2I.load", "strategy": "tensors", "outcome": "loaded", "n": 2},
                   {"target": "R2I.load", "strategy": "tensors", "outcome": "ValueError", "n": 5},
                   {"target": "R2I.load", "strategy": "tensors", "outcome": "KeyError", "n": 1}],
        "failures": [{"outcome": "KeyError"}], "mutations": 8, "peak_rss_mb": 700.0,
        "pytest_returncode": 1, "wall_s": 60.0, "examples_per_strategy": 8,
        "machine": {"cpu_model": "test CPU"},
    }  # fmt: skip
    text = study.markdown(result)
    assert "Of 8 mutations, 2 loaded cleanly and 5 were refused" in text
    assert "1 ended otherwise" in text and "| R2I.load | tensors | 8 | 2 | 5 | 1 |" in text
    study.plot(result, tmp_path / "fuzz.png")
    assert (tmp_path / "fuzz.png").stat().st_size > 0
