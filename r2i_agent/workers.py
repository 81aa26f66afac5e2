"""Env workers: which VecEnv steps the envs, and whether acting overlaps training (issue 18.4).

``R2I("MemoryMaze-9x9", n_envs=4, vec_env_cls="subproc")`` steps each env in its own worker
process (SB3's ``SubprocVecEnv``, as ``make_vec_env(..., vec_env_cls=...)`` builds it). With
``overlap`` on (the default for a ``SubprocVecEnv``), ``learn`` trains each phase on batches
drawn before it while an actor thread collects the next rollout
(:meth:`r2i_agent.train.Learner.collect`) with the parameters from before the phase
(``Learner.learn`` with ``overlap``), as the official code's actor and learner
do. The price is the policy's age: each rollout acts with parameters one train phase staler
than in the synchronous loop. The batches, keys and train ratio are as before, so an
overlapped run is exactly its strict-order reference whether the envs step in workers or not.
"""

from __future__ import annotations

from typing import Any

from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv, VecEnvWrapper

__all__ = ["VEC_ENV_CLASSES", "resolve_overlap", "resolve_vec_env_cls", "steps_in_workers"]

VEC_ENV_CLASSES: dict[str, type[VecEnv]] = {"dummy": DummyVecEnv, "subproc": SubprocVecEnv}


def resolve_vec_env_cls(value: Any) -> type[VecEnv] | None:
    """``vec_env_cls`` as ``R2I`` takes it: ``None``, ``"dummy"``, ``"subproc"`` or a
    ``VecEnv`` subclass (what ``make_vec_env`` takes).

    :raises ValueError: for anything else, naming the accepted values.
    """
    if value is None or (isinstance(value, type) and issubclass(value, VecEnv)):
        return value
    if isinstance(value, str) and value in VEC_ENV_CLASSES:
        return VEC_ENV_CLASSES[value]
    raise ValueError(
        f"vec_env_cls must be 'dummy', 'subproc' or a stable_baselines3 VecEnv class (as "
        f"make_vec_env takes), got {value!r}."
    )


def steps_in_workers(venv: VecEnv | None) -> bool:
    """Whether the VecEnv under any wrappers is a ``SubprocVecEnv``, whose ``step_async``
    returns at once while worker processes step."""
    while isinstance(venv, VecEnvWrapper):
        venv = venv.venv
    return isinstance(venv, SubprocVecEnv)


def resolve_overlap(overlap: bool | None, venv: VecEnv | None) -> bool:
    """``overlap`` as asked, or (``None``) on exactly when the envs step in workers.

    :raises TypeError: when ``overlap`` is neither a bool nor ``None``.
    """
    if overlap is None:
        return steps_in_workers(venv)
    if not isinstance(overlap, bool):
        raise TypeError(f"overlap must be True, False or None (auto), got {overlap!r}.")
    return overlap
