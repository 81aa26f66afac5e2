"""Bundled memory environments: POPGym-style tasks and BSuite ports (``r2i_agent.envs``)."""

from r2i_agent.envs.registration import (
    BundledEnv,
    bundled_envs,
    bundled_ids,
    register_envs,
    resolve_env_id,
)

register_envs()

__all__ = ["BundledEnv", "bundled_envs", "bundled_ids", "register_envs", "resolve_env_id"]
