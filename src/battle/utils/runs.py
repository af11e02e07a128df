"""Run folders that survive a kill: atomic checkpoints and config checks on resume.

A run folder holds ``config.json``, ``scenario.json``, ``meta.json``, ``metrics.jsonl`` and
``checkpoint/``. A checkpoint is written into ``checkpoint.tmp`` and swapped in by renames;
the one it replaces stays as ``checkpoint.old/`` until the next swap, so a crash at any moment,
or a file of the newest found truncated later, leaves a complete checkpoint to go on from
(:func:`latest_checkpoint` says on stderr when it falls back). Before anything is written,
:func:`~battle.utils.artefacts.claim_folder` refuses a folder that holds another kind of
artefact; a rerun that cannot resume says how to start over (``--force`` or another ``--out``).
``.run.lock`` is held (``flock``) while a process trains into the folder: a second process
pointed at the same folder (two comparisons or sweeps sharing an output folder) fails at
once instead of writing into the same files; the lock dies with its process.
"""

from __future__ import annotations

import json
import os
import shutil
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

from battle.errors import BattleError
from battle.utils.artefacts import CHECKPOINTS, LOCK_FILE, STATE_FILE, claim_folder, clear_folder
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


_WARNED: set[Path] = set()


def _safetensors_problem(path: Path) -> str | None:
    """Why the safetensors file ``path`` is unreadable (truncated, bad header), or None.

    Reads only the header: its tensors' byte ranges must end where the file ends.
    """
    try:
        size = path.stat().st_size
        with open(path, "rb") as handle:
            head = handle.read(8)
            if len(head) < 8:
                return f"{path.name} is truncated ({size} bytes)"
            length = int.from_bytes(head, "little")
            if length > size - 8:
                return f"{path.name} is truncated ({size} bytes, header of {length})"
            header = json.loads(handle.read(length))
        ends = [int(v["data_offsets"][1]) for k, v in header.items() if k != "__metadata__"]
    except (OSError, ValueError, TypeError, KeyError, IndexError) as exc:
        return f"{path.name} is unreadable ({type(exc).__name__})"
    expected = 8 + length + max(ends, default=0)
    if expected != size:
        return f"{path.name} is truncated ({size} bytes, {expected} expected)"
    return None


def checkpoint_problem(folder: Path) -> str | None:
    """Why the checkpoint ``folder`` cannot be resumed from (no or corrupt ``state.json``, a
    truncated safetensors file), or None when it is complete."""
    state = folder / STATE_FILE
    if not state.is_file():
        return f"it has no {STATE_FILE}"
    try:
        if not isinstance(json.loads(state.read_text()), dict):
            return f"its {STATE_FILE} is not a JSON object"
    except (OSError, ValueError):
        return f"its {STATE_FILE} is corrupt"
    for path in sorted(folder.glob("*.safetensors")):
        problem = _safetensors_problem(path)
        if problem is not None:
            return problem
    return None


def latest_checkpoint(out_dir: Path) -> Path | None:
    """The newest complete checkpoint folder of a run (None: the run has none).

    When ``checkpoint/`` is incomplete or corrupt (see :func:`checkpoint_problem`) the
    previous one, ``checkpoint.old/``, is used, with one line on stderr (once per folder);
    when no checkpoint folder is complete but one exists, the run cannot go on: an error.
    """
    problems: list[str] = []
    for name in CHECKPOINTS:
        folder = out_dir / name
        if not folder.is_dir():
            continue
        problem = checkpoint_problem(folder)
        if problem is None:
            if problems and folder.resolve() not in _WARNED:
                _WARNED.add(folder.resolve())
                step = json.loads((folder / STATE_FILE).read_text()).get("step", "?")
                print(
                    f"battle: {problems[0]}; using the previous checkpoint {folder} (step {step})",
                    file=sys.stderr,
                    flush=True,
                )
            return folder
        problems.append(f"{folder} is incomplete or corrupt: {problem}")
    if problems:
        raise BattleError(
            f"{'; '.join(problems)}; no complete checkpoint to go on from "
            f"(start over with --force, or remove {out_dir})"
        )
    return None


def keep_from_checkpoint(out_dir: Path, names: Iterable[str], kept: str) -> Path | None:
    """Copy the files ``names`` that the run's last checkpoint holds into ``out_dir/kept/``
    (replacing an older copy), so a finished run stays usable without its git-ignored
    checkpoint; without a checkpoint, or with none of the files in it, the copy already there
    stands. Returns the kept folder (None: none)."""
    folder = out_dir / kept
    ckpt = latest_checkpoint(out_dir)
    present = [n for n in names if ckpt is not None and (ckpt / n).is_file()]
    if ckpt is None or not present:
        return kept_folder(out_dir, kept)
    staging = out_dir / f"{kept}.tmp"
    shutil.rmtree(staging, ignore_errors=True)
    staging.mkdir()
    for name in present:
        shutil.copy2(ckpt / name, staging / name)
    shutil.rmtree(folder, ignore_errors=True)
    staging.rename(folder)
    return folder


def kept_folder(out_dir: Path, kept: str) -> Path | None:
    """``out_dir/kept/`` if :func:`keep_from_checkpoint` left files there, else None."""
    folder = out_dir / kept
    return folder if folder.is_dir() and any(folder.iterdir()) else None


