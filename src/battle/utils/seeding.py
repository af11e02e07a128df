"""Explicit seeds, generators and devices.

Library code never touches global random state: it takes a ``numpy.random.Generator``
or a ``torch.Generator`` (or an integer seed to derive one from). Only the CLI and the
trainers' entry points call :func:`seed_everything`, so that code outside battle that
uses the global generators (Meta-World's layouts, torch's default initialisation) is
reproducible too.
"""

from __future__ import annotations

import random

import numpy as np
import torch

from battle.errors import BattleError


def seed_everything(seed: int) -> np.random.Generator:
    """Seed python, numpy and torch globals and return a fresh numpy Generator."""
    if seed < 0:
        raise BattleError(f"seed must be >= 0, got {seed}")
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


def derive_seeds(rng: np.random.Generator, n: int) -> list[int]:
    """Draw ``n`` independent integer seeds from ``rng`` (for envs, workers, episodes)."""
    return [int(s) for s in rng.integers(0, 2**31 - 1, size=n)]


def resolve_device(device: str) -> torch.device:
    """Turn ``cpu``, ``cuda``, ``cuda:N`` or ``auto`` into a torch device.

    ``auto`` picks CUDA when it is available and the CPU otherwise; asking for CUDA on a
    machine without it is an error rather than a silent fallback.
    """
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if device == "cpu":
        return torch.device("cpu")
    if device.startswith("cuda"):
        if not torch.cuda.is_available():
            raise BattleError(f"device {device!r} requested but CUDA is not available here")
        return torch.device(device)
    raise BattleError(f"unknown device {device!r}; valid: cpu, cuda, cuda:N, auto")
