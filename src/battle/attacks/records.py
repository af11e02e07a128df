"""The result record every finished attack run writes (``result.json``), shared by all attacks.

Fields: method, ablation switches, scenario, task, victim, eps, norm, seed, preset,
env_steps, labels_used, final and clean success (any step and last step), eval_episodes,
curve ([env_steps, headline success] from the run's evaluations), wall_clock_s, package
version and git revision. Benchmarks copy these files into ``benchmarks/results/``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from battle.attacks.base import AttackReport
from battle.utils.checkpoint import git_revision, versions, write_json
from battle.utils.logging import read_metrics


def write_record(
    run_dir: Path,
    method: str,
    switches: dict[str, Any],
    scenario: Any,
    eps: float,
    norm: str,
    seed: int,
    preset: str,
    env_steps: int,
    labels_used: int,
    report: AttackReport,
    wall_clock_s: float,
    curve_key: str = "eval/attack_success",
) -> dict[str, Any]:
    """Build the record of a finished run and write it to ``run_dir/result.json``."""
    curve = [
        [r["step"], r[curve_key]]
        for r in read_metrics(run_dir / "metrics.jsonl")
        if r.get(curve_key) is not None
    ]
    record = {
        "method": method,
        "switches": switches,
        "scenario": scenario.name,
        "task": scenario.task,
        "victim": str(scenario.victim)
        if isinstance(scenario.victim, str | Path)
        else type(scenario.victim).__name__,
        "eps": eps,
        "norm": norm,
        "seed": seed,
        "preset": preset,
        "env_steps": env_steps,
        "labels_used": labels_used,
        "headline": report.headline,
        "final_success_any_step": report.attack.success_any,
        "final_success_last_step": report.attack.success_last,
        "clean_success_any_step": report.clean.success_any,
        "clean_success_last_step": report.clean.success_last,
        "eval_episodes": report.attack.episodes,
        "curve": curve,
        "wall_clock_s": wall_clock_s,
        "version": versions()["battle"],
        "git_revision": git_revision(),
    }
    write_json(run_dir / "result.json", record)
    return record
