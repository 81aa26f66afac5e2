"""The core training loop (paper Algorithm 1): prefill, then collect, store and train.

``Learner`` drives any SB3 ``VecEnv`` with an ``Agent``: it keeps the policy carry, turns
VecEnv steps into replay records with correct episode boundaries, and runs jitted train
steps at ``train_ratio`` replayed steps per env step (its one train-credit rule,
:attr:`Learner.train_steps_per_env_step`). :meth:`Learner.learn` is the one training loop, in
two strategies: synchronous, or overlapped (a thread collects the next rollout while a train
phase runs). It works on its own, and the ``R2I`` face drives it through :class:`LoopHooks`
(:mod:`r2i_agent.learn_hooks`: SB3's callbacks, counters, logger and clock).
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import copy
import time
import warnings
from collections.abc import Callable
from typing import Any

import jax
import numpy as np
from stable_baselines3.common.vec_env import VecEnv

from r2i_agent.agent import FLAG_KEYS, Agent, TrainState, split_key
from r2i_agent.checks import check_observations, check_rewards
from r2i_agent.config import R2IConfig
from r2i_agent.episodes import StepRecord, VecEpisodeTracker
from r2i_agent.replay import SequenceReplay
from r2i_agent.spaces import from_env_action, to_env_action

SKIP_WINDOW = 100
"""Updates over which :meth:`Learner.train` watches the share skipped as non-finite."""
SKIP_MIN_UPDATES = 20
SKIP_WARN_FRACTION = 0.1


def obs_to_dict(agent: Agent, obs: Any) -> dict[str, np.ndarray]:
    """A VecEnv observation (array or dict of arrays) -> the core's observation dict."""
    if agent.obs_spec.is_dict:
        return {k.name: np.asarray(obs[k.name]) for k in agent.obs_spec.keys}
    return {"obs": np.asarray(obs)}


