"""Shared test settings: CPU JAX, fixed seeds, no network."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MUJOCO_GL", "osmesa")
os.environ.setdefault("PYOPENGL_PLATFORM", "osmesa")

import pytest  # noqa: E402


@pytest.fixture(scope="session")
def smoke_kwargs() -> dict:
    """R2I keywords for a seconds-long smoke run on image or continuous envs."""
    return dict(
        preset="cpu", batch_size=2, batch_length=16, learning_starts=64, train_ratio=32, seed=0
    )
