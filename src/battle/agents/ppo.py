"""Proximal Policy Optimisation (Schulman et al. 2017) with GAE, for SA-RL and PA-AD adversaries.

One iteration: collect a rollout with the current policy; compute GAE(lambda) advantages and
returns (:func:`gae`, a pure function); then several epochs of minibatch steps on the clipped
surrogate plus the value loss, stopping early once the approximate KL to the rollout policy
passes ``1.5 * target_kl``. Defaults are the paper's Table 4.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import torch
from torch import nn

from battle.agents.networks import adam, gaussian_log_prob, mlp
from battle.errors import (
    AT_LEAST_ONE,
    FINITE,
    NON_NEGATIVE,
    POSITIVE,
    UNIT,
    BattleError,
    Range,
    check_fields,
)


def gae(
    rewards: np.ndarray,
    values: np.ndarray,
    next_values: np.ndarray,
    terminated: np.ndarray,
    episode_end: np.ndarray,
    gamma: float,
    lam: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Generalised advantage estimates and returns over one rollout of length T.

    ``delta_t = r_t + gamma * (1 - terminated_t) * V(s_{t+1}) - V(s_t)`` and
    ``A_t = delta_t + gamma * lam * (1 - end_t) * A_{t+1}``, where ``end_t`` marks the last
    step of an episode (terminated or truncated): truncation still bootstraps from
    ``next_values`` but stops the recursion. Returns ``(advantages, advantages + values)``.
    """
    T = len(rewards)
    adv = np.zeros(T, dtype=np.float64)
    running = 0.0
    for t in reversed(range(T)):
        delta = rewards[t] + gamma * (1.0 - terminated[t]) * next_values[t] - values[t]
        running = delta + gamma * lam * (1.0 - episode_end[t]) * running
        adv[t] = running
    return adv, adv + values


@dataclass(frozen=True)
class PPOConfig:
    """PPO hyper-parameters (defaults: the paper's Table 4, SA-RL)."""

    hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden widths of the policy and the value network."""
    lr: float = 5e-5
    """Adam learning rate."""
    rollout_steps: int = 2048
    """Environment steps per iteration."""
    minibatch: int = 32
    """Minibatch size."""
    epochs: int = 10
    """Passes over each rollout."""
    clip: float = 0.2
    """Clipping parameter of the surrogate."""
    gamma: float = 0.99
    """Discount."""
    lam: float = 0.95
    """GAE lambda."""
    entropy_coef: float = 0.0
    """Entropy bonus."""
    value_coef: float = 0.5
    """Weight of the value loss."""
    target_kl: float = 0.01
    """Stop an iteration's epochs once the approximate KL exceeds 1.5x this."""
    max_grad_norm: float = 0.5
    """Gradient clipping."""
    init_log_std: float = -0.5
    """Initial log std of the Gaussian policy."""

    def __post_init__(self) -> None:
        check_fields(
            self,
            "PPOConfig.",
            **dict.fromkeys(("rollout_steps", "minibatch", "epochs"), AT_LEAST_ONE),
            **dict.fromkeys(("lr", "clip", "target_kl", "max_grad_norm"), POSITIVE),
            gamma=Range(0.0, 1.0, high_open=True),
            lam=UNIT,
            **dict.fromkeys(("entropy_coef", "value_coef"), NON_NEGATIVE),
            init_log_std=FINITE,
        )
        if self.minibatch < 1 or self.rollout_steps < self.minibatch or self.epochs < 1:
            raise BattleError("PPOConfig needs 1 <= minibatch <= rollout_steps and epochs >= 1")


