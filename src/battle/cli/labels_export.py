"""``battle label export RUN``: a run's labels as file-teacher lines, to replay or inspect."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

from battle.errors import BattleError
from battle.preferences.labels import FILE_NAME, export_labels
from battle.utils.artefacts import claim_file

EXPORT_NAME = "labels.jsonl"
"""Default file name of an export, in the run folder."""


@dataclass(frozen=True)
class LabelExportArgs:
    """Write every query of a run's label store (labels.sqlite) as a JSONL line that
    --teacher file --labels-file reads: its id, segment names, label (null: skipped) and the
    digest of its states and actions. A run with the exported run's seed and config then
    asks the same queries and gets the same labels."""

    run: str = ""
    """Run folder of battle attack or battle pbrl (one holding labels.sqlite)."""
    out: str = ""
    """JSONL file to write; empty: RUN/labels.jsonl."""
    force: bool = False
    """Write over an existing file."""


def export(args: LabelExportArgs) -> dict[str, Any]:
    run = Path(args.run)
    if not args.run or not (run / FILE_NAME).is_file():
        raise BattleError(f"{args.run or 'RUN'} holds no {FILE_NAME}: give a run folder")
    out = Path(args.out) if args.out else run / EXPORT_NAME
    if out.is_dir():
        raise BattleError(f"--out {out} is a folder; give a file name")
    claim_file(out)  # never over a file an artefact folder is made of (config.json, ...)
    if out.exists() and not args.force:
        raise BattleError(f"{out} exists; pass --force to write over it")
    out.parent.mkdir(parents=True, exist_ok=True)
    counts = export_labels(run, out)
    return {"run_folder": str(run), "labels_file": str(out), "figures": counts}


def format_export(r: dict[str, Any]) -> str:
    f = r["figures"]
    return (
        f"exported {f['queries']} queries ({f['labelled']} labelled, {f['skipped']} skipped) "
        f"of {r['run_folder']} -> {r['labels_file']}"
    )
