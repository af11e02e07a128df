"""Victims with memory: the action depends on the episode so far, not only on the state.

A memoryless :class:`~battle.victims.base.Victim` maps a batch of states to actions. A
:class:`MemoryVictim` (e.g. a Decision Transformer) also reads a :class:`Context`: the last
``K - 1`` states it saw (perturbed, under attack) and the actions taken, the return-to-go of
each of the ``K`` steps and their time steps. It is called two ways:

* **acting** (``victim(obs)`` / ``victim.act(obs)`` without a context): the row(s) are
  evaluated on the victim's *live* context, the episode it is playing. The last single-row
  query is remembered; :meth:`MemoryVictim.record` then commits it with the action taken and
  the reward received. :class:`MemoryWrapper` does this around any env, so the rollout
  loops written for memoryless victims run a memory victim unchanged.
* **losses** (``victim(obs, context)``): ``B`` replay states, each with the context that was
  live when it was seen (:meth:`MemoryVictim.snapshot`, stored beside the state;
  :func:`stack_contexts` batches them; :class:`ContextStore` keeps one per replay slot).
  Gradients flow to ``obs``, the current (perturbed) state; the stored past is data.
  :class:`ContextBound` binds a batch's contexts, so loss code written for memoryless
  victims calls it unchanged.

The design and its costs are written down in docs/dt.md.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from typing import Any, NamedTuple

import gymnasium as gym
import numpy as np
import torch

from battle.victims.base import ActionDistribution, Victim


class Context(NamedTuple):
    """What a memory victim remembers of an episode, for ``B`` rows (``K``: its context)."""

    states: torch.Tensor
    """``(B, K - 1, obs_dim)`` past states as the victim saw them (raw, not normalised)."""
    actions: torch.Tensor
    """``(B, K - 1, act_dim)`` actions taken after those states."""
    returns_to_go: torch.Tensor
    """``(B, K)`` return still wanted at each past step and (last column) at the current
    one, unscaled."""
    timesteps: torch.Tensor
    """``(B, K)`` long: the episode step of each entry (the current step last)."""
    mask: torch.Tensor
    """``(B, K)`` 1 for a real entry, 0 for padding before the episode start."""

    def to(self, device: torch.device | str) -> Context:
        return Context(*(x.to(device) for x in self))

    def rows(self) -> int:
        return int(self.mask.shape[0])


def stack_contexts(contexts: Sequence[Context]) -> Context:
    """Concatenate contexts along the batch (e.g. the snapshots stored with replay states)."""
    return Context(*(torch.cat(parts) for parts in zip(*contexts, strict=True)))


class MemoryVictim(Victim):
    """Base class of victims with memory (see the module docstring for the two call modes)."""

    context_length: int
    """``K``: the steps (the current one included) the victim conditions on."""
    fixed_std: float
    """Std of the Gaussian :meth:`distribution` reports around the deterministic action."""

    def reset(self, target_return: float | None = None) -> None:
        """Start an episode: forget the past; optionally change the target return."""
        raise NotImplementedError

    def snapshot(self, rows: int = 1) -> Context:
        """The live context, detached, repeated ``rows`` times."""
        raise NotImplementedError

    def record(self, action: np.ndarray, reward: float, state: np.ndarray | None = None) -> None:
        """Commit the step: the last single-row acting query (or ``state`` when the victim
        was not asked this step), the ``action`` taken and the ``reward`` received."""
        raise NotImplementedError

    def predict(self, obs: torch.Tensor, context: Context) -> torch.Tensor:
        """``(B, act_dim)`` actions at ``(B, obs_dim)`` states, each in its context."""
        raise NotImplementedError

    def _remember(self, obs: torch.Tensor) -> None:
        """Keep ``obs`` (one row) as the state the next :meth:`record` commits."""
        raise NotImplementedError

    def live_state(self) -> Any:
        """The live episode (a copy), for :meth:`restore_live` (see :func:`kept_live`)."""
        raise NotImplementedError

    def restore_live(self, state: Any) -> None:
        """Put back a live episode :meth:`live_state` returned."""
        raise NotImplementedError

    def forward(self, obs: torch.Tensor, context: Context | None = None) -> torch.Tensor:
        """Deterministic action; on the live context when ``context`` is None (acting)."""
        single = obs.dim() == 1
        x = obs.unsqueeze(0) if single else obs
        if context is None:
            if x.shape[0] == 1:
                self._remember(x[0])
            context = self.snapshot(x.shape[0])
        action = self.predict(x, context.to(x.device))
        return action[0] if single else action

    def distribution(self, obs: torch.Tensor, context: Context | None = None) -> ActionDistribution:
        mean = self(obs, context)
        return ActionDistribution(mean, torch.full_like(mean, self.fixed_std), squashed=False)


class MemoryWrapper(gym.Wrapper):
    """Resets a memory victim at each episode start and records every step into its memory.

    The state recorded is the one the victim was last asked about (the perturbed state
    under attack); if another policy acted this step, it is the env's own state.
    """

    def __init__(self, env: gym.Env, victim: MemoryVictim) -> None:
        super().__init__(env)
        self.victim = victim
        self._obs: np.ndarray | None = None

    def reset(self, **kwargs: Any) -> tuple[Any, dict[str, Any]]:
        obs, info = self.env.reset(**kwargs)
        self.victim.reset()
        self._obs = np.asarray(obs)
        return obs, info

    def step(self, action: Any) -> tuple[Any, Any, bool, bool, dict[str, Any]]:
        obs, reward, terminated, truncated, info = self.env.step(action)
        self.victim.record(np.asarray(action), float(reward), self._obs)
        self._obs = np.asarray(obs)
        return obs, reward, terminated, truncated, info


def with_memory(env: gym.Env, victim: Victim) -> gym.Env:
    """``env`` wrapped in :class:`MemoryWrapper` when ``victim`` has memory, else ``env``."""
    return MemoryWrapper(env, victim) if isinstance(victim, MemoryVictim) else env


@contextmanager
def kept_live(victim: Victim) -> Iterator[None]:
    """Run a block (e.g. evaluation episodes) without disturbing a memory victim's live
    episode (e.g. the training episode it is in the middle of); a no-op for others."""
    if not isinstance(victim, MemoryVictim):
        yield
        return
    state = victim.live_state()
    try:
        yield
    finally:
        victim.restore_live(state)


class ContextBound(Victim):
    """A memory victim with one stored context per batch row: a memoryless ``Victim`` for a
    batch of exactly those rows, so the inner and outer losses (which call
    ``victim(obs)`` / ``victim.distribution(obs)``) run unchanged on replay states."""

    def __init__(self, victim: MemoryVictim, context: Context) -> None:
        super().__init__()
        self.victim, self.context = victim, context
        self.obs_dim, self.act_dim = victim.obs_dim, victim.act_dim
        self.fixed_std = victim.fixed_std

    def forward(self, obs: torch.Tensor) -> torch.Tensor:
        return self.victim(obs, self.context)

    def distribution(self, obs: torch.Tensor) -> ActionDistribution:
        return self.victim.distribution(obs, self.context)


class ContextStore:
    """The context snapshot of each replay slot (numpy arrays, one row per slot).

    ``arrays()`` names them for the replay buffer's checkpoint (``context_states``, ...).
    """

    def __init__(self, capacity: int, victim: MemoryVictim) -> None:
        k = victim.context_length
        self.data: dict[str, np.ndarray] = {
            "context_states": np.zeros((capacity, k - 1, victim.obs_dim), np.float32),
            "context_actions": np.zeros((capacity, k - 1, victim.act_dim), np.float32),
            "context_returns_to_go": np.zeros((capacity, k), np.float32),
            "context_timesteps": np.zeros((capacity, k), np.int64),
            "context_mask": np.zeros((capacity, k), np.float32),
        }

    def arrays(self) -> dict[str, np.ndarray]:
        return self.data

    def put(self, slot: int, context: Context) -> None:
        """Store a one-row context at ``slot``."""
        for array, part in zip(self.data.values(), context, strict=True):
            array[slot] = part[0].cpu().numpy()

    def get(self, idx: np.ndarray, device: torch.device | str = "cpu") -> Context:
        """The contexts of slots ``idx`` as one batch."""
        return Context(*(torch.as_tensor(a[idx], device=device) for a in self.data.values()))
