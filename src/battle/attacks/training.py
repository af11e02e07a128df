"""How every trained attack's run ends: one driver from a run folder to ``result.json``.

BATTLE (:class:`battle.attacks.battle.BattleRun`) and the RL baselines
(:class:`battle.attacks.rl_attacks.RLAttackRun`) train differently but finish the same way,
so the comparison differs only in the method: prepare (or resume) the run folder, train,
evaluate the deterministic attack on ``attack_eval_episodes`` fresh episodes (seeds from
``pebble.seed + EVAL_SEED_OFFSET``, as for the untrained controls), then write
``summary.json`` and the shared result record.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from battle.attacks.base import Attack, evaluate_attack
from battle.attacks.records import write_record
from battle.envs.scenarios import Scenario
from battle.preferences.intention import RESUMABLE_CHANGES
from battle.preferences.pebble_config import PEBBLE_PRESETS, RENAMED_PRESETS
from battle.utils.checkpoint import config_to_dict, write_json, write_meta
from battle.utils.overrides import config_overrides, format_overrides
from battle.utils.runs import RunClock, prepare_run_folder, run_lock
from battle.victims import Victim

if TYPE_CHECKING:
    from battle.attacks.config import BattleConfig
    from battle.attacks.rl_config import RLAttackConfig

EVAL_SEED_OFFSET = 20_000
"""The final evaluation's episodes are seeded from ``pebble.seed + EVAL_SEED_OFFSET``."""


def recipe(config: BattleConfig | RLAttackConfig, preset: str) -> dict[str, Any]:
    """The recipe of a run's ``config``: ``preset`` and ``overrides`` (``{path: value}``, also
    as ``override`` text) such that the method's preset of that name with those overrides is
    ``config`` exactly, whatever the preset holds today.

    A retired preset name is taken as it is called now; none or an unknown one as ``paper``.
    """
    from battle.attacks.config import BattleConfig, battle_preset
    from battle.attacks.rl_config import rl_attack_preset

    name = RENAMED_PRESETS.get(preset, preset)
    name = name if name in PEBBLE_PRESETS else "paper"
    base = battle_preset(name) if isinstance(config, BattleConfig) else rl_attack_preset(name)
    overrides = config_overrides(config, base)
    return {"preset": name, "overrides": overrides, "override": format_overrides(overrides)}


class AttackRun(Protocol):
    """A resumable training run of one attack, as :func:`train_and_record` drives it."""

    victim: Victim
    clock: RunClock

    def run(self, show_progress: bool) -> dict[str, Any]:
        """Train to the end (from a checkpoint if one exists); the last training evaluation."""
        ...

    def trained_attack(self) -> Attack:
        """The attack to evaluate (deterministic)."""
        ...

    def labels_used(self) -> int:
        """Preference labels asked so far."""
        ...

    def summary_extras(self) -> dict[str, Any]:
        """Method-specific fields of ``summary.json`` (e.g. PPO updates)."""
        ...

    def close(self) -> None:
        """Close envs and label stores."""
        ...


def train_and_record(
    scenario: Scenario,
    config: BattleConfig | RLAttackConfig,
    out_dir: Path,
    method: str,
    switches: dict[str, Any],
    start: Callable[[], AttackRun],
    show_progress: bool = False,
    resume: bool = True,
    preset: str = "",
) -> dict[str, Any]:
    """Train the run ``start()`` builds in ``out_dir``, evaluate it, write its records.

    The folder is locked for the whole call (:func:`battle.utils.runs.run_lock`).
    """
    with run_lock(out_dir):
        resumable = {f"pebble.{k}" for k in RESUMABLE_CHANGES} | {"attack_eval_episodes"}
        resumed = prepare_run_folder(out_dir, config_to_dict(config), scenario, resume, resumable)
        if not resumed:
            write_meta(out_dir, config.pebble.seed, method=method)
        run = start()
        try:
            final = run.run(show_progress)
            report = evaluate_attack(
                scenario,
                run.victim,
                run.trained_attack(),
                config.attack_eval_episodes,
                seed=config.pebble.seed + EVAL_SEED_OFFSET,
                max_steps=config.pebble.max_episode_steps,
            )
            labels = run.labels_used()
            extras = run.summary_extras()
        finally:
            run.close()
        wall = round(run.clock.elapsed(), 1)  # summed over invocations
        summary = {
            "method": method,
            "scenario": scenario.name,
            "task": scenario.task,
            "steps": config.pebble.total_steps,
            "labels": labels,
            **extras,
            "final": final,
            "report": report.summary(),
            "wall_clock_s": wall,
        }
        write_json(out_dir / "summary.json", summary)
        write_record(
            out_dir,
            method,
            switches,
            scenario,
            config.threat.eps,
            config.threat.norm,
            config.pebble.seed,
            preset,
            config.pebble.total_steps,
            labels,
            report,
            wall,
            recipe=recipe(config, preset),
        )
        return summary


__all__ = ["EVAL_SEED_OFFSET", "AttackRun", "recipe", "train_and_record"]
