"""Soft Actor-Critic (Haarnoja et al. 2018): tanh-Gaussian actor, twin critics, learned alpha.

One update, read top to bottom:

1. critic: ``y = r + gamma * not_done * (min Q'(s', a') - alpha * log pi(a'|s'))``,
   ``a' ~ pi(.|s')``; minimise both critics' squared error to ``y``;
2. actor (every ``actor_update_every`` updates): minimise ``alpha * log pi(a|s) - min Q(s, a)``
   plus an optional auxiliary loss (e.g. behaviour cloning while fine-tuning);
3. temperature: minimise ``-log_alpha * (log pi + target_entropy)``;
4. targets (every ``target_update_every`` updates): Polyak average with rate ``tau``.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F

from battle.agents.buffer import Batch
from battle.agents.networks import TanhGaussianActor, TwinQ, adam, polyak_
from battle.errors import (
    AT_LEAST_ONE,
    FINITE,
    POSITIVE,
    Range,
    check_fields,
    check_range,
)
from battle.utils.checkpoint import load_tensors, load_weights, save_tensors, save_weights


@dataclass(frozen=True)
class SACConfig:
    """SAC hyper-parameters (defaults: the paper's Table 5, victim training)."""

    hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden widths of actor and critics."""
    actor_lr: float = 1e-4
    """Adam learning rate of the actor."""
    critic_lr: float = 1e-4
    """Adam learning rate of the critics."""
    alpha_lr: float = 1e-4
    """Adam learning rate of the log temperature."""
    betas: tuple[float, float] = (0.9, 0.999)
    """Adam betas for every optimiser."""
    init_temperature: float = 0.1
    """Initial entropy temperature alpha."""
    learnable_temperature: bool = True
    """Tune alpha towards the target entropy."""
    target_entropy: float | None = None
    """Target entropy; ``None`` means ``-act_dim``."""
    gamma: float = 0.99
    """Discount."""
    tau: float = 0.005
    """Polyak rate of the target critics."""
    batch_size: int = 1024
    """Minibatch size."""
    target_update_every: int = 2
    """Update the target critics every this many updates."""
    actor_update_every: int = 1
    """Update actor and temperature every this many updates."""
    log_std_bounds: tuple[float, float] = (-5.0, 2.0)
    """Bounds of the actor's pre-tanh log standard deviation."""
    critic_layer_norm: bool = False
    """LayerNorm after every hidden layer of the critics (not in the paper; see ``TwinQ``)."""

    def __post_init__(self) -> None:
        check_fields(
            self,
            "SACConfig.",
            **dict.fromkeys(("actor_lr", "critic_lr", "alpha_lr", "init_temperature"), POSITIVE),
            tau=Range(0.0, 1.0, low_open=True),
            gamma=Range(0.0, 1.0, high_open=True),
            target_entropy=FINITE,
            **dict.fromkeys(
                ("batch_size", "target_update_every", "actor_update_every"), AT_LEAST_ONE
            ),
        )
        for name in ("betas", "log_std_bounds"):
            for value in getattr(self, name):
                check_range(name, value, FINITE, "SACConfig.")


SAC_PRESETS: dict[str, SACConfig] = {
    "paper": SACConfig(),
    "cpu": SACConfig(actor_lr=3e-4, critic_lr=3e-4, batch_size=256),
    "tiny": SACConfig(hidden=(32, 32), actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3, batch_size=32),
}
"""Named SAC settings: the paper's Table 5, a CPU-friendly one, and a tiny one for tests."""


class SAC:
    """A SAC learner. ``update(batch)`` does one gradient step of each part."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: SACConfig,
        device: torch.device,
        generator: torch.Generator | None = None,
    ) -> None:
        self.config, self.device = config, device
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.generator = generator
        self.actor = TanhGaussianActor(obs_dim, act_dim, config.hidden, config.log_std_bounds).to(
            device
        )
        self.critic = TwinQ(obs_dim, act_dim, config.hidden, config.critic_layer_norm).to(device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.log_alpha = torch.tensor(
            np.log(config.init_temperature), device=device, requires_grad=True
        )
        self.target_entropy = float(
            -act_dim if config.target_entropy is None else config.target_entropy
        )
        betas = config.betas
        self.actor_opt = adam(self.actor.parameters(), lr=config.actor_lr, betas=betas)
        self.critic_opt = adam(self.critic.parameters(), lr=config.critic_lr, betas=betas)
        self.alpha_opt = adam([self.log_alpha], lr=config.alpha_lr, betas=betas)
        self.updates = 0

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.exp().detach()

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Action(s) for numpy observation(s); sampled unless ``deterministic``."""
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        if deterministic:
            a = self.actor.deterministic(x)
        else:
            a, _ = self.actor.sample(x, self.generator)
        return a.cpu().numpy().astype(np.float64)

    def update_critic(self, batch: Batch) -> dict[str, float]:
        """One TD step of both critics towards the soft Bellman target."""
        with torch.no_grad():
            next_a, next_logp = self.actor.sample(batch.next_obs, self.generator)
            tq1, tq2 = self.critic_target(batch.next_obs, next_a)
            soft_v = torch.min(tq1, tq2) - self.alpha * next_logp
            target = batch.rew + self.config.gamma * batch.not_done * soft_v
        q1, q2 = self.critic(batch.obs, batch.act)
        loss = F.mse_loss(q1, target) + F.mse_loss(q2, target)
        self.critic_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.critic_opt.step()
        return {"critic_loss": loss.item(), "q": q1.mean().item()}

    def update_actor(
        self, batch: Batch, aux_loss: Callable[[TanhGaussianActor], torch.Tensor] | None = None
    ) -> dict[str, float]:
        """One step of the actor (plus ``aux_loss``) and of the temperature."""
        action, logp = self.actor.sample(batch.obs, self.generator)
        # The critic's weights get no gradient here (the backward still passes through it to
        # the action): skipping their weight gradients saves about a tenth of an update.
        self.critic.requires_grad_(False)
        try:
            q1, q2 = self.critic(batch.obs, action)
        finally:
            self.critic.requires_grad_(True)
        loss = (self.alpha * logp - torch.min(q1, q2)).mean()
        metrics = {"actor_loss": loss.item(), "entropy": -logp.mean().item()}
        if aux_loss is not None:
            aux = aux_loss(self.actor)
            metrics["aux_loss"] = aux.item()
            loss = loss + aux
        self.actor_opt.zero_grad(set_to_none=True)
        loss.backward()
        self.actor_opt.step()
        if self.config.learnable_temperature:
            alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
            self.alpha_opt.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_opt.step()
        metrics["alpha"] = self.alpha.item()
        return metrics

    def update(
        self, batch: Batch, aux_loss: Callable[[TanhGaussianActor], torch.Tensor] | None = None
    ) -> dict[str, float]:
        """Critic step, then (on schedule) actor and temperature steps, then targets."""
        self.updates += 1
        metrics = self.update_critic(batch)
        if self.updates % self.config.actor_update_every == 0:
            metrics.update(self.update_actor(batch, aux_loss))
        if self.updates % self.config.target_update_every == 0:
            self.soft_update_targets()
        return metrics

    def soft_update_targets(self) -> None:
        polyak_(self.critic_target, self.critic, self.config.tau)

    def reset_critic(self) -> None:
        """Re-initialise critics and their targets (PEBBLE does this after pre-training)."""
        self.critic = TwinQ(
            self.obs_dim, self.act_dim, self.config.hidden, self.config.critic_layer_norm
        ).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.critic_opt = adam(
            self.critic.parameters(), lr=self.config.critic_lr, betas=self.config.betas
        )

    def save(self, folder: Path) -> None:
        """Write actor, critic, target critic and temperature as safetensors."""
        save_weights(folder / "actor.safetensors", self.actor)
        save_weights(folder / "critic.safetensors", self.critic)
        save_weights(folder / "critic_target.safetensors", self.critic_target)
        save_tensors(
            folder / "alpha.safetensors", {"log_alpha": self.log_alpha.detach().cpu().reshape(1)}
        )

    def load(self, folder: Path) -> None:
        """Read what :meth:`save` wrote (optimiser state starts fresh)."""
        load_weights(folder / "actor.safetensors", self.actor)
        load_weights(folder / "critic.safetensors", self.critic)
        load_weights(folder / "critic_target.safetensors", self.critic_target)
        alpha = load_tensors(folder / "alpha.safetensors")["log_alpha"]
        with torch.no_grad():
            self.log_alpha.copy_(alpha.reshape(()).to(self.device))
