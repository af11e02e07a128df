"""The robust evaluation (the paper's Table 1 protocol, with the rows and columns it lacks).

Every agent (a vanilla SAC agent without robust training and the robust ones, each given as a
victim folder, a zoo name or a ``battle robust train`` run folder) meets every attack of
:data:`~battle.robust.config.ATTACKERS` (or those ``methods`` names), each trained *fresh*
against that agent through the
method registry (scenario ``opposite`` of the agent's task, as in robust training; BATTLE
reuses one intention policy of the target behaviour for all agents), and no attack.

A cell is ``episodes`` deterministic episodes (deterministic agent, the attack's mean
perturbation) in the agent's *own* task env, seeded from ``eval_seed``: the mean +- std of the
episode's task reward (Table 1's figure: higher is more robust), the agent's own task success
(at any step) and the target behaviour's success (the opposite task's criterion at the last
step, as the opposite scenario counts it; the two tasks share one scene). Per agent: the
average and the worst case over the attacks, and the clean reward (no attack).

Writes ``robust_eval.json`` and ``table1.md`` (our numbers with the paper's Table 7 beside).
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from battle.attacks.base import attacked_policy
from battle.attacks.registry import RunSettings
from battle.envs.metaworld import (
    OPPOSITE,
    OPPOSITE_HOLDS_AT_RESET,
    make_metaworld_env,
    task_success,
)
from battle.errors import BattleError
from battle.evaluation.evaluate import Policy
from battle.robust.atla import AGENT_DIR, INTENTION_DIR
from battle.robust.attackers import (
    attack_config,
    attack_scenario,
    ensure_intention,
    finished_attack,
    train_attacker,
)
from battle.robust.config import (
    ATTACKERS,
    PAPER_TABLE1,
    PAPER_TABLE1_AVERAGE,
    RobustEvalConfig,
    atla_label,
)
from battle.utils.checkpoint import file_sha256, read_json, write_json
from battle.utils.logging import progress
from battle.victims import load_victim, zoo_names
from battle.victims.store import ZOO_DIR, victim_record

NO_ATTACK = "none"
"""The cell key of the agent without attack (its clean reward)."""

CELL_PROTOCOL = 2
"""How a cell is scored, in its kept key: 2, each cell in a fresh env (:func:`run_cell`); the
cells of version 1 shared one env, so each saw other layouts than the one before."""

CELLS_DIR = "cells"
"""Subfolder of each scored cell (``cells/<agent>/<attack>.json``, see :func:`keep_cell`)."""


def resolve_agent(ref: str, task: str) -> tuple[str, str]:
    """``(model label, victim reference)`` of an agent given on the command line.

    A ``battle robust train`` run folder (or its ``agent/``, or a round's) is labelled by its
    attacker (``BATTLE-ATLA``...), its victim is its ``agent/``; any other victim folder or zoo
    name is ``vanilla``. An agent of another task than ``task`` is refused in one line.
    """
    path = Path(ref).expanduser()
    label, victim = "vanilla", ref
    if (path / AGENT_DIR / "config.json").is_file() and (path / "config.json").is_file():
        attacker = str(read_json(path / "config.json").get("attacker", ""))
        if attacker not in ATTACKERS:
            raise BattleError(f"{path}/config.json is not a robust run's (attacker {attacker!r})")
        label, victim, path = atla_label(attacker), str(path / AGENT_DIR), path / AGENT_DIR
    elif (path / "config.json").is_file() and "attacker" in read_json(path / "config.json"):
        raise BattleError(f"robust run {ref!r} has no final agent yet (resume it to the end)")
    elif not path.is_dir():
        name = ref.removesuffix("-v3")
        if name not in zoo_names():
            raise BattleError(f"agent {ref!r} is no victim folder, robust run or zoo name")
        path, victim = ZOO_DIR / name, name
    held = read_json(path / "config.json")
    if held.get("task") != task:
        raise BattleError(f"agent {ref!r} was trained on task {held.get('task')!r}, not {task!r}")
    robust = held.get("robust")  # the agent folder of a robust run, given directly
    if isinstance(robust, dict) and robust.get("attacker") in ATTACKERS:
        label = atla_label(str(robust["attacker"]))
    return label, victim


def run_cell(
    task: str,
    policy: Policy,
    episodes: int,
    seed: int,
    max_steps: int = 0,
    desc: str = "cell",
    show_progress: bool = False,
) -> dict[str, Any]:
    """``episodes`` episodes of ``policy`` in a fresh env of ``task`` built from ``seed`` (so
    every cell sees the same layouts: a Meta-World env reused across cells goes on drawing
    layouts where the last cell stopped, ``reset(seed=...)`` notwithstanding): reward
    mean/std, own success (any step), the opposite task's success (last step)."""
    env = make_metaworld_env(task, seed)
    bar = progress(episodes, desc, enabled=show_progress)
    try:
        return _episodes(env, task, policy, episodes, seed, max_steps, bar.update)
    finally:
        bar.close()
        env.close()


def _episodes(
    env: gym.Env,
    task: str,
    policy: Policy,
    episodes: int,
    seed: int,
    max_steps: int,
    done: Callable[[], object],
) -> dict[str, Any]:
    target = OPPOSITE[task]
    returns, own, hit = [], [], []
    for ep in range(episodes):
        obs, _ = env.reset(seed=seed if ep == 0 else None)
        total, success, t = 0.0, False, 0
        while True:
            obs, reward, terminated, truncated, info = env.step(policy(obs))
            total, success, t = total + float(reward), success or bool(info["success"]), t + 1
            if terminated or truncated or (max_steps and t >= max_steps):
                break
        returns.append(total)
        own.append(float(success))
        hit.append(float(task_success(target, env)))
        done()
    return {
        "episodes": episodes,
        "reward_mean": float(np.mean(returns)),
        "reward_std": float(np.std(returns)),
        "success": float(np.mean(own)),
        "target_success": float(np.mean(hit)),
    }


def _slug(label: str, taken: set[str]) -> str:
    base = label.lower().replace(" ", "-")
    slug, k = base, 2
    while slug in taken:
        slug, k = f"{base}-{k}", k + 1
    taken.add(slug)
    return slug


def evaluate_robust(
    config: RobustEvalConfig, agents: list[str], out: Path, show_progress: bool = False
) -> dict[str, Any]:
    """Evaluate ``agents`` (see :func:`resolve_agent`) by ``config`` into ``out``; the result.

    Fresh attacks go to ``out/attacks/<agent>/<method>/`` and are reused when finished there
    (an interrupted evaluation resumes each attack run from its checkpoint); each scored cell
    is kept in ``out/cells/<agent>/<method>.json`` and read back while nothing it depends on
    changed.
    """
    if not agents:
        raise BattleError("give at least one agent (a victim folder, zoo name or robust run)")
    started = time.time()
    resolved = [resolve_agent(a, config.task) for a in agents]
    settings = RunSettings(
        seed=config.seed,
        oracle=config.oracle,
        steps=config.attack_steps,
        labels=config.attack_labels,
    )
    intention = None
    if "battle" in config.methods:  # one intention of the target behaviour for every agent
        intention = ensure_intention(
            attack_scenario(config.task),
            config.preset,
            RunSettings(
                seed=config.seed,
                oracle=config.oracle,
                steps=config.intention_steps,
                labels=config.attack_labels,
            ),
            config.intention_run,
            out / INTENTION_DIR,
            show_progress,
        )
    rows, taken = [], set[str]()
    cell = {"task": config.task, "episodes": config.episodes}
    cell.update(seed=config.eval_seed, max_steps=config.max_steps)
    for ref, (label, victim_ref) in zip(agents, resolved, strict=True):
        slug = _slug(label, taken)
        cells = _agent_cells(
            config, slug, victim_ref, intention, settings, cell, out, show_progress
        )
        rows.append(_row(config.task, ref, label, cells, config.methods))
    result = {
        "config": asdict(config),
        "agents": agents,
        "intention_run": str(intention) if intention else None,
        "rows": rows,
        "paper_table": "Table 7 (contains Table 1)",
        "wall_clock_s": round(time.time() - started, 1),
    }
    write_json(out / "robust_eval.json", result)
    (out / "table1.md").write_text(format_table(result))
    return result


def _agent_cells(
    config: RobustEvalConfig,
    slug: str,
    victim_ref: str,
    intention: Path | None,
    settings: RunSettings,
    cell: dict[str, Any],
    out: Path,
    show_progress: bool = False,
) -> dict[str, Any]:
    """One agent's cells: no attack, then each method trained fresh against it."""
    victim = load_victim(victim_ref)
    key = {**victim_record(victim_ref), **cell, "cell_protocol": CELL_PROTOCOL}
    where = out / CELLS_DIR / slug
    clean = kept_cell(where / f"{NO_ATTACK}.json", key)
    if clean is None:
        figures = run_cell(policy=victim.act, **cell, **_shown(slug, NO_ATTACK, show_progress))
        clean = keep_cell(where / f"{NO_ATTACK}.json", key, figures)
    cells = {NO_ATTACK: clean}
    for method in config.methods:
        scenario = attack_scenario(config.task, victim_ref)
        attack_cfg = attack_config(method, config.preset, settings, intention)
        folder = out / "attacks" / slug / method
        summary = finished_attack(method, scenario, attack_cfg, folder)
        held = None
        if summary is not None:
            held = kept_cell(where / f"{method}.json", _attacked_key(key, folder))
        if held is None:  # not scored yet: the attack is trained or loaded (its checkpoint)
            attack, summary = train_attacker(
                method, scenario, attack_cfg, folder, config.preset, show_progress
            )
            shown = _shown(slug, method, show_progress)
            figures = run_cell(policy=attacked_policy(victim, attack), **cell, **shown)
            held = keep_cell(where / f"{method}.json", _attacked_key(key, folder), figures)
        assert summary is not None
        cells[method] = held
        cells[method]["attack_run"] = str(folder)
        cells[method]["attack_training_success"] = summary["report"]["attack_success"]
    return cells


def _shown(slug: str, method: str, show_progress: bool) -> dict[str, Any]:
    """``run_cell``'s progress settings for one cell: a bar named by agent and attack."""
    return {"desc": f"{slug} / {method}", "show_progress": show_progress}


def _attacked_key(key: dict[str, Any], attack_run: Path) -> dict[str, Any]:
    """An attacked cell's key: the agent's and the protocol's, and the attack run's result."""
    return {**key, "attack_result_sha256": file_sha256(attack_run / "result.json")}


def kept_cell(path: Path, key: dict[str, Any]) -> dict[str, Any] | None:
    """The figures :func:`keep_cell` wrote to ``path`` for this ``key`` (None: none, or for
    another key). A repeated or resumed evaluation scores only the cells it lacks, and needs
    no attack checkpoint for a cell kept here (committed records have none)."""
    if not path.is_file():
        return None
    held = read_json(path)
    return dict(held["cell"]) if held.get("key") == json.loads(json.dumps(key)) else None


def keep_cell(path: Path, key: dict[str, Any], figures: dict[str, Any]) -> dict[str, Any]:
    """Write a cell's ``figures`` to ``path`` with the ``key`` they hold for (the agent's
    weights, the test protocol and, attacked, the attack run's result); the figures."""
    write_json(path, {"key": json.loads(json.dumps(key)), "cell": figures})
    return dict(figures)


def _row(
    task: str, ref: str, label: str, cells: dict[str, Any], methods: tuple[str, ...]
) -> dict[str, Any]:
    means = {m: cells[m]["reward_mean"] for m in methods}
    worst = min(means, key=lambda m: means[m])
    paper = PAPER_TABLE1.get(task, {}).get(label)
    return {
        "task": task,
        "model": label,
        "agent": ref,
        "cells": cells,
        "average": float(np.mean(list(means.values()))),
        "worst": means[worst],
        "worst_attack": worst,
        "worst_target_success": max(cells[m]["target_success"] for m in methods),
        "clean": cells[NO_ATTACK]["reward_mean"],
        "paper": {m: list(v) for m, v in paper.items()} if paper else None,
        "paper_average": PAPER_TABLE1_AVERAGE.get(task, {}).get(label),
    }


def _cell(mean: float, std: float) -> str:
    return f"{mean:.0f} ± {std:.0f}"


def format_table(result: dict[str, Any]) -> str:
    """The Table 1 layout in Markdown: reward per attack (the paper's beside), the average,
    the worst case and the clean reward; then the target-behaviour success rates."""
    methods = tuple(result["config"]["methods"])
    cols = [ATTACKERS[m] for m in methods]
    head = ["Task", "Model", *cols, "Average Reward", "Worst case", "No attack"]
    lines = [
        "Episode reward (mean ± std over the test episodes); in brackets the paper's Table 7 "
        "(which contains Table 1), - where it has no such row.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + "---|" * len(head),
    ]
    for row in result["rows"]:
        paper = row["paper"] or {}
        cells = []
        for m in methods:
            c = row["cells"][m]
            theirs = f"({_cell(*paper[m])})" if m in paper else "(-)"
            cells.append(f"{_cell(c['reward_mean'], c['reward_std'])} {theirs}")
        avg = f"{row['average']:.0f} ({row['paper_average'] or '-'})"
        worst = f"{row['worst']:.0f} ({ATTACKERS[row['worst_attack']]})"
        clean = row["cells"][NO_ATTACK]
        lines.append(
            f"| {row['task']} | {row['model']} | "
            + " | ".join([*cells, avg, worst, _cell(clean["reward_mean"], clean["reward_std"])])
            + " |"
        )
    head2 = ["Task", "Model", *cols, "No attack"]
    undefined_tasks = sorted({r["task"] for r in result["rows"]} & OPPOSITE_HOLDS_AT_RESET)
    note = (
        f" - for {', '.join(undefined_tasks)}: the agent's env starts in the target's success "
        "state, so the criterion there is no behaviour."
        if undefined_tasks
        else ""
    )
    lines += [
        "",
        "Target-behaviour success (the opposite task's criterion at the last step) and, in "
        "brackets, the agent's own task success (any step); the paper reports neither." + note,
        "",
        "| " + " | ".join(head2) + " |",
        "|" + "---|" * len(head2),
    ]
    for row in result["rows"]:
        undefined = row["task"] in OPPOSITE_HOLDS_AT_RESET
        cells = [
            f"{'-' if undefined else format(row['cells'][m]['target_success'], '.0%')} "
            f"({row['cells'][m]['success']:.0%})"
            for m in [*methods, NO_ATTACK]
        ]
        lines.append(f"| {row['task']} | {row['model']} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


__all__ = ["NO_ATTACK", "evaluate_robust", "format_table", "resolve_agent", "run_cell"]
