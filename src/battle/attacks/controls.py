"""The untrained controls: attacks that learn nothing, only evaluated (Random, random-net).

A control's "training" builds its attack from the config alone (threat model, seed, network
shape), evaluates it on ``attack_eval_episodes`` fresh episodes (seeds from
``pebble.seed + EVAL_SEED_OFFSET``, as for the trained attacks) and writes the run folder
every method writes: ``config.json``, ``scenario.json``, ``meta.json`` (with the method),
``metrics.jsonl``, ``summary.json`` and the shared ``result.json``. Since the attack is a
function of ``config.json`` alone, :func:`control_loader` rebuilds it from the folder.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

import torch

from battle.attacks.adversary import untrained_adversary
from battle.attacks.base import Attack, RandomAttack, evaluate_attack
from battle.attacks.records import write_record
from battle.attacks.training import EVAL_SEED_OFFSET
from battle.envs.scenarios import Scenario, space_dims
from battle.preferences.teachers import Teacher
from battle.utils.checkpoint import config_to_dict, write_json, write_meta
from battle.utils.logging import MetricsLog
from battle.utils.runs import prepare_run_folder, run_lock
from battle.utils.seeding import resolve_device, seed_everything
from battle.victims import Victim, load_victim

if TYPE_CHECKING:
    from battle.attacks.config import BattleConfig
    from battle.attacks.rl_config import RLAttackConfig

MakeControl = Callable[[Any, int], Attack]
"""``(config, obs_dim) -> attack`` of a control (the config's threat model and seed)."""


def random_attack(config: RLAttackConfig, obs_dim: int) -> Attack:
    """Random: fresh uniform noise every step, drawn from the run's seed."""
    return RandomAttack(config.threat, obs_dim, config.pebble.seed)


def random_net(config: BattleConfig, obs_dim: int) -> Attack:
    """random-net: the mean perturbation of an untrained adversary network of the config's
    BATTLE shape, weights drawn from the run's seed (a fixed, state-dependent perturbation:
    the control that tells learning from an arbitrary consistent illusion)."""
    hidden, log_std_bounds = config.adversary_shape()
    return untrained_adversary(obs_dim, config.threat, config.pebble.seed, hidden, log_std_bounds)


def control_trainer(method: str, make: MakeControl) -> Callable[..., dict[str, Any]]:
    """The trainer (see :class:`battle.attacks.registry.Trainer`) of the control ``method``
    whose attack ``make`` builds: it evaluates that attack and writes the run folder."""

    def train(
        scenario: Scenario,
        config: Any,
        out_dir: Path,
        victim: Victim | None = None,
        teacher: Teacher | None = None,
        show_progress: bool = False,
        resume: bool = True,
        preset: str = "",
    ) -> dict[str, Any]:
        del teacher, resume  # a control asks for no labels and has nothing to resume
        with run_lock(out_dir):
            started, seed = time.time(), config.pebble.seed
            prepare_run_folder(out_dir, config_to_dict(config), scenario, True, markers=())
            write_meta(out_dir, seed, method=method)
            seed_everything(seed)
            victim = victim or load_victim(scenario.victim, resolve_device(config.pebble.device))
            env = scenario.make_env(seed)
            obs_dim = space_dims(env)[0]
            env.close()
            report = evaluate_attack(
                scenario,
                victim,
                make(config, obs_dim),
                config.attack_eval_episodes,
                seed=seed + EVAL_SEED_OFFSET,
                show_progress=show_progress,
                max_steps=config.pebble.max_episode_steps,
            )
            (out_dir / "metrics.jsonl").unlink(missing_ok=True)
            with MetricsLog(out_dir / "metrics.jsonl") as log:
                log.write(0, **{"eval/attack_success": report.attack.headline(scenario.headline)})
            summary = {"method": method, "report": report.summary()}
            write_json(out_dir / "summary.json", summary)
            eps, norm, wall = config.threat.eps, config.threat.norm, round(time.time() - started, 1)
            write_record(out_dir, method, {}, scenario, eps, norm, seed, preset, 0, 0, report, wall)
            return summary

    return train


def control_loader(
    make: MakeControl, config_type: type
) -> Callable[[Path, Path | None, Victim, torch.device], Attack]:
    """The loader (see :class:`battle.attacks.registry.Loader`) of a control: its attack
    rebuilt from the run folder's ``config.json`` (a ``config_type``)."""

    def load(run: Path, checkpoint: Path | None, victim: Victim, device: torch.device) -> Attack:
        from battle.attacks.saved import run_config

        return make(run_config(run, config_type), victim.obs_dim)

    return load
