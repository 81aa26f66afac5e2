"""Each example in ``examples/`` runs in its ``--quick`` mode.

The examples run in-process (their ``main``) so that they reuse the agent the other face tests
compiled: their quick mode uses the same tiny config and ``Discrete(4)`` spaces.
"""

from __future__ import annotations

import pathlib
import runpy
from typing import Any

import pytest

EXAMPLES = pathlib.Path(__file__).resolve().parents[1] / "examples"


def load(name: str) -> dict[str, Any]:
    return runpy.run_path(str(EXAMPLES / f"{name}.py"), run_name=f"example_{name}")


def test_quickstart(tmp_path: Any, capsys: Any) -> None:
    mean = load("quickstart")["main"](["--quick", "--out", str(tmp_path)])
    assert -1.0 <= mean <= 1.0
    out = capsys.readouterr().out
    assert (tmp_path / "r2i_quickstart.zip").is_file()
    assert "Saved and reloaded" in out and "One episode by hand" in out


def test_sb3_dropin(tmp_path: Any, capsys: Any) -> None:
    results = load("sb3_dropin")["main"](["--quick", "--out", str(tmp_path)])
    assert set(results) == {"R2I", "RecurrentPPO"}
    for name in results:
        assert (tmp_path / name / "best_model.zip").is_file()
        assert (tmp_path / name / "evaluations.npz").is_file()
    checkpoints = {p.name for p in (tmp_path / "R2I" / "checkpoints").iterdir()}
    assert {"r2i_64_steps.zip", "r2i_replay_buffer_64_steps.pkl"} <= checkpoints
    assert "RecurrentPPO" in capsys.readouterr().out


def test_custom_env() -> None:
    module = load("custom_env")
    env = module["TMaze"](length=2, render_mode="ansi")
    sign, _ = env.reset(seed=0)
    assert sign in (module["SIGN_LEFT"], module["SIGN_RIGHT"])
    assert env.render() == "@..<"
    assert env.step(module["FORWARD"])[0] == module["CORRIDOR"]
    assert env.render() == ("L" if sign == module["SIGN_LEFT"] else "R") + "@.<"
    assert env.step(module["LEFT"])[1:3] == (0.0, False)  # no effect inside the corridor
    assert env.step(module["FORWARD"])[0] == module["JUNCTION"]
    correct = module["LEFT"] if sign == module["SIGN_LEFT"] else module["RIGHT"]
    assert env.step(correct)[1:3] == (1.0, True)
    with pytest.raises(ValueError, match="length must be >= 1"):
        module["TMaze"](length=0)
    mean = module["main"](["--quick"])
    assert -1.0 <= mean <= 1.0
