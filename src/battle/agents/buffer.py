"""A fixed-capacity replay buffer in numpy, sampled with an explicit generator."""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import torch


class Batch(NamedTuple):
    """A minibatch of transitions (tensors on the learner's device)."""

    obs: torch.Tensor
    """(B, obs_dim) states."""
    act: torch.Tensor
    """(B, act_dim) executed actions."""
    rew: torch.Tensor
    """(B,) rewards."""
    next_obs: torch.Tensor
    """(B, obs_dim) next states."""
    not_done: torch.Tensor
    """(B,) 0 where the episode *terminated* (time-limit truncation still bootstraps)."""


class ReplayBuffer:
    """Ring buffer of ``(s, a, r, s', not_done)`` transitions."""

    def __init__(self, obs_dim: int, act_dim: int, capacity: int) -> None:
        if capacity <= 0:
            raise ValueError(f"capacity must be > 0, got {capacity}")
        self.capacity = capacity
        self.obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.act = np.zeros((capacity, act_dim), dtype=np.float32)
        self.rew = np.zeros(capacity, dtype=np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), dtype=np.float32)
        self.not_done = np.zeros(capacity, dtype=np.float32)
        self.pos = 0
        self.full = False

    def __len__(self) -> int:
        return self.capacity if self.full else self.pos

    def add(
        self, obs: np.ndarray, act: np.ndarray, rew: float, next_obs: np.ndarray, terminated: bool
    ) -> None:
        """Append one transition, overwriting the oldest when full."""
        i = self.pos
        self.obs[i], self.act[i], self.rew[i] = obs, act, rew
        self.next_obs[i], self.not_done[i] = next_obs, 0.0 if terminated else 1.0
        self.pos = (self.pos + 1) % self.capacity
        self.full = self.full or self.pos == 0

    def sample(self, batch_size: int, rng: np.random.Generator, device: torch.device) -> Batch:
        """A uniform minibatch drawn with ``rng``."""
        n = len(self)
        if n == 0:
            raise ValueError("cannot sample from an empty replay buffer")
        return self.batch(rng.integers(0, n, size=batch_size), device)

    def batch(self, idx: np.ndarray, device: torch.device) -> Batch:
        """The transitions at buffer slots ``idx``."""

        def t(x: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(x[idx], device=device)

        return Batch(t(self.obs), t(self.act), t(self.rew), t(self.next_obs), t(self.not_done))
