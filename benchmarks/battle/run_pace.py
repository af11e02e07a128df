"""Where a run's wall clock went, read off the times in its ``metrics.jsonl``.

    python benchmarks/battle/run_pace.py RUN [RUN ...]

Every metrics line carries the Unix time it was written (from session 33 on). Between two
consecutive training lines (one per ``log_every`` steps) lie plain steps, perhaps a query
round (reward learning and relabelling; its ``feedback/round`` line falls in the interval)
and perhaps an evaluation (its ``eval/...`` line, written after the evaluation ran). The
plain pace is the median interval without either; a round costs its interval's excess over
that, an evaluation the time from its step's training line to its own line (it runs right
after that step, so it falls in the next interval, which is charged without it). Prints, per
run, the wall clock, the plain milliseconds per step, and the totals spent in rounds (with
the labels held: an epoch's cost grows with them) and in evaluations.
"""

from __future__ import annotations

import argparse
import itertools
import json
import statistics
from pathlib import Path

from battle.utils.logging import read_metrics


def pace(run: Path) -> dict[str, float]:
    rows = [r for r in read_metrics(run / "metrics.jsonl") if "time" in r]
    if not rows:
        raise SystemExit(f"{run}: no timed metrics lines (written before session 33?)")
    train = [(r["step"], r["time"]) for r in rows if any(k.startswith("sac/") for k in r)]
    rounds = {r["step"]: r.get("feedback/labelled", 0.0) for r in rows if "feedback/round" in r}
    evals = {r["step"]: r["time"] for r in rows if "eval/attack_success" in r}
    train_at = dict(train)
    plain, round_cost = [], []
    evaluations = sum(t - train_at[s] for s, t in evals.items() if s in train_at)
    for (s0, t0), (s1, t1) in itertools.pairwise(train):
        if s1 <= s0:  # the same step twice, or a resume from an earlier checkpoint
            continue
        inside = [s for s in rounds if s0 < s <= s1]
        eval_here = evals[s0] - t0 if s0 in evals else 0.0  # it ran right after step s0's line
        seconds = t1 - t0 - eval_here
        if inside:
            round_cost.append((s1 - s0, seconds, rounds[inside[-1]]))
        else:
            plain.append(1000 * seconds / (s1 - s0))
    base = statistics.median(plain)
    in_rounds = sum(sec - base * steps / 1000 for steps, sec, _ in round_cost)
    last = round_cost[-1] if round_cost else (0, 0.0, 0.0)
    return {
        "steps": float(train[-1][0]),
        "wall_min": (rows[-1]["time"] - rows[0]["time"]) / 60,
        "plain_ms_per_step": base,
        "rounds": float(len(round_cost)),
        "rounds_min": in_rounds / 60,
        "last_round_s": last[1] - base * last[0] / 1000,
        "last_round_labels": float(last[2]),
        "evaluations_min": evaluations / 60,
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", type=Path, nargs="+")
    args = parser.parse_args()
    for run in args.runs:
        print(json.dumps({"run": str(run), **{k: round(v, 2) for k, v in pace(run).items()}}))


if __name__ == "__main__":
    main()
