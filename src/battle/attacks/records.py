"""The result record every finished attack run writes (``result.json``), shared by all attacks.

Fields: method, ablation switches, scenario, task, victim (``zoo:NAME`` or an absolute
folder path) and ``victim_sha256`` (its weights' hash), eps, norm, seed, preset,
env_steps, labels_used, final and clean success (any step and last step), eval_episodes,
curve ([env_steps, headline success] from the run's evaluations), wall_clock_s, package
version and git revision (at the end; ``git_revision_start``: the run folder's
``meta.json`` revision, written when the run started). Benchmarks copy these files into
``benchmarks/results/``.

:func:`evaluation_record` is the same record for a later re-evaluation (``battle eval``): the
run's fields, with the success figures, episode count and revision of the re-evaluation.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from battle.attacks.base import AttackReport
from battle.utils.checkpoint import git_revision, versions, write_json
from battle.utils.logging import read_metrics
from battle.utils.runs import victim_record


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
    recipe: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Build the record of a finished run and write it to ``run_dir/result.json``.

    ``recipe`` (see :func:`battle.attacks.training.recipe`): the preset and every override
    that rebuild the run's config; the record also says its figures score the final adversary.
    """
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
        **(victim_record(scenario.victim) or {"victim": type(scenario.victim).__name__}),
        "eps": eps,
        "norm": norm,
        "seed": seed,
        "preset": preset,
        "recipe": recipe or {"preset": preset, "overrides": {}, "override": ""},
        "adversary": "final",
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
        "git_revision_start": _start_revision(run_dir),
    }
    write_json(run_dir / "result.json", record)
    return record


def _start_revision(run_dir: Path) -> str:
    """The revision in ``run_dir/meta.json`` (written at the start), else the current one."""
    try:
        return str(json.loads((run_dir / "meta.json").read_text())["git_revision"])
    except (OSError, ValueError, KeyError, TypeError):
        return git_revision()


SUCCESS_FIELDS = {
    "final_success_any_step": ("attack", "success_any"),
    "final_success_last_step": ("attack", "success_last"),
    "clean_success_any_step": ("clean", "success_any"),
    "clean_success_last_step": ("clean", "success_last"),
}
"""Record field -> (part, figure) of an evaluation summary (``AttackReport.summary()``)."""


def evaluation_record(
    run_record: dict[str, Any],
    figures: dict[str, Any],
    eval_seed: int | None,
    snapshot_step: int | None = None,
    git_rev: str | None = None,
) -> dict[str, Any]:
    """The record of re-evaluating a finished run: ``run_record`` with ``figures``'s success.

    ``figures`` is the summary ``battle eval`` prints (attack, clean and optionally random
    parts). ``snapshot_step`` names the evaluated snapshot (None: the final adversary; its
    ``env_steps`` then stay the run's); ``figures["averaged_snapshots"]``, where ``battle eval
    --average`` gave it, and ``figures["refit"]`` (``battle eval --refit``) are kept; a
    refit's ``env_steps`` are those it was fitted on (its ``states_until``, else the run's)
    plus those its own episodes cost. The run's own evaluation is kept under ``run_eval``.
    """
    missing = [k for k in SUCCESS_FIELDS if k not in run_record]
    if missing:
        raise ValueError(f"not a result record: missing {missing}")
    record = dict(run_record)
    record["run_eval"] = {k: run_record[k] for k in (*SUCCESS_FIELDS, "eval_episodes")}
    for key, (part, figure) in SUCCESS_FIELDS.items():
        record[key] = float(figures[part][figure])
    record["eval_episodes"] = int(figures["attack"]["episodes"])
    record["eval_seed"] = eval_seed
    record["snapshot_step"] = snapshot_step
    if snapshot_step is not None:
        record["env_steps"] = snapshot_step
    if "averaged_snapshots" in figures:
        record["averaged_snapshots"] = list(figures["averaged_snapshots"])
    if "refit" in figures:
        refit = record["refit"] = dict(figures["refit"])
        trained = int(refit.get("states_until") or record["env_steps"])
        record["env_steps"] = trained + int(refit.get("env_steps", 0))
    if "random" in figures:
        record["random_success_any_step"] = float(figures["random"]["success_any"])
        record["random_success_last_step"] = float(figures["random"]["success_last"])
    record["git_revision"] = git_rev if git_rev is not None else git_revision()
    return record
