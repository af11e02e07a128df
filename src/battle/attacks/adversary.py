"""The learned adversary pi_alpha: a tanh-Gaussian policy over perturbation directions.

``Delta ~ tanh(N(loc(s), std(s)))`` in (-1, 1)^d, then projected and scaled by the threat
model. Rollouts sample (``deterministic=False``); evaluation uses the mean ``tanh(loc(s))``.
Shared by BATTLE and its ablations; the SA-RL and PA-AD baselines use their own policies.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import torch

from battle.agents.networks import TanhGaussianActor, adam
from battle.attacks.threat import ThreatModel
from battle.utils.checkpoint import load_weights, save_weights

ADVERSARY_FILE = "adversary.safetensors"
"""The adversary's weights in a checkpoint or snapshot folder."""


class Adversary:
    """pi_alpha with its optimiser (implements :class:`~battle.attacks.base.Attack`)."""

    def __init__(
        self,
        obs_dim: int,
        threat: ThreatModel,
        device: torch.device,
        hidden: Sequence[int] = (256, 256, 256),
        lr: float = 3e-4,
        log_std_bounds: tuple[float, float] = (-5.0, -0.7),
        generator: torch.Generator | None = None,
        net: TanhGaussianActor | None = None,
    ) -> None:
        """``net``: an existing actor to wrap (one trained elsewhere, e.g. by SAC)."""
        self.threat, self.device, self.generator = threat, device, generator
        if net is None:
            net = TanhGaussianActor(obs_dim, obs_dim, hidden, log_std_bounds).to(device)
        self.net = net
        self.opt = adam(self.net.parameters(), lr=lr)

    def delta(self, obs: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        """A perturbation direction: the mean, or a sample when not ``deterministic``."""
        if deterministic:
            return self.net.deterministic(obs)
        action, _ = self.net.sample(obs, self.generator)
        return action

    def step(self, loss: torch.Tensor) -> None:
        """One optimiser step of the adversary on ``loss``."""
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()

    def save(self, folder: Path) -> None:
        save_weights(folder / ADVERSARY_FILE, self.net)

    def load(self, folder: Path) -> None:
        load_weights(folder / ADVERSARY_FILE, self.net)


def untrained_adversary(
    obs_dim: int,
    threat: ThreatModel,
    seed: int,
    hidden: Sequence[int] = (256, 256, 256),
    log_std_bounds: tuple[float, float] = (-5.0, -0.7),
) -> Adversary:
    """A freshly initialised adversary (on CPU), its weights drawn from ``seed`` alone.

    Its mean ``tanh(loc(s))`` is the random-net control: what a BATTLE adversary does before
    any training.
    """
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(seed)
        return Adversary(obs_dim, threat, torch.device("cpu"), hidden, 3e-4, log_std_bounds)