def save_checkpoint(out_dir: Path, write: Callable[[Path], None]) -> Path:
    """Call ``write(folder)`` on a fresh folder, then swap it in as ``checkpoint/``.

    ``write`` must create ``state.json`` in the folder (that file marks a complete checkpoint).
    The checkpoint it replaces stays as ``checkpoint.old/`` until the next swap, so a file of
    the new one found truncated later (a full disk, a crash before the data reached it) falls
    back to the previous one (:func:`latest_checkpoint`) instead of ending the run.
    """
    tmp, final, old = (out_dir / n for n in ("checkpoint.tmp", *CHECKPOINTS))
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    write(tmp)
    problem = checkpoint_problem(tmp)
    if problem is not None:
        raise RuntimeError(f"a checkpoint writer left an incomplete checkpoint: {problem}")
    if final.exists():
        if checkpoint_problem(final) is None or not old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
            final.rename(old)
        else:  # keep the complete previous one; drop the corrupt newest
            shutil.rmtree(final)
    tmp.rename(final)
    return final


START_OVER = "to start over, rerun with --force (it deletes the run) or give another --out"
"""How a refused rerun into a run folder starts over (the end of its error line)."""


def victim_record(ref: Any) -> dict[str, str]:
    """The victim fields of ``scenario.json`` (:func:`battle.victims.store.victim_record`)."""
    from battle.victims.store import victim_record as record

    return record(ref)


def same_scenario(held: dict[str, Any], new: dict[str, Any]) -> bool:
    """Whether a run folder's ``scenario.json`` (``held``) describes the scenario ``new``.

    The victims are the same when their weights' sha256 match (a moved folder is the same
    victim), else when their references resolve alike; folders written before the victim was
    recorded match any victim.
    """
    victim_keys = ("victim", "victim_sha256")
    if {k: v for k, v in held.items() if k not in victim_keys} != {
        k: v for k, v in new.items() if k not in victim_keys
    }:
        return False
    if "victim" not in held or held["victim"] == new.get("victim"):
        return held.get("victim_sha256", "") in ("", new.get("victim_sha256", ""))
    if held.get("victim_sha256") and new.get("victim_sha256"):
        return bool(held["victim_sha256"] == new["victim_sha256"])
    return victim_record(held["victim"]).get("victim") == new.get("victim")


def _flatten(d: dict[str, Any], prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, dict):
            out.update(_flatten(v, key + "."))
        else:
            out[key] = v
    return out


def scenario_record(scenario: Any) -> dict[str, Any]:
    """What ``scenario.json`` holds: name, task, options and the victim (``battle eval``
    attacks the same victim), as JSON would read it back."""
    record: dict[str, Any] = {
        "name": scenario.name,
        "task": scenario.task,
        "options": scenario.options,
    }
    record.update(victim_record(scenario.victim))
    return dict(json.loads(json.dumps(record)))


def finished_unchanged(out_dir: Path, config: dict[str, Any], scenario: Any) -> bool:
    """Whether ``out_dir`` holds a finished run (``result.json`` and ``summary.json``) of
    exactly this config and scenario: nothing is left to train, and training again would only
    redo its final evaluation and add that time to its wall-clock."""
    files = ("result.json", "summary.json", "config.json", "scenario.json")
    if not all((out_dir / name).is_file() for name in files):
        return False
    held = read_json(out_dir / "config.json")
    return held == json.loads(json.dumps(with_schema(config))) and same_scenario(
        read_json(out_dir / "scenario.json"), scenario_record(scenario)
    )


def prepare_run_folder(
    out_dir: Path,
    config: dict[str, Any],
    scenario: Any,
    resume: bool,
    resumable: Iterable[str] = (),
    markers: Iterable[str] = ("labels.sqlite",),
    force: bool = False,
) -> bool:
    """Write (or, for an existing run, check) ``config.json`` and ``scenario.json``.

    ``config.json`` gets the current ``schema_version``; a run folder of an older layout resumes
    as if its retired keys were gone (:func:`battle.utils.checkpoint.migrate_config`).

        Returns whether the folder already held a run. Resuming is refused when ``resume`` is
        False, or when the config differs in a key not named in ``resumable`` (nested keys are
        dotted, e.g. ``pebble.total_steps``) or the scenario differs. ``force`` starts over:
        the folder's run is deleted first. A folder holding another kind of artefact is refused
        (:func:`claim_folder`).
    """
    claim_folder(out_dir, "run", force)
    if force:
        clear_folder(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    scen = scenario_record(scenario)
    new = json.loads(json.dumps(with_schema(config)))
    existing = any((out_dir / n).is_dir() for n in CHECKPOINTS) or any(
        (out_dir / m).is_file() for m in markers
    )
    if existing:
        if not resume:
            raise BattleError(f"{out_dir} already holds a run; resume it, or {START_OVER}")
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
                    f"(only {sorted(allowed)} may change); {START_OVER}"
                )
        if (out_dir / "scenario.json").is_file():
            held = read_json(out_dir / "scenario.json")
            if not same_scenario(held, scen):
                raise BattleError(
                    f"cannot resume {out_dir}: it was run on another scenario; {START_OVER}"
                )
    write_json(out_dir / "config.json", new)
    write_json(out_dir / "scenario.json", scen)
    return existing
