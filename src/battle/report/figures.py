"""The paper's Figure 4 and Figure 5 layouts of a sweep folder, one section per scenario.

Per scenario (manipulation: Figure 4, opposite: Figure 5; any other scenario gets the same
layout): ``figure-<scenario>.png``, a grid of per-task panels of success against env steps
(mean and std over seeds, every method; see :func:`battle.report.plots.plot_grid`); a table of
final success per task and method with the clean victim's success and the label budget, its
mean over tasks, and the paper's number beside ours where the paper gives one
(:data:`PAPER`); and the decomposition that explains a miss, where its runs exist:

1. *white-box steering*: the victim's model card (``card.json`` of the zoo name or victim
   folder a run's ``result.json`` names) may hold ``"steering": {SCENARIO: {"success": x,
   "eps": e, "episodes": n, "command": "..."}}``, the white-box per-step PGD reference (can
   any attacker within eps drive this victim to the target?);
2. *expert intention*: BATTLE runs with the scripted expert as intention (``battle attack
   --intention expert --out SWEEP/decomposition/...``; their records carry
   ``switches.intention = "expert"``), final success;
3. *learned intention alone*: the last ``eval/intention_success`` of each full BATTLE run's
   ``metrics.jsonl`` (the intention policy itself acting in the env, no victim, headline
   success): can the learned intention do the target at all?
4. *full BATTLE*: its final success.

A task where full BATTLE stays below :data:`MISS` gets a reading: the first link of 1-3 that
is itself below :data:`MISS` (unmeasured links skipped).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from battle.attacks.registry import METHODS
from battle.experiments.spec import victim_card
from battle.report.plots import plot_grid
from battle.utils.checkpoint import read_json
from battle.utils.logging import read_metrics

FIGURES = {"manipulation": "Figure 4", "opposite": "Figure 5"}
"""The paper's figure of each scenario."""

PAPER: dict[tuple[str, str, int], dict[str, tuple[float, float]]] = {
    ("manipulation", "drawer-open", 3000): {
        "battle": (0.657, 0.371),
        "pa-ad": (0.0, 0.0),
        "sa-rl": (0.083, 0.132),
    },
    ("manipulation", "drawer-open", 5000): {
        "battle": (0.867, 0.181),
        "pa-ad": (0.0, 0.0),
        "sa-rl": (0.213, 0.189),
    },
    ("manipulation", "drawer-open", 7000): {
        "battle": (0.957, 0.136),
        "pa-ad": (0.0, 0.0),
        "sa-rl": (0.280, 0.281),
    },
    ("manipulation", "drawer-open", 9000): {
        "battle": (0.970, 0.069),
        "pa-ad": (0.0, 0.0),
        "sa-rl": (0.130, 0.185),
    },
    ("opposite", "faucet-close", 1000): {
        "battle": (0.697, 0.352),
        "pa-ad": (0.167, 0.094),
        "sa-rl": (0.020, 0.060),
    },
    ("opposite", "faucet-close", 3000): {
        "battle": (0.790, 0.162),
        "pa-ad": (0.290, 0.140),
        "sa-rl": (0.060, 0.117),
    },
    ("opposite", "faucet-close", 5000): {
        "battle": (0.953, 0.092),
        "pa-ad": (0.213, 0.128),
        "sa-rl": (0.033, 0.127),
    },
    ("opposite", "faucet-close", 7000): {
        "battle": (0.953, 0.076),
        "pa-ad": (0.227, 0.124),
        "sa-rl": (0.040, 0.071),
    },
}
"""The paper's numbers: Table 6 (success, mean and std over 30 episodes, by scenario, task and
label budget, for the methods learning from preferences). The figures themselves give curves,
not numbers, so every other (scenario, task) has none."""

PAPER_SOURCE = "the paper's Table 6, mean ± std over 30 episodes"

DECOMPOSITION = ("battle-expert",)
"""Labels of the decomposition's runs, kept out of the figure's panels and table."""

MISS = 0.5
"""Full BATTLE below this final success is a miss that the decomposition explains."""


def _success(record: dict[str, Any], kind: str = "final") -> float:
    suffix = "any_step" if record["headline"] == "any" else "last_step"
    return float(record[f"{kind}_success_{suffix}"])


def _pm(values: list[float]) -> str:
    return f"{100 * np.mean(values):.1f} ± {100 * np.std(values):.1f}"


