"""In-training evaluations of BATTLE runs side by side, as a markdown table.

    python benchmarks/battle/curves.py RUN [RUN ...] [--until STEP] [--every STEP]

One row per evaluation step (up to ``--until``, every ``--every`` steps), one column per run:
``attack last step / intention alone`` (each over the run's own in-training episodes, 10 in
``--preset long``), plus the labels asked by then in the first run.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def evaluations(run: Path) -> dict[int, dict[str, float]]:
    """Evaluation rows of ``run``'s metrics.jsonl by env step."""
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    return {int(r["step"]): r for r in rows if "eval/attack_success_last" in r}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path, nargs="+")
    parser.add_argument("--until", type=int, default=150_000)
    parser.add_argument("--every", type=int, default=5000)
    args = parser.parse_args()
    evals = [evaluations(run) for run in args.runs]
    steps = sorted({s for e in evals for s in e if s <= args.until and s % args.every == 0})
    print("| step | labels | " + " | ".join(run.name for run in args.runs) + " |")
    print("|---" * (len(args.runs) + 2) + "|")
    for step in steps:
        cells = []
        for e in evals:
            row = e.get(step)
            if row is None:
                cells.append("-")
                continue
            alone = row.get("eval/intention_success")
            tail = "" if alone is None else f" / {alone:.1f}"
            cells.append(f"{row['eval/attack_success_last']:.1f}{tail}")
        labels = evals[0].get(step, {}).get("eval/labels")
        shown = "-" if labels is None else str(int(labels))
        print(f"| {step // 1000}k | {shown} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
