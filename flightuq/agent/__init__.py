"""The agent: Soft Actor-Critic with an ensemble of Gaussian distributional critics (see `sac`)."""

from __future__ import annotations

from flightuq.agent.config import AgentConfig, TrainConfig
from flightuq.agent.trained import TrainedAgent, load_agent
from flightuq.agent.uncertainty import ensemble_uncertainty

__all__ = ["AgentConfig", "TrainConfig", "TrainedAgent", "ensemble_uncertainty", "load_agent"]
