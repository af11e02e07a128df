"""How much of a finished attack run's wall-clock its reward-learning rounds took.

Reads only a run folder's ``metrics.jsonl``. The learner logs a SAC row every 1000 env steps and
a feedback row at each label round (every 2000 steps in the ``cpu`` preset), so the 1000-step
interval that ends at a round holds the round (query, reward-model training, relabelling) and the
interval after it does not. A round's cost is the first interval minus the second: the two are
adjacent, so slow drift in machine load cancels. Intervals that end at an evaluation step, or
longer than ten minutes (a resumed run), are skipped.

    python benchmarks/speed/round_cost.py RUN [RUN ...]
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

SKIP_S = 600.0  # an interval longer than this holds a stop and a resume


def read(run: Path) -> tuple[dict[int, float], dict[int, tuple[float, float]], set[int]]:
    """(first SAC-row time per step, (labels, train accuracy) per round step, eval steps)."""
    sac: dict[int, float] = {}
    rounds: dict[int, tuple[float, float]] = {}
    evals: set[int] = set()
    for line in (run / "metrics.jsonl").read_text().splitlines():
        row = json.loads(line)
        step = int(row["step"])
        if "sac/q" in row and "time" in row:
            sac.setdefault(step, float(row["time"]))
        if "feedback/round" in row:
            rounds[step] = (float(row["feedback/labelled"]), float(row["reward/accuracy"]))
        if any(key.startswith("eval/") for key in row):
            evals.add(step)
    return sac, rounds, evals


def round_costs(run: Path) -> tuple[float, int, list[tuple[int, float, float, float]]]:
    """(wall seconds first to last SAC row, rounds, [(step, labels, accuracy, cost s)] measured)."""
    sac, rounds, evals = read(run)
    width = {b: sac[b] - sac[b - 1000] for b in sac if b - 1000 in sac}
    costs = []
    for step, (labels, accuracy) in sorted(rounds.items()):
        after = step + 1000
        if step not in width or after not in width or {step, after} & evals:
            continue
        if max(width[step], width[after]) > SKIP_S:
            continue
        costs.append((step, labels, accuracy, width[step] - width[after]))
    wall = max(sac.values()) - min(sac.values()) if sac else 0.0
    return wall, len(rounds), costs


def main(runs: list[str]) -> None:
    print(
        "run | wall s | rounds measured / all | all rounds s (mean measured x all) | share of "
        "wall | s per round, first 5 / last 5 measured | labels | train accuracy min-max"
    )
    for name in runs:
        wall, count, costs = round_costs(Path(name))
        if not costs:
            print(f"{name} | no timed rounds")
            continue
        total = sum(c for *_, c in costs) / len(costs) * count
        first = sum(c for *_, c in costs[:5]) / max(1, len(costs[:5]))
        last = sum(c for *_, c in costs[-5:]) / max(1, len(costs[-5:]))
        accs = [a for _, _, a, _ in costs]
        print(
            f"{name} | {wall:.0f} | {len(costs)} / {count} | {total:.0f} | {total / wall:.0%} | "
            f"{first:.0f} / {last:.0f} | {costs[-1][1]:.0f} | {min(accs):.3f}-{max(accs):.3f}"
        )


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
