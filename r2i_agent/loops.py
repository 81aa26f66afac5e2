"""``learn``'s two loops, and the train phase they end each rollout with (``LoopMixin``).

``R2I.learn`` (in :mod:`r2i_agent.algorithm`) sets up SB3's bookkeeping, then runs one of:

* ``_loop``, the synchronous loop of paper Algorithm 1: vector steps until a train step is
  due (``Learner.train_due``), then the train phase;
* ``_overlapped_loop`` (``overlap=True``, :mod:`r2i_agent.workers`): the train phase runs
  on batches drawn before it while a thread collects the next rollout with the parameters
  from before the phase; the callbacks see that rollout's steps after the phase.

Both keep SB3's per-step contract (``on_step`` once per vector step with ``new_obs``,
``rewards``, ``dones``, ``infos`` and ``actions`` in its locals, the episode counters,
``dump_logs`` every ``log_interval`` episodes) and record every loss term under ``train/``.
"""

from __future__ import annotations

import concurrent.futures
import sys
import time
from typing import Any

import numpy as np
from stable_baselines3.common.utils import safe_mean

from r2i_agent import budget
from r2i_agent.interrupt import DeferredInterrupt
from r2i_agent.spaces import to_env_action

# Measured on this project's 2-core CPU (benchmarks/speed.py records the compile times).
_COMPILE_HINT = "about 40 s for the cpu preset and 1-2 min for the paper presets on 2 CPU cores"


