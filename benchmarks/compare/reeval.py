"""Re-evaluate every trained run of a comparison folder on the same fresh episodes.

A comparison's own final evaluation uses its ``--episodes`` (10 in the long Meta-World
comparisons, to keep the in-training evaluations cheap). This script runs ``battle eval RUN
--episodes N --seed S --record RUN/record-evalN-seedS.json`` for each learned method's run
(reusing a record of the same episodes where the run already has one), evaluates the random
attack once on the same episodes, and writes ``reevalN-seedS.md`` (mean +- std over seeds
of the headline success, with the clean victim and random attack on the same episodes).

Usage: python benchmarks/compare/reeval.py FOLDER [--episodes 30] [--seed 1000]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
from collections import defaultdict
from pathlib import Path

import numpy as np


def _existing(run: Path, episodes: int, seed: int) -> tuple[Path, Path] | None:
    """A record (and its printed evaluation) of the final adversary on these episodes."""
    for record in sorted(run.glob("record-*.json")):
        r = json.loads(record.read_text())
        same = r.get("eval_seed") == seed and r.get("eval_episodes") == episodes
        printed = run / record.name.removeprefix("record-")
        if same and r.get("snapshot_step") is None and printed.is_file():
            return record, printed
    return None


def _eval(run: Path, episodes: int, seed: int, random: bool) -> tuple[dict, dict]:
    """The record and printed figures of ``run``'s final adversary on these episodes."""
    found = _existing(run, episodes, seed)
    if found and (not random or "random" in json.loads(found[1].read_text())["figures"]):
        record, printed = found
    else:
        record = run / f"record-eval{episodes}-seed{seed}.json"
        printed = run / f"eval{episodes}-seed{seed}.json"
        command = ["battle", "eval", str(run), "--episodes", str(episodes), "--seed", str(seed)]
        command += ["--random" if random else "--no-random", "--no-progress", "--json"]
        command += ["--record", str(record)]
        env = {**os.environ, "OMP_NUM_THREADS": "1", "MUJOCO_GL": "egl"}
        out = subprocess.run(command, check=True, capture_output=True, text=True, env=env).stdout
        printed.write_text(out)
        print(f"evaluated {run.name}", flush=True)
    return json.loads(record.read_text()), json.loads(printed.read_text())["figures"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path)
    parser.add_argument("--episodes", type=int, default=30)
    parser.add_argument("--seed", type=int, default=1000)
    args = parser.parse_args()
    runs = sorted(p.parent for p in args.folder.glob("*/result.json"))
    learned = [r for r in runs if json.loads((r / "result.json").read_text())["method"] != "random"]
    if not learned:
        raise SystemExit(f"no finished learned runs in {args.folder}")
    records: dict[str, list[dict]] = defaultdict(list)
    random = None
    for i, run in enumerate(learned):
        record, figures = _eval(run, args.episodes, args.seed, random=i == 0)
        random = random or figures["random"]
        records[run.name.rsplit("-seed", 1)[0]].append(record)
    headline = records[next(iter(records))][0]["headline"]
    key = f"final_success_{headline}_step"
    random = random[f"success_{headline}"]
    lines = [
        f"# Re-evaluation: {args.episodes} episodes, env seed {args.seed} ({headline} step)",
        "",
        f"Command: `python benchmarks/compare/reeval.py {args.folder} --episodes {args.episodes}"
        f" --seed {args.seed}`. Same episodes for every run; random attack on them:"
        f" {100 * random:.1f}%.",
        "",
        "| method | success (%) mean +- std | per seed | clean victim per seed |",
        "|---|---|---|---|",
    ]
    for label, recs in records.items():
        values = np.array([100 * r[key] for r in recs])
        per_seed = ", ".join(f"s{r['seed']} {100 * r[key]:.1f}" for r in recs)
        clean = ", ".join(f"{100 * r[f'clean_success_{headline}_step']:.1f}" for r in recs)
        lines.append(
            f"| {label} | {values.mean():.1f} +- {values.std():.1f} | {per_seed} | {clean} |"
        )
    out = args.folder / f"reeval{args.episodes}-seed{args.seed}.md"
    out.write_text("\n".join(lines) + "\n")
    print(out.read_text())


if __name__ == "__main__":
    main()
