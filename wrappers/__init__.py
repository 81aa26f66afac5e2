"""Observation, action and episode-boundary adapters (installed as ``r2i_agent.wrappers``)."""
