"""Print the table of bundled environments (docs/environments.md), generated from the registry.

Usage::

    python examples/make_env_table.py > /tmp/table.md

Spaces come from building every registered id; episode lengths from a few seeded episodes of
random actions (a fixed length where every episode had it, else the cap: the step at which
episodes are truncated, or the env's ``max_episode_length``). Return ranges and what each family
tests are written out below (from the env docstrings); the script fails if a registered family
has no entry, so a new family cannot be left out of the docs. ``python tools/generated.py``
writes the table into docs/environments.md; a test fails when it is stale.
"""

from __future__ import annotations

import re
import warnings
from collections import defaultdict

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from r2i_agent.envs import BundledEnv, bundled_envs

EPISODES = 3
MAX_STEPS = 5_000

# family -> (episode length fixed?, episode return range, what it tests). "Fixed" families end
# at the same step every episode; the others can end early (a win, a loss, a fall) and are cut at
# a cap, which the table shows as "≤ cap".
FAMILY_NOTES: dict[str, tuple[bool, str, str]] = {
    "RepeatPrevious": (True, "[-1, 1]", "recall of an observation k steps back (k = 4 / 32 / 64)"),
    "RepeatFirst": (True, "[-1, 1]", "holding one observation for the whole episode"),
    "Autoencode": (True, "[-1, 1]", "storing a whole sequence and replaying it in reverse"),
    "CountRecall": (True, "[-1, 1]", "counting over the whole episode"),
    "HigherLower": (True, "[-1, 1]", "card counting; mostly reactive"),
    "Concentration": (False, "about [-1, 1]", "remembering where each card lies"),
    "MineSweeper": (False, "[-1, 1]", "spatial memory of clicked cells"),
    "Battleship": (False, "[-1, 1]", "spatial memory of shots and hits"),
    "MultiarmedBandit": (True, "[-1, 1]", "in-episode exploration and payout statistics"),
    "PositionOnlyCartPole": (False, "[0, 1]", "inferring velocities from positions"),
    "VelocityOnlyCartPole": (False, "[0, 1]", "integrating velocities into positions"),
    "NoisyPositionOnlyCartPole": (False, "[0, 1]", "filtering noisy positions"),
    "LabyrinthEscape": (False, "[-1, 1]", "navigation with a 3x3 view"),
    "LabyrinthExplore": (False, "[-1, 1]", "mapping a maze with a 3x3 view"),
    "MemoryLength": (True, "{-1, +1}", "bsuite memory_len: one bit kept over L steps"),
    "MemorySize": (True, "{-1, +1}", "bsuite memory_size: b bits kept over 2 steps, one queried"),
    "DiscountingChain": (True, "{1.0, 1.1}", "bsuite discounting_chain: credit over 1-100 steps"),
}


def _fmt_bound(value: np.ndarray) -> str:
    flat = np.unique(value)
    if flat.size == 1:
        return _fmt_number(float(flat[0]))
    return "[" + ", ".join(_fmt_number(float(v)) for v in value.reshape(-1)) + "]"


def _fmt_number(x: float) -> str:
    if np.isinf(x):
        return "inf" if x > 0 else "-inf"
    return f"{x:.3g}"


def format_space(space: spaces.Space) -> str:
    """A short, readable rendering of a space (``MultiDiscrete([3]*52)`` rather than 52 threes)."""
    if isinstance(space, spaces.Discrete):
        return f"Discrete({space.n})" if space.start == 0 else f"Discrete({space.n}, {space.start})"
    if isinstance(space, spaces.MultiDiscrete):
        nvec = space.nvec.reshape(-1)
        if nvec.size > 3 and np.all(nvec == nvec[0]):
            return f"MultiDiscrete([{nvec[0]}]*{nvec.size})"
        return f"MultiDiscrete({nvec.tolist()})"
    if isinstance(space, spaces.Box):
        low, high = _fmt_bound(space.low), _fmt_bound(space.high)
        return f"Box({low}, {high}, {space.shape}, {space.dtype})"
    return str(space)


