"""A bundled two-agent PettingZoo ``ParallelEnv`` memory task (not registered with gymnasium).

Each agent sees a private cue bit at ``t = 0`` only (``obs = [cue, cue_visible, query]``).
``agent_0`` is queried after ``delay`` steps, ``agent_1`` after ``2 * delay``: at its query
step an agent earns ``+1`` for outputting its cue (action ``0``/``1``) and ``-1`` otherwise,
and then *terminates* (it leaves ``env.agents`` early). An agent still waiting when
``max_steps`` is reached is *truncated*. Other steps pay ``0``.

Edges, as for every bundled env (:mod:`r2i_agent.envs._checks`), in PettingZoo's parallel
convention: ``step`` takes one action for each agent of ``env.agents`` (the live ones), each
checked against ``action_space(agent)``; a missing live agent, an agent that is done or unknown,
or an invalid action raises ``InvalidActionError`` (a ``ValueError``) before anything changes.
Stepping before ``reset`` or once every agent is done (``env.agents == []``) raises
``ResetNeededError`` (a ``RuntimeError``).
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from r2i_agent.envs._checks import (
    NEVER_RESET,
    InvalidActionError,
    ResetNeededError,
    check_action,
    reset_needed_message,
)


class TwoAgentMemory(ParallelEnv):
    """Two agents, each must recall its own early cue bit (see the module docstring)."""

    metadata: ClassVar[dict[str, Any]] = {"name": "two_agent_memory_v0", "render_modes": []}

    def __init__(self, delay: int = 3, max_steps: int = 20, render_mode: str | None = None):
        if delay < 1 or max_steps < 1:
            raise ValueError("delay and max_steps must be >= 1.")
        self.delay = delay
        self.max_steps = max_steps
        self.render_mode = render_mode
        self.possible_agents = ["agent_0", "agent_1"]
        self.agents: list[str] = []
        self._query = {"agent_0": delay, "agent_1": 2 * delay}
        self._obs_space = spaces.Box(0.0, 1.0, (3,), np.float32)
        self._act_space = spaces.Discrete(2)
        self._rng = np.random.default_rng()
        self._cue: dict[str, int] = {}
        self._t = 0
        self._ever_reset = False

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_space

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_space

    def _obs(self, agent: str) -> np.ndarray:
        first = self._t == 0
        cue = float(self._cue[agent]) if first else 0.0
        return np.array([cue, float(first), float(self._t == self._query[agent])], np.float32)

    def reset(
        self, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, np.ndarray], dict[str, dict]]:
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.agents = list(self.possible_agents)
        self._ever_reset = True
        self._t = 0
        self._cue = {a: int(self._rng.integers(2)) for a in self.agents}
        return {a: self._obs(a) for a in self.agents}, {a: {} for a in self.agents}

    def _checked_actions(self, actions: Any) -> dict[str, int]:
        """One checked action per live agent, or raise (see the module docstring)."""
        label = type(self).__name__
        if not self.agents:
            phase = "after every agent's episode ended" if self._ever_reset else NEVER_RESET
            raise ResetNeededError(reset_needed_message(label, phase))
        if not isinstance(actions, dict):
            raise InvalidActionError(
                f"Invalid actions {actions!r} for {label}: expected a dict agent -> action "
                f"for the live agents {self.agents}."
            )
        missing = [a for a in self.agents if a not in actions]
        extra = [a for a in actions if a not in self.agents]
        if missing or extra:
            raise InvalidActionError(
                f"Invalid actions for {label}: expected one action for each live agent "
                f"{self.agents}; missing {missing}, not live {extra}."
            )
        return {
            a: check_action(self.action_space(a), actions[a], f"{label} agent {a!r}")
            for a in self.agents
        }

    def step(self, actions: dict[str, Any]) -> tuple[dict, dict, dict, dict, dict]:
        checked = self._checked_actions(actions)
        acting = list(self.agents)
        queried = {a: self._t == self._query[a] for a in acting}
        rewards = {
            a: (1.0 if checked[a] == self._cue[a] else -1.0) if queried[a] else 0.0 for a in acting
        }
        self._t += 1
        terminations = {a: queried[a] for a in acting}
        truncations = {a: (not queried[a]) and self._t >= self.max_steps for a in acting}
        observations = {a: self._obs(a) for a in acting}
        infos = {a: {"cue": self._cue[a]} for a in acting}
        self.agents = [a for a in acting if not (terminations[a] or truncations[a])]
        return observations, rewards, terminations, truncations, infos

    def render(self) -> None:
        return None

    def close(self) -> None:
        pass
