"""The frozen, differentiable victim interface.

A victim maps observations to its deterministic (mean) action and, where it has one, its
action distribution. Its parameters never train, but gradients flow through it to the
observation, which is what an observation-perturbing adversary needs.

Wrap any ``torch.nn.Module`` policy in a few lines::

    import torch
    from battle.victims import ModuleVictim

    policy = torch.nn.Sequential(torch.nn.Linear(39, 64), torch.nn.ReLU(),
                                 torch.nn.Linear(64, 4), torch.nn.Tanh())
    victim = ModuleVictim(policy, obs_dim=39, act_dim=4, fixed_std=0.1)
    action = victim.act(obs)            # numpy in, numpy out, no gradient
    a = victim(torch.as_tensor(obs))    # differentiable w.r.t. the observation
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from battle.agents.networks import TanhGaussianActor
from battle.errors import BattleError


class ActionDistribution(NamedTuple):
    """A diagonal Gaussian, over pre-tanh actions when ``squashed``."""

    loc: torch.Tensor
    """(B, act_dim) mean (pre-tanh when squashed)."""
    scale: torch.Tensor
    """(B, act_dim) standard deviation (same space as ``loc``)."""
    squashed: bool
    """Whether the action is ``tanh`` of a sample."""


class Victim(nn.Module):
    """Base class of victims: frozen parameters, gradients to the observation."""

    obs_dim: int
    act_dim: int

    def freeze(self) -> Victim:
        """Stop parameter gradients and switch to eval mode; returns ``self``."""
        for p in self.parameters():
            p.requires_grad_(False)
        return self.eval()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        """Deterministic action in ``[-1, 1]^act_dim`` (differentiable in ``obs``)."""
        raise NotImplementedError

    def distribution(self, obs: torch.Tensor) -> ActionDistribution:
        """The victim's action distribution at ``obs``."""
        raise NotImplementedError

    @property
    def device(self) -> torch.device:
        for p in self.parameters():
            return p.device
        return torch.device("cpu")

    @torch.no_grad()
    def act(self, obs: np.ndarray) -> np.ndarray:
        """Deterministic action for numpy observation(s)."""
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=self.device)
        return self(x).cpu().numpy().astype(np.float64)


class TanhGaussianVictim(Victim):
    """A SAC-style tanh-Gaussian actor used as a victim (acts with ``tanh(loc)``)."""

    def __init__(self, actor: TanhGaussianActor) -> None:
        super().__init__()
        self.actor = actor
        self.obs_dim, self.act_dim = actor.obs_dim, actor.act_dim
        self.freeze()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.actor.deterministic(obs)

    def distribution(self, obs: torch.Tensor) -> ActionDistribution:
        loc, log_std = self.actor(obs)
        return ActionDistribution(loc, log_std.exp(), squashed=True)


class ModuleVictim(Victim):
    """Any deterministic ``nn.Module`` policy; its distribution has a fixed std.

    The module's output is clamped to ``[-1, 1]``. ``fixed_std`` (default 0.1) is the
    documented standard deviation used wherever a distribution is needed (the KL of the
    BATTLE attack), since a deterministic policy has none of its own.
    """

    def __init__(
        self, module: nn.Module, obs_dim: int, act_dim: int, fixed_std: float = 0.1
    ) -> None:
        super().__init__()
        if not fixed_std > 0:
            raise BattleError(f"fixed_std must be > 0, got {fixed_std}")
        self.module = module
        self.obs_dim, self.act_dim, self.fixed_std = obs_dim, act_dim, fixed_std
        self.freeze()

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.module(obs).clamp(-1.0, 1.0)

    def distribution(self, obs: torch.Tensor) -> ActionDistribution:
        mean = self(obs)
        return ActionDistribution(mean, torch.full_like(mean, self.fixed_std), squashed=False)


def check_fits(victim: Victim, obs_dim: int, act_dim: int, where: str = "the env") -> None:
    """Raise a clear error when the victim's sizes do not match the env's."""
    if victim.obs_dim != obs_dim or victim.act_dim != act_dim:
        raise BattleError(
            f"victim takes {victim.obs_dim} observations and gives {victim.act_dim} actions, "
            f"but {where} has {obs_dim} and {act_dim}"
        )
