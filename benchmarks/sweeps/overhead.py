"""Executor overhead: the same grid run by hand (one run_method call per run) and by run_sweep.

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/sweeps/overhead.py [repeats]

Both sides run the same four tiny runs inline (workers=1) in fresh folders; the order of the
two sides alternates between repeats so drift in machine load does not favour either. Prints
the wall-clock of each side per repeat and the overhead of the executor in percent.
"""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

from battle.experiments.executor import run_method, run_sweep
from battle.experiments.spec import expand, spec_from_dict

SPEC = {
    "name": "overhead",
    "scenarios": ["opposite"],
    "tasks": ["door-unlock", "drawer-open"],
    "methods": ["battle", "sa-rl"],
    "seeds": [0],
    "preset": "tiny",
}


def by_hand(out: Path) -> float:
    start = time.perf_counter()
    for run in expand(spec_from_dict(SPEC)):
        run_dir = out / run.name
        run_dir.mkdir(parents=True)
        run_method(run, run_dir)
    return time.perf_counter() - start


def by_executor(out: Path) -> float:
    start = time.perf_counter()
    result = run_sweep(spec_from_dict(SPEC), out, workers=1)
    assert not result["failed"], result["failed"]
    return time.perf_counter() - start


def main(repeats: int) -> None:
    rows = []
    for i in range(repeats):
        with tempfile.TemporaryDirectory() as tmp:
            sides = [("hand", by_hand), ("executor", by_executor)]
            if i % 2:
                sides.reverse()
            times = {name: fn(Path(tmp) / name) for name, fn in sides}
        rows.append(times)
        print(json.dumps({k: round(v, 2) for k, v in times.items()}), flush=True)
    hand = sum(r["hand"] for r in rows)
    executor = sum(r["executor"] for r in rows)
    print(
        json.dumps(
            {
                "repeats": repeats,
                "hand_s": round(hand, 2),
                "executor_s": round(executor, 2),
                "overhead_percent": round(100 * (executor - hand) / hand, 2),
            }
        )
    )


if __name__ == "__main__":
    main(int(sys.argv[1]) if len(sys.argv) > 1 else 4)
