"""BATTLE's two adversary-side updates on replay states: inner (eq. 6) and outer (eqs. 7-9).

Both are plain functions of the networks and a batch of clean states, so the training loop
in :mod:`battle.attacks.battle` reads like Algorithm 1 and the maths stays testable.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import torch

from battle.agents.sac import SAC
from battle.attacks.adversary import Adversary
from battle.attacks.meta import Critic, OuterNoise, detached_params, inner_loss, meta_gradient
from battle.attacks.weighting import WeightNet, normalise_weights
from battle.victims.base import ActionDistribution, Victim

ActorLike = Callable[[torch.Tensor], tuple[torch.Tensor, torch.Tensor]]
"""``obs -> (pre-tanh loc, log_std)``: a TanhGaussianActor, or one completed on pinned dims."""


def intention_distribution(actor: ActorLike, obs: torch.Tensor) -> ActionDistribution:
    """pi_theta(s) as a fixed target (no gradient)."""
    with torch.no_grad():
        loc, log_std = actor(obs)
    return ActionDistribution(loc, log_std.exp(), squashed=True)


def sharpened_target(dist: ActionDistribution, gain: float, std: float) -> ActionDistribution:
    """``clip(gain * tanh(loc), -1, 1)`` as a deterministic target of fixed ``std``.

    See ``BattleConfig.target_gain``: the intention's mean action, scaled up, in the form of a
    given expert's target (action-space Gaussian, ``squashed=False``).
    """
    act = (gain * torch.tanh(dist.loc)).clamp(-1.0, 1.0)
    return ActionDistribution(act, torch.full_like(act, std), squashed=False)


def state_weights(weight_net: WeightNet | None, obs: torch.Tensor) -> torch.Tensor:
    """h_w(s) normalised to batch mean 1 (no gradient), or all ones without h_w."""
    if weight_net is None:
        return torch.ones(obs.shape[0], device=obs.device, dtype=obs.dtype)
    with torch.no_grad():
        return normalise_weights(weight_net(obs))


def inner_update(
    adversary: Adversary,
    victim: Victim,
    target: ActionDistribution,
    weights: torch.Tensor,
    obs: torch.Tensor,
    dims: Sequence[int] | None = None,
) -> float:
    """One Adam step of pi_alpha on the weighted KL to the intention policy (eq. 6); the KL."""
    params: dict[str, torch.Tensor] = dict(adversary.net.named_parameters())
    loss = inner_loss(adversary.net, params, weights, obs, victim, target, adversary.threat, dims)
    adversary.step(loss)
    return float(loss.detach())


def min_critic(intention: SAC) -> Critic:
    """The intention's clipped double-Q, ``min(Q1, Q2)``, as one function."""

    def critic(s: torch.Tensor, a: torch.Tensor) -> torch.Tensor:
        q1, q2 = intention.critic(s, a)
        return torch.min(q1, q2)

    return critic


def outer_update(
    adversary: Adversary,
    weight_net: WeightNet,
    weight_opt: torch.optim.Optimizer,
    victim: Victim,
    intention: SAC,
    obs: torch.Tensor,
    eta: float,
    generator: torch.Generator | None,
    dims: Sequence[int] | None = None,
    target: ActionDistribution | None = None,
    critic: Critic | None = None,
) -> float:
    """One Adam step of h_w along the meta-gradient of J through the lookahead (eqs. 7-9).

    ``target``: the inner loss's target at ``obs`` (None: the intention's distribution).
    ``critic``: Q of eq. 7 (None: the intention's ``min(Q1, Q2)``).
    """
    if target is None:
        target = intention_distribution(intention.actor, obs)
    noise = OuterNoise(
        torch.randn(obs.shape, generator=generator, device=obs.device),
        torch.randn(target.loc.shape, generator=generator, device=obs.device),
    )
    critic = min_critic(intention) if critic is None else critic
    grads, value = meta_gradient(
        adversary.net,
        detached_params(adversary.net),
        weight_net,
        detached_params(weight_net),
        obs,
        victim,
        target,
        critic,
        intention.alpha,
        adversary.threat,
        eta,
        noise,
        dims,
    )
    weight_opt.zero_grad(set_to_none=True)
    for name, param in weight_net.named_parameters():
        param.grad = grads[name].detach()
    weight_opt.step()
    return float(value)
