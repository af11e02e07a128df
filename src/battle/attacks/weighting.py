"""The weighting function h_w of BATTLE: a positive weight per state, batch mean 1.

``h_w(s) = softplus(f_w(s)) + 1e-6`` with ``f_w`` a small MLP (39 -> 64 -> 64 -> 1 by default,
as the authors' ``Controller``). The weights used in the inner loss are normalised so that
their mean over the batch is 1: the inner loss then keeps the scale of the unweighted KL
whatever h_w learns, so the adversary's learning rate means the same throughout, and h_w can
only move emphasis between states, not switch the loss off. (The authors' weights are
``tanh + 1``, in (0, 2), without normalisation.)
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
import torch.nn.functional as F
from torch import nn

from battle.agents.networks import mlp


def normalise_weights(raw: torch.Tensor) -> torch.Tensor:
    """Scale positive weights so their mean over the batch is 1."""
    return raw / raw.mean()


class WeightNet(nn.Module):
    """h_w: positive raw weights per state (normalise per batch with :func:`normalise_weights`)."""

    def __init__(self, obs_dim: int, hidden: Sequence[int] = (64, 64)) -> None:
        super().__init__()
        self.net = mlp(obs_dim, 1, hidden)

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return F.softplus(self.net(obs)).squeeze(-1) + 1e-6
