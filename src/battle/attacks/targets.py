"""What BATTLE's inner and outer losses aim at: the target distribution at replay states.

With a learned intention the target is pi_theta(s), the intention's own action distribution
(completed on ``BattleConfig.intention_pinned``), optionally taken from a Polyak average of
its actor (``BattleConfig.target_tau``) and optionally sharpened into a deterministic target
(``BattleConfig.target_gain``). With a given scripted expert it is the expert's action
stored at each visited state, as a fixed-std Gaussian in action space.
"""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np
import torch

from battle.agents.networks import TanhGaussianActor, polyak_
from battle.attacks.bilevel import intention_distribution, sharpened_target
from battle.attacks.config import BattleConfig
from battle.attacks.intentions import LearnedIntention
from battle.utils.checkpoint import load_weights, save_weights
from battle.victims import ActionDistribution

TARGET_ACTOR = "intention_target.safetensors"
"""In checkpoints and snapshots of a run with ``target_tau`` > 0: the averaged intention actor."""


class LossTarget:
    """The losses' target pi_theta(s) (or the expert's action) at replay states ``idx``."""

    def __init__(
        self,
        config: BattleConfig,
        intention: LearnedIntention,
        expert_actions: np.ndarray | None = None,
    ) -> None:
        self.config, self.intention = config, intention
        self.expert_actions = expert_actions
        """The scripted expert's action at each buffer slot (``intention='expert'``), else None."""
        self.average: TanhGaussianActor | None = None
        """The Polyak-averaged intention actor (``target_tau`` > 0), else None."""
        if config.target_tau > 0:
            self.average = copy.deepcopy(self.actor).requires_grad_(False)

    @property
    def actor(self) -> TanhGaussianActor:
        """The intention's live actor (its own dimensions)."""
        return self.intention.agent.actor

    def __call__(self, obs: torch.Tensor, idx: np.ndarray) -> ActionDistribution:
        cfg = self.config
        if self.expert_actions is not None:
            act = torch.as_tensor(self.expert_actions[idx], device=obs.device)
            return ActionDistribution(act, torch.full_like(act, cfg.expert_std), squashed=False)
        actor = self.actor if self.average is None else self.average
        dist = intention_distribution(self.intention.policy(actor), obs)
        if cfg.target_gain > 0:
            return sharpened_target(dist, cfg.target_gain, cfg.expert_std)
        return dist

    def track(self) -> None:
        """One Polyak step of the average towards the live actor (no-op without an average)."""
        if self.average is not None:
            polyak_(self.average, self.actor, self.config.target_tau)

    def save(self, folder: Path) -> None:
        if self.average is not None:
            save_weights(folder / TARGET_ACTOR, self.average)

    def load(self, folder: Path) -> None:
        if self.average is not None:
            load_weights(folder / TARGET_ACTOR, self.average)


__all__ = ["TARGET_ACTOR", "LossTarget"]
