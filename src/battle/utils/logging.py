"""Metrics logs (JSONL, one object per line) and console progress."""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path
from types import TracebackType
from typing import Any

from tqdm import tqdm


class MetricsLog:
    """Append-only JSONL log of namespaced metrics (``train/...``, ``eval/...``).

    Each call to :meth:`write` appends one line and flushes, so a killed run keeps every
    line it wrote.
    """

    def __init__(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file = path.open("a")

    def write(self, step: int, **metrics: float | int | str) -> None:
        """Append ``{"step": step, **metrics}``; non-finite floats are written as null."""
        row: dict[str, Any] = {"step": step}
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
    return tqdm(
        total=total,
        desc=desc,
        initial=initial,
        disable=not enabled,
        file=sys.stderr,
        dynamic_ncols=True,
        mininterval=1.0,
    )
