"""A durable store of every query and its label, in SQLite (stdlib ``sqlite3``).

One row per query put to the teacher: both segments' names, their ``(k, obs_dim)`` states
and ``(k, act_dim)`` actions as float32 blobs, the teacher's true segment returns (for
audits only), the query round and env step, and the label (``NULL`` when the teacher
skipped it). Each round's rows are committed in one transaction as soon as the teacher
answers, so a crash loses no label, and re-opening the folder reloads them all.

Budget: every query *asked* counts, labelled or skipped (B-Pref's ``total_feedback``), so
``len(store) <= budget`` always holds exactly; training uses the labelled rows only.

Replay: a resumed run shows only the queries its checkpoint had seen
(:meth:`LabelStore.hide_after`); the rounds asked after it stay hidden and come back one round
at a time (:meth:`LabelStore.reveal_round`) where the schedule asks its next rounds, so a killed run
keeps an uninterrupted run's label schedule and no teacher is asked twice. Counts, the budget
left and :meth:`LabelStore.labelled` see the shown queries only; :meth:`LabelStore.records`
sees every one.

Export (:func:`export_labels`, ``battle label export RUN``): every stored query as a line of
the file teacher's JSONL (:class:`battle.preferences.teachers.FileTeacher`), with its id,
segment names, label (``null`` when skipped) and :func:`pair_digest`, so ``--teacher file``
replays a run's labels.
"""

from __future__ import annotations

import hashlib
import json
import os
import sqlite3
from pathlib import Path
from typing import NamedTuple

import numpy as np

from battle.errors import BattleError
from battle.preferences.segments import SegmentPairs

