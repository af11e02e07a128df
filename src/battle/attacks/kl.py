"""KL divergences between the victim's and the intention policy's action distributions.

For two tanh-Gaussian policies the KL equals the KL of their pre-tanh Gaussians (tanh is a
bijection, and KL is invariant under a shared bijection), so it is computed in closed form
there:

    KL(N(m_p, s_p) || N(m_q, s_q)) = sum_j log(s_q/s_p) + (s_p^2 + (m_p - m_q)^2) / (2 s_q^2) - 1/2

(The authors' code divides the squared mean gap by ``s_q`` instead of ``s_q^2`` and pairs
squashed means with unsquashed stds; battle does neither.)
"""

from __future__ import annotations

import torch

from battle.victims.base import ActionDistribution

_EDGE = 1.0 - 1e-6


def gaussian_kl(
    loc_p: torch.Tensor, scale_p: torch.Tensor, loc_q: torch.Tensor, scale_q: torch.Tensor
) -> torch.Tensor:
    """Closed-form KL(p || q) of diagonal Gaussians, summed over the last dimension."""
    var_ratio = (scale_p / scale_q).pow(2)
    mean_term = ((loc_p - loc_q) / scale_q).pow(2)
    return 0.5 * (var_ratio + mean_term - 1.0 - var_ratio.log()).sum(-1)


def as_pre_tanh(dist: ActionDistribution) -> tuple[torch.Tensor, torch.Tensor]:
    """A distribution as pre-tanh Gaussian parameters.

    A squashed distribution is returned as is. An unsquashed one (a deterministic victim with
    its fixed std ``s`` around mean action ``a``) becomes ``N(atanh(a), s)``: the victim acts
    with ``tanh(atanh(a)) = a``, and ``s`` is its documented fixed pre-tanh std.
    """
    if dist.squashed:
        return dist.loc, dist.scale
    return torch.atanh(dist.loc.clamp(-_EDGE, _EDGE)), dist.scale


def policy_kl(p: ActionDistribution, q: ActionDistribution) -> torch.Tensor:
    """KL(p || q) per state for two (tanh-)Gaussian action distributions."""
    loc_p, scale_p = as_pre_tanh(p)
    loc_q, scale_q = as_pre_tanh(q)
    return gaussian_kl(loc_p, scale_p, loc_q, scale_q)
