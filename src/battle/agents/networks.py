"""Networks shared by every agent: MLPs, the tanh-Gaussian actor, twin Q critics."""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import torch
import torch.nn.functional as F
from torch import nn


def mlp(
    in_dim: int,
    out_dim: int,
    hidden: Sequence[int],
    activation: type[nn.Module] = nn.ReLU,
    layer_norm: bool = False,
) -> nn.Sequential:
    """``Linear [-> LayerNorm] -> act`` for each hidden width, then a final ``Linear``."""
    layers: list[nn.Module] = []
    last = in_dim
    for width in hidden:
        layers.append(nn.Linear(last, width))
        if layer_norm:
            layers.append(nn.LayerNorm(width))
        layers.append(activation())
        last = width
    layers.append(nn.Linear(last, out_dim))
    return nn.Sequential(*layers)


def adam(
    params: Iterable[torch.Tensor] | Iterable[nn.Parameter],
    lr: float,
    betas: tuple[float, float] = (0.9, 0.999),
) -> torch.optim.Adam:
    """Adam with PyTorch's fused kernel: every parameter tensor in one pass.

    The same update as the default Adam to float rounding (and deterministic), but it
    dispatches one operation per step instead of a dozen per tensor, which is most of the
    cost for the small networks of this package on a CPU (one demo-preset SAC update, 128x2
    networks, batch 256: about 20% faster, measured by benchmarks/battle/sac_update_ms.py).
    """
    return torch.optim.Adam(params, lr=lr, betas=betas, fused=True)


def tanh_log_det_jacobian(pre_tanh: torch.Tensor) -> torch.Tensor:
    """``log(1 - tanh(u)^2)`` per element, computed stably as ``2(log 2 - u - softplus(-2u))``."""
    return 2.0 * (math.log(2.0) - pre_tanh - F.softplus(-2.0 * pre_tanh))


def gaussian_log_prob(x: torch.Tensor, loc: torch.Tensor, log_std: torch.Tensor) -> torch.Tensor:
    """Log density of a diagonal Gaussian, summed over the last dimension."""
    z = (x - loc) * torch.exp(-log_std)
    return (-0.5 * z.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)


@torch.no_grad()
def polyak_(target: nn.Module, source: nn.Module, tau: float) -> None:
    """``target <- (1 - tau) * target + tau * source``, every parameter in place.

    One ``_foreach_lerp_`` over all tensors: bit-identical to a ``lerp_`` per tensor, in one
    dispatch instead of one per tensor (about half the time for a 128x128 twin critic).
    """
    sources: list[torch.Tensor] = list(source.parameters())
    targets: list[torch.Tensor] = list(target.parameters())
    if len(sources) != len(targets):
        raise ValueError(f"polyak_: {len(targets)} target tensors for {len(sources)} sources")
    torch._foreach_lerp_(targets, sources, tau)


class TanhGaussianActor(nn.Module):
    """SAC's policy: ``a = tanh(u)``, ``u ~ N(loc(s), exp(log_std(s)))``.

    ``log_std`` is squashed smoothly into ``log_std_bounds`` (``log_std_mode="squash"``, as
    PEBBLE's actor does) or clipped into them (``"clip"``, as Stable-Baselines3's SAC does).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (256, 256, 256),
        log_std_bounds: tuple[float, float] = (-5.0, 2.0),
        log_std_mode: str = "squash",
    ) -> None:
        super().__init__()
        if not hidden:
            raise ValueError("the actor needs at least one hidden layer")
        if log_std_mode not in ("squash", "clip"):
            raise ValueError(f"log_std_mode must be 'squash' or 'clip', got {log_std_mode!r}")
        self.log_std_mode = log_std_mode
        self.obs_dim, self.act_dim = obs_dim, act_dim
        self.log_std_bounds = (float(log_std_bounds[0]), float(log_std_bounds[1]))
        self.trunk = mlp(obs_dim, hidden[-1], hidden[:-1])
        self.trunk.append(nn.ReLU())
        self.mean = nn.Linear(hidden[-1], act_dim)
        self.log_std = nn.Linear(hidden[-1], act_dim)

    def forward(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Pre-tanh Gaussian parameters ``(loc, log_std)``."""
        h = self.trunk(obs)
        low, high = self.log_std_bounds
        raw = self.log_std(h)
        if self.log_std_mode == "clip":
            return self.mean(h), raw.clamp(low, high)
        return self.mean(h), low + 0.5 * (high - low) * (torch.tanh(raw) + 1.0)

    def deterministic(self, obs: torch.Tensor) -> torch.Tensor:
        """The mean action ``tanh(loc(s))``."""
        loc, _ = self(obs)
        return torch.tanh(loc)

    def sample(
        self, obs: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """A reparameterised action and its log-probability (tanh correction included)."""
        loc, log_std = self(obs)
        noise = torch.randn(loc.shape, generator=generator, device=loc.device, dtype=loc.dtype)
        pre = loc + noise * log_std.exp()
        log_prob = gaussian_log_prob(pre, loc, log_std) - tanh_log_det_jacobian(pre).sum(-1)
        return torch.tanh(pre), log_prob


class TwinQ(nn.Module):
    """Two independent Q networks on ``(s, a)``; SAC uses their minimum.

    ``layer_norm`` normalises every hidden layer before its activation (the critic of RLPD,
    Ball et al. 2023, and BRO, Nauman et al. 2024: it bounds the Q features, which keeps the
    critic from diverging at high update-to-data ratios).
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden: Sequence[int] = (256, 256, 256),
        layer_norm: bool = False,
    ) -> None:
        super().__init__()
        self.q1 = mlp(obs_dim + act_dim, 1, hidden, layer_norm=layer_norm)
        self.q2 = mlp(obs_dim + act_dim, 1, hidden, layer_norm=layer_norm)

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        x = torch.cat([obs, act], dim=-1)
        return self.q1(x).squeeze(-1), self.q2(x).squeeze(-1)
