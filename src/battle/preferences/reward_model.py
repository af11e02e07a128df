"""The learned reward r̂_ψ(s, a): an ensemble of MLPs trained on preference labels.

As in PEBBLE: ``ensemble_size`` (3) independent MLPs on ``concat(s, a)``, 3 x 256 hidden
units with LeakyReLU and a ``tanh`` output (so r̂ ∈ [-1, 1] per step); one Adam over all
members and the members' losses summed; each member sees its own shuffle of the labels;
one round of training runs up to ``max_epochs`` passes in minibatches of 128 and stops
early once the members' mean training accuracy exceeds ``stop_accuracy`` (0.97). The
reward agents use is the ensemble mean.

The members are evaluated together: each layer's weights are stacked into one
``(members, in, out)`` tensor and applied with a batched matrix product.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from battle.agents.buffer import ReplayBuffer
from battle.agents.networks import adam
from battle.errors import AT_LEAST_ONE, POSITIVE, UNIT, BattleError, check_fields
from battle.preferences.labels import LabelledPairs
from battle.preferences.losses import bradley_terry_loss, preference_correct
from battle.preferences.segments import SegmentPairs
from battle.utils.checkpoint import load_weights, save_weights


@dataclass(frozen=True)
class RewardModelConfig:
    """Reward-ensemble hyper-parameters (defaults: PEBBLE / the official BATTLE code)."""

    ensemble_size: int = 3
    """Number of independent reward networks."""
    hidden: tuple[int, ...] = (256, 256, 256)
    """Hidden widths of each network."""
    lr: float = 3e-4
    """Adam learning rate (one optimiser over all members)."""
    batch_size: int = 128
    """Labelled pairs per minibatch."""
    max_epochs: int = 200
    """Most passes over all labels per training round."""
    stop_accuracy: float = 0.97
    """Stop a round once the mean training accuracy of an epoch exceeds this."""
    predict_chunk: int = 16384
    """Rows per forward pass when predicting or relabelling (memory bound only)."""

    def __post_init__(self) -> None:
        check_fields(
            self,
            "RewardModelConfig.",
            **dict.fromkeys(
                ("ensemble_size", "batch_size", "max_epochs", "predict_chunk"), AT_LEAST_ONE
            ),
            lr=POSITIVE,
            stop_accuracy=UNIT,
        )
        if not self.hidden or min(self.hidden) < 1:
            raise BattleError(f"RewardModelConfig.hidden must be positive widths: {self.hidden}")


class EnsembleMLP(nn.Module):
    """``members`` MLPs of one shape: ``(M, B, in) -> (M, B, out)`` in one batched product.

    Hidden layers use LeakyReLU; the output is squashed by ``tanh``. Each member's layers
    start like ``nn.Linear``'s default (uniform in ±1/sqrt(fan_in)).
    """

    def __init__(
        self,
        members: int,
        in_dim: int,
        out_dim: int,
        hidden: tuple[int, ...],
        generator: torch.Generator | None = None,
    ) -> None:
        super().__init__()
        widths = [in_dim, *hidden, out_dim]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in itertools.pairwise(widths):
            bound = 1.0 / math.sqrt(fan_in)
            w = (torch.rand(members, fan_in, fan_out, generator=generator) * 2 - 1) * bound
            b = (torch.rand(members, 1, fan_out, generator=generator) * 2 - 1) * bound
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            x = torch.baddbmm(b, x, w)
            x = torch.tanh(x) if i == last else F.leaky_relu(x)
        return x


class RewardEnsemble:
    """PEBBLE's reward model; ``predict`` gives the ensemble-mean reward of ``(s, a)``."""

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        config: RewardModelConfig,
        device: torch.device,
        generator: torch.Generator | None = None,
    ) -> None:
        self.obs_dim, self.act_dim, self.config, self.device = obs_dim, act_dim, config, device
        self.net = EnsembleMLP(
            config.ensemble_size, obs_dim + act_dim, 1, config.hidden, generator
        ).to(device)
        self.opt = adam(self.net.parameters(), lr=config.lr)
        self.members = config.ensemble_size

    # --- forward ----------------------------------------------------------------------------

    def member_rewards(
        self, obs: torch.Tensor, act: torch.Tensor, per_member: bool = False
    ) -> torch.Tensor:
        """Per-member rewards ``(M, *lead)`` of inputs ``(*lead, d)``.

        With ``per_member`` the inputs are ``(M, *lead, d)`` and member ``i`` sees row ``i``.
        """
        x = torch.cat([obs, act], dim=-1)
        if per_member:
            if x.shape[0] != self.members:
                raise ValueError(f"per-member inputs need {self.members} rows, got {x.shape[0]}")
            lead = x.shape[1:-1]
            flat = x.reshape(self.members, -1, x.shape[-1])
        else:
            lead = x.shape[:-1]
            flat = x.reshape(1, -1, x.shape[-1]).expand(self.members, -1, -1)
        return self.net(flat).reshape(self.members, *lead)

    @torch.no_grad()
    def predict(self, obs: np.ndarray, act: np.ndarray) -> np.ndarray:
        """Ensemble-mean reward for numpy ``(..., obs_dim)`` and ``(..., act_dim)`` arrays."""
        obs, act = np.asarray(obs), np.asarray(act)
        if obs.shape[:-1] != act.shape[:-1] or obs.shape[-1] != self.obs_dim:
            raise BattleError(
                f"predict expects (..., {self.obs_dim}) and (..., {self.act_dim}) arrays, "
                f"got {obs.shape} and {act.shape}"
            )
        lead = obs.shape[:-1]
        flat_obs = obs.reshape(-1, self.obs_dim)
        flat_act = act.reshape(-1, self.act_dim)
        mean = np.empty(flat_obs.shape[0], dtype=np.float32)
        step = self.config.predict_chunk
        for lo in range(0, flat_obs.shape[0], step):
            o = torch.as_tensor(flat_obs[lo : lo + step], dtype=torch.float32, device=self.device)
            a = torch.as_tensor(flat_act[lo : lo + step], dtype=torch.float32, device=self.device)
            mean[lo : lo + step] = self.member_rewards(o, a).mean(0).cpu().numpy()
        return mean.reshape(lead)

    @torch.no_grad()
    def preference_probs(self, pairs: SegmentPairs) -> np.ndarray:
        """``(M, n)`` each member's ``P[σ¹ ≻ σ⁰]`` for every pair."""
        ret0 = self._returns(pairs.first.obs, pairs.first.act)
        ret1 = self._returns(pairs.second.obs, pairs.second.act)
        return torch.sigmoid(ret1 - ret0).cpu().numpy().astype(np.float64)

    def _returns(self, obs: np.ndarray, act: np.ndarray) -> torch.Tensor:
        o = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        a = torch.as_tensor(act, dtype=torch.float32, device=self.device)
        return self.member_rewards(o, a).sum(-1)

    # --- training ---------------------------------------------------------------------------

    def train(self, data: LabelledPairs, rng: np.random.Generator) -> dict[str, float]:
        """One PEBBLE training round on every label; returns loss, accuracy and epochs."""
        n = len(data.label)
        if n == 0:
            raise BattleError("cannot train the reward model without labels")
        cfg, m = self.config, self.members
        tensors = [
            torch.as_tensor(x, dtype=torch.float32, device=self.device)
            for x in (data.obs0, data.act0, data.obs1, data.act1, data.label)
        ]
        obs0, act0, obs1, act1, label = tensors
        loss_sum, accuracy, epochs = 0.0, float("nan"), 0
        while epochs < cfg.max_epochs:
            epochs += 1
            order = rng.permuted(np.tile(np.arange(n), (m, 1)), axis=1)
            correct = counted = 0.0
            loss_sum = 0.0
            for lo in range(0, n, cfg.batch_size):
                idx = torch.as_tensor(order[:, lo : lo + cfg.batch_size], device=self.device)
                ret0 = self.member_rewards(obs0[idx], act0[idx], per_member=True).sum(-1)
                ret1 = self.member_rewards(obs1[idx], act1[idx], per_member=True).sum(-1)
                y = label[idx]
                loss = bradley_terry_loss(ret0, ret1, y, reduction="none").mean(1).sum()
                self.opt.zero_grad(set_to_none=True)
                loss.backward()
                self.opt.step()
                loss_sum += loss.item() * idx.shape[1] / m
                c, k = preference_correct(ret0.detach(), ret1.detach(), y)
                correct, counted = correct + float(c), counted + float(k)
            accuracy = correct / counted if counted > 0 else float("nan")
            if accuracy > cfg.stop_accuracy:
                break
        return {"loss": loss_sum / n, "accuracy": accuracy, "epochs": float(epochs)}

    # --- use --------------------------------------------------------------------------------

    def relabel(self, buffer: ReplayBuffer) -> None:
        """Overwrite ``buffer.rew`` of every stored transition with ``predict(s, a)``."""
        n = len(buffer)
        step = self.config.predict_chunk
        for lo in range(0, n, step):
            hi = min(lo + step, n)
            buffer.rew[lo:hi] = self.predict(buffer.obs[lo:hi], buffer.act[lo:hi])

    def save(self, path: Path) -> None:
        """Write the ensemble's weights as safetensors."""
        save_weights(path, self.net)

    def load(self, path: Path) -> None:
        """Read weights written by :meth:`save` (optimiser state starts fresh)."""
        load_weights(path, self.net)