def episode_length(env_id: str, fixed: bool) -> str:
    """``"N"`` for a fixed-length family, else ``"≤ cap"``, from seeded random episodes.

    The cap is the step at which an episode was truncated, or else the env's
    ``max_episode_length`` (popgym's convention, kept by the ports).
    """
    env = gym.make(env_id)
    env.action_space.seed(0)
    lengths, truncated_at = [], set()
    for episode in range(EPISODES):
        env.reset(seed=episode)
        steps, done = 0, False
        while not done and steps < MAX_STEPS:
            _, _, terminated, truncated, _ = env.step(env.action_space.sample())
            steps += 1
            done = terminated or truncated
            if truncated:
                truncated_at.add(steps)
        lengths.append(steps)
    cap = getattr(env.unwrapped, "max_episode_length", None)
    env.close()
    if fixed:
        if len(set(lengths)) != 1:
            raise SystemExit(f"{env_id} is listed as fixed-length but ran {lengths} steps")
        return str(lengths[0])
    if truncated_at:
        return f"≤ {max(truncated_at)}"
    if cap is None:
        raise SystemExit(f"{env_id}: no truncation seen and no max_episode_length to report")
    return f"≤ {cap}"


def _join(values: list[str]) -> str:
    """One value if all agree; ``a / b / c`` for three levels; ``first … last`` for sweeps."""
    if len(set(values)) == 1:
        return values[0]
    if len(values) <= 3:
        return " / ".join(values)
    return f"{values[0]} … {values[-1]}"


def _ids_cell(family: str, entries: list[BundledEnv]) -> str:
    levels = [re.fullmatch(rf"r2i/{family}-(.+)-v0", e.env_id) for e in entries]
    named = [m.group(1) for m in levels if m]
    parts = []
    if named:
        if named == ["Easy", "Medium", "Hard"]:
            parts.append(f"`r2i/{family}-{{Easy,Medium,Hard}}-v0`")
        else:
            symbol = {"MemoryLength": "L", "MemorySize": "b", "DiscountingChain": "delay"}.get(
                family, "x"
            )
            parts.append(f"`r2i/{family}-<{symbol}>-v0`, {symbol} ∈ {{{', '.join(named)}}}")
    for entry, match in zip(entries, levels, strict=True):
        if not match:
            kwargs = ", ".join(f"{k}={v!r}" for k, v in entry.kwargs.items())
            parts.append(f"`{entry.env_id}` (defaults {kwargs}; pass others to `gym.make`)")
    return "; ".join(parts)


def make_table() -> str:
    families: dict[str, list[BundledEnv]] = defaultdict(list)
    for entry in bundled_envs():
        families[entry.family].append(entry)
    missing = set(families) - set(FAMILY_NOTES)
    if missing:
        raise SystemExit(f"add {sorted(missing)} to FAMILY_NOTES in {__file__}")

    rows = [
        "| Family | Ids | Observation space | Action space | Episode length | Return | Tests |",
        "|---|---|---|---|---|---|---|",
    ]
    for family, entries in families.items():
        swept = [e for e in entries if re.fullmatch(rf"r2i/{family}-.+-v0", e.env_id)]
        obs, act, length = [], [], []
        for entry in swept:
            env = gym.make(entry.env_id)
            obs.append(format_space(env.observation_space))
            act.append(format_space(env.action_space))
            env.close()
            length.append(episode_length(entry.env_id, FAMILY_NOTES[family][0]))
        _, returns, tests = FAMILY_NOTES[family]
        cells = [
            family,
            _ids_cell(family, entries),
            _join(obs),
            _join(act),
            _join(length),
            returns,
            tests,
        ]
        rows.append("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |")
    return "\n".join(rows)


if __name__ == "__main__":
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        print(make_table())
