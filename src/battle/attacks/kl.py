"""KL divergences between the victim's and the intention policy's action distributions.

For two tanh-Gaussian policies the KL equals the KL of their pre-tanh Gaussians (tanh is a
bijection, and KL is invariant under a shared bijection), so it is computed in closed form
there:

    KL(N(m_p, s_p) || N(m_q, s_q)) = sum_j log(s_q/s_p) + (s_p^2 + (m_p - m_q)^2) / (2 s_q^2) - 1/2

(The authors' code divides the squared mean gap by ``s_q`` instead of ``s_q^2`` and pairs
squashed means with unsquashed stds; battle does neither.) Deterministic policies, which
have no distribution of their own, are handled in action space: see :func:`policy_kl`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch

from battle.victims.base import ActionDistribution


def gaussian_kl(
    loc_p: torch.Tensor, scale_p: torch.Tensor, loc_q: torch.Tensor, scale_q: torch.Tensor
) -> torch.Tensor:
    """Closed-form KL(p || q) of diagonal Gaussians, summed over the last dimension."""
    var_ratio = (scale_p / scale_q).pow(2)
    mean_term = ((loc_p - loc_q) / scale_q).pow(2)
    return 0.5 * (var_ratio + mean_term - 1.0 - var_ratio.log()).sum(-1)


def mean_action(dist: ActionDistribution) -> torch.Tensor:
    """The distribution's deterministic action: ``tanh(loc)`` when squashed, else ``loc``."""
    return torch.tanh(dist.loc) if dist.squashed else dist.loc


def select_dims(dist: ActionDistribution, dims: Sequence[int] | None) -> ActionDistribution:
    """The marginal of a diagonal distribution on action dimensions ``dims`` (None: all)."""
    if not dims:
        return dist
    index = list(dims)
    return ActionDistribution(dist.loc[..., index], dist.scale[..., index], dist.squashed)


def policy_kl(
    p: ActionDistribution, q: ActionDistribution, dims: Sequence[int] | None = None
) -> torch.Tensor:
    """KL(p || q) per state for two action distributions (of their marginals on ``dims``).

    Two tanh-Gaussians: the exact KL of their pre-tanh Gaussians. When either side is a
    deterministic policy with a fixed std (``squashed=False``: a wrapped module, or a given
    expert intention), both are compared as Gaussians in *action* space around their mean
    actions, with the fixed std(s) of the deterministic side(s) standing in for a squashed
    side's: the KL is then a scaled squared error of mean actions, which stays bounded where
    a deterministic action sits at +-1 (a pre-tanh comparison would blow up there).
    Both distributions are diagonal, so the KL of the marginals on ``dims`` is the sum of the
    per-dimension KLs over ``dims``.
    """
    p, q = select_dims(p, dims), select_dims(q, dims)
    if p.squashed and q.squashed:
        return gaussian_kl(p.loc, p.scale, q.loc, q.scale)
    scale_p = q.scale if p.squashed else p.scale
    scale_q = p.scale if q.squashed else q.scale
    return gaussian_kl(mean_action(p), scale_p, mean_action(q), scale_q)
