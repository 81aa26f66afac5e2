"""Memory Maze on gymnasium 1.x: ids, spaces, parity with memory-maze's dm_env, alias scoping."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Iterator
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

import r2i_agent  # noqa: F401  (registers the ids)
from r2i_agent.envs import memory_maze as mm

pytest.importorskip("dm_control")
if __import__("importlib.util").util.find_spec("memory_maze") is None:
    pytest.skip("memory-maze is not installed", allow_module_level=True)

SIZES = ("9x9", "11x11", "13x13", "15x15")
ACTIONS = [1, 1, 4, 1, 5, 2, 1, 3, 1, 0]


def _python(code: str) -> str:
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=120, env=os.environ
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    return proc.stdout


@pytest.fixture(scope="module")
def env() -> Iterator[gym.Env]:
    e = gym.make("r2i/MemoryMaze-9x9-v0")
    yield e
    e.close()


def test_ids_registered() -> None:
    for size in SIZES:
        for suffix in ("", "-ExtraObs"):
            spec = gym.spec(f"r2i/MemoryMaze-{size}{suffix}-v0")
            assert spec.entry_point == mm.ENTRY_POINT
    assert r2i_agent.resolve_env_id("MemoryMaze-9x9") == "r2i/MemoryMaze-9x9-v0"
    assert mm.SIZES == {"9x9": 1000, "11x11": 2000, "13x13": 3000, "15x15": 4000}


def test_import_is_lazy_and_gym_free() -> None:
    out = _python(
        "import sys, gymnasium as gym, r2i_agent\n"
        "assert 'r2i/MemoryMaze-15x15-ExtraObs-v0' in gym.registry\n"
        "mods = ('mujoco', 'dm_control', 'memory_maze', 'gym')\n"
        "print(sorted(m for m in mods if m in sys.modules))"
    )
    assert out.strip() == "[]"


def test_spaces_steps_and_parity(env: gym.Env) -> None:
    assert env.observation_space == gym.spaces.Box(0, 255, (64, 64, 3), np.uint8)
    assert env.action_space == gym.spaces.Discrete(6)
    obs, _ = env.reset(seed=3)
    assert obs.shape == (64, 64, 3) and obs.dtype == np.uint8
    ours = [obs]
    rewards = []
    for action in ACTIONS:
        obs, reward, terminated, truncated, info = env.step(action)
        assert env.observation_space.contains(obs)
        assert not terminated and not truncated and info["discount"] == 1.0
        ours.append(obs)
        rewards.append(reward)
    # memory-maze's own dm_env task, converted by hand.
    tasks = mm.import_memory_maze_tasks()
    ref = tasks.memory_maze_9x9(seed=3, image_only_obs=True)
    ts = ref.reset()
    theirs, ref_rewards = [ts.observation], []
    for action in ACTIONS:
        ts = ref.step(action)
        theirs.append(ts.observation)
        ref_rewards.append(float(ts.reward))
    ref.close()
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_array_equal(a, b)
    assert rewards == ref_rewards
    # target colour border, as memory-maze's gym ids draw it
    border = ours[0][:, :2].reshape(-1, 3)
    assert (border == border[0]).all()


def _composer_env(env: gym.Env) -> Any:
    inner = env.unwrapped.dm_env
    while "env" in vars(inner):  # memory-maze wrappers delegate attributes; walk to composer
        inner = inner.env
    return inner


def test_truncation_at_time_limit(env: gym.Env) -> None:
    inner = _composer_env(env)
    assert round(inner._time_limit / inner.control_timestep()) == 1000  # 1000-step episodes
    env.reset()
    inner = _composer_env(env)
    inner._time_limit = 2.0 - 1e-3  # 8 steps, to check the truncation mapping cheaply
    try:
        for t in range(8):
            _, _, terminated, truncated, _ = env.step(0)
            assert not terminated
            assert truncated == (t == 7)
    finally:
        inner._time_limit = 250 - 1e-3


def test_extra_obs() -> None:
    e = gym.make("r2i/MemoryMaze-9x9-ExtraObs-v0")
    obs, _ = e.reset(seed=1)
    assert isinstance(e.observation_space, gym.spaces.Dict)
    assert e.observation_space.contains(obs)
    for key in ("image", "target_color", "agent_pos", "agent_dir", "target_pos", "maze_layout"):
        assert key in obs
    assert obs["image"].shape == (64, 64, 3) and obs["maze_layout"].shape == (9, 9)
    assert obs["targets_pos"].shape == (3, 2)
    np.testing.assert_array_equal(
        obs["image"][0, 0], (obs["target_color"] * 255 * 0.7).astype(np.uint8)
    )
    e.close()


def test_alias_scoped_without_gym(env: gym.Env) -> None:
    assert "memory_maze.tasks" in sys.modules  # imported by the fixture, without old gym
    assert not any(name == "gym" or name.startswith("gym.") for name in sys.modules)
    with pytest.raises(ImportError):
        import gym  # noqa: F401


def test_alias_leaves_existing_gym_untouched() -> None:
    out = _python(
        "import sys, types\n"
        "fake = types.ModuleType('gym')\n"
        "sys.modules['gym'] = fake\n"
        "from r2i_agent.envs.memory_maze import import_memory_maze_tasks\n"
        "try:\n"
        "    import_memory_maze_tasks()\n"
        "except ImportError:\n"
        "    pass\n"
        "assert sys.modules['gym'] is fake\n"
        "assert 'gym.envs' not in sys.modules\n"
        "print('ok')"
    )
    assert out.strip().splitlines()[-1] == "ok"


def test_missing_memory_maze_error() -> None:
    out = _python(
        "import sys, gymnasium as gym, r2i_agent\n"
        "sys.modules['memory_maze'] = None\n"
        "try:\n"
        "    gym.make('r2i/MemoryMaze-9x9-v0')\n"
        "except ImportError as err:\n"
        "    print(err)\n"
    )
    assert 'pip install "r2i-agent[maze]"' in out


def test_gl_backend_selection(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("MUJOCO_GL", "osmesa")
    assert mm.select_gl_backend() == "osmesa"  # a user setting is kept
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.delitem(sys.modules, "dm_control._render", raising=False)
    tried: list[str] = []

    def osmesa_only(backend: str) -> bool:
        tried.append(backend)
        return backend == "osmesa"

    monkeypatch.setattr(mm, "_probe_gl", osmesa_only)
    assert mm.select_gl_backend() == "osmesa" and tried == ["egl", "osmesa"]
    assert os.environ["MUJOCO_GL"] == "osmesa"
    monkeypatch.delenv("MUJOCO_GL")
    monkeypatch.setattr(mm, "_probe_gl", lambda backend: False)
    with pytest.raises(RuntimeError, match="libosmesa6.*libegl1"):
        mm.select_gl_backend()
