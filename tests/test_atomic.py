"""Atomic saves leave nothing behind (issue 20, item 6): r2i_agent.atomic and its two users."""

from __future__ import annotations

import os
import pathlib
import signal
import subprocess
import sys
import textwrap

import numpy as np
import pytest

from r2i_agent import atomic
from r2i_agent.atomic import atomic_write, remove_stale_temps
from r2i_agent.replay import SequenceReplay


def temps(folder: pathlib.Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_write_replaces_target_and_leaves_no_temp(tmp_path: pathlib.Path) -> None:
    target = tmp_path / "model.zip"
    target.write_bytes(b"old")
    atomic_write(target, lambda f: f.write(b"new"))
    assert target.read_bytes() == b"new"
    assert temps(tmp_path) == []
    umask = os.umask(0)
    os.umask(umask)
    assert target.stat().st_mode & 0o777 == 0o666 & ~umask


def test_failed_write_keeps_the_old_file_and_removes_its_temp(tmp_path: pathlib.Path) -> None:
    target = tmp_path / "model.zip"
    target.write_bytes(b"old")

    def broken(f) -> None:
        f.write(b"half")
        raise KeyboardInterrupt  # any BaseException, as a Ctrl-C mid-save

    with pytest.raises(KeyboardInterrupt):
        atomic_write(target, broken)
    assert target.read_bytes() == b"old"
    assert temps(tmp_path) == []


def test_folder_is_fsynced_after_the_rename(tmp_path: pathlib.Path, monkeypatch) -> None:
    calls = []
    real = atomic.fsync_directory
    monkeypatch.setattr(
        atomic, "fsync_directory", lambda d: (calls.append((d, (d / "m").exists())), real(d))
    )
    atomic_write(tmp_path / "m", lambda f: f.write(b"x"))
    assert calls == [(tmp_path, True)]  # once, and only after the file had its final name


_SLOW_SAVE = textwrap.dedent(
    """
    import sys, time
    from r2i_agent.atomic import atomic_write

    def write(f):
        f.write(b"x" * 1000)
        f.flush()
        print("writing", flush=True)
        time.sleep(60)

    atomic_write(sys.argv[1], write)
    """
)


def _start_slow_save(target: pathlib.Path) -> subprocess.Popen:
    proc = subprocess.Popen(
        [sys.executable, "-c", _SLOW_SAVE, str(target)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "writing"
    return proc


def test_the_next_save_removes_what_a_killed_save_left(tmp_path: pathlib.Path) -> None:
    target = tmp_path / "model.zip"
    proc = _start_slow_save(target)
    try:
        # A save in progress is left alone, by a cleanup and by a concurrent save.
        assert len(temps(tmp_path)) == 1
        assert remove_stale_temps(target) == []
        atomic_write(tmp_path / "other.zip", lambda f: f.write(b"y"))
        assert len(temps(tmp_path)) == 1
    finally:
        proc.send_signal(signal.SIGKILL)
        proc.wait()
    assert len(temps(tmp_path)) == 1  # SIGKILL: no chance to clean up
    atomic_write(target, lambda f: f.write(b"new"))
    assert temps(tmp_path) == []
    assert target.read_bytes() == b"new"


def test_cleanup_touches_only_this_targets_temps(tmp_path: pathlib.Path) -> None:
    mine = tmp_path / ".model.zip.abc123.tmp"
    theirs = tmp_path / ".other.zip.abc123.tmp"
    unrelated = tmp_path / "model.zip.notes.tmp"
    for path in (mine, theirs, unrelated):
        path.write_bytes(b"z")
    assert remove_stale_temps(tmp_path / "model.zip") == [mine]
    assert sorted(temps(tmp_path)) == sorted([theirs.name, unrelated.name])


def test_replay_save_uses_it(tmp_path: pathlib.Path) -> None:
    replay = SequenceReplay(64, 1, seed=0)
    for t in range(8):
        replay.add_env(0, {"obs": np.full(3, t, np.float32), "is_first": np.bool_(t == 0)})
    target = tmp_path / "replay.npz"
    stale = tmp_path / ".replay.npz.dead.tmp"
    stale.write_bytes(b"left by a killed save")
    replay.save(target)
    assert temps(tmp_path) == []
    assert len(SequenceReplay.load(target)) == len(replay) == 8