class Learner:
    """Collect -> store -> train, for one ``Agent`` on one SB3 ``VecEnv``."""

    def __init__(
        self,
        config: R2IConfig,
        venv: VecEnv,
        seed: int = 0,
        agent: Agent | None = None,
        state: TrainState | None = None,
        replay: SequenceReplay | None = None,
    ) -> None:
        """``replay`` defaults to an in-RAM ``SequenceReplay`` of ``buffer_size`` seeded with
        ``seed``; pass one to keep it on disk or seed it apart."""
        self.config = config
        self.venv = venv
        self.n_envs = venv.num_envs
        self.agent = agent or Agent(config, venv.observation_space, venv.action_space)
        self.key = jax.random.key(seed)
        self.key, init_key = jax.random.split(self.key)
        self.state = state if state is not None else self.agent.init(init_key)
        if replay is None:
            replay = SequenceReplay(config.buffer_size, self.n_envs, seed=seed)
        self.replay = replay
        # The prefill's uniform actions come from a private copy of the action space seeded
        # here, so a run is reproducible from ``seed`` alone (the venv's own space may be
        # unseeded, or shared with other code that draws from it).
        self.random_space = copy.deepcopy(venv.action_space)
        self.random_space.seed(seed)
        self.tracker = VecEpisodeTracker(self.n_envs)
        self.env_steps = 0  # vector steps x n_envs since the start of training
        self.train_steps = 0
        self.train_credit = 0.0
        # Records of a loaded replay (R2I.load_replay_buffer): they count as the prefill.
        self.replay_records_loaded = 0
        self.obs: Any = None
        self.episode_start = np.ones(self.n_envs, bool)
        self.carry = self.agent.initial_carry(self.n_envs)
        self._acting: tuple[Any, Any] = (None, None)  # (train state, its acting params)
        self.pending_action: np.ndarray | None = None  # sent by step_async, not yet collected
        self.last_action = np.zeros(0)  # the core action of the last collected step
        self.last_metrics: dict[str, float] = {}
        self.recent_skips: collections.deque[tuple[int, int]] = collections.deque()
        self.skip_warned = False
        self.first_skip_warned = False
        self.skipped_share = 0.0  # of the last SKIP_WINDOW updates (train/skipped_share)
        # Places a train-state (sub)tree as this learner trains (the face: on its device, or
        # replicated over its devices); used when parameters are loaded into it.
        self.place: Callable[[Any], Any] = jax.device_put
        # Asked between train steps; the face sets it to its Ctrl-C state while it learns.
        self.stop_requested: Callable[[], bool] = Learner.never_stop

    @staticmethod
    def never_stop() -> bool:
        """The default :attr:`stop_requested`: train phases run to their end."""
        return False

    # ------------------------------------------------------------------ env side
    def reset(self, obs: Any = None) -> None:
        """Start every env's episode afresh and reset the policy carry.

        ``obs`` is the batched observation a ``venv.reset()`` the caller already made returned
        (SB3's ``_setup_learn`` resets the env itself); without it, ``venv.reset()`` is called.
        """
        if obs is None:
            obs = self.venv.reset()
        self.check(obs)
        out = self.tracker.reset(obs)
        self.obs, self.episode_start = out.obs, out.episode_start
        self.carry = self.agent.initial_carry(self.n_envs)

    def next_key(self) -> jax.Array:
        self.key, key = split_key(self.key)
        return key

    def acting_params(self, copy: bool = False) -> tuple[Any, Any]:
        """``(wm variables, actor_params)`` the policy acts with (``Agent.acting_params``,
        computed once per train state); ``copy``: arrays of their own, which a train step (it
        donates the state) does not delete."""
        if self._acting[0] is not self.state:
            state = self.state
            self._acting = (state, self.agent.acting_params(state.wm_params, state.actor_params))
        params = self._acting[1]
        return jax.tree.map(jax.numpy.copy, params) if copy else params

    def act(self, random: bool, params: tuple[Any, Any] | None = None) -> np.ndarray:
        """Core actions for the current obs (with ``params``, default the current ones); also
        advances the policy carry."""
        params = self.acting_params() if params is None else params
        carry, action = self.agent.policy_step(
            params, self.carry, obs_to_dict(self.agent, self.obs), self.episode_start,
            self.next_key(),
        )  # fmt: skip
        action = np.asarray(action)
        if random:
            env_action = np.stack([self.random_space.sample() for _ in range(self.n_envs)])
            action = from_env_action(self.agent.act_spec, env_action, self.n_envs)
            carry = {**carry, "action": action}
        self.carry = jax.tree.map(np.asarray, carry)
        return action

    def env_step(self, random: bool = False) -> tuple[Any, np.ndarray, np.ndarray, list[dict]]:
        """One vector step: act, step the VecEnv, store the records. Returns the VecEnv output."""
        self.step_async(random)
        return self.step_wait()

    def step_async(self, random: bool = False, params: tuple[Any, Any] | None = None) -> None:
        """The first half of :meth:`env_step`: act (with ``params``, default the current
        ones), and send the actions to the VecEnv (``VecEnv.step_async``); a
        ``SubprocVecEnv``'s workers step until :meth:`step_wait` collects the step."""
        if self.pending_action is not None:
            raise RuntimeError("step_async() called twice without step_wait() in between.")
        action = self.act(random, params)
        self.venv.step_async(to_env_action(self.agent.act_spec, action))
        self.pending_action = action

    def step_wait(self) -> tuple[Any, np.ndarray, np.ndarray, list[dict]]:
        """The second half of :meth:`env_step`: wait for the VecEnv, check and store."""
        if self.pending_action is None:
            raise RuntimeError("step_wait() called without a step_async() before it.")
        action, self.pending_action = self.pending_action, None
        self.last_action = action
        new_obs, rewards, dones, infos = self.venv.step_wait()
        self.check(new_obs, rewards, dones, infos)
        out = self.tracker.step(new_obs, rewards, dones, infos)
        dummy = np.zeros(self.agent.action_shape, self.agent.action_dtype)
        for i, env_records in enumerate(out.records):
            for record in env_records:
                self.store(i, record, dummy if record.is_last else action[i])
        self.obs, self.episode_start = out.obs, out.episode_start
        self.env_steps += self.n_envs
        return new_obs, rewards, dones, infos

    def check(
        self,
        obs: Any,
        rewards: np.ndarray | None = None,
        dones: np.ndarray | None = None,
        infos: list[dict] | None = None,
    ) -> None:
        """Refuse a VecEnv output before any of it reaches replay (:mod:`r2i_agent.checks`):
        an observation (or terminal observation) outside the space, or non-finite, or a
        non-finite reward is a ``ValueError`` naming the vector step (counted from 1 over the
        model's life, or ``reset``) and the env index."""
        space = self.agent.observation_space
        where = "reset" if rewards is None else f"vector step {self.env_steps // self.n_envs + 1}"
        check_observations(space, obs_to_dict(self.agent, obs), where)
        if rewards is not None:
            check_rewards(rewards, where)
        for i in np.flatnonzero(np.asarray(dones)) if dones is not None else ():
            final = (infos or [{}] * self.n_envs)[i].get("terminal_observation")
            if final is not None:
                one = jax.tree.map(lambda x: np.asarray(x)[None], final)
                check_observations(space, obs_to_dict(self.agent, one), f"{where} (the "
                                   f"terminal observation), env {i}", row_name="")  # fmt: skip

    def store(self, env_index: int, record: StepRecord, action: np.ndarray) -> None:
        """Add one env's step to replay (checked as it left the env, :meth:`check`)."""
        obs = record.obs if self.agent.obs_spec.is_dict else {"obs": record.obs}
        step = {k.name: np.asarray(obs[k.name], k.dtype) for k in self.agent.obs_spec.keys}
        step["action"] = np.asarray(action, self.agent.action_dtype)
        step["reward"] = np.float32(record.reward)
        for flag in FLAG_KEYS:
            step[flag] = np.bool_(getattr(record, flag))
        self.replay.add_env(env_index, step)

    # ------------------------------------------------------------------ train side
    @property
    def prefilling(self) -> bool:
        """Acting at random: fewer env steps than the prefill, and no loaded replay of it."""
        prefill = self.config.prefill
        return self.env_steps < prefill and self.replay_records_loaded < prefill

    @property
    def train_steps_per_env_step(self) -> float:
        """The train-credit rule: ``train_ratio`` replayed steps per env step, and each train
        step replays ``batch_size * batch_length`` of them."""
        cfg = self.config
        return cfg.train_ratio / (cfg.batch_size * cfg.batch_length)

    def train_due(self) -> int:
        """Add this vector step's credit; the number of train steps now due."""
        if self.prefilling or not self.replay.can_sample(self.config.batch_length):
            return 0
        self.train_credit += self.n_envs * self.train_steps_per_env_step
        due = int(self.train_credit)
        self.train_credit -= due
        return due

    def collect(
        self, max_env_steps: int, params: tuple[Any, Any] | None = None
    ) -> list[tuple[tuple, np.ndarray, int]]:
        """Vector steps (each :meth:`env_step`, with ``params`` if given) until a train step
        is due or ``max_env_steps`` are taken: ``[(VecEnv output, core action, train steps
        due), ...]``. ``R2I(..., overlap=True)`` runs this in a thread while it trains."""
        steps: list[tuple[tuple, np.ndarray, int]] = []
        while len(steps) * self.n_envs < max_env_steps:
            self.step_async(self.prefilling, params)
            output = self.step_wait()
            steps.append((output, self.last_action, self.train_due()))
            if steps[-1][2]:
                break
        return steps

    def draw_batches(self, steps: int) -> list[tuple[dict[str, np.ndarray], jax.Array]]:
        """The (batch, key) pairs the next ``steps`` train steps would draw, drawn now."""
        cfg = self.config
        return [(self.replay.sample(cfg.batch_size, cfg.batch_length), self.next_key())
                for _ in range(steps)]  # fmt: skip

    def train(
        self, steps: int, batches: list[tuple[dict[str, np.ndarray], jax.Array]] | None = None
    ) -> dict[str, float]:
        """Run ``steps`` jitted train steps on fresh replay batches, or on ``batches`` drawn
        before (:meth:`draw_batches`); warn (:meth:`_watch_skips`) when many of the recent
        ones were skipped as non-finite. :attr:`stop_requested`, asked before each step, ends
        the phase early when it returns True (``learn``'s Ctrl-C, :mod:`r2i_agent.interrupt`).
        """
        metrics = None
        skipped_before = np.asarray(self.state.skipped)  # (read now: train_step donates state)
        for i in range(steps):
            if self.stop_requested():
                steps = i
                break
            batch, key = batches[i] if batches is not None else self.draw_batches(1)[0]
            self.state, metrics = self.agent.train_step(self.state, batch, key)
            self.train_steps += 1
        if metrics is not None:
            self.last_metrics = {k: float(v) for k, v in jax.device_get(metrics).items()}
            self._watch_skips(steps, np.asarray(self.state.skipped) - skipped_before)
            self.last_metrics["train/skipped_share"] = self.skipped_share
        return self.last_metrics

    def _first_skip_message(self, dropped: int, steps: int) -> str:
        """The once-per-run note on the first update skipped for non-finite values."""
        ssm = self.config.world_model.ssm
        hint = ""
        if self.config.world_model.sequence_model == "s3m" and not ssm.clip_eigs:
            hint = (
                " With the paper's unconstrained Λ (clip_eigs=False) a positive Re(Λ) makes "
                "|Λ̄| > 1 and a long scan can overflow; clip_eigs=True keeps Re(Λ) < 0."
            )
        return (
            f"R2I skipped {dropped} of {steps} updates (the first this run) because their "
            "losses or gradients were not finite; the parameters were left unchanged and "
            f"train/skipped_updates counts such updates.{hint}"
        )

    def _watch_skips(self, steps: int, skipped: np.ndarray) -> None:
        """Warn once when more than ``SKIP_WARN_FRACTION`` of the last ``SKIP_WINDOW`` updates
        were skipped for non-finite values (again only after the share fell back below it).

        ``skipped`` counts this call's dropped world-model, actor and critic updates; an update
        counts as skipped if any part was (at least ``max(skipped)`` of ``steps``).
        """
        if int(np.max(skipped)) > 0 and not self.first_skip_warned:
            self.first_skip_warned = True
            message = self._first_skip_message(int(np.max(skipped)), steps)
            warnings.warn(message, RuntimeWarning, stacklevel=3)
        recent = self.recent_skips
        recent.append((steps, int(np.max(skipped))))
        while sum(n for n, _ in recent) - recent[0][0] >= SKIP_WINDOW:
            recent.popleft()  # keep the last SKIP_WINDOW updates (or the last call's)
        updates, dropped = (sum(column) for column in zip(*recent))
        share = self.skipped_share = dropped / max(updates, 1)
        if updates >= SKIP_MIN_UPDATES and share > SKIP_WARN_FRACTION:
            if not self.skip_warned:
                self.skip_warned = True
                warnings.warn(
                    f"R2I skipped {dropped} of its last {updates} updates because their "
                    "losses or gradients were not finite (train/skipped_updates counts them). "
                    "Likely causes: NaN or inf in the observations or rewards (replay checks "
                    "them as they enter, so look at values changed after that, e.g. by a "
                    "wrapper around the model), a learning rate too high for the model, or "
                    "rewards too large for the reward head (try preset='cpu' or smaller "
                    "model_lr). Learning is not progressing while updates are skipped.",
                    RuntimeWarning,
                    stacklevel=3,
                )
        else:
            self.skip_warned = False

    def adopt_replay(self, replay: SequenceReplay, source: str) -> None:
        """Train on ``replay`` from now on (checked against this learner); it counts as the
        prefill, and the envs start afresh so that its streams continue with new episodes."""
        if replay.n_envs != self.n_envs:
            raise ValueError(
                f"The replay buffer {source} holds {replay.n_envs} env streams but the model runs "
                f"{self.n_envs} envs; load it into a model with n_envs={replay.n_envs}."
            )
        if replay.keys:
            want = {k: (v.shape[2:], v.dtype) for k, v in self.agent.dummy_batch(1, 1).items()}
            if replay.layout() != want:
                raise ValueError(
                    f"The replay buffer {source} was recorded with other spaces: its records "
                    f"are {replay.layout()}, this model's are {want}."
                )
        if self.replay is not replay:
            self.replay.close()
        self.replay = replay
        self.replay_records_loaded = len(replay)
        self.obs = None

    # ------------------------------------------------------------------ the loop
    def learn(
        self, env_steps: int, hooks: LoopHooks | None = None, overlap: bool = False
    ) -> Learner:
        """Take ``env_steps`` more env steps (in whole vector steps), training whenever the
        train credit makes steps due; ``hooks`` see every step, rollout and train phase.

        A rollout is the run of vector steps between two train phases. With ``overlap``
        (:mod:`r2i_agent.workers`), each train phase runs on batches drawn before it while a
        thread collects the next rollout with the parameters from before the phase; the hooks
        see those steps after the phase.
        """
        hooks = hooks if hooks is not None else LoopHooks()
        if self.obs is None:
            self.reset()
        (self._learn_overlapped if overlap else self._learn_synchronous)(env_steps, hooks)
        return self

    def _learn_synchronous(self, budget: int, hooks: LoopHooks) -> None:
        taken, going = 0, True
        while going and taken < budget:
            hooks.rollout_start()
            due = 0
            while taken < budget:
                tick = time.perf_counter()
                output = self.env_step(random=self.prefilling)
                hooks.acted(time.perf_counter() - tick)
                taken += self.n_envs
                if not hooks.step(output, self.last_action):
                    going = False
                    break
                hooks.boundary()
                due = self.train_due()
                if due:
                    break
            hooks.rollout_end()
            if going and due:
                hooks.train(self, due, None)
                hooks.boundary()
                hooks.phase_done()

    def _learn_overlapped(self, budget: int, hooks: LoopHooks) -> None:
        with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="r2i-actor") as pool:
            steps = self.collect(budget)  # the first rollout
            taken = len(steps) * self.n_envs
            while steps:
                hooks.rollout_start()
                stopped = False
                for output, action, _ in steps:
                    if stopped:
                        hooks.skipped(1)  # collected after the stop: counted, not seen
                    elif not hooks.step(output, action):
                        stopped = True
                hooks.rollout_end()
                due = steps[-1][2]
                if stopped or not due:
                    return
                batches = self.draw_batches(due)
                actor = None
                if taken < budget:
                    params = self.acting_params(copy=True)
                    actor = pool.submit(self.collect, budget - taken, params)
                try:
                    hooks.train(self, due, batches)
                    hooks.boundary()
                except BaseException:  # e.g. Ctrl-C: no env step is left in flight, and the
                    if actor is not None:  # rollout collected meanwhile is counted
                        hooks.skipped(len(actor.result()))
                    raise
                tick = time.perf_counter()
                steps = [] if actor is None else actor.result()
                hooks.acted(time.perf_counter() - tick, len(steps))
                taken += len(steps) * self.n_envs
                hooks.phase_done()


