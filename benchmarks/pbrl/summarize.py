"""Summarise benchmarks/pbrl/runs/* into results.json and a markdown table (results.md)."""

from __future__ import annotations

import json
from pathlib import Path

HERE = Path(__file__).resolve().parent


def main() -> None:
    rows = []
    for run in sorted((HERE / "runs").glob("*/")):
        metrics = [
            json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines() if x.strip()
        ]
        evals = [m for m in metrics if "eval/success" in m]
        labels = [m for m in metrics if "feedback/asked" in m]
        summary_path = run / "summary.json"
        summary = json.loads(summary_path.read_text()) if summary_path.is_file() else {}
        curve = []
        for e in evals:
            asked = [x["feedback/asked"] for x in labels if x["step"] <= e["step"]]
            curve.append(
                {
                    "step": e["step"],
                    "success": e["eval/success"],
                    "success_any": e["eval/success_any"],
                    "success_last": e["eval/success_last"],
                    "labels": int(asked[-1]) if asked else 0,
                    "pearson": e.get("eval/reward_pearson"),
                }
            )
        rows.append(
            {
                "run": run.name,
                "finished": bool(summary),
                "curve": curve,
                "final": summary.get("final", {}),
                "wall_clock_s": summary.get("wall_clock_s"),
            }
        )
    (HERE / "results.json").write_text(json.dumps(rows, indent=2) + "\n")
    lines = [
        "| run | finished | steps | labels | success (headline) | any | last | r̂ pearson "
        "| wall-clock s |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        last = r["curve"][-1] if r["curve"] else {}
        f = r["final"] or {}

        def pct(x: object) -> str:
            return f"{100 * x:.0f}%" if isinstance(x, (int, float)) else "-"

        pearson = f.get("eval/reward_pearson", last.get("pearson"))
        lines.append(
            f"| {r['run']} | {'yes' if r['finished'] else 'no'} | {last.get('step', '-')} "
            f"| {last.get('labels', '-')} "
            f"| {pct(f.get('eval/success', last.get('success')))} "
            f"| {pct(f.get('eval/success_any', last.get('success_any')))} "
            f"| {pct(f.get('eval/success_last', last.get('success_last')))} "
            f"| {pearson if pearson is None else round(pearson, 2)} | {r['wall_clock_s'] or '-'} |"
        )
    lines.append("")
    lines.append("Success over training (step: headline success, labels used):")
    lines.append("")
    for r in rows:
        pts = ", ".join(
            f"{c['step']}: {100 * c['success']:.0f}% ({c['labels']} labels)" for c in r["curve"]
        )
        lines.append(f"- {r['run']}: {pts}")
    (HERE / "results.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))


if __name__ == "__main__":
    main()