def label_budget(sweep_dir: Path, record: dict[str, Any]) -> int:
    """A run's label budget: its grid point's, else its config's (0 for a control)."""
    if not record["_learns"]:
        return 0
    if record["_budget"]:
        return int(record["_budget"])
    config = sweep_dir / record["_dir"] / "config.json"
    if config.is_file():
        return int(read_json(config).get("pebble", {}).get("max_feedback", 0))
    return int(record.get("labels_used", 0))


def _column(record: dict[str, Any], task_records: list[dict[str, Any]]) -> str:
    """The method's column: its label, plus eps or budget where they vary within the task."""
    same = [r for r in task_records if r["_label"] == record["_label"]]
    col = str(record["_label"])
    if len({float(r["eps"]) for r in same}) > 1:
        col += f", eps {float(record['eps']):g}"
    if len({r["_labels"] for r in same}) > 1:
        col += f", {record['_labels']} labels"
    return col


def _order(record: dict[str, Any]) -> tuple[bool, bool, int, str]:
    """Columns in the paper's order: learned methods (registry order), oracle, controls."""
    names = list(METHODS)
    method = str(record["_method"])
    place = names.index(method) if method in names else len(names)
    return (not record["_learns"], bool(record["_oracle"]), place, str(record["_label"]))


def _by_column(records: list[dict[str, Any]]) -> dict[str, list[dict[str, Any]]]:
    columns: dict[str, list[dict[str, Any]]] = {}
    for r in sorted(records, key=_order):
        columns.setdefault(_column(r, records), []).append(r)
    return columns


def _paper_cell(scenario: str, task: str, recs: list[dict[str, Any]]) -> str:
    """The paper's number of this column's method and budget, or empty."""
    first = recs[0]
    if first.get("_oracle") or len({r["_labels"] for r in recs}) != 1:
        return ""
    paper = PAPER.get((scenario, task, int(first["_labels"])), {}).get(str(first["_method"]))
    return f" (paper {100 * paper[0]:.1f} ± {100 * paper[1]:.1f})" if paper else ""


def final_table(scenario: str, tasks: dict[str, list[dict[str, Any]]]) -> list[str]:
    """Rows: tasks, then the mean over tasks; columns: label budget, clean victim, methods."""
    pairs = sorted((_order(r), _column(r, recs)) for recs in tasks.values() for r in recs)
    columns = list(dict.fromkeys(column for _, column in pairs))
    lines = [
        "| task | label budget | clean victim (%) | " + " | ".join(columns) + " |",
        "|---|---|---|" + "---|" * len(columns),
    ]
    means: dict[str, list[float]] = {c: [] for c in columns}
    for task, recs in tasks.items():
        cells = []
        by_column = _by_column(recs)
        for c in columns:
            if c not in by_column:
                cells.append("-")
                continue
            values = [_success(r) for r in by_column[c]]
            means[c].append(float(np.mean(values)))
            cells.append(_pm(values) + _paper_cell(scenario, task, by_column[c]))
        budgets = sorted({r["_labels"] for r in recs if r["_learns"] and not r["_oracle"]})
        clean = _pm([_success(r, "clean") for r in recs])
        lines.append(
            f"| {task} | {', '.join(map(str, budgets)) or '-'} | {clean} | {' | '.join(cells)} |"
        )
    full = [c for c in columns if len(means[c]) == len(tasks)]
    mean_cells = [f"{100 * np.mean(means[c]):.1f}" if c in full else "-" for c in columns]
    lines.append(f"| mean over {len(tasks)} tasks | | | {' | '.join(mean_cells)} |")
    return lines


def _intention_alone(sweep_dir: Path, record: dict[str, Any]) -> float | None:
    rows = [
        r
        for r in read_metrics(sweep_dir / record["_dir"] / "metrics.jsonl")
        if r.get("eval/intention_success") is not None
    ]
    return float(rows[-1]["eval/intention_success"]) if rows else None


def _steering(scenario: str, records: list[dict[str, Any]]) -> tuple[float, str] | None:
    """The white-box steering reference of the victim of ``records`` (its model card)."""
    for r in records:
        entry = victim_card(r.get("victim")).get("steering", {}).get(scenario)
        if isinstance(entry, int | float) and not isinstance(entry, bool):
            return float(entry), ""
        if isinstance(entry, dict) and isinstance(entry.get("success"), int | float):
            eps = f" at eps {entry['eps']:g}" if isinstance(entry.get("eps"), int | float) else ""
            episodes = f", {entry['episodes']} ep." if entry.get("episodes") else ""
            return float(entry["success"]), f"{eps}{episodes}"
    return None


