"""The face's side of the training loop: :class:`SB3Hooks` drives SB3's callback protocol,
counters, logger and the time-left clock around :meth:`r2i_agent.train.Learner.learn`.

``R2I.learn`` builds one per call. What it does at each hook is what SB3's off-policy
algorithms do in ``collect_rollouts`` and ``train``: count ``num_timesteps``, hand the step's
locals to the callbacks (a ``False`` from ``on_step`` stops), fill the episode-info buffers,
dump the logger every ``log_interval`` episodes, and record every loss term under ``train/``.
It also announces the train step's one-off compile, times the phases for
:class:`r2i_agent.budget.LearnClock`, and raises the deferred Ctrl-C at the loop's boundaries
(:mod:`r2i_agent.interrupt`).
"""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING, Any

import numpy as np
from stable_baselines3.common.utils import safe_mean

from r2i_agent import budget
from r2i_agent.interrupt import DeferredInterrupt
from r2i_agent.spaces import to_env_action
from r2i_agent.train import Learner, LoopHooks

if TYPE_CHECKING:
    from r2i_agent.algorithm import R2I

__all__ = ["SB3Hooks", "dump_logs", "record_train", "train_log_key"]

# Measured on this project's 2-core CPU (benchmarks/speed.py records the compile times).
COMPILE_HINT = "about 40 s for the cpu preset and 1-2 min for the paper presets on a CPU"


class SB3Hooks(LoopHooks):
    """One ``learn`` call's hooks: ``total`` is its target ``num_timesteps``, ``announce``
    whether its progress bar is on (then the compile is announced even at ``verbose=0``)."""

    def __init__(
        self,
        model: R2I,
        callback: Any,
        log_interval: int | None,
        clock: budget.LearnClock,
        announce: bool,
        total: int,
        interrupt: DeferredInterrupt,
    ) -> None:
        self.model, self.callback, self.log_interval = model, callback, log_interval
        self.clock, self.announce, self.total = clock, announce, total
        self.interrupt = interrupt
        self.estimated = False

    def rollout_start(self) -> None:
        self.callback.on_rollout_start()

    def step(self, output: tuple, action: np.ndarray) -> bool:
        """SB3's per-step bookkeeping for one vector step, with its callbacks' locals."""
        model = self.model
        model.num_timesteps += model.n_envs
        new_obs, rewards, dones, infos = output
        actions = to_env_action(model.learner.agent.act_spec, action)  # noqa: F841 (callbacks)
        dones = np.asarray(dones).astype(bool)
        self.callback.update_locals(locals())
        if self.callback.on_step() is False:  # as SB3: only a False return stops, None does not
            return False
        model._update_info_buffer(infos, dones)
        model._update_current_progress_remaining(model.num_timesteps, model._total_timesteps)
        for done in dones:
            if done:
                model._episode_num += 1
                if self.log_interval is not None and model._episode_num % self.log_interval == 0:
                    model.dump_logs()
        return True

    def skipped(self, vector_steps: int) -> None:
        model = self.model
        model.num_timesteps += model.n_envs * vector_steps
        model._last_obs = model.learner.obs
        model._last_episode_starts = model.learner.episode_start

    def rollout_end(self) -> None:
        model = self.model
        model._last_obs, model._last_episode_starts = model.learner.obs, model.learner.episode_start
        self.callback.on_rollout_end()

    def train(self, learner: Learner, steps: int, batches: list | None) -> None:
        """``R2I.train`` (on ``batches`` drawn before, if given), timed for the estimate; the
        process's first (compiling) step is announced and not timed."""
        model, agent = self.model, learner.agent
        if not getattr(agent, "train_step_compiled", False):
            loud = model.verbose >= 1 or self.announce
            if loud:
                print(
                    f"R2I: compiling the train step (once per process and config; "
                    f"{COMPILE_HINT}; later runs load it from the XLA cache)...",
                    flush=True,
                )
            tick = time.perf_counter()
            model.train(1, None if batches is None else batches[:1])
            batches = None if batches is None else batches[1:]
            agent.train_step_compiled = True
            if loud:
                print(f"R2I: train step compiled and run in {time.perf_counter() - tick:.1f} s.")
            steps -= 1
        if steps:
            tick = time.perf_counter()
            model.train(steps, batches)
            self.clock.trained(time.perf_counter() - tick, steps)

    def boundary(self) -> None:
        self.interrupt.check()

    def acted(self, seconds: float, vector_steps: int = 1) -> None:
        self.clock.acted(seconds, vector_steps)

    def phase_done(self) -> None:
        """Report the time left once enough train steps are timed (once per call)."""
        if self.estimated or not self.clock.ready():
            return
        model = self.model
        on_cpu = model.jax_device.platform == "cpu"
        left = self.total - model.num_timesteps
        self.clock.report(left, model.preset, on_cpu, model.verbose, stacklevel=6)
        self.estimated = True


def record_train(model: R2I, steps: int, metrics: dict[str, float]) -> None:
    """Count ``steps`` updates and record every loss term under ``train/`` (``R2I.train``)."""
    model._n_updates += steps
    model.logger.record("train/n_updates", model._n_updates, exclude="tensorboard")
    for key, value in metrics.items():
        model.logger.record(train_log_key(key), value)


def dump_logs(model: R2I) -> None:
    """Record the ``time/`` and ``rollout/`` keys and write the logger, as SB3's off-policy
    algorithms do (``R2I.dump_logs``)."""
    assert model.ep_info_buffer is not None and model.ep_success_buffer is not None
    elapsed = max((time.time_ns() - model.start_time) / 1e9, sys.float_info.epsilon)
    fps = int((model.num_timesteps - model._num_timesteps_at_start) / elapsed)
    logger, infos = model.logger, model.ep_info_buffer
    logger.record("time/episodes", model._episode_num, exclude="tensorboard")
    if len(infos) > 0 and len(infos[0]) > 0:
        logger.record("rollout/ep_rew_mean", safe_mean([info["r"] for info in infos]))
        logger.record("rollout/ep_len_mean", safe_mean([info["l"] for info in infos]))
    logger.record("time/fps", fps)
    logger.record("time/time_elapsed", int(elapsed), exclude="tensorboard")
    logger.record("time/total_timesteps", model.num_timesteps, exclude="tensorboard")
    if len(model.ep_success_buffer) > 0:
        logger.record("rollout/success_rate", safe_mean(model.ep_success_buffer))
    logger.dump(step=model.num_timesteps)


def train_log_key(metric: str) -> str:
    """A core metric name -> its SB3 logger key: ``loss/actor`` -> ``train/actor_loss``,
    ``loss/dec/obs`` -> ``train/dec_obs_loss``, ``actor/entropy`` -> ``train/actor_entropy``."""
    if metric.startswith("train/"):
        return metric
    if metric.startswith("loss/"):
        return f"train/{metric[len('loss/') :].replace('/', '_')}_loss"
    return f"train/{metric.replace('/', '_')}"
