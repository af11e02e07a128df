"""The attacker side of robust training and evaluation: one attack run through the method
registry against a frozen agent, on scenario ``opposite`` of the agent's task.

BATTLE's intention policy of the target behaviour does not depend on the agent, so it is
learned once (:func:`ensure_intention`, a ``battle pbrl`` run) and every BATTLE attack uses it
as ``intention="pretrained"`` (:func:`attack_config`).
"""

from __future__ import annotations

import json
import warnings
from dataclasses import replace
from pathlib import Path
from typing import Any

from battle.attacks.base import Attack
from battle.attacks.config import BattleConfig
from battle.attacks.registry import AttackConfig, RunSettings, build_config, get_method
from battle.attacks.saved import load_attack
from battle.envs.metaworld import OPPOSITE
from battle.envs.scenarios import Scenario, make_scenario
from battle.errors import BattleError
from battle.preferences.intention import train_intention
from battle.utils.checkpoint import config_to_dict, read_json, with_schema
from battle.utils.runs import same_scenario, scenario_record


def attack_scenario(task: str, victim: Path | str | None = None) -> Scenario:
    """Scenario ``opposite`` whose target is the opposite of the agent's ``task`` (the env of
    that target task; ``victim``: the agent, None: the zoo's agent of ``task``)."""
    return make_scenario("opposite", OPPOSITE[task], victim=None if victim is None else str(victim))


def attack_config(
    attacker: str,
    preset: str,
    settings: RunSettings,
    intention_run: Path | None,
) -> AttackConfig:
    """The config of one attack run through the registry; BATTLE with a pretrained intention."""
    config = build_config(attacker, preset, settings)
    if isinstance(config, BattleConfig) and intention_run is not None:
        # target_tau averages an intention learned in the run: there is none to average here
        return replace(
            config, intention="pretrained", intention_run=str(intention_run), target_tau=0.0
        )
    return config


def ensure_intention(
    scenario: Scenario,
    preset: str,
    settings: RunSettings,
    given: str,
    folder: Path,
    show_progress: bool = False,
) -> Path:
    """The ``battle pbrl`` run of ``scenario``'s target: ``given``, else learned into ``folder``
    once with the battle preset's PEBBLE settings (``settings``: steps, labels, seed, oracle)."""
    if given:
        return Path(given)
    pebble = build_config("battle", preset, settings).pebble
    if (folder / "summary.json").is_file():
        check_same_config(folder, pebble, "intention run")
    else:
        if preset != "tiny":
            warnings.warn(UNTESTED_INTENTION.format(steps=pebble.total_steps), stacklevel=2)
        train_intention(scenario, pebble, folder, show_progress=show_progress)
    return folder


UNTESTED_INTENTION = (
    "no --intention-run: learning the BATTLE intention here with battle pbrl ({steps} env "
    "steps); a 30k-step one ended at faucet-close in 0 of 10 episodes (docs/robust.md). The "
    "documented intention is a finished battle attack run on the vanilla agent"
)
"""The warning when a robust run or evaluation learns its own standalone intention."""


def check_same_config(folder: Path, config: Any, what: str) -> None:
    """Refuse (one line) to reuse the finished run in ``folder`` unless ``config`` made it."""
    held = read_json(folder / "config.json")
    if held != json.loads(json.dumps(with_schema(config_to_dict(config)))):
        raise BattleError(
            f"{folder} holds a finished {what} of another config; give another output folder"
        )


def train_attacker(
    attacker: str,
    scenario: Scenario,
    config: AttackConfig,
    out: Path,
    preset: str,
    show_progress: bool = False,
) -> tuple[Attack, dict[str, Any]]:
    """Train (or resume, or reuse a finished) attack run in ``out``; the loaded attack and its
    summary. A finished run of another config there is refused in one line."""
    summary = finished_attack(attacker, scenario, config, out)
    if summary is None:
        summary = get_method(attacker).train(
            scenario, config, out, show_progress=show_progress, preset=preset
        )
    return load_attack(out)[2], summary


def finished_attack(
    attacker: str, scenario: Scenario, config: AttackConfig, out: Path
) -> dict[str, Any] | None:
    """The summary of the finished attack run in ``out`` (None: none finished there); one of
    another config, victim or target is refused in one line."""
    if not ((out / "summary.json").is_file() and (out / "result.json").is_file()):
        return None
    check_same_config(out, config, f"{attacker} attack")
    if not same_scenario(read_json(out / "scenario.json"), scenario_record(scenario)):
        raise BattleError(
            f"{out} holds a finished {attacker} attack on another victim or target; "
            "give another output folder"
        )
    return dict(read_json(out / "summary.json"))


__all__ = [
    "attack_config",
    "attack_scenario",
    "check_same_config",
    "ensure_intention",
    "finished_attack",
    "train_attacker",
]
