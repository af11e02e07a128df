"""Report of a sweep folder: a Markdown and an HTML table and a curve plot per scenario x task.

:func:`build_report` reads every ``result.json`` under the folder (and each run's
``run.json`` written by the sweep executor, for the method, label budget and eps of the grid
point), groups runs by (scenario, task) and, within each, by method, eps and label budget:
mean ± std over seeds of the final headline success, the clean success, labels and env
steps used, the number of seeds. Runs with ``failed.json`` and no ``result.json`` are listed.
Each (scenario, task) gets ``curve-<scenario>-<task>.png`` (headline success against env
steps, mean with shaded std over seeds; see :func:`battle.report.plots.plot_comparison`).

The report opens with the paper's layout: one row per (scenario, task), one column per
method (Figures 4/5, Table 2) or, when the sweep varies the label budget or eps, per budget
(Table 6, Figure 8), each cell the mean ± std over seeds; and with the command that ran the
sweep. Then, per scenario, the Figure 4/5 layout (:mod:`battle.report.figures`): a grid of
per-task curve panels, the final success per task and method beside the clean victim and the
paper's numbers, and the decomposition of BATTLE's misses. A section per run links its
learned-versus-true reward plot (Figure 9, made from the run's saved reward model and query
pool, with the Pearson correlation) and any GIF of attacked episodes in its folder.
"""

from __future__ import annotations

import html
import re
from pathlib import Path
from typing import Any

import numpy as np

from battle.attacks.registry import find_method, method_of_record, report_label
from battle.errors import BattleError
from battle.report.figures import DECOMPOSITION, figure_sections
from battle.report.plots import plot_comparison
from battle.report.rewards import reward_vs_true
from battle.utils.checkpoint import read_json, write_text


def _method(record: dict[str, Any], run: dict[str, Any]) -> tuple[str, bool]:
    """The method of a run (the sweep's run.json, else the record's method and switches) and
    whether it used the oracle reward."""
    method = str(run["method"]) if run.get("method") else method_of_record(record)
    oracle = bool(run.get("oracle", (record.get("switches") or {}).get("oracle", False)))
    return method, oracle


def _success(record: dict[str, Any], kind: str) -> float:
    suffix = "any_step" if record["headline"] == "any" else "last_step"
    return float(record[f"{kind}_success_{suffix}"])


def collect(sweep_dir: Path) -> tuple[list[dict[str, Any]], list[dict[str, Any]]]:
    """Every finished run (record plus ``_label``, ``_learns``, ``_budget``, ``_dir``) and
    every failed one."""
    finished, failed = [], []
    for path in sorted(sweep_dir.rglob("result.json")):
        record = read_json(path)
        run_file = path.parent / "run.json"
        run = read_json(run_file) if run_file.is_file() else {}
        method, oracle = _method(record, run)
        entry = find_method(method)
        record["_label"] = report_label(method, oracle)
        record["_method"], record["_oracle"] = method, oracle
        record["_learns"] = entry.learns if entry else True
        record["_budget"] = int(run.get("labels", 0))
        record["_dir"] = str(path.parent.relative_to(sweep_dir))
        finished.append(record)
    for path in sorted(sweep_dir.rglob("failed.json")):
        if not (path.parent / "result.json").is_file():
            info = read_json(path)
            info["_dir"] = str(path.parent.relative_to(sweep_dir))
            failed.append(info)
    return finished, failed