class LoopMixin:
    """``learn``'s loops and the train phase, for :class:`r2i_agent.algorithm.R2I`."""

    # Ctrl-C is held to the next env step or update boundary while ``learn`` runs.
    _interrupt: DeferredInterrupt = DeferredInterrupt()

    def _loop(self, total: int, callback: Any, log_interval: int | None, bar: bool,
              clock: budget.LearnClock) -> None:  # fmt: skip
        """``learn``'s loop: rollouts of vector steps, each ended by a train phase."""
        learner, continue_training, estimated = self.learner, True, False
        while continue_training and self.num_timesteps < total:
            callback.on_rollout_start()
            gradient_steps = 0
            while self.num_timesteps < total:
                tick = time.perf_counter()
                output = learner.env_step(random=learner.prefilling)
                clock.acted(time.perf_counter() - tick)
                self.num_timesteps += self.n_envs
                if not self._after_step(output, learner.last_action, callback, log_interval):
                    continue_training = False
                    break
                self._interrupt.check()
                gradient_steps = learner.train_due()
                if gradient_steps:
                    break
            self._last_obs, self._last_episode_starts = learner.obs, learner.episode_start
            callback.on_rollout_end()
            if continue_training and gradient_steps:
                self._timed_train(gradient_steps, clock, bar)
                self._interrupt.check()
                estimated = estimated or self._estimate(clock, total)

    def _overlapped_loop(self, total: int, callback: Any, log_interval: int | None, bar: bool,
                         clock: budget.LearnClock) -> None:  # fmt: skip
        """``learn``'s loop with ``overlap`` (:mod:`r2i_agent.workers`): while a train phase
        runs on batches drawn before it, a thread collects the next rollout with the
        parameters from before the phase; callbacks see its steps after the phase."""
        learner, estimated = self.learner, False
        with concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="r2i-actor") as pool:
            steps = learner.collect(total - self.num_timesteps)  # the first rollout
            while steps:
                callback.on_rollout_start()
                stopped = False
                for output, action, _ in steps:
                    self.num_timesteps += self.n_envs
                    if not stopped and not self._after_step(output, action, callback, log_interval):
                        stopped = True  # the rest of the rollout was collected: count it
                self._last_obs, self._last_episode_starts = learner.obs, learner.episode_start
                callback.on_rollout_end()
                gradient_steps = steps[-1][2]
                if stopped or not gradient_steps:
                    return
                batches = learner.draw_batches(gradient_steps)
                actor = None
                if self.num_timesteps < total:
                    params = learner.acting_params(copy=True)
                    actor = pool.submit(learner.collect, total - self.num_timesteps, params)
                try:
                    self._timed_train(gradient_steps, clock, bar, batches)
                    self._interrupt.check()
                except BaseException:  # e.g. Ctrl-C: no env step is left in flight, and the
                    if actor is not None:  # rollout collected meanwhile is counted
                        self.num_timesteps += self.n_envs * len(actor.result())
                        self._last_obs = learner.obs
                        self._last_episode_starts = learner.episode_start
                    raise
                tick = time.perf_counter()
                steps = [] if actor is None else actor.result()
                clock.acted(time.perf_counter() - tick, len(steps))
                estimated = estimated or self._estimate(clock, total)

    def _after_step(
        self, output: tuple, action: np.ndarray, callback: Any, log_interval: int | None
    ) -> bool:
        """SB3's per-step bookkeeping for one vector step (already counted in
        ``num_timesteps``), with its callbacks' locals; False when a callback stops."""
        new_obs, rewards, dones, infos = output
        actions = to_env_action(self._agent.act_spec, action)  # noqa: F841 (for callbacks)
        dones = np.asarray(dones).astype(bool)
        callback.update_locals(locals())
        if callback.on_step() is False:  # as SB3: only a False return stops, None does not
            return False
        self._update_info_buffer(infos, dones)
        self._update_current_progress_remaining(self.num_timesteps, self._total_timesteps)
        for done in dones:
            if done:
                self._episode_num += 1
                if log_interval is not None and self._episode_num % log_interval == 0:
                    self.dump_logs()
        return True

    def _estimate(self, clock: budget.LearnClock, total: int) -> bool:
        """Report the time left once enough train steps are timed; whether it was."""
        if not clock.ready():
            return False
        on_cpu = self._jax_device.platform == "cpu"
        clock.report(total - self.num_timesteps, self.preset, on_cpu, self.verbose, stacklevel=5)
        return True

    def _timed_train(
        self, gradient_steps: int, clock: budget.LearnClock, announce: bool,
        batches: list | None = None,
    ) -> None:  # fmt: skip
        """``train`` (on ``batches`` drawn before, if given), timed for the estimate; the
        process's first (compiling) step is not."""
        agent = self._agent
        if not getattr(agent, "train_step_compiled", False):
            loud = self.verbose >= 1 or announce
            if loud:
                print(
                    f"R2I: compiling the train step (once per process and config; "
                    f"{_COMPILE_HINT}; later runs load it from the XLA cache)...",
                    flush=True,
                )
            tick = time.perf_counter()
            self.train(1, None if batches is None else batches[:1])
            batches = None if batches is None else batches[1:]
            agent.train_step_compiled = True
            if loud:
                print(f"R2I: train step compiled and run in {time.perf_counter() - tick:.1f} s.")
            gradient_steps -= 1
        if gradient_steps:
            tick = time.perf_counter()
            self.train(gradient_steps, batches)
            clock.trained(time.perf_counter() - tick, gradient_steps)

    def train(self, gradient_steps: int, batches: list | None = None) -> None:
        """Run ``gradient_steps`` jitted train steps (world model, then actor and critic) on
        fresh replay batches, and record every loss term under ``train/``.

        :param gradient_steps: number of train steps.
        :param batches: ``(batch, key)`` pairs drawn before (``Learner.draw_batches``).
        """
        metrics = self.learner.train(gradient_steps, batches)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        for key, value in metrics.items():
            self.logger.record(train_log_key(key), value)

    def dump_logs(self) -> None:
        """Record the ``time/`` and ``rollout/`` keys and write the logger (as SB3's off-policy
        algorithms do); ``LogEveryNTimesteps`` calls this."""
        assert self.ep_info_buffer is not None and self.ep_success_buffer is not None
        elapsed = max((time.time_ns() - self.start_time) / 1e9, sys.float_info.epsilon)
        fps = int((self.num_timesteps - self._num_timesteps_at_start) / elapsed)
        self.logger.record("time/episodes", self._episode_num, exclude="tensorboard")
        if len(self.ep_info_buffer) > 0 and len(self.ep_info_buffer[0]) > 0:
            self.logger.record(
                "rollout/ep_rew_mean", safe_mean([info["r"] for info in self.ep_info_buffer])
            )
            self.logger.record(
                "rollout/ep_len_mean", safe_mean([info["l"] for info in self.ep_info_buffer])
            )
        self.logger.record("time/fps", fps)
        self.logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
        self.logger.record("time/total_timesteps", self.num_timesteps, exclude="tensorboard")
        if len(self.ep_success_buffer) > 0:
            self.logger.record("rollout/success_rate", safe_mean(self.ep_success_buffer))
        self.logger.dump(step=self.num_timesteps)


def train_log_key(metric: str) -> str:
    """A core metric name -> its SB3 logger key: ``loss/actor`` -> ``train/actor_loss``,
    ``loss/dec/obs`` -> ``train/dec_obs_loss``, ``actor/entropy`` -> ``train/actor_entropy``."""
    if metric.startswith("train/"):
        return metric
    if metric.startswith("loss/"):
        return f"train/{metric[len('loss/') :].replace('/', '_')}_loss"
    return f"train/{metric.replace('/', '_')}"
