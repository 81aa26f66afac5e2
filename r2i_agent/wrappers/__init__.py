"""Observation and action adapters, the dm_env and PettingZoo bridges.

Episode boundaries are the core's: :mod:`r2i_agent.episodes`.
"""

from r2i_agent.wrappers.action import FlattenMultiDiscreteAction
from r2i_agent.wrappers.dm_env import DmEnvToGymnasium, flat_space, spec_to_space
from r2i_agent.wrappers.observation import OneHotObservation, one_hot_encode, one_hot_size

__all__ = [
    "DmEnvToGymnasium",
    "FlattenMultiDiscreteAction",
    "OneHotObservation",
    "flat_space",
    "one_hot_encode",
    "one_hot_size",
    "spec_to_space",
]
