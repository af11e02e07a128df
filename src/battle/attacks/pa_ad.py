"""PA-AD (Sun et al. 2022): an RL "director" picks a direction, an optimiser "actor" follows it.

The director is a PPO policy over the clean state whose action ``d`` in R^act_dim is a
direction in the victim's *action* space (not normalised; only its cosine matters). The actor
finds the observation within the budget that moves the victim's action along ``d``:
with ``Delta_a(u) = victim(s + eps * u) - victim(s)`` and
``loss(u) = -(cos(Delta_a, d) + ||Delta_a||_2)``,

- ``fgsm`` (default, the authors' MuJoCo actor): start at ``u0 ~ U(-1/10, 1/10)`` (noise of
  eps/10) and take one steepest-*descent* step of the full budget, ``s~ = s - eps *
  sign(grad loss)`` for L-inf. The authors' MuJoCo code steps *up* the loss (moving the action
  against ``d``); their Atari code and the paper descend, as here.
- ``pgd``: ``pgd_steps`` steepest-descent steps of ``pgd_step_size * eps``, each projected into
  the ball.

For the L2 and L1 threat models the signed step becomes the normalised gradient and the
largest-gradient coordinate respectively (the steepest-descent steps of those norms). The
Attack protocol's ``delta`` is ``(s~ - s) / eps``, so the threat model reproduces ``s~``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch.nn import functional as F

from battle.agents.ppo import PPOConfig
from battle.attacks.ppo_attack import PPOAttack, read_attack_settings
from battle.attacks.rl_attacks import train_rl_attack
from battle.attacks.rl_config import PAADActorConfig, RLAttackConfig
from battle.attacks.threat import Norm, ThreatModel, project
from battle.envs.scenarios import Scenario
from battle.preferences.teachers import Teacher
from battle.utils.checkpoint import config_from_dict
from battle.victims import Victim

METHOD = "pa-ad"


def steepest_step(grad: torch.Tensor, norm: Norm) -> torch.Tensor:
    """The unit-ball step of ``norm`` that most increases a linear function with ``grad``."""
    if norm == "linf":
        return torch.sign(grad)
    if norm == "l2":
        return grad / grad.norm(dim=-1, keepdim=True).clamp_min(1e-12)
    idx = grad.abs().argmax(dim=-1, keepdim=True)
    one_hot = torch.zeros_like(grad).scatter_(-1, idx, 1.0)
    return one_hot * torch.sign(grad)


def direction_loss(delta_action: torch.Tensor, direction: torch.Tensor) -> torch.Tensor:
    """PA-AD's actor loss per row: ``-(cos(Delta_a, d) + ||Delta_a||_2)``."""
    cos = F.cosine_similarity(delta_action, direction.expand_as(delta_action), dim=-1, eps=1e-8)
    length = delta_action.pow(2).sum(-1).add(1e-12).sqrt()
    return -(cos + length)


def actor_delta(
    victim: Victim | torch.nn.Module,
    obs: torch.Tensor,
    direction: torch.Tensor,
    threat: ThreatModel,
    config: PAADActorConfig,
    generator: torch.Generator | None = None,
) -> torch.Tensor:
    """The actor's Delta (unit-ball units) at ``obs`` for ``direction``; batched on rows.

    ``threat.apply(obs, result)`` is the actor's perturbed observation ``s~``.
    """
    obs, direction = obs.detach(), direction.detach().to(obs.dtype)
    mask = threat.mask(obs.shape[-1], obs.device).to(obs.dtype)
    if threat.eps == 0:
        return torch.zeros_like(obs)
    with torch.enable_grad():
        with torch.no_grad():
            base = victim(obs)

        def descent(u: torch.Tensor) -> torch.Tensor:
            u = u.detach().requires_grad_(True)
            moved = victim(obs + threat.eps * u * mask) - base
            (grad,) = torch.autograd.grad(direction_loss(moved, direction).sum(), u)
            return steepest_step(-grad * mask, threat.norm) * mask

        u = torch.zeros_like(obs)
        if config.random_start:
            noise = torch.rand(obs.shape, generator=generator, device=obs.device, dtype=obs.dtype)
            u = (2.0 * noise - 1.0) * 0.1 * mask
        if config.method == "fgsm":
            return descent(u).detach()
        for _ in range(config.pgd_steps):
            u = project(u + config.pgd_step_size * descent(u), threat.norm) * mask
        return u.detach()


class PAADAttack(PPOAttack):
    """PA-AD's director (PPO over directions) plus its actor (the Attack protocol)."""

    method = METHOD

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        threat: ThreatModel,
        ppo: PPOConfig,
        victim: Victim | torch.nn.Module,
        actor: PAADActorConfig | None = None,
        device: torch.device | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(obs_dim, act_dim, threat, ppo, device or torch.device("cpu"), seed)
        self.victim, self.actor = victim, actor or PAADActorConfig()

    @staticmethod
    def action_size(obs_dim: int, act_dim: int) -> int:
        return act_dim

    def delta_from_action(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return actor_delta(self.victim, obs, action, self.threat, self.actor, self.generator)

    def settings(self) -> dict[str, Any]:
        from dataclasses import asdict

        return {**super().settings(), "actor": asdict(self.actor)}


def load_pa_ad(
    folder: Path, victim: Victim | torch.nn.Module, device: torch.device | None = None
) -> PAADAttack:
    """The PA-AD attack saved in ``folder``, acting against ``victim``."""
    s = read_attack_settings(folder, METHOD)
    actor = config_from_dict(PAADActorConfig, s["actor"], "attack.json actor")
    attack = PAADAttack(
        s["obs_dim"], s["act_dim"], s["threat"], s["ppo"], victim, actor, device, s["seed"]
    )
    attack.load(folder)
    return attack


def train_pa_ad(
    scenario: Scenario,
    config: RLAttackConfig,
    out_dir: Path,
    victim: Victim | None = None,
    show_progress: bool = False,
    resume: bool = True,
    preset: str = "",
    teacher: Teacher | None = None,
) -> dict[str, Any]:
    """Train PA-AD on ``scenario`` into ``out_dir``; writes summary.json and result.json."""

    def make(obs_dim: int, act_dim: int, v: Victim, device: torch.device, seed: int) -> PPOAttack:
        return PAADAttack(
            obs_dim, act_dim, config.threat, config.ppo, v, config.actor, device, seed
        )

    return train_rl_attack(
        scenario,
        config,
        out_dir,
        make,
        METHOD,
        victim=victim,
        teacher=teacher,
        show_progress=show_progress,
        resume=resume,
        preset=preset,
        switches={"actor": config.actor.method},
    )
