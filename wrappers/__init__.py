"""Observation, action and episode-boundary adapters (installed as ``r2i_agent.wrappers``)."""

from r2i_agent.wrappers.action import FlattenMultiDiscreteAction
from r2i_agent.wrappers.dm_env import DmEnvToGymnasium, flat_space, spec_to_space
from r2i_agent.wrappers.episode import EpisodeTracker, StepRecord, VecEpisodeTracker, VecStepOutput
from r2i_agent.wrappers.observation import OneHotObservation, one_hot_encode, one_hot_size

__all__ = [
    "DmEnvToGymnasium",
    "EpisodeTracker",
    "FlattenMultiDiscreteAction",
    "OneHotObservation",
    "StepRecord",
    "VecEpisodeTracker",
    "VecStepOutput",
    "flat_space",
    "one_hot_encode",
    "one_hot_size",
    "spec_to_space",
]