class LoopHooks:
    """The caller's side of :meth:`Learner.learn`: these do nothing (and train plainly). The
    ``R2I`` face's (:class:`r2i_agent.learn_hooks.SB3Hooks`) count env steps, run SB3's
    callbacks, log, time the phases for the estimate and stop on Ctrl-C."""

    def rollout_start(self) -> None:
        """A rollout begins."""

    def step(self, output: tuple, action: np.ndarray) -> bool:
        """After each vector step (``output`` is the VecEnv's, ``action`` the core action it
        took); False stops the loop."""
        return True

    def skipped(self, vector_steps: int) -> None:
        """Vector steps taken that :meth:`step` will not see: an overlapped rollout's steps
        after a stop, or collected while a train phase was interrupted."""

    def rollout_end(self) -> None:
        """A rollout ended (a train phase is due, the budget is spent, or a step stopped)."""

    def train(self, learner: Learner, steps: int, batches: list | None) -> None:
        """Run a train phase of ``steps`` train steps (on ``batches`` drawn before, if any)."""
        learner.train(steps, batches)

    def boundary(self) -> None:
        """A point where the loop may be stopped by raising (after a synchronous env step
        and after a train phase): the learner is whole there."""

    def acted(self, seconds: float, vector_steps: int = 1) -> None:
        """Wall time spent acting (waiting for the overlapped rollout, with its steps)."""

    def phase_done(self) -> None:
        """A train phase and its bookkeeping are done."""


