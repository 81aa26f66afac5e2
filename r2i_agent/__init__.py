"""r2i-agent: R2I (Recall to Imagine, Samsami et al., ICLR 2024) behind a Stable-Baselines3 face.

``import r2i_agent`` registers every bundled environment with gymnasium.
"""

from __future__ import annotations

from typing import Any

from r2i_agent.envs import bundled_ids, register_envs, resolve_env_id

__version__ = "0.1.0"
__all__ = ["R2I", "__version__", "bundled_ids", "register_envs", "resolve_env_id"]


def __getattr__(name: str) -> Any:
    # The agent pulls in JAX; load it on first use so that env-only users stay light.
    if name == "R2I":
        from r2i_agent.algorithm import R2I

        return R2I
    raise AttributeError(f"module 'r2i_agent' has no attribute {name!r}")
