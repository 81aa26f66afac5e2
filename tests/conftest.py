"""Shared test settings: CPU JAX, fixed seeds, no network."""

import atexit
import os
import shutil
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

# One XLA compilation cache per test session, in a fresh temporary directory removed at exit
# (pytest-xdist's workers, and the command-line and example tests' subprocesses, inherit it
# from the process that made it). XLA compiles are much of the
# suite's time on 2 cores, and several tests build the same agent: the Atari smoke run reuses
# the Memory Maze run's train step, for instance. JAX stores only compiles of 1 s or more.
if "JAX_COMPILATION_CACHE_DIR" not in os.environ:
    _XLA_CACHE = tempfile.mkdtemp(prefix="r2i-tests-xla-cache-")
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _XLA_CACHE
    atexit.register(shutil.rmtree, _XLA_CACHE, ignore_errors=True)

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def smoke_kwargs() -> dict:
    """R2I keywords for a seconds-long smoke run on image or continuous envs."""
    return dict(
        preset="cpu", batch_size=2, batch_length=16, learning_starts=64, train_ratio=32, seed=0
    )


@pytest.fixture(autouse=True)
def _paper_preset_by_default(request: pytest.FixtureRequest, monkeypatch: pytest.MonkeyPatch):
    """Without a ``preset``, R2I picks the cpu preset when JAX has no GPU or TPU (issue 30).
    Most tests predate that rule and build what a GPU machine builds (the paper preset for the
    env); tests marked ``cpu_default`` see this machine as it is."""
    if "cpu_default" not in request.keywords:
        from r2i_agent import build

        monkeypatch.setattr(build, "has_accelerator", lambda: True)
