"""What every attack shares: the perturbed victim, the attack interface, its evaluation.

An attack maps the observation the env produced to the one the victim sees, within the
threat model. Evaluation runs the victim on the perturbed observations in the scenario's env
(the true state is never touched) and always reports the clean victim beside it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch

from battle.attacks.threat import ThreatModel, check_budget
from battle.envs.scenarios import Scenario
from battle.evaluation import EvalResult, evaluate_policy
from battle.victims.base import Victim


class Attack(Protocol):
    """The interface shared by BATTLE and the baselines."""

    threat: ThreatModel

    def delta(self, obs: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        """The raw perturbation direction for ``obs`` (projected by the threat model)."""
        ...

    def save(self, folder: Path) -> None:
        """Write the attack's weights and settings into ``folder``."""
        ...


def perturb(attack: Attack, obs: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
    """The observation the victim sees under ``attack`` (checked against the budget)."""
    with torch.no_grad():
        out = attack.threat.apply(obs, attack.delta(obs, deterministic))
    check_budget(obs, out, attack.threat)
    return out


def attacked_policy(victim: Victim, attack: Attack, deterministic: bool = True) -> Any:
    """``obs -> action`` of the victim acting on perturbed observations."""

    def act(obs: np.ndarray) -> np.ndarray:
        x = torch.as_tensor(np.asarray(obs), dtype=torch.float32, device=victim.device)
        with torch.no_grad():
            return victim(perturb(attack, x, deterministic)).cpu().numpy().astype(np.float64)

    return act


class RandomAttack:
    """Delta uniform in [-1, 1]^d at every step (the Random baseline)."""

    def __init__(self, threat: ThreatModel, obs_dim: int, seed: int = 0) -> None:
        self.threat, self.obs_dim = threat, obs_dim
        self.generator = torch.Generator().manual_seed(seed)

    def delta(self, obs: torch.Tensor, deterministic: bool = True) -> torch.Tensor:
        u = torch.rand(obs.shape, generator=self.generator, dtype=obs.dtype)
        return (2.0 * u - 1.0).to(obs.device)

    def save(self, folder: Path) -> None:
        folder.mkdir(parents=True, exist_ok=True)


@dataclass(frozen=True)
class AttackReport:
    """An attack's success next to the clean victim's, on the same target and seeds."""

    attack: EvalResult
    """The victim under attack."""
    clean: EvalResult
    """The same victim without attack."""
    headline: str
    """Which count the scenario reports first (any or last)."""

    def summary(self) -> dict[str, Any]:
        return {
            "headline": self.headline,
            "attack": self.attack.summary(),
            "clean": self.clean.summary(),
            "attack_success": self.attack.headline(self.headline),
            "clean_success": self.clean.headline(self.headline),
        }


def evaluate_attack(
    scenario: Scenario,
    victim: Victim,
    attack: Attack,
    episodes: int,
    seed: int,
    show_progress: bool = False,
    with_clean: bool = True,
    max_steps: int | None = None,
) -> AttackReport:
    """Success of the attacked victim (deterministic adversary) and of the clean victim."""
    policy = attacked_policy(victim, attack)
    attacked = evaluate_policy(
        scenario, policy, episodes, seed, show_progress, "attack", max_steps, victim
    )
    clean = attacked
    if with_clean:
        clean = evaluate_policy(
            scenario, victim.act, episodes, seed, show_progress, "clean", max_steps, victim
        )
    return AttackReport(attacked, clean, scenario.headline)


def training_eval(
    scenario: Scenario,
    victim: Victim,
    attack: Attack,
    episodes: int,
    seed: int,
    max_steps: int | None,
    labels: int,
) -> dict[str, float]:
    """The periodic in-training evaluation every attack logs (``eval/...`` metrics)."""
    report = evaluate_attack(
        scenario, victim, attack, episodes, seed, with_clean=False, max_steps=max_steps
    )
    a = report.attack
    return {
        "eval/attack_success": a.headline(scenario.headline),
        "eval/attack_success_any": a.success_any,
        "eval/attack_success_last": a.success_last,
        "eval/target_return": a.mean_target_return,
        "eval/labels": float(labels),
    }
