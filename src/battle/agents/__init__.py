"""Learning agents: networks, replay buffer, SAC."""

from battle.agents.buffer import Batch, ReplayBuffer
from battle.agents.networks import TanhGaussianActor, TwinQ, mlp
from battle.agents.sac import SAC, SACConfig

__all__ = ["SAC", "Batch", "ReplayBuffer", "SACConfig", "TanhGaussianActor", "TwinQ", "mlp"]
