"""PEBBLE's unsupervised pre-training reward: a k-NN estimate of state entropy.

``r_int(s) = ||s - s_k||₂ / std``, where ``s_k`` is the k-th nearest neighbour (k = 5) of
``s`` among all states in the replay buffer, in raw observation space, and ``std`` is a
running standard deviation of the values seen so far. Like B-Pref we take the (k+1)-th
smallest distance, because the batch's own state sits in the buffer at distance 0.

The running statistics use the textbook parallel update (Chan et al.): the mean moves by
``delta * n_batch / n_total``. B-Pref's ``mean + delta + n/N`` is a typo we do not copy.
"""

from __future__ import annotations

import torch


def knn_distance(
    x: torch.Tensor, states: torch.Tensor, k: int = 5, chunk: int = 8192
) -> torch.Tensor:
    """``(B,)`` distance from each row of ``x`` (B, d) to its (k+1)-th nearest row of ``states``.

    Exact, in chunks of ``chunk`` buffer states (memory ``B x (chunk + k + 1)``). With fewer
    than ``k + 1`` states the farthest one is used.
    """
    if x.dim() != 2 or states.dim() != 2 or x.shape[1] != states.shape[1]:
        raise ValueError(f"need (B, d) and (N, d) tensors, got {tuple(x.shape)}, {states.shape}")
    if states.shape[0] == 0:
        raise ValueError("no states to measure distances to")
    if k < 1:
        raise ValueError(f"k must be >= 1, got {k}")
    keep = min(k + 1, states.shape[0])
    best: torch.Tensor | None = None
    for lo in range(0, states.shape[0], chunk):
        d = torch.cdist(x, states[lo : lo + chunk])
        pool = d if best is None else torch.cat([best, d], dim=1)
        best = pool.topk(min(keep, pool.shape[1]), dim=1, largest=False).values
    assert best is not None
    return best[:, keep - 1]


class RunningMeanStd:
    """Running mean and variance of a stream of scalars."""

    def __init__(self, epsilon: float = 1e-4) -> None:
        self.mean = 0.0
        self.var = 1.0
        self.count = epsilon

    def update(self, values: torch.Tensor) -> None:
        """Fold a batch of values into the statistics."""
        v = values.detach().double().reshape(-1)
        n = v.numel()
        if n == 0:
            return
        batch_mean = float(v.mean())
        batch_var = float(v.var(unbiased=False))
        total = self.count + n
        delta = batch_mean - self.mean
        self.mean += delta * n / total
        m2 = self.var * self.count + batch_var * n + delta**2 * self.count * n / total
        self.var = m2 / total
        self.count = total

    @property
    def std(self) -> float:
        return float(self.var**0.5)

    def state_dict(self) -> dict[str, float]:
        return {"mean": self.mean, "var": self.var, "count": self.count}

    def load_state_dict(self, state: dict[str, float]) -> None:
        self.mean, self.var, self.count = state["mean"], state["var"], state["count"]


def state_entropy_reward(
    x: torch.Tensor, states: torch.Tensor, stats: RunningMeanStd, k: int = 5
) -> torch.Tensor:
    """The normalised intrinsic reward of a batch; updates ``stats`` with the raw values."""
    raw = knn_distance(x, states, k)
    stats.update(raw)
    return raw / max(stats.std, 1e-8)
