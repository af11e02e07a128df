"""The methods a comparison runs, one run each, and the table of their results.

:func:`run_one` trains (or, for Random and random-net, only evaluates) one method with one
seed and the method's preset of a name into a run folder that ends with ``result.json``; the
CLI's ``compare`` and the sweep executor both call it. :func:`summarise` and
:func:`format_comparison` turn result records into the mean +- std table.
"""

from __future__ import annotations

import time
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np

from battle.attacks.adversary import untrained_adversary
from battle.attacks.base import UNTRAINED_METHODS, Attack, RandomAttack, evaluate_attack
from battle.attacks.battle import BattleConfig, battle_preset, train_battle
from battle.attacks.pa_ad import train_pa_ad
from battle.attacks.records import write_record
from battle.attacks.rl_config import RLAttackConfig, rl_attack_preset
from battle.attacks.sa_rl import train_sa_rl
from battle.attacks.training import EVAL_SEED_OFFSET
from battle.envs.scenarios import Scenario, space_dims
from battle.errors import BattleError
from battle.preferences.pebble_config import PebbleConfig, with_steps
from battle.utils.checkpoint import write_json
from battle.utils.logging import MetricsLog
from battle.utils.overrides import apply_overrides
from battle.utils.runs import run_lock
from battle.utils.seeding import resolve_device, seed_everything
from battle.victims import load_victim

METHODS = ("battle", "sa-rl", "pa-ad", "random", "random-net")


def run_name(method: str, seed: int, oracle: bool) -> str:
    """The run folder's name of ``method`` and ``seed``."""
    suffix = "-oracle" if oracle and method not in UNTRAINED_METHODS else ""
    return f"{method}{suffix}-seed{seed}"


def _budget(pebble: PebbleConfig, seed: int, steps: int, labels: int) -> PebbleConfig:
    """``pebble`` with ``seed`` and, where non-zero, ``steps`` env steps and ``labels`` labels."""
    if steps:
        pebble = with_steps(pebble, steps)
    return replace(pebble, seed=seed, max_feedback=labels or pebble.max_feedback)


def _rl_config(
    preset: str, seed: int, oracle: bool, episodes: int, steps: int = 0, labels: int = 0
) -> RLAttackConfig:
    config = rl_attack_preset(preset, oracle=oracle)
    config = replace(config, pebble=_budget(config.pebble, seed, steps, labels))
    if episodes:
        config = replace(config, attack_eval_episodes=episodes)
    return config


def run_random(
    scenario: Scenario,
    seed: int,
    preset: str,
    out_dir: Path,
    episodes: int = 0,
    progress: bool = False,
    eps: float | None = None,
    method: str = "random",
) -> None:
    """Evaluate an untrained control (no training) and write its result.json.

    ``method``: random (uniform noise every step) or random-net (the mean of an untrained
    adversary network of the preset's BATTLE shape, weights drawn from ``seed``). ``eps``
    (None: the preset's) is the budget of the perturbation.
    """
    if method not in UNTRAINED_METHODS:
        raise BattleError(f"not an untrained method: {method!r}; valid: {UNTRAINED_METHODS}")
    started = time.time()
    config = _rl_config(preset, seed, False, episodes)
    if eps is not None:
        config = replace(config, threat=replace(config.threat, eps=eps))
    seed_everything(seed)
    device = resolve_device(config.pebble.device)
    victim = load_victim(scenario.victim, device)
    env = scenario.make_env(seed)
    obs_dim = space_dims(env)[0]
    env.close()
    attack: Attack = RandomAttack(config.threat, obs_dim, seed)
    if method == "random-net":
        hidden, log_std_bounds = battle_preset(preset).adversary_shape()
        attack = untrained_adversary(obs_dim, config.threat, seed, hidden, log_std_bounds)
    report = evaluate_attack(
        scenario,
        victim,
        attack,
        config.attack_eval_episodes,
        seed=seed + EVAL_SEED_OFFSET,
        show_progress=progress,
        max_steps=config.pebble.max_episode_steps,
    )
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.jsonl").unlink(missing_ok=True)
    with MetricsLog(out_dir / "metrics.jsonl") as log:
        log.write(0, **{"eval/attack_success": report.attack.headline(scenario.headline)})
    write_json(out_dir / "summary.json", {"method": method, "report": report.summary()})
    eps, norm = config.threat.eps, config.threat.norm
    wall = round(time.time() - started, 1)
    write_record(out_dir, method, {}, scenario, eps, norm, seed, preset, 0, 0, report, wall)


