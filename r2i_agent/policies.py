"""The policy aliases SB3 and rl_zoo3 pass as ``policy=``, and how the face reads its first
two arguments (``R2I(env)``, ``R2I(policy, env)``, keywords only).

R2I has no torch policy module: these classes name what the encoders will be, and are checked
against the observation space. Their public home, and the path format-1 model files pickle
them under (:data:`r2i_agent.safe_pickle.ALLOWED`), is :mod:`r2i_agent.algorithm`, which
re-exports them.
"""

from __future__ import annotations

from typing import Any

from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv

from r2i_agent.spaces import obs_spec

__all__ = [
    "POLICY_ALIASES",
    "CnnPolicy",
    "MlpPolicy",
    "MultiInputPolicy",
    "R2IPolicy",
    "resolve_policy",
    "split_policy_env",
]


class R2IPolicy:
    """The networks R2I builds: encoders chosen per observation entry, then the world model
    and actor-critic of :class:`~r2i_agent.agent.Agent`.

    R2I has no torch policy module; these classes exist so that SB3's ``R2I("MlpPolicy",
    env)``, rl_zoo3's ``policy=`` hyperparameter and the ``policy_class`` that SB3 stores in
    the zip keep working. The encoders follow the observation space whichever alias is
    chosen: vectors, ``Discrete`` and ``MultiDiscrete`` entries get an MLP (one-hot for the
    discrete ones), uint8 images get a CNN.
    """


class MlpPolicy(R2IPolicy):
    """For vector, ``Discrete`` and ``MultiDiscrete`` observations (no images, no ``Dict``)."""


class CnnPolicy(R2IPolicy):
    """For uint8 image observations, HWC or CHW (not ``Dict``)."""


class MultiInputPolicy(R2IPolicy):
    """For ``Dict`` observations, any mix of vectors, discrete entries and images."""


for _alias in (R2IPolicy, MlpPolicy, CnnPolicy, MultiInputPolicy):
    _alias.__module__ = "r2i_agent.algorithm"
del _alias

POLICY_ALIASES: dict[str, type[R2IPolicy]] = {
    "MlpPolicy": MlpPolicy,
    "CnnPolicy": CnnPolicy,
    "MultiInputPolicy": MultiInputPolicy,
}


def split_policy_env(policy: Any, env: Any) -> tuple[Any, Any]:
    """Accept ``R2I(env)``, ``R2I(policy, env)`` and keyword-only construction: the policy
    (an alias name, ``"auto"`` or an :class:`R2IPolicy` class) and the env."""
    if policy is None:
        return "auto", env
    if isinstance(policy, str) and (policy in POLICY_ALIASES or policy == "auto"):
        return policy, env
    if isinstance(policy, type) and issubclass(policy, R2IPolicy):
        return policy, env
    if isinstance(policy, type):
        raise TypeError(
            f"R2I builds its own networks; policy={policy.__name__} is not supported. Use "
            f"'auto' or one of {sorted(POLICY_ALIASES)} (tune the networks with config "
            "fields such as units=, state_size=, or policy_kwargs=)."
        )
    if env is not None:
        raise TypeError(
            f"R2I got two environments ({policy!r} and {env!r}). Call it as R2I(env, ...), "
            f"R2I(policy, env, ...) with policy in {sorted(POLICY_ALIASES)} or 'auto', "
            "or with keywords only."
        )
    return "auto", policy


def resolve_policy(policy: str | type[R2IPolicy], venv: VecEnv | None) -> type[R2IPolicy]:
    """The alias class for ``policy`` (``"auto"`` picks one from the observation space),
    checked against the env's observation space: ``ValueError`` naming the one to use."""
    if isinstance(policy, type):
        policy_class = policy
    elif policy == "auto":
        if venv is None:
            return MlpPolicy
        space = venv.observation_space
        if isinstance(space, spaces.Dict):
            return MultiInputPolicy
        return CnnPolicy if obs_spec(space).image_keys else MlpPolicy
    else:
        policy_class = POLICY_ALIASES[policy]
    if venv is None:
        return policy_class
    space = venv.observation_space
    name = policy_class.__name__
    if isinstance(space, spaces.Dict):
        if policy_class is not MultiInputPolicy:
            raise ValueError(
                f"You must use `MultiInputPolicy` (or 'auto') with a Dict observation space, "
                f"not {name}."
            )
    elif policy_class is MultiInputPolicy:
        raise ValueError(
            f"MultiInputPolicy is for Dict observation spaces; this env observes {space}. "
            "Use 'MlpPolicy', 'CnnPolicy' or 'auto'."
        )
    elif obs_spec(space).image_keys and policy_class is MlpPolicy:
        raise ValueError(
            f"The observations {space} are uint8 images, which R2I encodes with a CNN: use "
            "'CnnPolicy' or 'auto'."
        )
    elif not obs_spec(space).image_keys and policy_class is CnnPolicy:
        raise ValueError(
            f"CnnPolicy needs uint8 image observations (H, W, C) or (C, H, W); this env "
            f"observes {space}. Use 'MlpPolicy' or 'auto'."
        )
    return policy_class
