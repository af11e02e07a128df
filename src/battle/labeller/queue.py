"""The queue of queries waiting for a person, kept in the run's label store (labels.sqlite).

Three tables beside the label store's own:

* ``human_meta``: what the page shows about the run (target description, label budget, the
  scenario to render clips with, segment length);
* ``human_queries``: every query a run put to its person, with both segments (states,
  actions, teacher rewards, simulator states for the clips) and a status: ``open`` (waiting
  for answers, which may be undone), ``done`` (handed to the run, which stores it in the
  label store) or ``superseded`` (a killed run's query its resumed run had no room for);
* ``human_clicks``: one row per click, never changed: ``label`` (0: left σ⁰ preferred, 0.5
  equal, 1: right σ¹ preferred), ``skip`` (no answer) or ``undo`` (takes back the query's
  last answer). A query's answer is its last click unless that is an undo.

Every write is its own transaction (``BEGIN IMMEDIATE``), so two processes (the run and the
page's server) and two browser tabs see one order of clicks: an answer to a query that is no
longer open, or that already has an answer, is refused, so no query is labelled twice.
"""

from __future__ import annotations

import json
import math
import os
import sqlite3
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from battle.errors import BattleError
from battle.preferences.labels import FILE_NAME, float32_bytes, pair_digest
from battle.preferences.segments import SegmentPairs, Segments

_SCHEMA = """
CREATE TABLE IF NOT EXISTS human_meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS human_queries (
    id INTEGER PRIMARY KEY,
    batch INTEGER NOT NULL,
    round INTEGER NOT NULL,
    seg0 TEXT NOT NULL,
    seg1 TEXT NOT NULL,
    segments BLOB NOT NULL,
    states BLOB,
    status TEXT NOT NULL DEFAULT 'open'
);
CREATE TABLE IF NOT EXISTS human_clicks (
    id INTEGER PRIMARY KEY,
    query INTEGER NOT NULL,
    kind TEXT NOT NULL,
    label REAL,
    tab TEXT NOT NULL,
    time REAL NOT NULL
);
"""

CHOICES: dict[str, float | None] = {"left": 0.0, "right": 1.0, "equal": 0.5, "skip": None}
"""A click's choice and the label it gives (None: skipped, no answer)."""


@dataclass(frozen=True)
class Query:
    """One query of the queue, without its arrays."""

    id: int
    batch: int
    round: int
    """The label store's round the query was asked for."""
    seg0: str
    seg1: str
    status: str


def pair_arrays(pair: SegmentPairs) -> tuple[np.ndarray, ...]:
    """σ⁰'s states and actions, then σ¹'s: what :func:`pair_digest` fingerprints."""
    return pair.first.obs, pair.first.act, pair.second.obs, pair.second.act


def _pack(arrays: dict[str, np.ndarray]) -> bytes:
    """Arrays as one blob: a JSON header line (names, dtypes, shapes) and the raw bytes."""
    header = [(k, str(v.dtype), list(v.shape)) for k, v in arrays.items()]
    body = b"".join(np.ascontiguousarray(v).tobytes() for v in arrays.values())
    return json.dumps(header).encode() + b"\n" + body


def _unpack(blob: bytes) -> dict[str, np.ndarray]:
    head, _, body = blob.partition(b"\n")
    out, pos = {}, 0
    for name, dtype, shape in json.loads(head):
        size = int(np.prod(shape)) * np.dtype(dtype).itemsize
        out[name] = np.frombuffer(body[pos : pos + size], dtype=dtype).reshape(shape).copy()
        pos += size
    return out


