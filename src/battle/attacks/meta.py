"""BATTLE's bi-level losses and the meta-gradient of the weighting function (eqs. 6-9).

* Inner loss (eq. 6):
  ``L_att(alpha; w) = mean_i h_w(s_i) * KL(pi_{victim o alpha}(s_i) || pi_theta(s_i))``:
  the adversary's mean perturbation at ``s_i`` is fed to the victim, the intention policy's
  distribution ``pi_theta`` is fixed (no gradient), the weights are normalised to batch mean 1.
* Lookahead (eq. 8): ``alpha_hat(w) = alpha - eta * grad_alpha L_att(alpha; w)``.
* Outer loss (eq. 7):
  ``J(alpha_hat) = mean_i mu * log pi_{victim o alpha_hat}(a_i|s_i) - Q(s_i, a_i)``
  with ``Q`` and ``mu`` (the temperature) from the intention policy's SAC. The density of the
  perturbed policy (a pushforward through the adversary's noise) is intractable, so battle
  samples ``Delta ~ pi_alpha_hat(s)``, then ``a ~ pi_victim(s + eps * Delta)``, and uses the
  victim's own log-density of ``a`` at that perturbed state; both samples are
  reparameterised, so gradients reach ``alpha_hat``.
* Meta-gradient (eq. 9): ``grad_w J(alpha_hat(w))``, through the lookahead. It is exactly the
  per-state form of the paper, ``sum_i dJ/dh_i * dh_i/dw`` with
  ``dJ/dh_i = -eta * grad J(alpha_hat) . grad_alpha KL_i``, computed by ``torch.func`` (grad of
  a function that itself takes a grad), not the batch-level scalar of the authors' code.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import torch
from torch import nn
from torch.func import functional_call, grad

from battle.agents.networks import gaussian_log_prob, tanh_log_det_jacobian
from battle.attacks.kl import policy_kl
from battle.attacks.threat import ThreatModel
from battle.attacks.weighting import normalise_weights
from battle.victims.base import ActionDistribution, Victim

Params = dict[str, torch.Tensor]
Critic = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


class OuterNoise(NamedTuple):
    """Standard-normal noise of the outer loss's two samples (fixed for one meta step)."""

    delta: torch.Tensor
    """(B, obs_dim) noise of the adversary's sample."""
    action: torch.Tensor
    """(B, act_dim) noise of the victim's sample."""


def adversary_mean(adversary: nn.Module, params: Params, obs: torch.Tensor) -> torch.Tensor:
    """The adversary's deterministic perturbation direction ``tanh(loc(s))`` in [-1, 1]."""
    loc, _ = functional_call(adversary, params, (obs,))
    return torch.tanh(loc)


def inner_loss(
    adversary: nn.Module,
    params: Params,
    weights: torch.Tensor,
    obs: torch.Tensor,
    victim: Victim,
    intention: ActionDistribution,
    threat: ThreatModel,
    dims: Sequence[int] | None = None,
) -> torch.Tensor:
    """Eq. 6: state-weighted KL between the perturbed victim and the intention policy.

    ``dims``: the action dimensions compared (None: all, as in the paper).
    """
    perturbed = threat.apply(obs, adversary_mean(adversary, params, obs))
    kl = policy_kl(victim.distribution(perturbed), intention, dims)
    return (weights * kl).mean()


def outer_loss(
    adversary: nn.Module,
    params: Params,
    obs: torch.Tensor,
    victim: Victim,
    critic: Critic,
    temperature: torch.Tensor | float,
    threat: ThreatModel,
    noise: OuterNoise,
) -> torch.Tensor:
    """Eq. 7: the intention policy's SAC loss of the perturbed victim's actions."""
    loc, log_std = functional_call(adversary, params, (obs,))
    delta = torch.tanh(loc + log_std.exp() * noise.delta)
    perturbed = threat.apply(obs, delta)
    dist = victim.distribution(perturbed)
    sample = dist.loc + dist.scale * noise.action
    log_prob = gaussian_log_prob(sample, dist.loc, dist.scale.log())
    if dist.squashed:
        log_prob = log_prob - tanh_log_det_jacobian(sample).sum(-1)
        sample = torch.tanh(sample)
    return (temperature * log_prob - critic(obs, sample.clamp(-1.0, 1.0))).mean()


def lookahead(
    adversary: nn.Module,
    params: Params,
    weights: torch.Tensor,
    obs: torch.Tensor,
    victim: Victim,
    intention: ActionDistribution,
    threat: ThreatModel,
    eta: float,
    dims: Sequence[int] | None = None,
) -> Params:
    """Eq. 8: one SGD step of the adversary on the weighted inner loss (differentiable in w)."""
    args = (weights, obs, victim, intention, threat, dims)
    g = grad(inner_loss, argnums=1)(adversary, params, *args)
    return {k: params[k] - eta * g[k] for k in params}


def meta_gradient(
    adversary: nn.Module,
    adv_params: Params,
    weight_net: nn.Module,
    w_params: Params,
    obs: torch.Tensor,
    victim: Victim,
    intention: ActionDistribution,
    critic: Critic,
    temperature: torch.Tensor | float,
    threat: ThreatModel,
    eta: float,
    noise: OuterNoise,
    dims: Sequence[int] | None = None,
) -> tuple[Params, torch.Tensor]:
    """Eq. 9: ``grad_w J(alpha_hat(w))`` and the outer loss value (``dims``: of the inner KL)."""

    def objective(wp: Params) -> tuple[torch.Tensor, torch.Tensor]:
        weights = normalise_weights(functional_call(weight_net, wp, (obs,)))
        new_params = lookahead(
            adversary, adv_params, weights, obs, victim, intention, threat, eta, dims
        )
        j = outer_loss(adversary, new_params, obs, victim, critic, temperature, threat, noise)
        return j, j.detach()

    grads, value = grad(objective, has_aux=True)(w_params)
    return grads, value


def detached_params(module: nn.Module) -> Params:
    """A module's parameters as a dict of detached tensors (for ``functional_call``)."""
    return {k: v.detach() for k, v in module.named_parameters()}
