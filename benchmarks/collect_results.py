"""Copy the result records of every committed benchmark run into ``benchmarks/results/``.

One JSON file per record, named after the run folder's path under ``benchmarks/`` (slashes
become ``__``):

- every run folder's ``result.json`` (the run's own final evaluation);
- every re-evaluation of a finished run saved from ``battle eval --json`` (files named
  ``*eval30*.json``, beside the run or naming it in ``run_folder``), turned into the same
  record by :func:`battle.attacks.records.evaluation_record` (the run's fields, the
  re-evaluation's success figures, episodes, eval seed and snapshot step; ``git_revision``
  is ``unknown`` where the evaluation did not record it); where ``battle eval --record``
  wrote that record beside the run (``record-<name>.json``), it is copied instead.

Usage: .venv/bin/python benchmarks/collect_results.py   (re-run after adding runs; it
rewrites the JSON files of benchmarks/results/ from scratch.)
"""

from __future__ import annotations

import json
import shutil
import subprocess
from pathlib import Path
from typing import Any

from battle.attacks.records import evaluation_record

BENCH = Path(__file__).resolve().parent
RESULTS = BENCH / "results"


def committed() -> set[Path] | None:
    """The files of ``benchmarks/`` git tracks (committed or staged); ``None`` outside a git
    checkout, where every file on disk counts. A run still going (untracked) gives no record."""
    try:
        out = subprocess.run(
            ["git", "ls-files", "-z", "--", "."],
            cwd=BENCH,
            capture_output=True,
            check=True,
            text=True,
        ).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    return {(BENCH / name).resolve() for name in out.split("\0") if name}


def flat_name(path: Path) -> str:
    return "__".join(path.relative_to(BENCH).parts)


def find_run(eval_file: Path, figures_run: str, tracked: set[Path] | None) -> Path | None:
    """The committed run folder an evaluation file belongs to: its own, or the one it names."""

    def is_run(folder: Path) -> bool:
        result = folder / "result.json"
        return result.is_file() and (tracked is None or result.resolve() in tracked)

    if is_run(eval_file.parent):
        return eval_file.parent
    name = Path(figures_run).name
    for candidate in (eval_file.parent / name, Path(figures_run)):
        if is_run(candidate) and BENCH in candidate.resolve().parents:
            return candidate
    return None


def _once(files: list[Path], tracked: set[Path] | None) -> list[Path]:
    """The committed ``files`` without those reached again through a symlinked folder (a
    comparison that links a run kept elsewhere): one record per real file, its real path."""
    seen: set[Path] = set()
    kept = []
    for f in sorted(files, key=lambda f: (f.resolve() != f.absolute(), str(f))):
        if tracked is not None and f.resolve() not in tracked:
            continue
        if f.resolve() not in seen:
            seen.add(f.resolve())
            kept.append(f)
    return sorted(kept)


def main() -> None:
    RESULTS.mkdir(exist_ok=True)
    for old in RESULTS.glob("*.json"):
        old.unlink()
    tracked = committed()
    found = _once([p for p in BENCH.rglob("result.json") if RESULTS not in p.parents], tracked)
    runs = [p.parent for p in found]
    for run in runs:
        shutil.copyfile(run / "result.json", RESULTS / f"{flat_name(run)}.json")
    evaluations = 0
    records = _once(list(BENCH.rglob("record-*.json")), tracked)  # from battle eval --record
    for record_file in records:
        if RESULTS in record_file.parents or not (record_file.parent / "result.json").is_file():
            continue
        stem = record_file.stem.removeprefix("record-")
        shutil.copyfile(record_file, RESULTS / f"{flat_name(record_file.parent)}__{stem}.json")
        evaluations += 1
    for eval_file in _once(list(BENCH.rglob("*eval30*.json")), tracked):
        recorded = eval_file.parent / f"record-{eval_file.name}"
        if RESULTS in eval_file.parents or eval_file.name.startswith("record-"):
            continue
        if recorded.exists():  # battle eval --record wrote it (copied above)
            continue
        data: dict[str, Any] = json.loads(eval_file.read_text())
        figures = data.get("figures")
        if not isinstance(figures, dict) or "attack" not in figures:
            continue
        owner = find_run(eval_file, str(data.get("run_folder", "")), tracked)
        if owner is None:
            print(f"skipped {eval_file.relative_to(BENCH)}: its run folder is not committed")
            continue
        record = evaluation_record(
            json.loads((owner / "result.json").read_text()),
            figures,
            figures.get("eval_seed"),
            figures.get("snapshot_step"),
            git_rev=str(data.get("git_revision", "unknown")),
        )
        record["evaluation_file"] = str(eval_file.relative_to(BENCH))
        name = f"{flat_name(owner)}__{eval_file.stem}.json"
        (RESULTS / name).write_text(json.dumps(record, indent=2, sort_keys=True) + "\n")
        evaluations += 1
    print(f"{len(runs)} run records and {evaluations} re-evaluation records in {RESULTS}")


if __name__ == "__main__":
    main()
