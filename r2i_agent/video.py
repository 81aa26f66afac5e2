"""Evaluation videos: a trained model's episodes recorded to MP4 (issue 32, item 2).

:func:`record_video` plays ``episodes`` episodes of an env made with
``render_mode="rgb_array"`` (every bundled env draws a frame: POPGym and BSuite a picture of
their state, Memory Maze, Atari and DMC their camera), carrying the agent's recurrent state
through :meth:`R2I.predict <r2i_agent.algorithm.R2I.predict>`, and writes one MP4 per episode
with gymnasium's ``RecordVideo`` (moviepy; the ``video`` extra). ``R2I.record_video``,
``r2i eval MODEL ENV --video DIR`` and ``r2i train ... --video`` call it.
"""

from __future__ import annotations

import os
import pathlib
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:
    from r2i_agent.algorithm import R2I


def make_render_env(env_id: str, seed: int) -> Any:
    """``env_id`` made to render RGB frames; ``ValueError`` naming the env when it cannot."""
    import gymnasium as gym

    try:
        env = gym.make(env_id, render_mode="rgb_array")
    except TypeError as error:  # an entry point without render_mode
        raise ValueError(
            f"{env_id!r} cannot render frames (render_mode='rgb_array' was refused: {error}); "
            "record a video of an env that renders."
        ) from error
    if env.render_mode != "rgb_array":
        env.close()
        raise ValueError(f"{env_id!r} does not render rgb_array frames; it cannot be recorded.")
    env.reset(seed=seed)
    return env


def record_video(
    model: R2I,
    folder: str | os.PathLike[str],
    env_id: str | None = None,
    episodes: int = 1,
    seed: int = 0,
    deterministic: bool = True,
    name_prefix: str = "r2i",
    fps: int | None = None,
) -> list[pathlib.Path]:
    """Record ``episodes`` episodes of ``model`` on ``env_id`` (default: the env it was
    trained on) to ``folder/<name_prefix>-episode-<i>.mp4``; returns the files, in order.

    :raises ValueError: when the env has no id to make it from, or renders no frames.
    :raises ImportError: naming the extra to install, when moviepy is missing.
    """
    from gymnasium.wrappers import RecordVideo

    try:
        import moviepy  # noqa: F401 - gymnasium's recorder writes with it
    except ImportError as error:
        raise ImportError(
            'recording videos needs moviepy: pip install "r2i-agent[video]"'
        ) from error
    if episodes < 1:
        raise ValueError(f"episodes must be at least 1, got {episodes}")
    from r2i_agent.budget import env_id as venv_id
    from r2i_agent.envs import resolve_env_id

    env_id = resolve_env_id(env_id) if env_id else venv_id(model.get_env())
    if not env_id:
        raise ValueError("the model has no env with a gymnasium id: pass env_id='...'")
    folder = pathlib.Path(folder)
    base = make_render_env(env_id, seed)
    # A copy: the env's metadata is usually its class's dict, shared by every instance.
    base.metadata = {
        "render_fps": 10,
        **base.metadata,
        **({} if fps is None else {"render_fps": fps}),
    }
    env = RecordVideo(base, str(folder), episode_trigger=lambda _: True,
                      name_prefix=name_prefix, disable_logger=True)  # fmt: skip
    with warnings.catch_warnings():
        # moviepy starts ffmpeg with subprocess (fork then exec at once), which JAX's fork
        # warning cannot tell from a fork that goes on running Python.
        warnings.filterwarnings("ignore", "os.fork", RuntimeWarning)
        _play(model, env, episodes, seed, deterministic)
    return [folder / f"{name_prefix}-episode-{i}.mp4" for i in range(episodes)]


def _play(model: R2I, env: Any, episodes: int, seed: int, deterministic: bool) -> None:
    """``episodes`` episodes of ``model`` on ``env``, its memory carried; closes ``env``."""
    try:
        for episode in range(episodes):
            obs, _ = env.reset(seed=seed + episode)
            state, start, done = None, np.ones((1,), dtype=bool), False
            while not done:
                action, state = model.predict(
                    obs, state=state, episode_start=start, deterministic=deterministic
                )
                obs, _, terminated, truncated, _ = env.step(action)
                start, done = np.zeros((1,), dtype=bool), bool(terminated or truncated)
    finally:
        env.close()
