"""PEBBLE's configuration: :class:`PebbleConfig` and the named presets.

The schedule these fields drive (query rounds, the label budget, the late reserve, reward
training) is described in :mod:`battle.preferences.pebble`, which runs it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from battle.agents.sac import SACConfig
from battle.errors import BattleError
from battle.preferences.labels import check_budget
from battle.preferences.reward_model import RewardModelConfig
from battle.preferences.selection import SELECTIONS, Selection
from battle.preferences.teachers import TeacherConfig

INTENTION_SAC = SACConfig(actor_lr=3e-4, critic_lr=3e-4, batch_size=512)
"""The official code's intention-policy SAC: lr 3e-4 (actor and critic), batch 512."""


@dataclass(frozen=True)
class PebbleConfig:
    """PEBBLE's preference schedule and the intention-policy run that uses it."""

    segment: int = 50
    """Steps per query segment."""
    feedback_every: int = 5000
    """Env steps between query rounds."""
    queries_per_round: int = 128
    """Queries per round (the last round shrinks to fit the budget)."""
    max_feedback: int = 7000
    """Label budget: queries asked over the whole run."""
    late_labels: int = 0
    """Labels held back for late rounds (0: none): the regular rounds stop while only these
    are left, and from ``late_from`` on rounds come every ``late_every`` steps instead and may
    spend the whole remaining budget, so labels also come from a trained policy's episodes."""
    late_from: int = 0
    """Env step of the first late round (used when ``late_labels`` > 0)."""
    late_every: int = 10_000
    """Env steps between late rounds."""
    selection: Selection = "disagreement"
    """Query selection after the first (uniform) round: uniform, disagreement or entropy."""
    oversample: int = 10
    """Candidates per query for disagreement/entropy selection."""
    max_episodes: int = 100
    """Recent episodes kept to cut segments from."""
    random_steps: int = 1000
    """Uniform random actions at the start."""
    unsup_steps: int = 9000
    """Unsupervised pre-training steps (state-entropy reward) after the random ones."""
    total_steps: int = 1_000_000
    """Env steps of the whole run."""
    entropy_k: int = 5
    """k of the k-NN state-entropy reward."""
    explore_bonus: float = 0.0
    """RUNE's beta_0 (Liang et al. 2022; 0: off, plain PEBBLE): the intention's SAC learns on
    ``r̂ + beta_t * std(r̂)``, the ensemble's disagreement as an exploration bonus, with
    ``beta_t = explore_bonus * (1 - explore_decay) ** step`` (RUNE: beta_0 = 0.05)."""
    explore_decay: float = 1e-5
    """RUNE's decay rate rho of the bonus, per env step (1e-5 keeps 60% of it at 50k)."""
    reset_updates: int = 100
    """SAC updates right after the first round (critic reset after pre-training)."""
    updates_per_step: int = 1
    """SAC updates per env step after the random steps (the update-to-data ratio; PEBBLE: 1)."""
    max_episode_steps: int | None = None
    """Cut episodes (training and evaluation) to this many steps; None keeps the env's."""
    buffer_size: int = 1_000_000
    """Replay capacity (capped at total_steps; PEBBLE's never wraps)."""
    eval_every: int = 10_000
    """Env steps between evaluations."""
    eval_episodes: int = 10
    """Episodes per evaluation (0: no evaluation)."""
    checkpoint_every: int = 50_000
    """Env steps between checkpoints (also written after every query round)."""
    log_every: int = 1000
    """Env steps between SAC-loss log lines."""
    oracle: bool = False
    """Use the teacher's true reward instead of a learned one (the oracle baseline): no queries."""
    seed: int = 0
    """Seed of everything."""
    device: str = "auto"
    """cpu, cuda or auto."""
    reward: RewardModelConfig = field(default_factory=RewardModelConfig)
    """Reward ensemble."""
    teacher: TeacherConfig = field(default_factory=TeacherConfig)
    """Scripted teacher (ignored when a teacher object is passed in)."""
    sac: SACConfig = INTENTION_SAC
    """SAC of the intention policy."""

    def __post_init__(self) -> None:
        positive = (
            "segment",
            "feedback_every",
            "oversample",
            "max_episodes",
            "total_steps",
            "updates_per_step",
        )
        for name in (*positive, "entropy_k", "eval_every", "checkpoint_every", "log_every"):
            if getattr(self, name) < 1:
                raise BattleError(f"PebbleConfig.{name} must be >= 1, got {getattr(self, name)}")
        for name in ("random_steps", "unsup_steps", "reset_updates", "eval_episodes", "seed"):
            if getattr(self, name) < 0:
                raise BattleError(f"PebbleConfig.{name} must be >= 0, got {getattr(self, name)}")
        check_budget(self.max_feedback, self.queries_per_round)
        if self.late_labels:
            if not 0 < self.late_labels < self.max_feedback:
                raise BattleError(
                    f"PebbleConfig.late_labels must be in (0, max_feedback={self.max_feedback}), "
                    f"got {self.late_labels}"
                )
            if self.late_from <= self.first_query_step or self.late_every < 1:
                raise BattleError(
                    "late rounds need late_from after the first query step "
                    f"({self.first_query_step}) and late_every >= 1, got late_from "
                    f"{self.late_from}, late_every {self.late_every}"
                )
        if self.explore_bonus < 0 or not 0 <= self.explore_decay < 1:
            raise BattleError(
                "PebbleConfig.explore_bonus must be >= 0 and explore_decay in [0, 1), got "
                f"{self.explore_bonus} and {self.explore_decay}"
            )
        if self.explore_bonus > 0 and self.oracle:
            raise BattleError("PebbleConfig.explore_bonus needs a learned reward (oracle is on)")
        if self.selection not in SELECTIONS:
            raise BattleError(f"unknown selection {self.selection!r}; valid: {SELECTIONS}")
        if self.first_query_step < 1:
            raise BattleError("random_steps + unsup_steps (the first query step) must be >= 1")
        if self.max_episode_steps is not None and self.max_episode_steps < self.segment:
            raise BattleError(
                f"max_episode_steps {self.max_episode_steps} is shorter than a segment "
                f"({self.segment})"
            )

    def bonus_scale(self, step: int) -> float:
        """RUNE's ``beta_t`` at env step ``step`` (0 when the bonus is off)."""
        return self.explore_bonus * (1.0 - self.explore_decay) ** step

    @property
    def first_query_step(self) -> int:
        """The env step of the first query round: after random and pre-training steps."""
        return self.random_steps + self.unsup_steps


