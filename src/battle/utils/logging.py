"""Metrics logs (JSONL, one object per line) and console progress.

Everything a run prints on stderr while a progress bar is open goes through :func:`say`, which
writes the line above the bar; an error that ends a run is printed after :func:`end_progress`
has closed the open bars, so that it starts a line of its own.
"""

from __future__ import annotations

import json
import math
import sys
import time
import weakref
from pathlib import Path
from types import TracebackType
from typing import Any

from tqdm import tqdm

_BARS: weakref.WeakSet[tqdm] = weakref.WeakSet()
"""Every progress bar :func:`progress` made that has not been garbage collected."""


class MetricsLog:
    """Append-only JSONL log of namespaced metrics (``train/...``, ``eval/...``).

    Each call to :meth:`write` appends one line and flushes, so a killed run keeps every
    line it wrote. A run resumed from its checkpoint at step ``resume_from`` first drops the
    lines written after that step: they belong to steps it is about to run again, and keeping
    them would leave each of those steps twice in the log. Every line also records
    ``time``, the wall clock (Unix seconds) it was written at, so a run's pace can be read
    off its log.
    """

    def __init__(self, path: Path, resume_from: int | None = None) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        if resume_from is not None and path.exists():
            trim_after(path, resume_from)
        self._file = path.open("a")

    def write(self, step: int, **metrics: float | int | str) -> None:
        """Append ``{"step": step, "time": now, **metrics}``; non-finite floats become null."""
        row: dict[str, Any] = {"step": step, "time": round(time.time(), 1)}
        for key, value in metrics.items():
            if isinstance(value, float) and not math.isfinite(value):
                row[key] = None
            else:
                row[key] = value
        self._file.write(json.dumps(row) + "\n")
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def __enter__(self) -> MetricsLog:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()


def read_metrics(path: Path) -> list[dict[str, Any]]:
    """Every row of a metrics log (missing file: empty list)."""
    if not path.is_file():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def progress(total: int, desc: str, enabled: bool = True, initial: int = 0) -> tqdm:
    """A progress bar on stderr (so ``--json`` output on stdout stays clean)."""
    bar = tqdm(
        total=total,
        desc=desc,
        initial=initial,
        disable=not enabled,
        file=sys.stderr,
        dynamic_ncols=True,
        mininterval=1.0,
    )
    _BARS.add(bar)
    return bar


def say(message: str) -> None:
    """Print one line on stderr, above any open progress bar (never glued onto its line)."""
    tqdm.write(message, file=sys.stderr)


def end_progress() -> None:
    """Close every open progress bar, so that what is printed next starts a line of its own
    (an error that ends a run leaves its bar open)."""
    for bar in list(_BARS):
        bar.close()
    _BARS.clear()


def trim_after(path: Path, step: int) -> int:
    """Drop the lines of the JSONL log ``path`` written after ``step``; how many.

    A line cut short by a kill (not valid JSON) is dropped as well.
    """
    lines = path.read_text().splitlines(keepends=True)
    kept = [line for line in lines if (at := _step_of(line)) is not None and at <= step]
    if len(kept) < len(lines):
        path.write_text("".join(line if line.endswith("\n") else line + "\n" for line in kept))
    return len(lines) - len(kept)


def _step_of(line: str) -> int | None:
    try:
        row = json.loads(line)
    except json.JSONDecodeError:
        return None
    return int(row.get("step", 0)) if isinstance(row, dict) else None
