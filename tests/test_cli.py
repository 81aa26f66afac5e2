"""The ``r2i`` command: ``envs``, ``train`` and ``eval``.

``train`` and ``eval`` run in-process (``cli.main``) with the tiny config the other face tests
use, so that they reuse its compiled agent; ``envs`` runs through the installed entry point.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from typing import Any

import pytest

from r2i_agent import cli
from r2i_agent.envs import bundled_ids

TINY_SET = ["batch_size=2", "batch_length=8", "learning_starts=32", "train_ratio=16"]


def test_envs_lists_every_bundled_id() -> None:
    command = shutil.which("r2i")
    args = [command, "envs"] if command else [sys.executable, "-m", "r2i_agent.cli", "envs"]
    result = subprocess.run(args, capture_output=True, text=True, check=True, timeout=120)
    lines = result.stdout.splitlines()
    assert lines[0].split() == ["id", "family", "description"]
    listed = [line.split()[0] for line in lines[2:] if line.startswith("r2i/")]
    assert listed == bundled_ids()
    assert f"{len(listed)} environments" in result.stdout


def test_parse_override() -> None:
    assert cli.parse_override("batch_size=16") == ("batch_size", 16)
    assert cli.parse_override("model_lr=3e-4") == ("model_lr", 3e-4)
    assert cli.parse_override("sequence_model=gru") == ("sequence_model", "gru")
    with pytest.raises(Exception, match="expected KEY=VALUE"):
        cli.parse_override("batch_size")


def test_train_then_eval(tmp_path: Any, capsys: Any) -> None:
    out = tmp_path / "run"
    argv = ["train", "RepeatPrevious-Easy", "--steps", "110", "--preset", "cpu", "--seed", "0"]
    argv += ["--out", str(out), "--eval-episodes", "2", "--video", str(out / "videos")]
    argv += [arg for value in TINY_SET for arg in ("--set", value)]
    assert cli.main(argv) == 0
    printed = capsys.readouterr().out
    assert "Training R2I (preset cpu) on r2i/RepeatPrevious-Easy-v0" in printed
    assert "mean return" in printed and "over 2 episodes" in printed

    assert (out / cli.MODEL_FILE).is_file()
    assert (out / cli.CURVE_FILE).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    rows = cli.read_metrics(out / cli.METRICS_FILE)
    assert rows and rows[-1]["time/total_timesteps"] == "110"
    assert any(row.get("rollout/ep_rew_mean") for row in rows)  # 51-step episodes ended
    assert any(row.get("train/world_model_loss") for row in rows)
    result = json.loads((out / cli.RESULT_FILE).read_text())
    assert result["steps"] == 110 and result["preset"] == "cpu"
    assert -1.0 <= result["mean_return"] <= 1.0
    # --video: the final evaluation's first episode (51 steps and the reset frame).
    assert result["videos"] == [str(out / "videos" / "r2i-episode-0.mp4")]
    assert _frame_count(out / "videos" / "r2i-episode-0.mp4") == 52

    argv = ["eval", str(out / cli.MODEL_FILE), "RepeatPrevious-Easy", "--episodes", "1"]
    assert cli.main([*argv, "--video", str(tmp_path / "eval")]) == 0
    printed = capsys.readouterr().out
    assert "mean return" in printed and "Recorded 1 episode(s)" in printed
    assert _frame_count(tmp_path / "eval" / "r2i-episode-0.mp4") == 52


def _frame_count(path: Any) -> int:
    import imageio

    reader = imageio.get_reader(path)
    try:
        return int(reader.count_frames())
    finally:
        reader.close()


def test_errors_exit_with_status_2(tmp_path: Any, capsys: Any) -> None:
    assert cli.main(["train", "No-Such-Env", "--out", str(tmp_path)]) == 2
    assert "Unknown environment 'No-Such-Env'" in capsys.readouterr().err
    assert cli.main(["train", "RepeatPrevious-Easy", "--set", "colour=red"]) == 2
    assert "unexpected keyword argument(s) ['colour']" in capsys.readouterr().err
    assert cli.main(["eval", str(tmp_path / "missing.zip"), "RepeatPrevious-Easy"]) == 2
    assert "No R2I model at" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        cli.main(["train"])  # argparse: ENV is required
