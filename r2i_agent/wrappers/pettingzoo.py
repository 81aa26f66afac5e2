"""PettingZoo ``ParallelEnv`` → SB3 ``VecEnv`` with parameter sharing, and per-agent inference.

:class:`ParallelEnvToVecEnv` gives every agent of ``possible_agents`` one vector index (one
shared policy acts for all of them). Unlike SuperSuit's ``pettingzoo_env_to_vec_env_v1``
(PettingZoo's ``ParallelEnv`` API) it keeps truncation apart from termination
(``infos[i]["TimeLimit.truncated"] = truncated and not terminated``), adds a per-agent
``terminal_observation``, returns bool ``dones`` and supports ``seed()``.

Agents that drop out early: when agent ``i`` is done its index reports ``dones[i] = True``
(with ``terminal_observation``) at once. Until every agent is done, index ``i`` then keeps
returning that last observation with reward ``0`` and ``infos[i]["agent_active"] = False``
(its actions are ignored): a *padding* segment. When the whole episode ends the env is reset
(SAME_STEP autoreset) and every padding index also reports ``dones[i] = True``, marked
``TimeLimit.truncated`` (never terminal) and ``"padding": True``, so each real episode of
every index starts right after a done (its episode start). Learners may drop padding steps
using ``agent_active``.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env.base_vec_env import VecEnv, VecEnvIndices


class ParallelEnvToVecEnv(VecEnv):
    """An SB3 ``VecEnv`` over one PettingZoo ``ParallelEnv``: one index per possible agent.

    :param parallel_env: the env; every agent must have the same observation and action space.
    :param seed: the seed of the first ``reset`` (also settable through :meth:`seed`).
    """

    def __init__(self, parallel_env: Any, seed: int | None = None) -> None:
        self.par_env = parallel_env
        self.agents: list[str] = list(parallel_env.possible_agents)
        if not self.agents:
            raise ValueError("The ParallelEnv has no possible_agents.")
        obs_space = parallel_env.observation_space(self.agents[0])
        act_space = parallel_env.action_space(self.agents[0])
        for agent in self.agents[1:]:
            if parallel_env.observation_space(agent) != obs_space:
                raise ValueError(
                    f"Parameter sharing needs identical observation spaces: {agent!r} has "
                    f"{parallel_env.observation_space(agent)}, {self.agents[0]!r} has "
                    f"{obs_space}. Pad them first (e.g. supersuit.pad_observations_v0)."
                )
            if parallel_env.action_space(agent) != act_space:
                raise ValueError(
                    f"Parameter sharing needs identical action spaces: {agent!r} has "
                    f"{parallel_env.action_space(agent)}, {self.agents[0]!r} has {act_space}. "
                    "Pad them first (e.g. supersuit.pad_action_space_v0)."
                )
        self.render_mode = getattr(parallel_env, "render_mode", None)
        super().__init__(len(self.agents), obs_space, act_space)
        if seed is not None:
            self._seeds = [seed] * self.num_envs
        self._actions: np.ndarray | None = None
        self._last_obs: list[Any] = [None] * self.num_envs
        self._done = [False] * self.num_envs

    # -- helpers ---------------------------------------------------------------------------
    def _stack(self, obs: Sequence[Any]) -> Any:
        if isinstance(self.observation_space, spaces.Dict):
            return {k: np.stack([np.asarray(o[k]) for o in obs]) for k in self.observation_space}
        return np.stack([np.asarray(o) for o in obs])

    def _reset_env(self) -> list[dict[str, Any]]:
        seed = self._seeds[0]
        options = self._options[0] or None
        obs, infos = self.par_env.reset(seed=seed, options=options)
        self._reset_seeds()
        self._reset_options()
        for i, agent in enumerate(self.agents):
            if agent not in obs:
                raise RuntimeError(f"reset() returned no observation for agent {agent!r}.")
            self._last_obs[i] = obs[agent]
        self._done = [False] * self.num_envs
        self.reset_infos = [dict(infos.get(agent, {})) for agent in self.agents]
        return self.reset_infos

    # -- VecEnv API ------------------------------------------------------------------------
    def reset(self) -> Any:
        """Reset the ParallelEnv (with the seed from :meth:`seed`, if any); stacked obs."""
        self._reset_env()
        return self._stack(self._last_obs)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        assert self._actions is not None, "step_async() must come first."
        live = set(self.par_env.agents)
        action_dict = {
            agent: self._actions[i]
            for i, agent in enumerate(self.agents)
            if agent in live and not self._done[i]
        }
        obs, rewards, terms, truncs, env_infos = self.par_env.step(action_dict)
        n = self.num_envs
        rew = np.zeros(n, dtype=np.float32)
        dones = np.zeros(n, dtype=bool)
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        padding = [False] * n
        for i, agent in enumerate(self.agents):
            if self._done[i] or agent not in action_dict:
                padding[i] = True
                infos[i]["agent_active"] = False
                continue
            info = dict(env_infos.get(agent, {}))
            info["agent_active"] = True
            if agent in obs:
                self._last_obs[i] = obs[agent]
            rew[i] = float(rewards.get(agent, 0.0))
            terminated = bool(terms.get(agent, False))
            truncated = bool(truncs.get(agent, False))
            if terminated or truncated:
                dones[i] = True
                self._done[i] = True
                info["terminal_observation"] = self._last_obs[i]
                info["TimeLimit.truncated"] = truncated and not terminated
            infos[i] = info
        if all(self._done) or not self.par_env.agents:
            for i in range(n):
                if padding[i] or not self._done[i]:  # waiting indices close a padding segment
                    dones[i] = True
                    infos[i]["terminal_observation"] = self._last_obs[i]
                    infos[i]["TimeLimit.truncated"] = True
                    infos[i]["padding"] = padding[i]
            reset_infos = self._reset_env()
            for i in range(n):
                infos[i]["reset_info"] = reset_infos[i]
        return self._stack(self._last_obs), rew, dones, infos

    def seed(self, seed: int | None = None) -> Sequence[int | None]:
        """Seed the next ``reset`` of the (single) ParallelEnv; one seed for all indices."""
        if seed is None:
            seed = int(np.random.default_rng().integers(np.iinfo(np.uint32).max))
        self._seeds = [seed] * self.num_envs
        return self._seeds

    def close(self) -> None:
        self.par_env.close()

    def _indices(self, indices: VecEnvIndices) -> Iterable[int]:
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, int):
            return [indices]
        return indices

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        """The ParallelEnv's attribute, once per index (all indices share one env)."""
        value = getattr(self.par_env, attr_name)
        return [value for _ in self._indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        setattr(self.par_env, attr_name, value)

    def env_method(
        self, method_name: str, *method_args: Any, indices: VecEnvIndices = None, **kwargs: Any
    ) -> list[Any]:
        """Call the method once on the shared env; its result is repeated per index."""
        result = getattr(self.par_env, method_name)(*method_args, **kwargs)
        return [result for _ in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class: type, indices: VecEnvIndices = None) -> list[bool]:
        return [False for _ in self._indices(indices)]

    def get_images(self) -> Sequence[np.ndarray | None]:
        return [None for _ in range(self.num_envs)]


class MultiAgentPredictor:
    """Run a recurrent policy (SB3's ``predict(obs, state, episode_start, deterministic)``,
    e.g. a trained R2I) for each agent of a raw ``ParallelEnv`` loop, one memory per agent.

    Example::

        runner = MultiAgentPredictor(model, env.possible_agents)
        obs, _ = env.reset(seed=0)
        runner.reset()
        while env.agents:
            live = {agent: obs[agent] for agent in env.agents}
            obs, rewards, terms, truncs, infos = env.step(runner.predict(live))
    """

    def __init__(self, model: Any, agents: Sequence[str]) -> None:
        self.model = model
        self.agents = list(agents)
        self.states: dict[str, Any] = {}
        self.episode_start: dict[str, bool] = {}
        self.reset()

    def reset(self, agents: Iterable[str] | None = None) -> None:
        """Forget the memory of ``agents`` (all by default): their next step starts an episode."""
        for agent in self.agents if agents is None else agents:
            self.states[agent] = None
            self.episode_start[agent] = True

    def predict(self, observations: dict[str, Any], deterministic: bool = False) -> dict[str, Any]:
        """One action per agent in ``observations``, each from its own recurrent state."""
        actions: dict[str, Any] = {}
        for agent, obs in observations.items():
            if agent not in self.states:
                raise KeyError(f"Unknown agent {agent!r}; known agents: {self.agents}.")
            batched = (
                {k: np.asarray(v)[None] for k, v in obs.items()}
                if isinstance(obs, dict)
                else np.asarray(obs)[None]
            )
            action, state = self.model.predict(
                batched,
                state=self.states[agent],
                episode_start=np.array([self.episode_start[agent]]),
                deterministic=deterministic,
            )
            self.states[agent] = state
            self.episode_start[agent] = False
            actions[agent] = np.asarray(action)[0]
        return actions
