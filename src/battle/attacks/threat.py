"""The threat model shared by every attack: ``s~ = s + eps * Delta`` with Delta in a unit ball.

The adversary outputs ``Delta``; :func:`project` maps it into the unit ball of the chosen norm
(L-inf by default, so ``||s~ - s||_inf <= eps``), a mask restricts which observation
dimensions may change, and :func:`check_budget` verifies any attack's output. The true state
in the env is never changed: only what the victim sees.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

import torch

from battle.errors import BattleError, Range, check_range
from battle.utils.parsing import parse_int_list

Norm = Literal["linf", "l2", "l1"]

EPS_RANGE = Range(0.0, 10.0, low_open=True)
"""Budgets an attack may have: > 0 and at most 10 (raw observations; Meta-World's lie in
about [-1, 1], so 10 already frees every observation)."""


def project_l1_ball(x: torch.Tensor, radius: float = 1.0) -> torch.Tensor:
    """Euclidean projection of each row of ``x`` onto the L1 ball of ``radius``.

    The sort-based algorithm of Duchi et al. (2008): rows already inside are unchanged; the
    others are soft-thresholded by the ``theta`` that puts them on the sphere.
    """
    flat = x.reshape(-1, x.shape[-1])
    absx = flat.abs()
    inside = absx.sum(-1) <= radius
    u, _ = torch.sort(absx, dim=-1, descending=True)
    css = u.cumsum(-1)
    k = torch.arange(1, flat.shape[-1] + 1, device=x.device, dtype=x.dtype)
    cond = u - (css - radius) / k > 0
    rho = cond.to(x.dtype).cumsum(-1).argmax(-1, keepdim=True)  # last index where cond holds
    theta = (css.gather(-1, rho) - radius) / (rho.to(x.dtype) + 1)
    projected = torch.sign(flat) * (absx - theta).clamp_min(0.0)
    out = torch.where(inside.unsqueeze(-1), flat, projected)
    return out.reshape(x.shape)


def project(delta: torch.Tensor, norm: Norm = "linf") -> torch.Tensor:
    """Map ``delta`` into the unit ball of ``norm`` (last dimension).

    L-inf clips each entry to [-1, 1]; L2 rescales rows longer than 1; L1 is the exact
    Euclidean projection onto the L1 ball.
    """
    if norm == "linf":
        return delta.clamp(-1.0, 1.0)
    if norm == "l2":
        length = delta.norm(dim=-1, keepdim=True)
        return delta / length.clamp_min(1.0)
    if norm == "l1":
        return project_l1_ball(delta, 1.0)
    raise BattleError(f"unknown norm {norm!r}; valid: linf, l2, l1")


@dataclass(frozen=True)
class ThreatModel:
    """How far, in which norm and in which dimensions an attack may move the observation."""

    eps: float = 0.1
    """Budget: radius of the ball on raw observations (the paper: 0.1)."""
    norm: Norm = "linf"
    """Norm of the ball: linf (the paper), l2 or l1."""
    dims: tuple[int, ...] = ()
    """Observation dimensions that may be perturbed; empty means all."""

    def __post_init__(self) -> None:
        check_range("eps", self.eps, EPS_RANGE)
        if self.norm not in ("linf", "l2", "l1"):
            raise BattleError(f"unknown norm {self.norm!r}; valid: linf, l2, l1")

    def mask(self, obs_dim: int, device: torch.device | None = None) -> torch.Tensor:
        """1 for the dimensions that may change, 0 elsewhere."""
        if not self.dims:
            return torch.ones(obs_dim, device=device)
        bad = [d for d in self.dims if not 0 <= d < obs_dim]
        if bad:
            raise BattleError(f"perturbed dims {bad} are outside the observation (size {obs_dim})")
        m = torch.zeros(obs_dim, device=device)
        m[list(self.dims)] = 1.0
        return m

    def apply(self, obs: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
        """The observation the victim sees: ``obs + eps * mask * project(mask * delta)``."""
        m = self.mask(obs.shape[-1], obs.device).to(obs.dtype)
        return obs + self.eps * project(delta * m, self.norm) * m


def check_budget(
    obs: torch.Tensor, perturbed: torch.Tensor, threat: ThreatModel, tol: float = 1e-5
) -> None:
    """Raise if ``perturbed`` leaves the threat model's ball around ``obs`` or a frozen dim."""
    diff = (perturbed - obs).reshape(-1, obs.shape[-1])
    order = {"linf": float("inf"), "l2": 2.0, "l1": 1.0}[threat.norm]
    size = torch.linalg.vector_norm(diff, ord=order, dim=-1).max().item() if diff.numel() else 0.0
    if size > threat.eps * (1 + tol) + tol:
        raise BattleError(f"perturbation of {threat.norm} size {size:.6g} exceeds eps={threat.eps}")
    frozen = 1.0 - threat.mask(obs.shape[-1], obs.device)
    if (diff.abs() * frozen).max().item() > tol if diff.numel() else False:
        raise BattleError("perturbation changed an observation dimension outside --dims")


def parse_dims(spec: str | Sequence[int]) -> tuple[int, ...]:
    """``"0-3,36"`` or a sequence of ints into a sorted tuple of dimensions."""
    if not isinstance(spec, str):
        return tuple(sorted({int(d) for d in spec}))
    return parse_int_list(spec)