def summarise_group(records: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (method, eps, label budget): mean and std over seeds, and costs."""
    groups: dict[tuple[str, float, int], list[dict[str, Any]]] = {}
    for r in records:
        groups.setdefault((r["_label"], float(r["eps"]), r["_budget"]), []).append(r)
    rows = []
    for (label, eps, budget), recs in groups.items():
        success = np.asarray([_success(r, "final") for r in recs])
        clean = np.asarray([_success(r, "clean") for r in recs])
        rows.append(
            {
                "method": label,
                "learns": recs[0]["_learns"],
                "eps": eps,
                "budget": budget,
                "seeds": sorted(int(r["seed"]) for r in recs),
                "success_mean": float(success.mean()),
                "success_std": float(success.std()),
                "clean_mean": float(clean.mean()),
                "labels": float(np.mean([r["labels_used"] for r in recs])),
                "env_steps": float(np.mean([r["env_steps"] for r in recs])),
                "records": recs,
            }
        )
    return rows


def _table(rows: list[dict[str, Any]]) -> list[str]:
    lines = [
        "| method | eps | label budget | seeds | final success (%) | clean success (%) "
        "| labels used | env steps |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        budget = str(r["budget"]) if r["budget"] else "preset"
        budget = budget if r["learns"] else "-"
        lines.append(
            f"| {r['method']} | {r['eps']:g} | {budget} | {len(r['seeds'])} | "
            f"{100 * r['success_mean']:.1f} ± {100 * r['success_std']:.1f} | "
            f"{100 * r['clean_mean']:.1f} | {r['labels']:.0f} | {r['env_steps']:.0f} |"
        )
    return lines


def _column(row: dict[str, Any], rows: list[dict[str, Any]]) -> str:
    """A summary row's name in tables and curve legends: method, plus the swept budget if any."""
    col = row["method"]
    if len({r["eps"] for r in rows}) > 1:
        col += f", eps {row['eps']:g}"
    if row["learns"] and len({r["budget"] for r in rows if r["learns"]}) > 1:
        col += f", {row['budget'] or 'preset'} labels"
    return col


def paper_table(groups: dict[tuple[str, str], list[dict[str, Any]]]) -> list[str]:
    """Rows (scenario, task), columns method (x budget, where it varies within a task, e.g.
    Table 6; not Figure 5's one budget per task): mean ± std success in %."""
    rows = {key: summarise_group(recs) for key, recs in groups.items()}
    columns = list(dict.fromkeys(_column(r, group) for group in rows.values() for r in group))
    lines = [
        "| scenario | task | " + " | ".join(columns) + " |",
        "|---|---|" + "---|" * len(columns),
    ]
    for (scenario, task), group in sorted(rows.items()):
        cells = {
            _column(r, group): f"{100 * r['success_mean']:.1f} ± {100 * r['success_std']:.1f}"
            for r in group
        }
        row = " | ".join(cells.get(c, "-") for c in columns)
        lines.append(f"| {scenario} | {task} | {row} |")
    return lines


def run_artifacts(sweep_dir: Path, records: list[dict[str, Any]]) -> list[str]:
    """Per run: the Figure 9 plot (made here if the run learned a reward) and its videos."""
    lines = []
    for r in sorted(records, key=lambda rec: str(rec["_dir"])):
        run_dir = sweep_dir / r["_dir"]
        parts = []
        corr = reward_vs_true(run_dir, run_dir / "reward_vs_true.png")
        if corr is not None:
            parts.append(
                f"[learned vs true reward]({r['_dir']}/reward_vs_true.png), r = {corr:.2f}"
            )
        parts += [f"[video]({r['_dir']}/{gif.name})" for gif in sorted(run_dir.glob("*.gif"))]
        if parts:
            lines.append(f"* `{r['_dir']}`: " + "; ".join(parts))
    return lines


def _safe(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text)


def build_report(sweep_dir: str | Path) -> Path:
    """Write ``report.md``, ``report.html`` and the curve PNGs into ``sweep_dir``."""
    sweep_dir = Path(sweep_dir)
    if not sweep_dir.is_dir():
        raise BattleError(f"no sweep folder at {sweep_dir}")
    finished, failed = collect(sweep_dir)
    if not finished and not failed:
        raise BattleError(f"no result.json or failed.json under {sweep_dir}")
    sweep_file = sweep_dir / "sweep.json"
    info = read_json(sweep_file) if sweep_file.is_file() else {}
    name = info["spec"]["name"] if info else sweep_dir.name
    presets = sorted({str(r["preset"]) for r in finished})
    seeds = sorted({int(r["seed"]) for r in finished})
    commands = [str(c) for c in info.get("commands", [info.get("command", "")]) if c]
    budgets = sorted({int(r["labels_used"]) for r in finished})
    lines = [
        f"# Sweep report: {name}",
        "",
        f"Preset: {', '.join(presets) or '-'}; seeds: {', '.join(map(str, seeds)) or '-'}; "
        f"labels used per run: {', '.join(map(str, budgets)) or '-'}; "
        f"{len(finished)} finished run(s), {len(failed)} failed. Success is the headline "
        "success rate of the final attack evaluation, mean ± std over seeds.",
        "",
    ]
    if len(commands) == 1:
        lines += ["Command:", "", f"    {commands[0]}", ""]
    elif commands:
        lines += ["Commands (every call into this folder, oldest first):", ""]
        lines += [*(f"    {c}" for c in commands), ""]
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for r in finished:
        groups.setdefault((str(r["scenario"]), str(r["task"])), []).append(r)
    if groups:
        shown = {k: [r for r in v if r["_label"] not in DECOMPOSITION] for k, v in groups.items()}
        shown = {k: v for k, v in shown.items() if v}
        lines += ["## Summary (the paper's layout)", "", *paper_table(shown), ""]
        lines += figure_sections(sweep_dir, finished)
    for (scenario, task), recs in sorted(groups.items()):
        rows = summarise_group(recs)
        lines += [f"## {scenario} / {task}", "", *_table(rows), ""]
        curves = {_column(row, rows): row["records"] for row in rows}
        png = f"curve-{_safe(scenario)}-{_safe(task)}.png"
        if plot_comparison(curves, sweep_dir / png, f"{scenario} {task}") is not None:
            lines += [f"![{scenario} {task}]({png})", ""]
    artifacts = run_artifacts(sweep_dir, finished)
    if artifacts:
        lines += ["## Runs: learned reward and videos", "", *artifacts, ""]
    if failed:
        lines += ["## Failed runs", ""]
        lines += [f"* `{f['_dir']}`: {f.get('error', '?')}" for f in failed]
        lines.append("")
    text = "\n".join(lines)
    out = sweep_dir / "report.md"
    write_text(out, text)
    write_text(sweep_dir / "report.html", markdown_to_html(text, f"Sweep report: {name}"))
    return out


def _cells(line: str) -> list[str]:
    return [c.strip() for c in line.strip().strip("|").split("|")]


def markdown_to_html(text: str, title: str) -> str:
    """The subset of Markdown :func:`build_report` writes (headings, tables, images, lists)."""
    body: list[str] = []
    lines = text.splitlines()
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("|"):
            table = []
            while i < len(lines) and lines[i].startswith("|"):
                table.append(lines[i])
                i += 1
            head = "".join(f"<th>{html.escape(c)}</th>" for c in _cells(table[0]))
            body.append(f"<table>\n<tr>{head}</tr>")
            for row in table[2:]:
                cells = "".join(f"<td>{html.escape(c)}</td>" for c in _cells(row))
                body.append(f"<tr>{cells}</tr>")
            body.append("</table>")
            continue
        image = re.fullmatch(r"!\[(.*)\]\((.*)\)", line)
        if line.startswith("### "):
            body.append(f"<h3>{html.escape(line[4:])}</h3>")
        elif line.startswith("## "):
            body.append(f"<h2>{html.escape(line[3:])}</h2>")
        elif line.startswith("# "):
            body.append(f"<h1>{html.escape(line[2:])}</h1>")
        elif image:
            alt, src = (html.escape(g, quote=True) for g in image.groups())
            body.append(f'<p><img src="{src}" alt="{alt}"></p>')
        elif line.startswith("* "):
            body.append(f"<ul><li>{html.escape(line[2:]).replace('`', '')}</li></ul>")
        elif line.strip():
            body.append(f"<p>{html.escape(line)}</p>")
        i += 1
    style = "table{border-collapse:collapse}td,th{border:1px solid #999;padding:2px 6px}"
    return (
        f"<!DOCTYPE html>\n<html><head><meta charset='utf-8'><title>{html.escape(title)}"
        f"</title><style>{style}</style></head><body>\n" + "\n".join(body) + "\n</body></html>\n"
    )
