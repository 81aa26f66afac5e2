"""Episode-boundary bookkeeping: env streams → replay records with ``is_first/is_last/is_terminal``.

Record convention (DreamerV3's ``embodied`` driver and replay). Replay step ``t`` of
one env stream holds

* ``obs``: the observation ``o_t``;
* ``reward``: the reward received on *arriving* at ``o_t`` (``0.0`` when ``is_first``);
* ``is_first``: ``o_t`` is the first observation of an episode;
* ``is_last``: ``o_t`` is the last observation of an episode (terminated *or* truncated);
* ``is_terminal``: the episode really ended at ``o_t`` (``terminated``); a truncation, e.g. a
  ``TimeLimit`` or SB3's ``infos[i]["TimeLimit.truncated"]``, is ``is_last`` but not
  ``is_terminal``;
* the action chosen at ``o_t``, which the *caller* stores next to the record. The action of an
  ``is_last`` record is never executed: store a dummy (e.g. zeros).

Records are handed out only once their action is known. A ``step`` call returns, per env:

* the record of the observation the policy just acted on: its action is the one just passed
  to ``env.step`` / ``venv.step`` (``is_last=False``);
* if the episode ended in that step, also the record of the final observation
  (``is_last=True``, dummy action).

So each env's stream gains one record per env step plus one per episode end, and every record
with ``is_last=False`` pairs with the action sent in the call that returned it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any, NamedTuple

import numpy as np


class StepRecord(NamedTuple):
    """One replay step of one env (see the module docstring for the convention)."""

    obs: Any
    """``o_t``: an array, or a dict of arrays for ``Dict`` spaces; always a private copy."""
    reward: float
    """The reward received on arriving at ``o_t``; ``0.0`` when ``is_first``."""
    is_first: bool
    is_last: bool
    is_terminal: bool


class VecStepOutput(NamedTuple):
    """What :class:`VecEpisodeTracker` returns from ``reset`` and ``step``."""

    obs: Any
    """The batched observation to feed the policy now (exactly what the VecEnv returned)."""
    episode_start: np.ndarray
    """``(n_envs,)`` bool: ``obs[i]`` starts an episode (reset the recurrent state of env i)."""
    records: list[list[StepRecord]]
    """``records[i]``: env i's new replay records in time order (empty after ``reset``)."""


def _copy_obs(obs: Any) -> Any:
    """A private copy of one (unbatched) observation: an array or a dict of arrays."""
    if isinstance(obs, Mapping):
        return {key: _copy_obs(value) for key, value in obs.items()}
    return np.array(obs, copy=True)


def _env_slice(obs: Any, i: int) -> Any:
    """Env ``i``'s observation out of a batched array or dict of batched arrays."""
    if isinstance(obs, Mapping):
        return {key: _env_slice(value, i) for key, value in obs.items()}
    if isinstance(obs, tuple):
        raise TypeError("Tuple observations are not supported (SB3 VecEnvs do not produce them).")
    return np.array(obs[i], copy=True)


def _batch_size(obs: Any) -> int:
    if isinstance(obs, Mapping):
        sizes = {_batch_size(value) for value in obs.values()}
        if len(sizes) != 1:
            raise ValueError(f"Dict observation entries disagree on the batch size: {sizes}.")
        return sizes.pop()
    return len(obs)


class _Pending(NamedTuple):
    """An observation the policy is about to act on, awaiting its action."""

    obs: Any
    reward: float
    is_first: bool

    def record(self) -> StepRecord:
        return StepRecord(self.obs, self.reward, self.is_first, False, False)


def _final_record(obs: Any, reward: float, terminal: bool) -> StepRecord:
    return StepRecord(obs, float(reward), False, True, bool(terminal))


class EpisodeTracker:
    """Bookkeeping for one ``gymnasium.Env`` (no autoreset).

    Usage::

        tracker = EpisodeTracker()
        obs, info = env.reset(seed=0)
        tracker.reset(obs)
        while True:
            action = policy(obs)
            obs, reward, terminated, truncated, info = env.step(action)
            for rec in tracker.step(obs, reward, terminated, truncated):
                replay.add(rec, action if not rec.is_last else dummy_action)
            if tracker.needs_reset:
                obs, info = env.reset()
                tracker.reset(obs)
    """

    def __init__(self) -> None:
        self._pending: _Pending | None = None

    @property
    def needs_reset(self) -> bool:
        """True before the first ``reset`` and after an episode ended."""
        return self._pending is None

    def reset(self, obs: Any) -> None:
        """Start an episode at ``obs`` (from ``env.reset()``).

        A pending, unfinished episode is dropped without an ``is_last`` record; the next
        record is ``is_first`` so a sequence model still sees the boundary.
        """
        self._pending = _Pending(_copy_obs(obs), 0.0, True)

    def step(self, obs: Any, reward: float, terminated: bool, truncated: bool) -> list[StepRecord]:
        """Consume one ``env.step`` result; return the records completed by it.

        ``[record of the acted-on observation]``, plus the ``is_last`` record of ``obs`` if
        ``terminated or truncated`` (``is_terminal = terminated``).
        """
        if self._pending is None:
            raise RuntimeError("EpisodeTracker.step() needs reset(obs) first (or after an end).")
        records = [self._pending.record()]
        if terminated or truncated:
            records.append(_final_record(_copy_obs(obs), reward, bool(terminated)))
            self._pending = None
        else:
            self._pending = _Pending(_copy_obs(obs), float(reward), False)
        return records