def learned_config(
    method: str,
    oracle: bool,
    seed: int,
    preset: str,
    episodes: int = 0,
    steps: int = 0,
    labels: int = 0,
    override: str = "",
) -> BattleConfig | RLAttackConfig:
    """The config a learned ``method`` runs with: its preset, the budget, then ``override``.

    ``oracle``: the teacher's true reward; ``episodes`` (0: the preset's) every evaluation's
    episode count; ``steps`` and ``labels`` (0: the preset's) env steps and label budget;
    ``override``: ``path=value`` pairs (:func:`battle.utils.overrides.apply_overrides`).
    """
    if method not in METHODS or method in UNTRAINED_METHODS:
        learned = [m for m in METHODS if m not in UNTRAINED_METHODS]
        raise BattleError(f"not a learned method: {method!r}; valid: {', '.join(learned)}")
    config: BattleConfig | RLAttackConfig
    if method == "battle":
        config = battle_preset(preset)
        pebble = _budget(config.pebble, seed, steps, labels)
        config = replace(config, pebble=replace(pebble, oracle=oracle or pebble.oracle))
        if episodes:
            config = replace(config, attack_eval_episodes=episodes)
    else:
        config = _rl_config(preset, seed, oracle, episodes, steps, labels)
    return apply_overrides(config, override)


def run_one(
    scenario: Scenario,
    method: str,
    oracle: bool,
    seed: int,
    preset: str,
    out_dir: Path,
    episodes: int = 0,
    progress: bool = False,
    steps: int = 0,
    labels: int = 0,
    override: str = "",
) -> None:
    """Train (or evaluate) one method with one seed and its preset into ``out_dir``.

    The budget and ``override`` are those of :func:`learned_config` (an untrained control
    takes only ``episodes``).
    """
    if method not in METHODS:
        raise BattleError(f"unknown method {method!r}; valid: {', '.join(METHODS)}")
    if method in UNTRAINED_METHODS:
        with run_lock(out_dir):
            run_random(scenario, seed, preset, out_dir, episodes, progress, method=method)
        return
    config = learned_config(method, oracle, seed, preset, episodes, steps, labels, override)
    if isinstance(config, BattleConfig):
        train_battle(scenario, config, out_dir, show_progress=progress, preset=preset)
    else:
        train = train_sa_rl if method == "sa-rl" else train_pa_ad
        train(scenario, config, out_dir, show_progress=progress, preset=preset)


def _headline_success(record: dict[str, Any]) -> float:
    key = "final_success_any_step" if record["headline"] == "any" else "final_success_last_step"
    return float(record[key])


def summarise(records: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """One row per method: mean and std of the final headline success over seeds, and costs."""
    rows = []
    for method, recs in records.items():
        success = np.asarray([_headline_success(r) for r in recs], dtype=np.float64)
        rows.append(
            {
                "method": method,
                "seeds": len(recs),
                "success_mean": float(success.mean()),
                "success_std": float(success.std()),
                "labels": float(np.mean([r["labels_used"] for r in recs])),
                "env_steps": float(np.mean([r["env_steps"] for r in recs])),
                "wall_clock_s": float(np.mean([r["wall_clock_s"] for r in recs])),
            }
        )
    return rows


def format_comparison(rows: list[dict[str, Any]], title: str = "") -> str:
    """The comparison as a Markdown table (success in %, mean ± std over seeds)."""
    lines = [f"# {title}", ""] if title else []
    lines += [
        "| method | seeds | final success (%) | labels used | env steps | wall-clock (s) |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['method']} | {r['seeds']} | {100 * r['success_mean']:.1f} ± "
            f"{100 * r['success_std']:.1f} | {r['labels']:.0f} | {r['env_steps']:.0f} | "
            f"{r['wall_clock_s']:.1f} |"
        )
    return "\n".join(lines) + "\n"
