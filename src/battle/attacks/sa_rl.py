"""SA-RL (Zhang et al. 2021): the adversary is a PPO policy whose action is the perturbation.

The PPO action ``a`` in R^obs_dim is clipped by ``hardtanh`` to [-1, 1] and applied by the
threat model (``s~ = s + eps * project(hardtanh(a))``; for L-inf exactly the authors'
``s + hardtanh(a) * eps``). At test time the attack is deterministic: ``hardtanh(mu(s))``.
As in the paper, the adversary learns from PEBBLE's r̂ instead of the negated victim reward
(``oracle``: the teacher's true target reward); the run loop is
:mod:`battle.attacks.rl_attacks`.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
from torch.nn import functional as F

from battle.agents.ppo import PPOConfig
from battle.attacks.ppo_attack import PPOAttack, read_attack_settings
from battle.attacks.rl_attacks import train_rl_attack
from battle.attacks.rl_config import RLAttackConfig
from battle.attacks.threat import ThreatModel
from battle.envs.scenarios import Scenario
from battle.preferences.teachers import Teacher
from battle.victims import Victim

METHOD = "sa-rl"


class SARLAttack(PPOAttack):
    """SA-RL's adversary: Delta = hardtanh(PPO action) (the Attack protocol)."""

    method = METHOD

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        threat: ThreatModel,
        ppo: PPOConfig,
        device: torch.device | None = None,
        seed: int = 0,
    ) -> None:
        super().__init__(obs_dim, act_dim, threat, ppo, device or torch.device("cpu"), seed)

    @staticmethod
    def action_size(obs_dim: int, act_dim: int) -> int:
        return obs_dim

    def delta_from_action(self, obs: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return F.hardtanh(action, -1.0, 1.0)


def load_sa_rl(folder: Path, device: torch.device | None = None) -> SARLAttack:
    """The SA-RL attack saved in ``folder`` (by :meth:`SARLAttack.save`)."""
    s = read_attack_settings(folder, METHOD)
    attack = SARLAttack(s["obs_dim"], s["act_dim"], s["threat"], s["ppo"], device, s["seed"])
    attack.load(folder)
    return attack


def train_sa_rl(
    scenario: Scenario,
    config: RLAttackConfig,
    out_dir: Path,
    victim: Victim | None = None,
    show_progress: bool = False,
    resume: bool = True,
    preset: str = "",
    teacher: Teacher | None = None,
) -> dict[str, Any]:
    """Train SA-RL on ``scenario`` into ``out_dir``; writes summary.json and result.json."""

    def make(obs_dim: int, act_dim: int, _: Victim, device: torch.device, seed: int) -> PPOAttack:
        return SARLAttack(obs_dim, act_dim, config.threat, config.ppo, device, seed)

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
    )
