"""Atari (ale-py's gymnasium envs) with DreamerV3's preprocessing, as ``r2i/atari-<Game>-v0``.

``make_atari("Pong")`` makes ``ALE/Pong-v5`` with ``frameskip=1`` and sticky actions
(``repeat_action_probability=0.25``, the v5 default, applied per emulator frame as with v5's
own frameskip), then :class:`DreamerAtari` repeats each action 4 times, sums the rewards, takes
the max over the last two frames, and resizes to 64x64 (area resampling, as DreamerV3's
``resize: opencv``). Observations are ``(64, 64, 3)`` uint8, or ``(64, 64, 1)`` with
``grayscale=True``. ``noops=N`` takes 0..N random no-op steps at reset (DreamerV3: 0). Life
loss does not end episodes; the ALE time limit (108k frames) gives ``truncated=True``.
The minimal action set is the default (``full_action_space=True`` for DreamerV3's 18).
The outermost layer is the bundled envs' shared guard (``r2i_agent.envs._checks``): stepping
before ``reset`` or after the episode ended raises ``ResetNeededError``, and actions must be
integers of the action space (no float, ``None`` or out-of-range action reaches the ALE).

Registration is lazy: ``ale_py`` is imported only when an env is made. The ids cover the
Atari 100K games (:data:`ATARI_100K`); :func:`atari_id` registers any other game on demand.
``R2I("ALE/Pong-v5")`` itself gives raw 210x160 frames, which R2I rejects; pass
``atari_id("ALE/Pong-v5")`` (``"r2i/atari-Pong-v0"``) instead.
"""

from __future__ import annotations

import re
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

NAMESPACE = "r2i"
ENTRY_POINT = "r2i_agent.wrappers.atari:make_atari"

ATARI_100K: tuple[str, ...] = (
    "Alien", "Amidar", "Assault", "Asterix", "BankHeist", "BattleZone", "Boxing", "Breakout",
    "ChopperCommand", "CrazyClimber", "DemonAttack", "Freeway", "Frostbite", "Gopher", "Hero",
    "Jamesbond", "Kangaroo", "Krull", "KungFuMaster", "MsPacman", "Pong", "PrivateEye", "Qbert",
    "RoadRunner", "Seaquest", "UpNDown",
)  # fmt: skip

_GRAY = np.array([0.299, 0.587, 1.0 - (0.299 + 0.587)], np.float32)


def resize_area(frame: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Resize an (H, W, C) uint8 frame to ``size`` (H, W) with area (box) resampling."""
    from PIL import Image

    h, w = size
    if frame.shape[:2] == (h, w):
        return frame
    channels = [
        np.asarray(Image.fromarray(frame[..., c]).resize((w, h), Image.Resampling.BOX))
        for c in range(frame.shape[-1])
    ]
    return np.stack(channels, axis=-1).astype(np.uint8)


def to_grayscale(frame: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 -> (H, W, 1) uint8 with DreamerV3's luminance weights."""
    gray = frame.astype(np.float32) @ _GRAY
    return np.clip(np.rint(gray), 0, 255).astype(np.uint8)[..., None]


class DreamerAtari(gym.Wrapper):
    """Action repeat with max-pooling over the last two frames, resize, optional grayscale.

    Wrap an env whose own frameskip is 1 and whose observations are (H, W, 3) uint8 RGB.
    """

    def __init__(
        self,
        env: gym.Env,
        repeat: int = 4,
        size: tuple[int, int] = (64, 64),
        grayscale: bool = False,
        noops: int = 0,
    ):
        super().__init__(env)
        if repeat < 1 or noops < 0:
            raise ValueError(f"repeat must be >= 1 and noops >= 0, got {repeat}, {noops}.")
        if size[0] % 16 or size[1] % 16:
            raise ValueError(f"size must be divisible by 16 for R2I's CNN, got {size}.")
        inner = env.observation_space
        if not (isinstance(inner, spaces.Box) and inner.dtype == np.uint8 and inner.shape[-1] == 3):
            raise TypeError(f"DreamerAtari needs (H, W, 3) uint8 RGB frames, got {inner!r}.")
        self.repeat, self.size, self.grayscale, self.noops = (
            int(repeat),
            tuple(size),
            grayscale,
            noops,
        )
        shape = (*self.size, 1 if grayscale else 3)
        self.observation_space = spaces.Box(0, 255, shape, np.uint8)

    def _process(self, frame: np.ndarray) -> np.ndarray:
        frame = resize_area(np.asarray(frame, np.uint8), self.size)
        return to_grayscale(frame) if self.grayscale else frame

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        obs, info = self.env.reset(seed=seed, options=options)
        if self.noops:
            for _ in range(int(self.np_random.integers(0, self.noops + 1))):
                obs, _, terminated, truncated, info = self.env.step(0)
                if terminated or truncated:
                    obs, info = self.env.reset()
        return self._process(obs), info

    def step(self, action: Any):
        total = 0.0
        frames: list[np.ndarray] = []
        terminated = truncated = False
        info: dict[str, Any] = {}
        for _ in range(self.repeat):
            obs, reward, terminated, truncated, info = self.env.step(action)
            total += float(reward)
            frames = [*frames[-1:], np.asarray(obs)]
            if terminated or truncated:
                break
        frame = np.maximum(frames[0], frames[-1]) if len(frames) == 2 else frames[-1]
        return self._process(frame), total, bool(terminated), bool(truncated), info


def _ensure_ale() -> None:
    try:
        import ale_py
    except ImportError as exc:  # pragma: no cover - depends on the extra
        raise ImportError(
            "Atari envs need ale-py (ROMs included): pip install 'r2i-agent[atari]'"
        ) from exc
    gym.register_envs(ale_py)


def make_atari(
    game: str,
    *,
    repeat: int = 4,
    size: int = 64,
    grayscale: bool = False,
    noops: int = 0,
    sticky: bool = True,
    full_action_space: bool = False,
    render_mode: str | None = None,
    **ale_kwargs: Any,
) -> gym.Env:
    """``ALE/<game>-v5`` with DreamerV3's preprocessing (see the module docstring)."""
    from r2i_agent.envs._checks import EdgeGuardWrapper

    _ensure_ale()
    env = gym.make(
        f"ALE/{game}-v5",
        frameskip=1,
        repeat_action_probability=0.25 if sticky else 0.0,
        full_action_space=full_action_space,
        render_mode=render_mode,
        **ale_kwargs,
    )
    dreamer = DreamerAtari(env, repeat=repeat, size=(size, size), grayscale=grayscale, noops=noops)
    return EdgeGuardWrapper(dreamer)


def atari_id(game: str) -> str:
    """``"Pong"``, ``"ALE/Pong-v5"`` -> ``"r2i/atari-Pong-v0"`` (registered if it was not)."""
    match = re.fullmatch(r"(?:ALE/)?([A-Za-z0-9]+)(?:-v\d+)?", game)
    if match is None:
        raise ValueError(f"Not an Atari game name or ALE id: {game!r}.")
    name = match.group(1)
    env_id = f"{NAMESPACE}/atari-{name}-v0"
    if env_id not in gym.registry:
        # order_enforce=False: make_atari's EdgeGuardWrapper refuses a step before reset.
        gym.register(id=env_id, entry_point=ENTRY_POINT, kwargs={"game": name}, order_enforce=False)
    return env_id


def register_atari() -> None:
    """Register ``r2i/atari-<Game>-v0`` for the Atari 100K games (idempotent, imports nothing)."""
    for game in ATARI_100K:
        atari_id(game)
