"""A run's SQLite database: proposals, finished evaluations, worker deaths.

SQLite in WAL mode, one transaction per change, committed before the caller goes on
(before the optimizer is told), so a run killed at any moment, even by SIGKILL, loses
no finished evaluation: a row is either committed whole or not there.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sqlite3
import time
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from ._errors import TuneError
from ._objective import EvalStatus, Evaluation

__all__ = ["DB_NAME", "Record", "RunStore"]

DB_NAME = "run.sqlite"
#: Suffix of the database while it is being created.
TMP_SUFFIX = ".creating"


def remove_partial_database(db_path: Path) -> None:
    """Delete what a run killed while creating ``db_path`` leaves: the temporary database
    and SQLite's files next to it (the journal, when killed inside its transaction)."""
    tmp = db_path.with_name(db_path.name + TMP_SUFFIX)
    for sidecar in ("", "-journal", "-wal", "-shm"):
        tmp.with_name(tmp.name + sidecar).unlink(missing_ok=True)
#: Status of a proposed evaluation that has not finished (yet).
PENDING = "pending"
_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS evaluations (
    call INTEGER PRIMARY KEY,
    batch INTEGER NOT NULL,
    weights TEXT NOT NULL,
    seed INTEGER NOT NULL,
    status TEXT NOT NULL,
    cost REAL,
    tracking REAL,
    penalty REAL,
    fell INTEGER,
    wall_time REAL,
    attempts INTEGER NOT NULL DEFAULT 0,
    message TEXT NOT NULL DEFAULT '',
    info TEXT NOT NULL DEFAULT '{}',
    episode TEXT,
    proposed_at REAL NOT NULL,
    finished_at REAL
);
CREATE TABLE IF NOT EXISTS events (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    call INTEGER NOT NULL,
    attempt INTEGER NOT NULL,
    kind TEXT NOT NULL,
    message TEXT NOT NULL,
    time REAL NOT NULL
);
"""


@dataclasses.dataclass(frozen=True, kw_only=True)
class Record:
    """One row of the evaluations table.

    Attributes:
        call: evaluation index, 0 = the start point.
        batch: index of the optimizer batch the point was proposed in.
        weights: the tuned weights {name: value}.
        seed: the evaluation's seed.
        status: an `EvalStatus` once finished, None while pending.
        cost, tracking, penalty: J and its two parts (None while pending).
        fell: the robot fell (or the evaluation failed and was scored as a fall).
        wall_time: wall time of the evaluation. [s]
        attempts: how many times it was submitted.
        message: why it failed, if it did.
        info: the episode summary and other JSON-able facts.
        episode: episode log file, relative to the run directory, if saved.
    """

    call: int
    batch: int
    weights: dict[str, float]
    seed: int
    status: EvalStatus | None
    cost: float | None
    tracking: float | None
    penalty: float | None
    fell: bool | None
    wall_time: float | None
    attempts: int
    message: str
    info: dict[str, Any]
    episode: str | None

    @property
    def finished(self) -> bool:
        return self.status is not None

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["status"] = self.status.value if self.status is not None else PENDING
        return d


class RunStore:
    """The database of one run directory.

    Args:
        path: the database file.
        create: create it (it must not exist) rather than open an existing one.
    """

    def __init__(
        self, path: str | Path, *, create: bool, meta: Mapping[str, Any] | None = None
    ) -> None:
        self.path = Path(path)
        if create:
            if self.path.exists():
                raise TuneError(f"{self.path} already exists")
            self._create(meta or {})
        elif not self.path.is_file():
            raise TuneError(f"{self.path}: no run database there")
        self._db = sqlite3.connect(self.path, isolation_level=None, timeout=30.0)
        self._db.execute("PRAGMA journal_mode=WAL")
        self._db.execute("PRAGMA synchronous=FULL")
        tables = {r[0] for r in self._db.execute("SELECT name FROM sqlite_master")}
        if not {"meta", "evaluations", "events"} <= tables:
            self._db.close()
            raise TuneError(f"{self.path} is not a robustwalk run database")

    def _create(self, meta: Mapping[str, Any]) -> None:
        """Build the schema and meta under a temporary name, then rename: a database
        that exists is complete, even if the process is killed while creating it."""
        tmp = self.path.with_name(self.path.name + TMP_SUFFIX)
        remove_partial_database(self.path)
        db = sqlite3.connect(tmp, isolation_level=None)
        try:
            db.executescript(_SCHEMA)
            db.execute("BEGIN")
            db.executemany(
                "INSERT INTO meta (key, value) VALUES (?, ?)",
                [(k, json.dumps(v)) for k, v in meta.items()],
            )
            db.execute("COMMIT")
        finally:
            db.close()
        os.replace(tmp, self.path)

    def close(self) -> None:
        self._db.close()

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- meta ---------------------------------------------------------------------
    def set_meta(self, values: Mapping[str, Any]) -> None:
        with self._transaction():
            self._db.executemany(
                "INSERT OR REPLACE INTO meta (key, value) VALUES (?, ?)",
                [(k, json.dumps(v)) for k, v in values.items()],
            )

    def meta(self) -> dict[str, Any]:
        return {k: json.loads(v) for k, v in self._db.execute("SELECT key, value FROM meta")}

    # -- evaluations --------------------------------------------------------------
    def propose(self, batch: int, items: Iterable[tuple[int, Mapping[str, float], int]]) -> None:
        """Record a batch of proposals (call, weights, seed) as pending, in one transaction."""
        now = time.time()
        with self._transaction():
            self._db.executemany(
                "INSERT OR IGNORE INTO evaluations (call, batch, weights, seed, status, "
                "proposed_at) VALUES (?, ?, ?, ?, ?, ?)",
                [
                    (call, batch, json.dumps(dict(w)), int(seed), PENDING, now)
                    for call, w, seed in items
                ],
            )

    def finish(
        self, call: int, evaluation: Evaluation, *, attempts: int, episode: str | None
    ) -> None:
        """Commit one finished evaluation."""
        e = evaluation
        with self._transaction():
            cur = self._db.execute(
                "UPDATE evaluations SET status=?, cost=?, tracking=?, penalty=?, fell=?, "
                "wall_time=?, attempts=?, message=?, info=?, episode=?, finished_at=? "
                "WHERE call=?",
                (
                    e.status.value,
                    float(e.cost),
                    float(e.tracking),
                    float(e.penalty),
                    int(bool(e.fell)),
                    float(e.wall_time),
                    int(attempts),
                    e.message,
                    json.dumps(e.info, default=_json_default),
                    episode,
                    time.time(),
                    int(call),
                ),
            )
            if cur.rowcount != 1:
                raise TuneError(f"evaluation {call} was never proposed")

    def log_event(self, call: int, attempt: int, kind: str, message: str) -> None:
        with self._transaction():
            self._db.execute(
                "INSERT INTO events (call, attempt, kind, message, time) VALUES (?, ?, ?, ?, ?)",
                (int(call), int(attempt), kind, message, time.time()),
            )

    def events(self) -> list[dict[str, Any]]:
        cur = self._db.execute("SELECT call, attempt, kind, message, time FROM events ORDER BY id")
        return [
            dict(zip(("call", "attempt", "kind", "message", "time"), r, strict=True)) for r in cur
        ]

    def records(self) -> list[Record]:
        """Every row, by call index."""
        cur = self._db.execute(
            "SELECT call, batch, weights, seed, status, cost, tracking, penalty, fell, "
            "wall_time, attempts, message, info, episode FROM evaluations ORDER BY call"
        )
        out = []
        for r in cur:
            status = None if r[4] == PENDING else EvalStatus(r[4])
            out.append(
                Record(
                    call=r[0],
                    batch=r[1],
                    weights=json.loads(r[2]),
                    seed=r[3],
                    status=status,
                    cost=r[5],
                    tracking=r[6],
                    penalty=r[7],
                    fell=None if r[8] is None else bool(r[8]),
                    wall_time=r[9],
                    attempts=r[10],
                    message=r[11],
                    info=json.loads(r[12]),
                    episode=r[13],
                )
            )
        return out

    def _transaction(self):
        return _Transaction(self._db)


class _Transaction:
    def __init__(self, db: sqlite3.Connection) -> None:
        self._db = db

    def __enter__(self) -> None:
        self._db.execute("BEGIN IMMEDIATE")

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self._db.execute("COMMIT")
        else:
            self._db.execute("ROLLBACK")


def _json_default(value: Any) -> Any:
    try:
        import numpy as np

        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, np.ndarray):
            return value.tolist()
    except ImportError:  # pragma: no cover
        pass
    if isinstance(value, Path):
        return str(value)
    if hasattr(value, "value"):
        return value.value
    raise TypeError(f"not JSON-able: {value!r}")
