"""The runs a comparison makes, one method and seed each, and the table of their results.

:func:`run_one` trains (or, for the untrained controls, only evaluates) one method of
:mod:`battle.attacks.registry` with one seed and its preset of a name into a run folder that
ends with ``result.json``; the CLI's ``compare`` calls it. :func:`summarise` and
:func:`format_comparison` turn result records into the mean +- std table.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from battle.attacks.registry import (
    AttackConfig,
    RunSettings,
    build_config,
    get_method,
    method_names,
    train_method,
)
from battle.envs.scenarios import Scenario
from battle.errors import BattleError


def run_name(method: str, seed: int, oracle: bool) -> str:
    """The run folder's name of ``method`` and ``seed``."""
    suffix = "-oracle" if oracle and get_method(method).oracle else ""
    return f"{method}{suffix}-seed{seed}"


def learned_config(
    method: str,
    oracle: bool,
    seed: int,
    preset: str,
    episodes: int = 0,
    steps: int = 0,
    labels: int = 0,
    override: str = "",
) -> AttackConfig:
    """The config a learned ``method`` runs with: its preset, the budget, then ``override``.

    ``oracle``: the teacher's true reward; ``episodes`` (0: the preset's) every evaluation's
    episode count; ``steps`` and ``labels`` (0: the preset's) env steps and label budget;
    ``override``: ``path=value`` pairs (:func:`battle.utils.overrides.apply_overrides`).
    """
    if not get_method(method).learns:
        learned = ", ".join(method_names(learns=True))
        raise BattleError(f"not a learned method: {method!r}; valid: {learned}")
    settings = RunSettings(seed, oracle, episodes, steps, labels, override=override)
    return build_config(method, preset, settings)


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
    eps: float | None = None,
) -> None:
    """Train (or evaluate) one method with one seed and its preset into ``out_dir``.

    The budget and ``override`` are those of :func:`learned_config` (an untrained control
    takes only ``episodes`` and ``eps``, the threat model's budget; None: the preset's).
    """
    oracle = oracle and get_method(method).oracle
    settings = RunSettings(seed, oracle, episodes, steps, labels, eps, override)
    train_method(method, scenario, preset, settings, out_dir, show_progress=progress)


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
                **_test_columns(recs),
            }
        )
    return rows


def _test_columns(recs: list[dict[str, Any]]) -> dict[str, Any]:
    """Mean and std over seeds of the test-protocol success and the clean victim's on the
    same episodes (records carrying ``test`` figures; none if any lacks them)."""
    if not recs or not all("test" in r for r in recs):
        return {}
    attack = np.asarray([r["test"]["attack_success"] for r in recs], dtype=np.float64)
    clean = np.asarray([r["test"]["clean_success"] for r in recs], dtype=np.float64)
    return {
        "test_mean": float(attack.mean()),
        "test_std": float(attack.std()),
        "test_clean_mean": float(clean.mean()),
        "test_episodes": int(recs[0]["test"]["attack"]["episodes"]),
        "test_seed": int(recs[0]["test"]["eval_seed"]),
    }


def format_comparison(rows: list[dict[str, Any]], title: str = "") -> str:
    """The comparison as a Markdown table (success in %, mean ± std over seeds): the test
    protocol's success and the clean victim's (where the rows have them), then each run's
    own final evaluation."""
    tested = bool(rows) and all("test_mean" in r for r in rows)
    lines = [f"# {title}", ""] if title else []
    head = "| method | seeds | "
    if tested:
        n, seed = rows[0]["test_episodes"], rows[0]["test_seed"]
        head += f"test success (%, {n} episodes, env seed {seed} on) | clean victim (%) | "
    head += "own final evaluation (%) | labels used | env steps | wall-clock (s) |"
    lines += [head, "|---" * (head.count(" | ") + 1) + "|"]
    for r in rows:
        cells = [r["method"], str(r["seeds"])]
        if tested:
            cells.append(f"{100 * r['test_mean']:.1f} ± {100 * r['test_std']:.1f}")
            cells.append(f"{100 * r['test_clean_mean']:.1f}")
        cells.append(f"{100 * r['success_mean']:.1f} ± {100 * r['success_std']:.1f}")
        cells += [f"{r['labels']:.0f}", f"{r['env_steps']:.0f}", f"{r['wall_clock_s']:.1f}"]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"
