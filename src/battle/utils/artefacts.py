"""What kind of artefact a folder holds, so that no command writes over another's.

battle writes four kinds of folder: a run (``battle attack``/``pbrl``, a sweep's or a
comparison's run), a victim (``battle victim train/import/export``), a sweep and a comparison
(their output folders); a refit folder lives inside a run. :func:`artefact_kind` tells them
by the files in :data:`ARTEFACTS`; :func:`claim_folder` refuses, before anything is written, a
folder that holds another kind (or files battle did not write) unless ``--force``, and
:func:`claim_file` a single-file output that would replace one of a folder's own files.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from battle.errors import BattleError

STATE_FILE = "state.json"
"""The file that marks a complete checkpoint folder."""
LOCK_FILE = ".run.lock"
"""The lock a training process holds in its run folder (:func:`battle.utils.runs.run_lock`)."""
CHECKPOINTS = ("checkpoint", "checkpoint.old")
"""A run's checkpoint folders, newest first: the previous one is kept until the next swap."""

ARTEFACTS: tuple[tuple[str, tuple[str, ...]], ...] = (
    ("victim", ("actor.safetensors", "card.json", "train_config.json")),
    ("sweep", ("sweep.json", ".sweep.lock")),
    ("comparison", ("comparison.md",)),
    (
        "run",
        (
            "scenario.json",
            *CHECKPOINTS,
            "result.json",
            "summary.json",
            "labels.sqlite",
            "metrics.jsonl",
            "run.json",
        ),
    ),
)
"""Each kind of folder battle writes and the files (or folders) that tell it: a victim folder
(``battle victim train/import/export``), a sweep or a comparison (their output folders), a run
(``battle attack``/``pbrl``/a sweep's or comparison's run). A refit folder inside a run is told
by its ``meta.json`` (``"method": "battle-refit"``)."""
FOREIGN = ("config.json", "meta.json")
"""Files battle writes into every kind of folder: in a folder of no known kind, someone
else's files that writing there would overwrite."""


def artefact_kind(folder: Path) -> tuple[str, str] | None:
    """``(kind, evidence)`` of what ``folder`` holds (see :data:`ARTEFACTS`): ``unknown`` for
    a folder of no known kind that has a :data:`FOREIGN` file; None for a missing or empty
    folder, or one with nothing a write would overwrite."""
    if not folder.is_dir():
        return None
    meta = folder / "meta.json"
    if meta.is_file():
        try:
            if json.loads(meta.read_text()).get("method") == "battle-refit":
                return "refit", "meta.json"
        except (OSError, ValueError, AttributeError):
            pass
    for kind, markers in ARTEFACTS:
        for marker in markers:
            if (folder / marker).exists():
                return kind, marker
    for name in FOREIGN:
        if (folder / name).exists():
            return "unknown", name
    return None


def claim_folder(
    folder: Path, kind: str, force: bool = False, replace_same: bool = False, has_force: bool = True
) -> bool:
    """Check that writing a ``kind`` into ``folder`` loses nothing; whether it holds one already.

    Refused (one line) unless ``force``: a folder holding another kind of artefact (or files
    of no kind battle knows), and, with ``replace_same``, one already holding a ``kind`` (a
    finished victim is not overwritten). Nothing is written or removed here; with ``force``
    the caller replaces what is there (:func:`clear_folder`). ``has_force``: whether the
    command has a ``--force`` to suggest.
    """
    found = artefact_kind(folder)
    if found is None:
        return False
    held, evidence = found
    if force:
        return held == kind
    hint = ", or --force to replace it" if has_force else ""
    if held == "unknown":
        raise BattleError(
            f"{folder} holds files battle did not write ({evidence}); give another --out{hint}"
        )
    if held != kind:
        raise BattleError(
            f"{folder} holds a {held} ({evidence}), not a {kind}; give another --out{hint}"
        )
    if replace_same:
        raise BattleError(f"{folder} already holds a {kind}; give another --out{hint}")
    return True


def clear_folder(folder: Path) -> None:
    """Empty ``folder`` for a fresh artefact (``--force``): every entry but the run lock.

    Only a folder battle wrote (:func:`artefact_kind` not ``unknown``) is emptied; in another
    the files are left, and only those the new artefact writes are replaced.
    """
    found = artefact_kind(folder)
    if found is None or found[0] == "unknown":
        return
    for entry in folder.iterdir():
        if entry.name == LOCK_FILE:
            continue
        if entry.is_dir() and not entry.is_symlink():
            shutil.rmtree(entry)
        else:
            entry.unlink()


OWN_FILES = (
    "config.json",
    "meta.json",
    "scenario.json",
    "result.json",
    "summary.json",
    "card.json",
    "sweep.json",
    "run.json",
    STATE_FILE,
)
"""Files that make up an artefact folder (a single-file output must not be one of them)."""


def claim_file(path: Path) -> None:
    """Refuse (one line) a single-file output (e.g. ``battle eval --record``) that would
    replace one of the files an artefact folder is made of (:data:`OWN_FILES`)."""
    found = artefact_kind(path.parent)
    if path.name in OWN_FILES and found is not None:
        raise BattleError(
            f"{path} is the {path.name} of a {found[0]} folder; write to another file name"
        )


__all__ = [
    "ARTEFACTS",
    "CHECKPOINTS",
    "FOREIGN",
    "LOCK_FILE",
    "OWN_FILES",
    "STATE_FILE",
    "artefact_kind",
    "claim_file",
    "claim_folder",
    "clear_folder",
]