class VecEpisodeTracker:
    """Bookkeeping for an SB3 ``VecEnv`` (SB3's autoreset inside the step that ends an episode).

    For env ``i`` with ``dones[i]`` true, ``new_obs[i]`` is already the next episode's first
    observation and ``infos[i]["terminal_observation"]`` holds the real last one;
    ``infos[i]["TimeLimit.truncated"]`` marks a truncation. ``dones`` may be bool or uint8.

    Usage::

        tracker = VecEpisodeTracker(venv.num_envs)
        out = tracker.reset(venv.reset())
        while training:
            actions, state = policy(out.obs, state, episode_start=out.episode_start)
            out = tracker.step(*venv.step(actions))
            for i, env_records in enumerate(out.records):
                for rec in env_records:
                    replay.add(i, rec, actions[i] if not rec.is_last else dummy_action)

    Per env and ``step`` call the records are ``[acted-on obs]`` when not done and
    ``[acted-on obs, terminal obs (is_last)]`` when done; the acted-on record has
    ``is_first = dones[i]`` of the *previous* call (true for every env right after
    ``reset``) and, if ``is_first``, reward 0.
    """

    def __init__(self, n_envs: int) -> None:
        if isinstance(n_envs, bool) or not isinstance(n_envs, int | np.integer) or n_envs < 1:
            raise ValueError(f"n_envs must be a positive integer, got {n_envs!r}.")
        self.n_envs = int(n_envs)
        self._pending: list[_Pending] | None = None

    def reset(self, obs: Any) -> VecStepOutput:
        """Start every env at the batched ``obs`` returned by ``venv.reset()``."""
        self._check_batch(obs)
        self._pending = [_Pending(_env_slice(obs, i), 0.0, True) for i in range(self.n_envs)]
        return VecStepOutput(obs, np.ones(self.n_envs, dtype=bool), [[] for _ in self._pending])

    def step(
        self,
        new_obs: Any,
        rewards: Sequence[float] | np.ndarray,
        dones: Sequence[bool] | np.ndarray,
        infos: Sequence[dict[str, Any]],
    ) -> VecStepOutput:
        """Consume one ``venv.step`` result (see the class docstring for the records)."""
        if self._pending is None:
            raise RuntimeError("VecEpisodeTracker.step() called before reset(obs).")
        self._check_batch(new_obs)
        done_flags = np.asarray(dones).astype(bool).reshape(-1)
        reward_values = np.asarray(rewards, dtype=np.float64).reshape(-1)
        if done_flags.size != self.n_envs or reward_values.size != self.n_envs:
            raise ValueError(
                f"Expected {self.n_envs} rewards and dones, got {reward_values.size} and "
                f"{done_flags.size}."
            )
        if len(infos) != self.n_envs:
            raise ValueError(f"Expected {self.n_envs} info dicts, got {len(infos)}.")
        records: list[list[StepRecord]] = []
        for i in range(self.n_envs):
            env_records = [self._pending[i].record()]
            reward = float(reward_values[i])
            if done_flags[i]:
                info = infos[i]
                if "terminal_observation" not in info:
                    raise KeyError(
                        f"infos[{i}] has no 'terminal_observation' although dones[{i}] is set; "
                        "VecEpisodeTracker expects an SB3 VecEnv (SAME_STEP autoreset)."
                    )
                terminal = not bool(info.get("TimeLimit.truncated", False))
                env_records.append(
                    _final_record(_copy_obs(info["terminal_observation"]), reward, terminal)
                )
                self._pending[i] = _Pending(_env_slice(new_obs, i), 0.0, True)
            else:
                self._pending[i] = _Pending(_env_slice(new_obs, i), reward, False)
            records.append(env_records)
        return VecStepOutput(new_obs, done_flags.copy(), records)

    def _check_batch(self, obs: Any) -> None:
        size = _batch_size(obs)
        if size != self.n_envs:
            raise ValueError(f"Expected a batch of {self.n_envs} observations, got {size}.")