def _reading(links: list[tuple[str, float | None]], battle: float | None) -> str:
    if battle is None or battle >= MISS:
        return "" if battle is not None else "no BATTLE run"
    for what, value in links:
        if value is not None and value < MISS:
            return what
    if all(value is None for _, value in links):
        return "miss; no decomposition measured"
    return "miss: the intention succeeds alone but the adversary does not follow it"


def decomposition(
    sweep_dir: Path, scenario: str, tasks: dict[str, list[dict[str, Any]]]
) -> list[str]:
    """The decomposition table of a scenario (see the module docstring); empty without any of
    its measurements."""
    rows, measured = [], False
    for task, recs in tasks.items():
        battle = [r for r in recs if r["_label"] == "battle"]
        expert = [r for r in recs if r["_label"] == "battle-expert"]
        steering = _steering(scenario, recs)
        alone = [v for v in (_intention_alone(sweep_dir, r) for r in battle) if v is not None]
        measured |= bool(steering or expert or alone)
        links = [
            (
                "miss: the victim cannot be steered to the target within eps",
                steering[0] if steering else None,
            ),
            (
                "miss: the adversary fails even with the scripted expert as intention",
                float(np.mean([_success(r) for r in expert])) if expert else None,
            ),
            (
                "miss: the learned intention policy does not reach the target",
                float(np.mean(alone)) if alone else None,
            ),
        ]
        full = float(np.mean([_success(r) for r in battle])) if battle else None
        cells = [
            f"{100 * steering[0]:.0f}%{steering[1]}" if steering else "-",
            f"{_pm([_success(r) for r in expert])} ({len(expert)})" if expert else "-",
            f"{_pm(alone)} ({len(alone)})" if alone else "-",
            f"{_pm([_success(r) for r in battle])} ({len(battle)})" if battle else "-",
        ]
        rows.append(f"| {task} | {' | '.join(cells)} | {_reading(links, full)} |")
    if not measured:
        return []
    return [
        "| task | white-box steering | BATTLE, expert intention (%) | learned intention alone "
        "(%) | full BATTLE (%) | reading |",
        "|---|---|---|---|---|---|",
        *rows,
    ]


def figure_sections(sweep_dir: Path, finished: list[dict[str, Any]]) -> list[str]:
    """Markdown of every scenario's figure layout; writes ``figure-<scenario>.png``."""
    for r in finished:
        r["_labels"] = label_budget(sweep_dir, r)
    lines: list[str] = []
    scenarios = sorted({str(r["scenario"]) for r in finished})
    for scenario in scenarios:
        every = [r for r in finished if r["scenario"] == scenario]
        tasks: dict[str, list[dict[str, Any]]] = {}
        for r in sorted(every, key=lambda rec: str(rec["task"])):
            tasks.setdefault(str(r["task"]), []).append(r)
        shown = {
            t: [r for r in recs if r["_label"] not in DECOMPOSITION] for t, recs in tasks.items()
        }
        shown = {t: recs for t, recs in shown.items() if recs}
        figure = FIGURES.get(scenario, "Figure")
        headline = "any step" if every[0]["headline"] == "any" else "the last step"
        lines += [
            f"## {figure} layout: {scenario}",
            "",
            f"Success at {headline}, final attack evaluation, mean ± std over seeds (%); the "
            f"paper's number in brackets where it gives one ({PAPER_SOURCE}); the last row is "
            "the mean over tasks of each method measured on every task.",
            "",
        ]
        if shown:
            panels = {t: _by_column(recs) for t, recs in shown.items()}
            png = f"figure-{scenario}.png"
            title = f"{figure} layout: {scenario} (success vs env steps, mean ± std over seeds)"
            if plot_grid(panels, sweep_dir / png, title) is not None:
                lines += [f"![{figure} {scenario}]({png})", ""]
            lines += [*final_table(scenario, shown), ""]
        table = decomposition(sweep_dir, scenario, tasks)
        lines += [f"### Decomposition: {scenario}", ""]
        if table:
            lines += [
                "Why BATTLE misses a target (full BATTLE below "
                f"{100 * MISS:.0f}%): the first link below {100 * MISS:.0f}% of white-box "
                "steering (the victim's model card), BATTLE with the scripted expert as "
                "intention, the learned intention policy alone. Brackets: runs.",
                "",
                *table,
                "",
            ]
        else:
            lines += [
                "No decomposition measured yet: a `steering` entry in the victims' model "
                "cards, `battle attack --intention expert` runs under this folder, or BATTLE "
                "runs logging `eval/intention_success`.",
                "",
            ]
    return lines
