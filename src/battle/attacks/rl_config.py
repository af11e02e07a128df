"""Configuration of the RL-trained baselines (SA-RL, PA-AD) and their named presets."""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any, Literal

from battle.agents.ppo import PPOConfig
from battle.attacks.threat import ThreatModel
from battle.errors import AT_LEAST_ONE, POSITIVE, BattleError, check_fields
from battle.preferences.pebble_config import PEBBLE_PRESETS, PebbleConfig, check_preset

ActorMethod = Literal["fgsm", "pgd"]


@dataclass(frozen=True)
class PAADActorConfig:
    """PA-AD's optimisation "actor" (ignored by SA-RL)."""

    method: ActorMethod = "fgsm"
    """fgsm (the authors' MuJoCo code: one signed step from a random start) or pgd."""
    random_start: bool = True
    """Start from noise ~ U(-eps/10, eps/10) (the authors' ``eps / attack_steps``)."""
    pgd_steps: int = 10
    """Steps of the pgd actor."""
    pgd_step_size: float = 0.25
    """Step of the pgd actor as a fraction of eps (each step is projected into the ball)."""

    def __post_init__(self) -> None:
        if self.method not in ("fgsm", "pgd"):
            raise BattleError(f"unknown PA-AD actor {self.method!r}; valid: fgsm, pgd")
        check_fields(self, "PA-AD actor ", pgd_steps=AT_LEAST_ONE, pgd_step_size=POSITIVE)


@dataclass(frozen=True)
class RLAttackConfig:
    """An RL-trained baseline: PEBBLE schedule, threat model, PPO adversary, reward source."""

    pebble: PebbleConfig = field(default_factory=lambda: PEBBLE_PRESETS["paper"])
    """Preference schedule, label budget, total steps, episode length, evaluation, seed.

    Its ``sac``, ``unsup_steps`` entropy pre-training, ``random_steps`` actions and ``oracle``
    are not used (the first query still comes at ``random_steps + unsup_steps``).
    """
    threat: ThreatModel = field(default_factory=ThreatModel)
    """Budget eps, norm and perturbed dimensions."""
    ppo: PPOConfig = field(default_factory=PPOConfig)
    """The adversary's PPO (defaults: the paper's Table 4)."""
    oracle: bool = False
    """Reward = the teacher's true target reward instead of r̂; no queries are asked."""
    attack_eval_episodes: int = 10
    """Episodes of each attack evaluation (the victim under the deterministic adversary)."""
    actor: PAADActorConfig = field(default_factory=PAADActorConfig)
    """PA-AD's actor (FGSM or PGD); ignored by SA-RL."""

    def __post_init__(self) -> None:
        check_fields(self, attack_eval_episodes=AT_LEAST_ONE)


def rl_attack_preset(name: str, **overrides: Any) -> RLAttackConfig:
    """A named preset of the RL baselines with field overrides.

    ``paper``: the PEBBLE paper preset (1M steps) and Table 4's PPO (3x256, lr 5e-5,
    rollouts of 2048). ``cpu`` and ``demo``: BATTLE's schedule and label budget of the same
    name (PEBBLE ``cpu``: 150k steps, 5000 labels; ``demo``: 80k steps, 4000 labels) with a
    128x128 PPO at lr 3e-4 on rollouts of 1000 steps, so ``battle compare`` differs from
    BATTLE only in the method. ``tiny``: seconds (tests): 300 steps, 16x16 nets, rollouts
    of 60.
    """
    check_preset(name)
    if name == "tiny":
        base = RLAttackConfig(
            pebble=PEBBLE_PRESETS["tiny"],
            ppo=PPOConfig(hidden=(16, 16), lr=1e-3, rollout_steps=60, minibatch=20, epochs=2),
            attack_eval_episodes=1,
            actor=PAADActorConfig(pgd_steps=3),
        )
    elif name in ("demo", "cpu"):
        base = RLAttackConfig(
            pebble=PEBBLE_PRESETS[name],
            ppo=PPOConfig(hidden=(128, 128), lr=3e-4, rollout_steps=1000),
            attack_eval_episodes=10,
        )
    else:
        base = RLAttackConfig()
    return replace(base, **overrides)
