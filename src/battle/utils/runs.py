"""Run folders that survive a kill: atomic checkpoints and config checks on resume.

A run folder holds ``config.json``, ``scenario.json``, ``meta.json``, ``metrics.jsonl`` and
``checkpoint/``. A checkpoint is written into ``checkpoint.tmp`` and swapped in by renames,
so a crash at any moment leaves either the old or the new checkpoint readable.
``.run.lock`` is held (``flock``) while a process trains into the folder: a second process
pointed at the same folder (two comparisons or sweeps sharing an output folder) fails at
once instead of writing into the same files; the lock dies with its process.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from battle.errors import BattleError
from battle.utils.checkpoint import (
    SCHEMA_VERSION,
    read_json,
    retired_paths,
    schema_version,
    with_schema,
    write_json,
)

try:
    import fcntl
except ImportError:  # not POSIX: runs are not locked
    fcntl = None  # type: ignore[assignment]

STATE_FILE = "state.json"
LOCK_FILE = ".run.lock"


@contextmanager
def run_lock(out_dir: Path) -> Iterator[None]:
    """Hold ``out_dir/.run.lock`` for the block; refuse at once if another process holds it."""
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / LOCK_FILE, "a+") as handle:
        if fcntl is not None:
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                handle.seek(0)
                owner = handle.read().strip() or "?"
                raise BattleError(
                    f"{out_dir} is being trained by another process (pid {owner}); wait for "
                    "it to finish, or give this run another folder"
                ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(str(os.getpid()))
        handle.flush()
        try:
            yield
        finally:
            if fcntl is not None:
                fcntl.flock(handle, fcntl.LOCK_UN)


class RunClock:
    """Wall-clock seconds of a run summed over its invocations (kept in the checkpoint state).

    A resumed run counts the seconds saved with the checkpoint it resumes from, so a run
    killed and resumed reports its whole cost, and re-running a finished one adds only the
    re-run's own seconds (the work lost after its last checkpoint is not counted).
    """

    KEY = "elapsed_s"

    def __init__(self, state: Mapping[str, Any]) -> None:
        self.before = float(state.get(self.KEY, 0.0))
        """Seconds of earlier invocations, up to the checkpoint resumed from."""
        self.started = time.time()

    def elapsed(self) -> float:
        """Seconds so far, earlier invocations included."""
        return self.before + time.time() - self.started

    def stamp(self, state: dict[str, Any]) -> None:
        """Record the elapsed seconds in a checkpoint's state."""
        state[self.KEY] = round(self.elapsed(), 3)


def latest_checkpoint(out_dir: Path) -> Path | None:
    """The readable checkpoint folder of a run, if any (``.old`` survives a crash mid-swap)."""
    for name in ("checkpoint", "checkpoint.old"):
        if (out_dir / name / STATE_FILE).is_file():
            return out_dir / name
    return None


def save_checkpoint(out_dir: Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(folder)`` on a fresh folder, then swap it in as ``checkpoint/`` atomically.

    ``write`` must create ``state.json`` in the folder (that file marks a complete checkpoint).
    """
    tmp, final, old = (out_dir / n for n in ("checkpoint.tmp", "checkpoint", "checkpoint.old"))
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    write(tmp)
    if not (tmp / STATE_FILE).is_file():
        raise RuntimeError("a checkpoint writer must create state.json")
    if final.exists():
        shutil.rmtree(old, ignore_errors=True)
        final.rename(old)
    tmp.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return final


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def prepare_run_folder(
    out_dir: Path,
    config: dict[str, Any],
    scenario: Any,
    resume: bool,
    resumable: Iterable[str] = (),
    markers: Iterable[str] = ("labels.sqlite",),
) -> bool:
    """Write (or, for an existing run, check) ``config.json`` and ``scenario.json``.

    ``config.json`` gets the current ``schema_version``; a run folder of an older layout resumes
    as if its retired keys were gone (:func:`battle.utils.checkpoint.migrate_config`).

        Returns whether the folder already held a run. Resuming is refused when ``resume`` is
        False, or when the config differs in a key not named in ``resumable`` (nested keys are
        dotted, e.g. ``pebble.total_steps``) or the scenario differs.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    scen_dict: dict[str, Any] = {
        "name": scenario.name,
        "task": scenario.task,
        "options": scenario.options,
    }
    if isinstance(scenario.victim, str | Path):
        scen_dict["victim"] = str(scenario.victim)  # `battle eval` attacks the same victim
    scen = json.loads(json.dumps(scen_dict))
    new = json.loads(json.dumps(with_schema(config)))
    existing = latest_checkpoint(out_dir) is not None or any(
        (out_dir / m).is_file() for m in markers
    )
    if existing:
        if not resume:
            raise BattleError(f"{out_dir} already holds a run; resume it or pick another folder")
        if (out_dir / "config.json").is_file():
            held = read_json(out_dir / "config.json")
            old, flat_new = _flatten(held), _flatten(new)
            changed = sorted(k for k in set(old) | set(flat_new) if old.get(k) != flat_new.get(k))
            if schema_version(held, f"{out_dir}/config.json") < SCHEMA_VERSION:
                changed = [k for k in changed if k not in retired_paths()]  # migrated on load
            allowed = set(resumable)
            refused = [k for k in changed if k not in allowed]
            if refused:
                raise BattleError(
                    f"cannot resume {out_dir}: config differs in {refused} "
                    f"(only {sorted(allowed)} may change)"
                )
        if (out_dir / "scenario.json").is_file():
            held, victim = read_json(out_dir / "scenario.json"), scen.get("victim")
            held.setdefault("victim", victim)  # folders written before the victim was recorded
            if held != {**scen, "victim": victim}:
                raise BattleError(f"cannot resume {out_dir}: it was run on another scenario")
    write_json(out_dir / "config.json", new)
    write_json(out_dir / "scenario.json", scen)
    return existing
