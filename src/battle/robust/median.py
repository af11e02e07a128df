"""Table 1 over seeds, as ATLA reports it: per model, the *median agent*.

ATLA trains every setting several times and reports the agent whose robustness is the median
(its README asks for 21 runs per setting). Robustness here is the agent's worst-case reward
over the attacks of its evaluation, so of ``n`` seeds' evaluations (each a ``battle robust
eval`` result of the same task and attacks) each model's row is the one whose worst case is
the median: the middle one for odd ``n``, the lower of the two middle ones for even ``n`` (an
agent that was measured, never an average of two). The row keeps the worst cases of every
seed beside it, so the spread the median hides stays in the table.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from battle.errors import BattleError
from battle.robust.evaluate import format_table


def median_index(values: Sequence[float]) -> int:
    """Index of the median of ``values`` (the lower middle one for an even count; ties by
    position)."""
    if not values:
        raise ValueError("median of no values")
    order = sorted(range(len(values)), key=lambda i: (values[i], i))
    return order[(len(values) - 1) // 2]


def median_table(results: Sequence[dict[str, Any]], sources: Sequence[str]) -> dict[str, Any]:
    """One result in the layout of ``battle robust eval``'s whose rows are each model's median
    agent over ``results`` (the evaluations of several seeds; ``sources`` names each, e.g. its
    folder). Every result must have the same task and attacks and the same models."""
    if len(results) != len(sources) or not results:
        raise BattleError("give one source per evaluation, and at least one evaluation")
    first = results[0]
    for r, src in zip(results, sources, strict=True):
        if r["config"]["task"] != first["config"]["task"]:
            raise BattleError(
                f"{src} evaluates {r['config']['task']}, not {first['config']['task']}"
            )
        if tuple(r["config"]["methods"]) != tuple(first["config"]["methods"]):
            raise BattleError(
                f"{src} has the attacks {r['config']['methods']}, not {first['config']['methods']}"
            )
        if [row["model"] for row in r["rows"]] != [row["model"] for row in first["rows"]]:
            raise BattleError(f"{src} has other models than {sources[0]}")
    rows = []
    for k in range(len(first["rows"])):
        worst = [r["rows"][k]["worst"] for r in results]
        pick = median_index(worst)
        rows.append({**results[pick]["rows"][k], "median_of": worst, "source": sources[pick]})
    return {
        "config": first["config"],
        "sources": list(sources),
        "rows": rows,
        "paper_table": first.get("paper_table"),
    }


def format_median(result: dict[str, Any]) -> str:
    """The median table (:func:`~battle.robust.evaluate.format_table`) and which seed each row
    comes from, with every seed's worst case."""
    n = len(result["sources"])
    lines = [f"Median agent of {n} evaluations by worst-case reward (ATLA's report).", ""]
    lines.append(format_table(result))
    lines += ["| Model | median agent from | worst case of every evaluation |", "|---|---|---|"]
    for row in result["rows"]:
        every = ", ".join(f"{w:.0f}" for w in row["median_of"])
        lines.append(f"| {row['model']} | {row['source']} | {every} |")
    return "\n".join(lines) + "\n"


__all__ = ["format_median", "median_index", "median_table"]