class HumanQueue:
    """The ``human_*`` tables of ``folder/labels.sqlite`` (created when missing)."""

    def __init__(self, folder: Path, create: bool = True) -> None:
        self.path = folder / FILE_NAME
        if not create and not self.path.is_file():
            raise BattleError(f"{folder} holds no label store ({FILE_NAME}): is it a run folder?")
        folder.mkdir(parents=True, exist_ok=True)
        try:
            self._db = sqlite3.connect(self.path, timeout=30, check_same_thread=False)
            self._db.isolation_level = None  # transactions are explicit (BEGIN IMMEDIATE)
            self._db.executescript(_SCHEMA)
        except sqlite3.DatabaseError as exc:
            raise BattleError(f"cannot open label store {self.path}: {exc}") from None

    @contextmanager
    def _write(self) -> Iterator[sqlite3.Connection]:
        self._db.execute("BEGIN IMMEDIATE")
        try:
            yield self._db
        except BaseException:
            self._db.execute("ROLLBACK")
            raise
        self._db.execute("COMMIT")

    # --- run side ---------------------------------------------------------------------------

    def set_meta(self, **values: Any) -> None:
        with self._write() as db:
            for key, value in values.items():
                db.execute(
                    "INSERT OR REPLACE INTO human_meta VALUES (?, ?)", (key, json.dumps(value))
                )

    def meta(self) -> dict[str, Any]:
        rows = self._db.execute("SELECT key, value FROM human_meta").fetchall()
        return {k: json.loads(v) for k, v in rows}

    def add_batch(self, pairs: SegmentPairs, round_: int, states: tuple[Any, Any]) -> list[int]:
        """Queue one round's pairs (``states``: each side's ``(n, k, d)`` simulator states or
        None); returns their query ids."""
        names0, names1 = pairs.id_strings()
        with self._write() as db:
            batch = int(
                db.execute("SELECT COALESCE(MAX(batch) + 1, 0) FROM human_queries").fetchone()[0]
            )
            ids = []
            for i in range(len(pairs)):
                segs = {
                    f"{key}{side}": np.asarray(getattr(seg, key)[i])
                    for side, seg in enumerate((pairs.first, pairs.second))
                    for key in ("obs", "act", "rew", "ids")
                }
                sim = None
                if states[0] is not None and states[1] is not None:
                    sim = _pack({"state0": states[0][i], "state1": states[1][i]})
                cur = db.execute(
                    "INSERT INTO human_queries (batch, round, seg0, seg1, segments, states) "
                    "VALUES (?, ?, ?, ?, ?, ?)",
                    (batch, int(round_), names0[i], names1[i], _pack(segs), sim),
                )
                ids.append(int(cur.lastrowid or 0))
        return ids

    def pairs_of(self, ids: list[int]) -> SegmentPairs:
        """The stored segments of the queries ``ids``, in that order."""
        parts = [_unpack(self._row(q, "segments")) for q in ids]

        def side(s: int) -> Segments:
            return Segments(
                *(np.stack([p[f"{key}{s}"] for p in parts]) for key in ("obs", "act", "rew", "ids"))
            )

        return SegmentPairs(side(0), side(1))

    def states_of(self, query: int) -> tuple[np.ndarray, np.ndarray] | None:
        blob = self._row(query, "states")
        if blob is None:
            return None
        arrays = _unpack(blob)
        return arrays["state0"], arrays["state1"]

    def _row(self, query: int, column: str) -> Any:
        row = self._db.execute(
            f"SELECT {column} FROM human_queries WHERE id = ?", (query,)
        ).fetchone()
        if row is None:
            raise BattleError(f"no query {query} in {self.path}")
        return row[0]

    def close_queries(self, ids: list[int], status: str = "done") -> None:
        """Set the status of ``ids``: ``done`` (handed to the run), ``open`` or ``superseded``."""
        with self._write() as db:
            db.executemany(
                "UPDATE human_queries SET status = ? WHERE id = ?", [(status, q) for q in ids]
            )

    # --- reading ----------------------------------------------------------------------------

    def queries(self, status: str | None = None) -> list[Query]:
        sql = "SELECT id, batch, round, seg0, seg1, status FROM human_queries"
        rows = self._db.execute(
            sql + (" WHERE status = ?" if status else "") + " ORDER BY id",
            (status,) if status else (),
        ).fetchall()
        return [Query(*row) for row in rows]

    def answers(self, ids: list[int] | None = None) -> dict[int, float | None]:
        """Each answered query's label (None: skipped); unanswered queries are absent."""
        rows = self._db.execute(
            "SELECT c.query, c.kind, c.label FROM human_clicks c JOIN "
            "(SELECT query, MAX(id) AS last FROM human_clicks GROUP BY query) m "
            "ON c.id = m.last"
        ).fetchall()
        wanted = None if ids is None else set(ids)
        return {
            int(q): (None if kind == "skip" else float(label))
            for q, kind, label in rows
            if kind != "undo" and (wanted is None or q in wanted)
        }

    def labels_for(self, ids: list[int]) -> np.ndarray | None:
        """Labels of ``ids`` (NaN: skipped) once every one is answered, else None."""
        answers = self.answers(ids)
        if len(answers) < len(ids):
            return None
        return np.asarray([math.nan if answers[q] is None else answers[q] for q in ids])

    def stored_labels(self) -> int:
        """Queries in the label store proper (every round a run has stored)."""
        try:
            return int(self._db.execute("SELECT COUNT(*) FROM queries").fetchone()[0])
        except sqlite3.OperationalError:
            return 0

    # --- page side --------------------------------------------------------------------------

    def click(self, query: int, choice: str, tab: str) -> None:
        """Record one answer; refused (BattleError) unless the query is open and unanswered."""
        if choice not in CHOICES:
            raise BattleError(f"unknown choice {choice!r}; valid: {', '.join(CHOICES)}")
        with self._write() as db:
            self._check_open(db, query)
            if query in self.answers([query]):
                raise BattleError(f"query {query} is already answered")
            kind = "skip" if CHOICES[choice] is None else "label"
            db.execute(
                "INSERT INTO human_clicks (query, kind, label, tab, time) VALUES (?, ?, ?, ?, ?)",
                (query, kind, CHOICES[choice], tab, time.time()),
            )

    def undo(self, tab: str) -> int:
        """Take back this tab's last answer still open; returns its query id."""
        with self._write() as db:
            answers = self.answers()
            rows = db.execute(
                "SELECT c.id, c.query FROM human_clicks c JOIN human_queries q ON q.id = c.query "
                "WHERE c.tab = ? AND c.kind != 'undo' AND q.status = 'open' ORDER BY c.id DESC",
                (tab,),
            ).fetchall()
            for click, query in rows:
                last = db.execute(
                    "SELECT MAX(id) FROM human_clicks WHERE query = ?", (query,)
                ).fetchone()[0]
                if last == click and query in answers:
                    db.execute(
                        "INSERT INTO human_clicks (query, kind, label, tab, time) "
                        "VALUES (?, 'undo', NULL, ?, ?)",
                        (query, tab, time.time()),
                    )
                    return int(query)
        raise BattleError("nothing to undo: no answer of this page is still open")

    @staticmethod
    def _check_open(db: sqlite3.Connection, query: int) -> None:
        row = db.execute("SELECT status FROM human_queries WHERE id = ?", (query,)).fetchone()
        if row is None:
            raise BattleError(f"no query {query}")
        if row[0] != "open":
            raise BattleError(f"query {query} was already handed to the run")

    def export_jsonl(self, path: Path) -> int:
        """Every answered query as a file-teacher line ``{"seg0", "seg1", "label", "digest"}``
        (``null``: skipped; ``query`` is left out, as these ids are the queue's, not the label
        store's), written to a temporary name and renamed; returns the count."""
        answers = self.answers()
        done = [q for q in self.queries() if q.id in answers]
        lines = []
        for q in done:
            pair = self.pairs_of([q.id])
            blobs = [float32_bytes(x[0]) for x in pair_arrays(pair)]
            row = {"seg0": q.seg0, "seg1": q.seg1, "label": answers[q.id]}
            lines.append(json.dumps({**row, "digest": pair_digest(*blobs)}))
        tmp = path.with_name(f".{path.name}.tmp")
        tmp.write_text("".join(line + "\n" for line in lines))
        os.replace(tmp, path)
        return len(lines)

    def close(self) -> None:
        self._db.close()
