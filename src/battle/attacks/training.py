"""How every trained attack's run ends: one driver from a run folder to ``result.json``.

BATTLE (:class:`battle.attacks.battle.BattleRun`) and the RL baselines
(:class:`battle.attacks.rl_attacks.RLAttackRun`) train differently but finish the same way,
so the comparison differs only in the method: prepare (or resume) the run folder, train,
evaluate the deterministic attack on ``attack_eval_episodes`` fresh episodes (seeds from
``pebble.seed + EVAL_SEED_OFFSET``, as for the untrained controls), then write
``summary.json`` and the shared result record.

Before anything is written, :func:`check_run` checks what a run would otherwise find wrong
only later (the env's sizes against the victim, the perturbed and loss dimensions, a
pretrained intention run, the folder's kind), so a bad setting never leaves a folder behind.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any, Protocol

from battle.attacks.base import Attack, evaluate_attack
from battle.attacks.records import write_record
from battle.attacks.saved import keep_attack
from battle.envs.scenarios import Scenario
from battle.errors import BattleError
from battle.preferences.intention import RESUMABLE_CHANGES
from battle.preferences.pebble_config import PEBBLE_PRESETS, RENAMED_PRESETS
from battle.utils.artefacts import claim_folder
from battle.utils.checkpoint import config_to_dict, read_json, write_json, write_meta
from battle.utils.logging import say
from battle.utils.overrides import config_overrides, format_overrides
from battle.utils.runs import RunClock, finished_unchanged, prepare_run_folder, run_lock
from battle.victims import Victim, check_fits, load_victim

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


def check_run(
    scenario: Scenario,
    config: BattleConfig | RLAttackConfig,
    out_dir: Path,
    victim: Victim | None = None,
    force: bool = False,
) -> None:
    """Refuse (one line) a run that would fail after its folder is written, writing nothing:
    ``out_dir`` holding another kind of artefact, a victim that does not fit the scenario's
    env, perturbed dimensions (``threat.dims``) outside its observation, ``loss_dims`` or
    ``intention_pinned`` outside its actions (or pinning them all), a pretrained intention run
    that does not fit, a given (expert) intention on a scenario without a scripted target.
    It builds the env once (for its sizes) and loads the victim."""
    from battle.attacks.config import BattleConfig, check_loss_dims
    from battle.envs.scenarios import space_dims
    from battle.victims.memory import MemoryVictim

    claim_folder(out_dir, "run", force)
    env = scenario.make_env(config.pebble.seed)
    try:
        obs_dim, act_dim = space_dims(env)
    finally:
        env.close()
    if victim is None:
        victim = load_victim(scenario.victim, "cpu")
    check_fits(victim, obs_dim, act_dim, f"the {scenario.task} env")
    config.threat.mask(obs_dim)  # the perturbed dims lie in the observation
    if isinstance(config, BattleConfig):
        check_loss_dims(config.loss_dims, act_dim)
        check_loss_dims(config.intention_pinned, act_dim, name="intention_pinned")
        if len(set(config.intention_pinned)) >= act_dim:
            raise BattleError("intention_pinned leaves the intention no action dimension")
        if config.intention_pinned and isinstance(victim, MemoryVictim):
            raise BattleError("intention_pinned is not supported for victims with memory")
        if config.intention == "pretrained":
            from battle.attacks.intentions import check_pretrained

            check_pretrained(scenario, config.intention_run, config.pebble.sac.hidden)
        if config.intention == "expert":
            from battle.attacks.intentions import scripted_intention

            scripted_intention(scenario)  # a scenario without a scripted target is refused


class AttackRun(Protocol):
    """A resumable training run of one attack, as :func:`train_and_record` drives it."""

    victim: Victim
    clock: RunClock
    state: dict[str, Any]
    """The run's state; ``step``: the env step it goes on from (its checkpoint's, or 0)."""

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
    victim: Victim | None = None,
    force: bool = False,
) -> dict[str, Any]:
    """Train the run ``start()`` builds in ``out_dir``, evaluate it, write its records.

    :func:`check_run` (with ``victim``, None: the scenario's) runs first, before anything is
    written; ``force`` starts over, deleting the run the folder holds. A finished run of the
    same config and scenario is left as it is (its ``summary.json`` is returned); a changed
    resumable field (e.g. more steps) resumes it. The folder is locked for
    the whole call (:func:`battle.utils.runs.run_lock`).
    """
    check_run(scenario, config, out_dir, victim, force)
    with run_lock(out_dir):
        if resume and not force and finished_unchanged(out_dir, config_to_dict(config), scenario):
            say(
                f"battle: {out_dir} is finished with this config; its records stand "
                "(battle eval re-scores it; --force starts over)"
            )
            keep_attack(out_dir)
            return dict(read_json(out_dir / "summary.json"))
        resumable = {f"pebble.{k}" for k in RESUMABLE_CHANGES} | {"attack_eval_episodes"}
        resumed = prepare_run_folder(
            out_dir, config_to_dict(config), scenario, resume, resumable, force=force
        )
        if not resumed:
            write_meta(out_dir, config.pebble.seed, method=method)
        run = start()
        resumed_from = int(run.state["step"]) if resumed else None
        if resumed_from is not None:
            say(f"battle: resuming from step {resumed_from} ({out_dir})")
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
        keep_attack(out_dir)  # re-scored without the git-ignored checkpoint
        wall = round(run.clock.elapsed(), 1)  # summed over invocations
        summary = {
            "method": method,
            "scenario": scenario.name,
            "task": scenario.task,
            "steps": config.pebble.total_steps,
            "labels": labels,
            "resumed_from_step": resumed_from,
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


__all__ = ["EVAL_SEED_OFFSET", "AttackRun", "check_run", "recipe", "train_and_record"]
