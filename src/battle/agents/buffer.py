"""A fixed-capacity replay buffer in numpy, sampled with an explicit generator.

:meth:`ReplayBuffer.save` writes the stored transitions (oldest first) as safetensors, with
any per-slot arrays that belong beside them; :meth:`ReplayBuffer.load` reads them into a
buffer of any capacity (the newest transitions are kept when it is smaller), so a resumed run
keeps its data.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch
from safetensors import SafetensorError
from safetensors.numpy import load_file

from battle.errors import BattleError
from battle.utils.checkpoint import save_arrays

FIELDS = ("obs", "act", "rew", "next_obs", "not_done")
"""The transition arrays a buffer file holds; other names in it are per-slot extras."""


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

    def chronological(self) -> np.ndarray:
        """Buffer slots from the oldest transition to the newest."""
        if not self.full:
            return np.arange(self.pos)
        return (self.pos + np.arange(self.capacity)) % self.capacity

    def save(self, path: Path, extras: Mapping[str, np.ndarray] | None = None) -> None:
        """Write the transitions (oldest first) and per-slot ``extras`` (indexed like them)."""
        order = self.chronological()
        arrays = {name: np.ascontiguousarray(getattr(self, name)[order]) for name in FIELDS}
        for name, values in (extras or {}).items():
            if name in FIELDS or len(values) != self.capacity:
                raise ValueError(f"extra {name!r} must be a new name with one row per slot")
            arrays[name] = np.ascontiguousarray(values[order])
        save_arrays(path, arrays)

    def load(self, path: Path) -> dict[str, np.ndarray]:
        """Read what :meth:`save` wrote; returns the extras, row ``i`` for slot ``i``."""
        try:
            arrays = load_file(str(path))
        except (SafetensorError, OSError, ValueError) as exc:
            raise BattleError(f"corrupt replay buffer file {path}: {exc}") from None
        missing = [name for name in FIELDS if name not in arrays]
        if missing:
            raise BattleError(f"replay buffer file {path} lacks {missing}")
        if arrays["obs"].shape[1:] != self.obs.shape[1:] or (
            arrays["act"].shape[1:] != self.act.shape[1:]
        ):
            held = f"obs {arrays['obs'].shape[1:]} / act {arrays['act'].shape[1:]}"
            raise BattleError(
                f"replay buffer file {path} holds {held}, "
                f"this buffer obs {self.obs.shape[1:]} / act {self.act.shape[1:]}"
            )
        keep = min(len(arrays["obs"]), self.capacity)
        for name in FIELDS:
            getattr(self, name)[:keep] = arrays[name][len(arrays[name]) - keep :]
        self.pos, self.full = keep % self.capacity, keep == self.capacity
        return {k: v[len(v) - keep :] for k, v in arrays.items() if k not in FIELDS}