class GaussianPolicy(nn.Module):
    """State-independent-std Gaussian policy and a value head (separate networks)."""

    def __init__(
        self, obs_dim: int, act_dim: int, hidden: Sequence[int], init_log_std: float
    ) -> None:
        super().__init__()
        self.pi = mlp(obs_dim, act_dim, hidden, nn.Tanh)
        self.v = mlp(obs_dim, 1, hidden, nn.Tanh)
        self.log_std = nn.Parameter(torch.full((act_dim,), init_log_std))

    def dist_params(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        loc = self.pi(obs)
        return loc, self.log_std.expand_as(loc)

    def value(self, obs: torch.Tensor) -> torch.Tensor:
        return self.v(obs).squeeze(-1)


class Rollout(NamedTuple):
    """One iteration's data (numpy, length T)."""

    obs: np.ndarray
    act: np.ndarray
    log_prob: np.ndarray
    rew: np.ndarray
    value: np.ndarray
    next_value: np.ndarray
    terminated: np.ndarray
    episode_end: np.ndarray


class PPO:
    """A PPO learner over unbounded Gaussian actions (callers squash or clip them)."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: PPOConfig,
        device: torch.device,
        generator: torch.Generator | None = None,
    ) -> None:
        self.config, self.device, self.generator = config, device, generator
        self.policy = GaussianPolicy(obs_dim, act_dim, config.hidden, config.init_log_std).to(
            device
        )
        self.opt = adam(self.policy.parameters(), lr=config.lr)

    @torch.no_grad()
    def act(self, obs: np.ndarray, deterministic: bool = False) -> tuple[np.ndarray, float, float]:
        """``(action, log_prob, value)`` for one observation."""
        x = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        loc, log_std = self.policy.dist_params(x)
        if deterministic:
            a = loc
        else:
            noise = torch.randn(loc.shape, generator=self.generator, device=self.device)
            a = loc + noise * log_std.exp()
        return (
            a.cpu().numpy().astype(np.float64),
            float(gaussian_log_prob(a, loc, log_std)),
            float(self.policy.value(x)),
        )

    @torch.no_grad()
    def value(self, obs: np.ndarray) -> float:
        return float(
            self.policy.value(torch.as_tensor(obs, dtype=torch.float32, device=self.device))
        )

    def update(self, rollout: Rollout, rng: np.random.Generator) -> dict[str, float]:
        """Several epochs of clipped-surrogate minibatch steps on one rollout."""
        c = self.config
        adv, ret = gae(
            rollout.rew,
            rollout.value,
            rollout.next_value,
            rollout.terminated,
            rollout.episode_end,
            c.gamma,
            c.lam,
        )

        def t(x: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(x, dtype=torch.float32, device=self.device)

        obs, act, old_logp, adv_t, ret_t = (
            t(rollout.obs),
            t(rollout.act),
            t(rollout.log_prob),
            t(adv),
            t(ret),
        )
        adv_t = (adv_t - adv_t.mean()) / (adv_t.std() + 1e-8)
        n, stats = (
            len(obs),
            {"approx_kl": 0.0, "policy_loss": 0.0, "value_loss": 0.0, "epochs": 0.0},
        )
        for epoch in range(c.epochs):
            order = rng.permutation(n)
            kls = []
            for start in range(0, n - c.minibatch + 1, c.minibatch):
                idx = torch.as_tensor(order[start : start + c.minibatch], device=self.device)
                loc, log_std = self.policy.dist_params(obs[idx])
                logp = gaussian_log_prob(act[idx], loc, log_std)
                ratio = (logp - old_logp[idx]).exp()
                surrogate = torch.min(
                    ratio * adv_t[idx], ratio.clamp(1 - c.clip, 1 + c.clip) * adv_t[idx]
                )
                value_loss = (self.policy.value(obs[idx]) - ret_t[idx]).pow(2).mean()
                entropy = (log_std + 0.5 * np.log(2 * np.pi * np.e)).sum(-1).mean()
                loss = -surrogate.mean() + c.value_coef * value_loss - c.entropy_coef * entropy
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                nn.utils.clip_grad_norm_(self.policy.parameters(), c.max_grad_norm)
                self.opt.step()
                with torch.no_grad():
                    kls.append(float(((ratio - 1) - (logp - old_logp[idx])).mean()))
                stats["policy_loss"], stats["value_loss"] = (
                    -surrogate.mean().item(),
                    value_loss.item(),
                )
            stats["approx_kl"], stats["epochs"] = (
                float(np.mean(kls)) if kls else 0.0,
                float(epoch + 1),
            )
            if stats["approx_kl"] > 1.5 * c.target_kl:
                break
        return stats
