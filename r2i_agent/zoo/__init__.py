"""R2I in rl_zoo3: its own ``train``, ``enjoy`` and ``--optimize``, with R2I registered.

    python -m r2i_agent.zoo train --algo r2i --env r2i/RepeatPrevious-Easy-v0 -n 5000
    python -m r2i_agent.zoo enjoy --algo r2i --env r2i/RepeatPrevious-Easy-v0 -f logs/
    python -m r2i_agent.zoo train --algo r2i --env ... -n 5000 --optimize --n-trials 10

:func:`register` adds R2I to the zoo's tables (``rl_zoo3.utils.ALGOS``, the Optuna samplers
of ``rl_zoo3.hyperparams_opt``); :mod:`r2i_agent.zoo.__main__` then runs the zoo's own entry
points, with this package's ``hyperparams/r2i.yml`` as the config file unless ``--conf-file``
names another. Nothing of the zoo is copied. Needs the ``zoo`` extra
(``pip install "r2i-agent[zoo]"``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

HYPERPARAMS = Path(__file__).resolve().parent / "hyperparams" / "r2i.yml"
"""The zoo's hyperparameter file for R2I: an entry per bundled env id, and ``default``."""

ALGO = "r2i"

# The S3M sizes a trial may take: the cpu preset's and the one sized for long memory
# (benchmarks/results/memory_capacity: 3 x P256 x H256 holds 64 past observations).
SIZES: dict[str, dict[str, int]] = {
    "cpu": {"n_layers": 2, "state_size": 64, "units": 128, "deter": 128},
    "sized": {"n_layers": 3, "state_size": 256, "units": 256, "deter": 256},
}
REPLAYED_STEPS = 1024  # batch_size * batch_length of every trial: the cpu preset's


def sample_r2i_params(
    trial: Any, n_actions: int, n_envs: int, additional_args: dict[str, Any]
) -> dict[str, Any]:
    """R2I's Optuna sampler for the zoo's ``--optimize``: what matters for a memory task.

    The train ratio, the world model's learning rate, the S3M's sizes (the cpu preset's or
    those sized for long memory; the sizing rule is off so the choice stands), the replay
    window's length at the cpu preset's 1024 replayed steps per batch (the window fitting is
    off too), and the actor's entropy scale (paper Table 2: 3e-4). ``n_actions``, ``n_envs``
    and ``additional_args`` are the zoo's and unused.
    """
    del n_actions, n_envs, additional_args
    batch_length = trial.suggest_categorical("batch_length", [64, 128, 256, 512])
    size = trial.suggest_categorical("sizes", list(SIZES))
    return {
        "train_ratio": float(trial.suggest_categorical("train_ratio", [16, 32, 64, 128, 256])),
        "model_lr": trial.suggest_float("model_lr", 1e-4, 3e-3, log=True),
        "batch_length": batch_length,
        "batch_size": REPLAYED_STEPS // batch_length,
        "entropy": trial.suggest_float("entropy", 1e-4, 3e-3, log=True),
        "fit_memory": False,
        "window_episodes": 0,
        **SIZES[size],
    }


def convert_r2i_params(sampled: dict[str, Any]) -> dict[str, Any]:
    """A stored trial's parameters as R2I keywords (the zoo's ``--trial-id`` path)."""
    params = dict(sampled)
    batch_length = params["batch_length"]
    params["batch_size"] = REPLAYED_STEPS // batch_length
    params["train_ratio"] = float(params["train_ratio"])
    params.update(SIZES[params.pop("sizes")], fit_memory=False, window_episodes=0)
    return params


def register() -> None:
    """Add R2I to rl_zoo3's algorithm table and its Optuna samplers (idempotent).

    :raises ImportError: naming the extra to install, when rl_zoo3 is missing.
    """
    try:
        from rl_zoo3 import hyperparams_opt, utils
    except ImportError as error:
        raise ImportError(
            'R2I\'s rl_zoo3 integration needs the zoo: pip install "r2i-agent[zoo]"'
        ) from error
    from r2i_agent.algorithm import R2I

    utils.ALGOS[ALGO] = R2I
    hyperparams_opt.HYPERPARAMS_SAMPLER[ALGO] = sample_r2i_params
    hyperparams_opt.HYPERPARAMS_CONVERTER[ALGO] = convert_r2i_params


__all__ = ["ALGO", "HYPERPARAMS", "convert_r2i_params", "register", "sample_r2i_params"]
