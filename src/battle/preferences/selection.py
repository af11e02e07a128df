"""Which segment pairs to ask about (PEBBLE's ``feed_type`` 0, 1 and 2).

* ``uniform``: random pairs from the episode store;
* ``disagreement``: draw ``oversample`` x as many candidates, keep those where the ensemble
  members disagree most: the largest std across members of ``P[σ⁰ ≻ σ¹]``;
* ``entropy``: the same, ranked by the entropy of the members' mean ``P[σ⁰ ≻ σ¹]``.

Both scores are symmetric in the two segments (``P[σ⁰ ≻ σ¹] = 1 - P[σ¹ ≻ σ⁰]``), so which
one the model reports does not matter. The first round has no trained model and must be
uniform; the caller decides when that is.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal

import numpy as np
import torch

from battle.errors import BattleError
from battle.preferences.losses import binary_entropy
from battle.preferences.segments import EpisodeStore, SegmentPairs

Selection = Literal["uniform", "disagreement", "entropy"]
SELECTIONS: tuple[str, ...] = ("uniform", "disagreement", "entropy")

PreferenceProbs = Callable[[SegmentPairs], np.ndarray]
"""``pairs -> (members, n)`` each ensemble member's preference probability."""


def disagreement_scores(probs: np.ndarray) -> np.ndarray:
    """Std across members (axis 0) of each pair's preference probability."""
    return np.asarray(probs, dtype=np.float64).std(axis=0)


def entropy_scores(probs: np.ndarray) -> np.ndarray:
    """Entropy (nats) of the members' mean preference probability for each pair."""
    mean = torch.as_tensor(np.asarray(probs, dtype=np.float64).mean(axis=0))
    return binary_entropy(mean).numpy()


def top_indices(scores: np.ndarray, n: int) -> np.ndarray:
    """Indices of the ``n`` largest scores, largest first (ties: lower index first)."""
    order = np.argsort(-np.asarray(scores), kind="stable")
    return order[:n]


def select_pairs(
    store: EpisodeStore,
    n: int,
    length: int,
    rng: np.random.Generator,
    method: Selection = "uniform",
    preference_probs: PreferenceProbs | None = None,
    oversample: int = 10,
) -> SegmentPairs:
    """Up to ``n`` distinct query pairs of segments of ``length`` steps, chosen by ``method``.

    ``disagreement`` and ``entropy`` need ``preference_probs`` (e.g.
    :meth:`RewardEnsemble.preference_probs`).
    """
    if method not in SELECTIONS:
        raise BattleError(f"unknown selection {method!r}; valid: {', '.join(SELECTIONS)}")
    if n < 1:
        raise BattleError(f"number of queries must be >= 1, got {n}")
    if method == "uniform":
        return store.cut_pairs(n, length, rng)
    if preference_probs is None:
        raise BattleError(f"{method} selection needs a reward model's preference_probs")
    if oversample < 1:
        raise BattleError(f"oversample must be >= 1, got {oversample}")
    candidates = store.cut_pairs(n * oversample, length, rng)
    probs = preference_probs(candidates)
    if probs.ndim != 2 or probs.shape[1] != len(candidates):
        raise BattleError(f"preference_probs gave shape {probs.shape} for {len(candidates)}")
    scores = disagreement_scores(probs) if method == "disagreement" else entropy_scores(probs)
    return candidates.take(top_indices(scores, n))