FILE_NAME = "labels.sqlite"

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS queries (
    id INTEGER PRIMARY KEY,
    round INTEGER NOT NULL,
    step INTEGER NOT NULL,
    seg0 TEXT NOT NULL,
    seg1 TEXT NOT NULL,
    obs0 BLOB NOT NULL,
    act0 BLOB NOT NULL,
    obs1 BLOB NOT NULL,
    act1 BLOB NOT NULL,
    ret0 REAL NOT NULL,
    ret1 REAL NOT NULL,
    label REAL
);
"""


class LabelledPairs(NamedTuple):
    """The labelled queries, as arrays ready for training."""

    obs0: np.ndarray
    """(n, k, obs_dim) states of σ⁰."""
    act0: np.ndarray
    """(n, k, act_dim) actions of σ⁰."""
    obs1: np.ndarray
    """(n, k, obs_dim) states of σ¹."""
    act1: np.ndarray
    """(n, k, act_dim) actions of σ¹."""
    label: np.ndarray
    """(n,) float32 probability that σ¹ is preferred (0, 0.5 or 1)."""


def check_budget(budget: int, batch_size: int) -> None:
    """A label budget must allow at least one full query batch."""
    if batch_size < 1:
        raise BattleError(f"query batch size must be >= 1, got {batch_size}")
    if budget < batch_size:
        raise BattleError(
            f"label budget {budget} is smaller than one query batch ({batch_size}); "
            "raise max_feedback or lower queries_per_round"
        )


def pair_digest(obs0: bytes, act0: bytes, obs1: bytes, act1: bytes) -> str:
    """A query's content fingerprint: 16 hex digits of the SHA-256 of its float32 states and
    actions (σ⁰'s, then σ¹'s), as the store keeps them."""
    digest = hashlib.sha256()
    for part in (obs0, act0, obs1, act1):
        digest.update(part)
    return digest.hexdigest()[:16]


def float32_bytes(x: np.ndarray) -> bytes:
    """The bytes the store keeps of an array (float32, C order)."""
    return np.ascontiguousarray(x, dtype=np.float32).tobytes()


class LabelStore:
    """Append-only SQLite store of queries and labels in ``folder/labels.sqlite``."""

    def __init__(
        self,
        folder: Path,
        obs_dim: int,
        act_dim: int,
        segment: int,
        budget: int,
        batch_size: int,
    ) -> None:
        check_budget(budget, batch_size)
        folder.mkdir(parents=True, exist_ok=True)
        self.path = folder / FILE_NAME
        self.budget, self.batch_size = budget, batch_size
        self.shape = {"obs_dim": obs_dim, "act_dim": act_dim, "segment": segment}
        try:
            self._db = sqlite3.connect(self.path)
            with self._db:
                self._db.executescript(_SCHEMA)
                row = self._db.execute("SELECT value FROM meta WHERE key='shape'").fetchone()
                if row is None:
                    self._db.execute(
                        "INSERT INTO meta VALUES ('shape', ?)", (json.dumps(self.shape),)
                    )
        except sqlite3.DatabaseError as exc:
            raise BattleError(f"cannot open label store {self.path}: {exc}") from None
        if row is not None and json.loads(row[0]) != self.shape:
            raise BattleError(
                f"label store {self.path} holds segments of shape {json.loads(row[0])}, "
                f"this run needs {self.shape}"
            )
        self.stored = self._count("SELECT COUNT(*) FROM queries")
        """Every query in the store, shown or hidden."""
        self._shown_to = self._count("SELECT COALESCE(MAX(id), 0) FROM queries")
        self._recount()

    def _count(self, sql: str, *args: int) -> int:
        return int(self._db.execute(sql, args).fetchone()[0])

    def _recount(self) -> None:
        """Counts over the shown queries (ids up to ``_shown_to``)."""
        shown = "FROM queries WHERE id <= ?"
        self._asked = self._count(f"SELECT COUNT(*) {shown}", self._shown_to)
        self._labelled = self._count(
            f"SELECT COUNT(*) {shown} AND label IS NOT NULL", self._shown_to
        )
        self._rounds = self._count(f"SELECT COALESCE(MAX(round) + 1, 0) {shown}", self._shown_to)
        self._cache: LabelledPairs | None = None

    def hide_after(self, asked: int) -> None:
        """Show only the first ``asked`` queries (a checkpoint's); the rest wait for replay."""
        if not 0 <= asked <= self.stored:
            raise BattleError(f"cannot show {asked} queries of the {self.stored} stored")
        row = self._db.execute(
            "SELECT id FROM queries ORDER BY id LIMIT 1 OFFSET ?", (asked - 1,)
        ).fetchone()
        self._shown_to = int(row[0]) if asked > 0 and row is not None else 0
        self._recount()

    @property
    def hidden(self) -> int:
        """Stored queries not shown yet (asked after the checkpoint a run resumed from)."""
        return self.stored - self._asked

    def reveal_round(self) -> int:
        """Show the next hidden round; returns its number of queries (0 when none is hidden)."""
        row = self._db.execute(
            "SELECT round FROM queries WHERE id > ? ORDER BY id LIMIT 1", (self._shown_to,)
        ).fetchone()
        if row is None:
            return 0
        before = self._asked
        self._shown_to = self._count("SELECT MAX(id) FROM queries WHERE round = ?", int(row[0]))
        self._recount()
        return self._asked - before

    def __len__(self) -> int:
        """Queries asked so far (labelled or skipped, shown): what the budget counts."""
        return self._asked

    @property
    def remaining(self) -> int:
        """Queries the budget still allows."""
        return max(0, self.budget - self._asked)

    @property
    def rounds(self) -> int:
        """Query rounds recorded (the next round's number)."""
        return self._rounds

    @property
    def num_labelled(self) -> int:
        """Queries that carry a label."""
        return self._labelled

    def append(self, pairs: SegmentPairs, labels: np.ndarray, step: int) -> None:
        """Record one round of queries and labels (NaN = skipped), committed at once."""
        if self.hidden:
            raise BattleError(f"{self.hidden} stored queries wait for replay: reveal them first")
        labels = np.asarray(labels, dtype=np.float64).reshape(-1)
        n = len(pairs)
        if labels.shape[0] != n:
            raise BattleError(f"{labels.shape[0]} labels for {n} queries")
        if n > self.remaining:
            raise BattleError(
                f"{n} queries exceed the label budget ({self._asked} of {self.budget} used)"
            )
        ok = np.isnan(labels) | np.isin(labels, (0.0, 0.5, 1.0))
        if not ok.all():
            raise BattleError(f"labels must be 0, 0.5, 1 or NaN (skipped), got {labels[~ok]}")
        k, d_obs, d_act = self.shape["segment"], self.shape["obs_dim"], self.shape["act_dim"]
        for seg in (pairs.first, pairs.second):
            if seg.obs.shape[1:] != (k, d_obs) or seg.act.shape[1:] != (k, d_act):
                raise BattleError(
                    f"segments of shape {seg.obs.shape[1:]}/{seg.act.shape[1:]} do not fit "
                    f"the store ({k}, {d_obs})/({k}, {d_act})"
                )
        names0, names1 = pairs.id_strings()
        ret0, ret1 = pairs.first.rew.sum(1), pairs.second.rew.sum(1)

        blob = float32_bytes
        rows = [
            (
                self._rounds,
                int(step),
                names0[i],
                names1[i],
                blob(pairs.first.obs[i]),
                blob(pairs.first.act[i]),
                blob(pairs.second.obs[i]),
                blob(pairs.second.act[i]),
                float(ret0[i]),
                float(ret1[i]),
                None if np.isnan(labels[i]) else float(labels[i]),
            )
            for i in range(n)
        ]
        with self._db:
            self._db.executemany(
                "INSERT INTO queries (round, step, seg0, seg1, obs0, act0, obs1, act1, "
                "ret0, ret1, label) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)",
                rows,
            )
        self.stored += n
        self._shown_to = self._count("SELECT MAX(id) FROM queries")
        self._recount()

    def next_episode(self) -> int:
        """One more than the largest episode number any stored segment names (0 if none)."""
        names = self._db.execute("SELECT seg0, seg1 FROM queries").fetchall()
        numbers = [int(name.split(":")[0]) for row in names for name in row]
        return max(numbers, default=-1) + 1

    def labelled(self) -> LabelledPairs:
        """Every shown labelled query, in the order asked."""
        if self._cache is None:
            k, d_obs, d_act = self.shape["segment"], self.shape["obs_dim"], self.shape["act_dim"]
            rows = self._db.execute(
                "SELECT obs0, act0, obs1, act1, label FROM queries "
                "WHERE label IS NOT NULL AND id <= ? ORDER BY id",
                (self._shown_to,),
            ).fetchall()

            def arrays(col: int, d: int) -> np.ndarray:
                raw = b"".join(r[col] for r in rows)
                if len(raw) != len(rows) * k * d * 4:
                    raise BattleError(f"corrupt label store {self.path}: wrong blob sizes")
                return np.frombuffer(raw, dtype=np.float32).reshape(len(rows), k, d).copy()

            self._cache = LabelledPairs(
                arrays(0, d_obs),
                arrays(1, d_act),
                arrays(2, d_obs),
                arrays(3, d_act),
                np.asarray([r[4] for r in rows], dtype=np.float32),
            )
        return self._cache

    def records(self) -> list[dict[str, object]]:
        """Every query without arrays: ``query, round, step, seg0, seg1, ret0, ret1, label``."""
        cur = self._db.execute(
            "SELECT id, round, step, seg0, seg1, ret0, ret1, label FROM queries ORDER BY id"
        )
        keys = ("query", "round", "step", "seg0", "seg1", "ret0", "ret1", "label")
        return [dict(zip(keys, row, strict=True)) for row in cur.fetchall()]

    def export_jsonl(self, path: Path) -> dict[str, int]:
        """Write every stored query as a FileTeacher line (see :func:`export_labels`)."""
        return _write_export(self._db, path)

    def close(self) -> None:
        self._db.close()


def export_labels(run: Path, path: Path) -> dict[str, int]:
    """Write the queries of the run folder ``run``'s label store to ``path`` as file-teacher
    lines ``{"query", "seg0", "seg1", "label", "digest"}``, in the order asked (skipped
    queries: ``"label": null``); returns the counts ``queries``, ``labelled`` and ``skipped``.

    The file is written to a temporary name and renamed, so ``path`` is never half written.
    """
    db_path = run / FILE_NAME
    if not db_path.is_file():
        raise BattleError(f"{run} has no label store ({FILE_NAME}): not a run that asked labels")
    try:
        db = sqlite3.connect(f"file:{db_path}?mode=ro", uri=True)
    except sqlite3.DatabaseError as exc:
        raise BattleError(f"cannot open label store {db_path}: {exc}") from None
    try:
        return _write_export(db, path)
    finally:
        db.close()


def _write_export(db: sqlite3.Connection, path: Path) -> dict[str, int]:
    try:
        rows = db.execute(
            "SELECT id, seg0, seg1, label, obs0, act0, obs1, act1 FROM queries ORDER BY id"
        ).fetchall()
    except sqlite3.DatabaseError as exc:
        raise BattleError(f"cannot read the label store: {exc}") from None
    lines = [
        json.dumps({"query": q, "seg0": s0, "seg1": s1, "label": y, "digest": pair_digest(*blobs)})
        for q, s0, s1, y, *blobs in rows
    ]
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text("".join(line + "\n" for line in lines))
    os.replace(tmp, path)
    labelled = sum(1 for row in rows if row[3] is not None)
    return {"queries": len(rows), "labelled": labelled, "skipped": len(rows) - labelled}