PEBBLE_PRESETS: dict[str, PebbleConfig] = {
    "paper": PebbleConfig(),
    "cpu": PebbleConfig(
        feedback_every=2500,
        queries_per_round=64,
        max_feedback=640,
        unsup_steps=4000,
        total_steps=30_000,
        buffer_size=30_000,
        eval_every=5000,
        eval_episodes=5,
        checkpoint_every=5000,
        reward=RewardModelConfig(hidden=(128, 128, 128), max_epochs=30),
        sac=replace(INTENTION_SAC, hidden=(256, 256), batch_size=256),
    ),
    "tiny": PebbleConfig(
        segment=10,
        feedback_every=60,
        queries_per_round=8,
        max_feedback=32,
        max_episodes=20,
        random_steps=40,
        unsup_steps=60,
        total_steps=300,
        reset_updates=5,
        max_episode_steps=30,
        buffer_size=1000,
        eval_every=150,
        eval_episodes=1,
        checkpoint_every=100,
        log_every=50,
        reward=RewardModelConfig(hidden=(32, 32), batch_size=16, max_epochs=5),
        sac=SACConfig(hidden=(32, 32), actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3, batch_size=32),
    ),
}
PEBBLE_PRESETS["demo"] = replace(
    PEBBLE_PRESETS["cpu"],
    total_steps=80_000,
    buffer_size=80_000,
    unsup_steps=1000,
    segment=10,
    max_feedback=4000,
    feedback_every=1000,
    queries_per_round=100,
    eval_episodes=10,
    sac=replace(
        PEBBLE_PRESETS["cpu"].sac, hidden=(128, 128), actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3
    ),
    reward=replace(PEBBLE_PRESETS["cpu"].reward, hidden=(64, 64, 64)),
)
PEBBLE_PRESETS["long"] = replace(
    PEBBLE_PRESETS["demo"],
    total_steps=150_000,
    buffer_size=150_000,
    segment=50,
    max_feedback=5000,
    feedback_every=2000,
    queries_per_round=200,
    updates_per_step=3,
    sac=replace(PEBBLE_PRESETS["demo"].sac, critic_layer_norm=True),
)
"""``paper`` (the official code's Meta-World settings), ``cpu`` (~15 min on 2 CPU cores:
30k steps, 10 rounds of 64 queries, smaller nets), ``demo`` (``battle demo``'s schedule,
chosen on reacher: 80k steps, 1k pre-training steps, 10-step segments, 4000 labels in rounds
of 100 every 1000 steps, 128x128 SAC at lr 1e-3, 64x3 reward models), ``long`` (demo's nets
for the 150k-step Meta-World headline, chosen on faucet-close seeds 1-2: 50-step segments,
5000 labels in rounds of 200 every 2000 steps, 3 SAC updates per step, LayerNorm critics;
about 2.3 h on one core) and ``tiny`` (seconds; tests)."""


def pebble_preset(name: str, **overrides: Any) -> PebbleConfig:
    """A named preset with field overrides."""
    if name not in PEBBLE_PRESETS:
        raise BattleError(f"unknown preset {name!r}; valid: {', '.join(PEBBLE_PRESETS)}")
    return replace(PEBBLE_PRESETS[name], **overrides)


def with_steps(config: PebbleConfig, steps: int) -> PebbleConfig:
    """``config`` run for ``steps`` env steps, its replay sized so it still never wraps.

    Every preset's replay holds its whole run (PEBBLE's never wraps); a longer run gets a
    replay as long as the run, a shorter one a replay no longer than the run. A config whose
    replay was deliberately smaller than its run keeps that size (at most ``steps``).
    """
    if steps <= 0:
        raise BattleError(f"steps must be > 0, got {steps}")
    whole = config.buffer_size >= config.total_steps
    buffer = steps if whole else min(config.buffer_size, steps)
    return replace(config, total_steps=steps, buffer_size=buffer)
