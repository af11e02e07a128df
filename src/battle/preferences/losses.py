"""Bradley-Terry preference maths as pure functions (the paper's Eq. 1 and 2).

Label convention (as in B-Pref): a label ``y`` is the probability that the *second* segment
σ¹ is preferred, so ``y = 1`` means σ¹ ≻ σ⁰, ``y = 0`` means σ⁰ ≻ σ¹ and ``y = 0.5`` is a
tie. With ``R⁰, R¹`` the summed predicted rewards of the two segments,

    P[σ¹ ≻ σ⁰] = exp R¹ / (exp R⁰ + exp R¹) = sigmoid(R¹ - R⁰)
    loss       = -(y log P[σ¹ ≻ σ⁰] + (1 - y) log P[σ⁰ ≻ σ¹])
               = y softplus(R⁰ - R¹) + (1 - y) softplus(R¹ - R⁰),

which is the paper's Eq. 2 with ``y(1) = y`` and ``y(0) = 1 - y``.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F


def _check(ret0: torch.Tensor, ret1: torch.Tensor, label: torch.Tensor | None = None) -> None:
    if ret0.shape != ret1.shape:
        raise ValueError(f"segment returns differ in shape: {tuple(ret0.shape)} vs {ret1.shape}")
    if label is not None and label.shape != ret0.shape:
        raise ValueError(f"labels {tuple(label.shape)} do not match returns {tuple(ret0.shape)}")


def segment_returns(rewards: torch.Tensor) -> torch.Tensor:
    """Sum of per-step rewards over the last (time) dimension."""
    return rewards.sum(-1)


def preference_logit(ret0: torch.Tensor, ret1: torch.Tensor) -> torch.Tensor:
    """Log-odds that σ¹ is preferred: ``R¹ - R⁰``."""
    _check(ret0, ret1)
    return ret1 - ret0


def preference_probability(ret0: torch.Tensor, ret1: torch.Tensor) -> torch.Tensor:
    """``P[σ¹ ≻ σ⁰] = sigmoid(R¹ - R⁰)`` (Eq. 1)."""
    return torch.sigmoid(preference_logit(ret0, ret1))


def bradley_terry_loss(
    ret0: torch.Tensor, ret1: torch.Tensor, label: torch.Tensor, reduction: str = "mean"
) -> torch.Tensor:
    """Cross-entropy of the Bradley-Terry predictor against (soft) labels (Eq. 2).

    Args:
        ret0: summed predicted reward of σ⁰, any shape.
        ret1: the same for σ¹.
        label: probability that σ¹ is preferred (0, 0.5 or 1; any value in [0, 1] works).
        reduction: ``mean``, ``sum`` or ``none``.
    """
    _check(ret0, ret1, label)
    return F.binary_cross_entropy_with_logits(
        preference_logit(ret0, ret1), label.to(ret0.dtype), reduction=reduction
    )


def preference_correct(
    ret0: torch.Tensor, ret1: torch.Tensor, label: torch.Tensor
) -> tuple[torch.Tensor, torch.Tensor]:
    """``(correct, counted)``: hard labels predicted right, and how many labels are hard.

    Ties (label 0.5) have no right answer and are left out of both counts.
    """
    _check(ret0, ret1, label)
    hard = label != 0.5
    predicted = (ret1 > ret0).to(label.dtype)
    correct = ((predicted == label) & hard).sum()
    return correct, hard.sum()


def preference_accuracy(ret0: torch.Tensor, ret1: torch.Tensor, label: torch.Tensor) -> float:
    """Fraction of hard labels predicted right (NaN when every label is a tie)."""
    correct, counted = preference_correct(ret0, ret1, label)
    return float(correct) / float(counted) if int(counted) > 0 else float("nan")


def binary_entropy(p: torch.Tensor) -> torch.Tensor:
    """Entropy in nats of a Bernoulli(p), 0 at p in {0, 1}."""
    q = p.clamp(1e-12, 1 - 1e-12)
    return -(q * q.log() + (1 - q) * (1 - q).log())