def evaluate(
    agent: Agent,
    state: TrainState,
    venv: VecEnv,
    n_episodes: int,
    seed: int = 0,
    deterministic: bool = True,
) -> np.ndarray:
    """Returns of ``n_episodes`` complete episodes with the agent's memory carried along."""
    with contextlib.suppress(AttributeError):  # e.g. SuperSuit's ConcatVecEnv has no seed()
        venv.seed(seed)
    obs = venv.reset()
    carry = agent.initial_carry(venv.num_envs)
    episode_start = np.ones(venv.num_envs, bool)
    key = jax.random.key(seed)
    running = np.zeros(venv.num_envs)
    returns: list[float] = []
    params = agent.acting_params(state.wm_params, state.actor_params)
    while len(returns) < n_episodes:
        key, step_key = split_key(key)
        carry, action = agent.policy_step(
            params, carry, obs_to_dict(agent, obs), episode_start, step_key,
            deterministic=deterministic,
        )  # fmt: skip
        obs, rewards, dones, _ = venv.step(to_env_action(agent.act_spec, np.asarray(action)))
        running += rewards
        episode_start = np.asarray(dones).astype(bool)
        for i in np.flatnonzero(episode_start):
            returns.append(float(running[i]))
            running[i] = 0.0
    return np.asarray(returns[:n_episodes])
