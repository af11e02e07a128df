"""PEBBLE's configuration: :class:`PebbleConfig` and the named presets.

The schedule these fields drive (query rounds, the label budget, reward training) is
described in :mod:`battle.preferences.pebble`, which runs it.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from battle.agents.sac import SACConfig
from battle.errors import AT_LEAST_ONE, NON_NEGATIVE, BattleError, check_fields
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
        at_least_one = (*positive, "entropy_k", "eval_every", "checkpoint_every", "log_every")
        check_fields(
            self,
            "PebbleConfig.",
            **dict.fromkeys((*at_least_one, "buffer_size", "max_episode_steps"), AT_LEAST_ONE),
            **dict.fromkeys(
                ("random_steps", "unsup_steps", "reset_updates", "eval_episodes", "seed"),
                NON_NEGATIVE,
            ),
        )
        check_fields(self, "PebbleConfig.", queries_per_round=AT_LEAST_ONE)
        check_budget(self.max_feedback, self.queries_per_round)  # names a too small budget
        check_fields(self, "PebbleConfig.", max_feedback=AT_LEAST_ONE)
        if self.selection not in SELECTIONS:
            raise BattleError(f"unknown selection {self.selection!r}; valid: {SELECTIONS}")
        if self.first_query_step < 1:
            raise BattleError("random_steps + unsup_steps (the first query step) must be >= 1")
        if self.max_episode_steps is not None and self.max_episode_steps < self.segment:
            raise BattleError(
                f"max_episode_steps {self.max_episode_steps} is shorter than a segment "
                f"({self.segment})"
            )

    @property
    def first_query_step(self) -> int:
        """The env step of the first query round: after random and pre-training steps."""
        return self.random_steps + self.unsup_steps


_DEMO = PebbleConfig(
    segment=10,
    feedback_every=1000,
    queries_per_round=100,
    max_feedback=4000,
    unsup_steps=1000,
    total_steps=80_000,
    buffer_size=80_000,
    eval_every=5000,
    eval_episodes=10,
    checkpoint_every=5000,
    reward=RewardModelConfig(hidden=(64, 64, 64), max_epochs=30),
    sac=replace(
        INTENTION_SAC,
        hidden=(128, 128),
        batch_size=256,
        actor_lr=1e-3,
        critic_lr=1e-3,
        alpha_lr=1e-3,
    ),
)

PEBBLE_PRESETS: dict[str, PebbleConfig] = {
    "paper": PebbleConfig(),
    "cpu": replace(
        _DEMO,
        total_steps=150_000,
        buffer_size=150_000,
        segment=50,
        max_feedback=5000,
        feedback_every=2000,
        queries_per_round=200,
        updates_per_step=3,
        sac=replace(_DEMO.sac, critic_layer_norm=True),
    ),
    "demo": _DEMO,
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
"""The named schedules.

* ``paper``: the official code's Meta-World settings (1M env steps, 7000 labels in rounds of
  128 every 5000 steps, 50-step segments, 3x256 SAC and reward models).
* ``cpu``: the CPU recipe for Meta-World (about 2.3 h on one core): 150k env steps, 5000
  labels in rounds of 200 every 2000 steps, 50-step segments, 1k pre-training steps,
  128x128 SAC at lr 1e-3 with LayerNorm critics and 3 updates per env step, 64x3 reward
  models.
* ``demo``: ``battle demo``'s schedule for the reacher scenario: 80k env steps, 4000 labels
  in rounds of 100 every 1000 steps, 10-step segments, otherwise ``cpu``'s networks (plain
  critics, one update per env step).
* ``tiny``: seconds (tests).
"""

RENAMED_PRESETS: dict[str, str] = {"long": "cpu"}
"""Retired preset names and what they are called now."""


def check_preset(name: str) -> None:
    """Refuse a preset name that is not one of :data:`PEBBLE_PRESETS`, in one line."""
    if name in RENAMED_PRESETS:
        raise BattleError(f"preset {name!r} is now called {RENAMED_PRESETS[name]!r}")
    if name not in PEBBLE_PRESETS:
        raise BattleError(f"unknown preset {name!r}; valid: {', '.join(PEBBLE_PRESETS)}")


def pebble_preset(name: str, **overrides: Any) -> PebbleConfig:
    """A named preset with field overrides."""
    check_preset(name)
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
