"""The session log: every event of a study session in one SQLite file (WAL).

One schema serves real sessions and simulated studies alike, so the same analysis
reads both. A *session* is one participant doing one task (in the bite-acquisition
study: eating one plate) with one method; its *events* are the recovery loop's
events (each forward pass with confidences, query, answer, execution, outcome),
written and committed as they happen (a simulated study's once per session:
:meth:`SessionLog.batch`), by episode (the ``bite`` column: episodes are
bites in that study; a live session also keeps each answer in *received_answers*
the moment it arrives); *bites* hold each episode's outcome; *questionnaires* the
four Likert answers after each method block (a simulated study's are modelled, not
answered: ``modelled`` 1); *frames* each camera frame a live robot's session saw (a PNG,
the aligned depth as zlib-compressed .npy, and where it came from), so a resume
rebuilds the session from the log: a live camera cannot be replayed. Older files gain
the empty table.

The ``meta`` table holds the ``schema_version`` the file was written with
(:data:`SCHEMA_VERSION`). A file written by a newer version of the code (a higher
schema version) is refused with :class:`SchemaVersionError` before anything is read
or written; an older one is read as it is, and migrated when opened for writing
(:data:`MIGRATIONS`; version 2 added ``questionnaires.modelled``, 0 for the rows
already there: they were real answers or empty).
"""

from __future__ import annotations

import contextlib
import json
import sqlite3
import time
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from modularhil.events import Event

SCHEMA_VERSION = 2
"""The session-log format this code writes, and the newest it reads."""
SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS sessions (
    id TEXT PRIMARY KEY,
    study TEXT,
    participant TEXT NOT NULL,
    method TEXT NOT NULL,
    plate TEXT NOT NULL,
    plate_seed INTEGER,
    interface TEXT NOT NULL,
    heterogeneity INTEGER NOT NULL DEFAULT 0,
    block INTEGER,
    started REAL NOT NULL,
    ended REAL,
    status TEXT NOT NULL DEFAULT 'running',
    config TEXT
);
CREATE TABLE IF NOT EXISTS events (
    session TEXT NOT NULL REFERENCES sessions(id),
    seq INTEGER NOT NULL,
    bite INTEGER NOT NULL,
    kind TEXT NOT NULL,
    t INTEGER NOT NULL,
    at REAL NOT NULL,
    data TEXT NOT NULL,
    PRIMARY KEY (session, seq)
);
CREATE TABLE IF NOT EXISTS bites (
    session TEXT NOT NULL REFERENCES sessions(id),
    bite INTEGER NOT NULL,
    success INTEGER NOT NULL,
    queries INTEGER NOT NULL,
    executions INTEGER NOT NULL,
    query_cost REAL NOT NULL,
    reason TEXT,
    PRIMARY KEY (session, bite)
);
CREATE TABLE IF NOT EXISTS received_answers (
    session TEXT NOT NULL REFERENCES sessions(id),
    question TEXT NOT NULL,
    module TEXT NOT NULL,
    answer TEXT NOT NULL,
    at REAL NOT NULL,
    PRIMARY KEY (session, question)
);
CREATE TABLE IF NOT EXISTS frames (
    session TEXT NOT NULL REFERENCES sessions(id),
    bite INTEGER NOT NULL,
    attempt INTEGER NOT NULL,
    image BLOB NOT NULL,
    depth BLOB,
    meta TEXT NOT NULL,
    at REAL NOT NULL,
    PRIMARY KEY (session, bite, attempt)
);
CREATE TABLE IF NOT EXISTS questionnaires (
    study TEXT NOT NULL DEFAULT '',
    participant TEXT NOT NULL,
    method TEXT NOT NULL,
    mental_physical_demand INTEGER CHECK (mental_physical_demand BETWEEN 1 AND 5),
    effort INTEGER CHECK (effort BETWEEN 1 AND 5),
    subjective_success INTEGER CHECK (subjective_success BETWEEN 1 AND 5),
    satisfaction INTEGER CHECK (satisfaction BETWEEN 1 AND 5),
    at REAL NOT NULL,
    modelled INTEGER NOT NULL DEFAULT 0,
    PRIMARY KEY (study, participant, method)
);
"""
MIGRATIONS: dict[int, tuple[str, str, str]] = {
    2: ("questionnaires", "modelled", "INTEGER NOT NULL DEFAULT 0"),
}
"""version -> (table, column, definition) added by that version."""
LIKERT = ("mental_physical_demand", "effort", "subjective_success", "satisfaction")


class SchemaVersionError(ValueError):
    """A session database this code cannot read: written by a newer version."""


def schema_version(db: sqlite3.Connection) -> int | None:
    """The ``schema_version`` a session database was written with (None: none
    recorded, e.g. a new file); :class:`SchemaVersionError` when it is not a number."""
    has_meta = db.execute(
        "SELECT 1 FROM sqlite_master WHERE type = 'table' AND name = 'meta'"
    ).fetchone()
    if has_meta is None:
        return None
    row = db.execute("SELECT value FROM meta WHERE key = 'schema_version'").fetchone()
    if row is None:
        return None
    try:
        return int(row[0])
    except (TypeError, ValueError):
        raise SchemaVersionError(
            f"unreadable session-log schema version {row[0]!r} (this code reads versions "
            f"up to {SCHEMA_VERSION})"
        ) from None


def check_schema_version(db: sqlite3.Connection, path: str | Path) -> None:
    """:class:`SchemaVersionError` unless this code reads ``db`` (module docstring)."""
    found = schema_version(db)
    if found is not None and found > SCHEMA_VERSION:
        raise SchemaVersionError(
            f"{path} is a session log of schema version {found}, written by a newer "
            f"version of modularhil; this one reads versions up to {SCHEMA_VERSION}: "
            "upgrade modularhil to open it"
        )


class NotASessionLog(ValueError):
    """A path that is not a session log this code can read (the message says why)."""


def open_read_only(path: str | Path) -> sqlite3.Connection:
    """A session log, read-only: reading a study never changes (or locks out) one being
    logged. :class:`NotASessionLog` (one line) for a missing file, a file that is not
    SQLite or not a session log, and one written by a newer version."""
    p = Path(path)
    if not p.exists():
        raise NotASessionLog(f"{p}: no such session log")
    if not p.is_file():
        raise NotASessionLog(f"{p}: not a file")
    try:
        con = sqlite3.connect(p.resolve().as_uri() + "?mode=ro", uri=True)
        check_schema_version(con, p)
        tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    except sqlite3.DatabaseError as e:
        raise NotASessionLog(f"{p}: not a session log ({e})") from None
    except SchemaVersionError as e:
        con.close()
        raise NotASessionLog(str(e)) from None
    if not {"sessions", "events"} <= tables:
        con.close()
        raise NotASessionLog(f"{p}: not a session log (no sessions or events table)")
    return con


class SessionLog:
    """Append-only writer/reader of the session database; each write is committed
    (inside :meth:`batch`: when the batch ends)."""

    def __init__(self, path: str | Path, timeout_s: float = 30.0) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.db = sqlite3.connect(self.path, timeout=timeout_s, isolation_level=None)
        try:
            check_schema_version(self.db, self.path)  # before anything is written
        except BaseException:
            self.db.close()
            raise
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.executescript(SCHEMA)
        self._migrate()
        self.db.execute(
            "INSERT OR REPLACE INTO meta VALUES ('schema_version', ?)", (str(SCHEMA_VERSION),)
        )

    def _migrate(self) -> None:
        """Bring an older file's tables up to :data:`SCHEMA_VERSION` (adding the
        columns later versions added; the version check ran first)."""
        for _version, (table, column, definition) in sorted(MIGRATIONS.items()):
            have = {r[1] for r in self.db.execute(f"PRAGMA table_info({table})")}
            if column not in have:
                self.db.execute(f"ALTER TABLE {table} ADD COLUMN {column} {definition}")

    def close(self) -> None:
        self.db.close()

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """The writes inside as one transaction, committed when the block ends (also
        on an error: what was written stays). A simulated study batches each plate
        session (thousands of events in seconds; a crash loses at most the open
        session, which the study would replay anyway); a live session does not, so
        every write of a person's session is committed as it happens. Nested: the
        outermost block commits."""
        if self.db.in_transaction:
            yield
            return
        self.db.execute("BEGIN")
        try:
            yield
        finally:
            if self.db.in_transaction:
                self.db.execute("COMMIT")

    def __enter__(self) -> SessionLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # -- writing -----------------------------------------------------------------
    def start_session(
        self,
        session: str,
        *,
        participant: str,
        method: str,
        plate: str,
        interface: str,
        plate_seed: int | None = None,
        study: str | None = None,
        heterogeneity: bool = False,
        block: int | None = None,
        config: Mapping[str, Any] | None = None,
    ) -> None:
        self.db.execute(
            "INSERT INTO sessions (id, study, participant, method, plate, plate_seed, interface,"
            " heterogeneity, block, started, config) VALUES (?,?,?,?,?,?,?,?,?,?,?)",
            (
                session,
                study,
                participant,
                method,
                plate,
                plate_seed,
                interface,
                int(heterogeneity),
                block,
                time.time(),
                json.dumps(dict(config or {})),
            ),
        )

    def event(self, session: str, bite: int, event: Event) -> None:
        """Record one loop event (call it from the loop's ``on_event``)."""
        d = event.to_dict()
        self.db.execute(
            "INSERT INTO events (session, seq, bite, kind, t, at, data) VALUES "
            "(?, (SELECT COALESCE(MAX(seq), 0) + 1 FROM events WHERE session = ?), ?, ?, ?, ?, ?)",
            (session, session, bite, event.kind, event.t, event.at, json.dumps(d)),
        )

    def bite(
        self,
        session: str,
        bite: int,
        *,
        success: bool,
        queries: int,
        executions: int,
        query_cost: float,
        reason: str = "",
    ) -> None:
        self.db.execute(
            "INSERT INTO bites VALUES (?,?,?,?,?,?,?)",
            (session, bite, int(success), queries, executions, float(query_cost), reason),
        )

    def answer_received(self, session: str, question: str, module: str, answer: Any) -> None:
        """Keep an answer the moment it arrives, before the robot has used it (so a
        crash in between does not make the person answer again)."""
        self.db.execute(
            "INSERT OR REPLACE INTO received_answers VALUES (?,?,?,?,?)",
            (session, question, module, json.dumps(answer), time.time()),
        )

    def received_answer(self, session: str, question: str) -> tuple[str, Any] | None:
        """(module, answer) received for ``question`` of ``session``, if any."""
        row = self.db.execute(
            "SELECT module, answer FROM received_answers WHERE session = ? AND question = ?",
            (session, question),
        ).fetchone()
        return None if row is None else (str(row[0]), json.loads(row[1]))

    def add_frame(
        self,
        session: str,
        bite: int,
        attempt: int,
        image_png: bytes,
        depth_npy: bytes | None,
        meta: Mapping[str, Any],
    ) -> None:
        """Keep the frame episode ``bite`` saw before attempt ``attempt`` (from 0)."""
        self.db.execute(
            "INSERT INTO frames VALUES (?,?,?,?,?,?,?)",
            (session, bite, attempt, image_png, depth_npy, json.dumps(dict(meta)), time.time()),
        )

    def frame(
        self, session: str, bite: int, attempt: int
    ) -> tuple[bytes, bytes | None, Any] | None:
        """(PNG, depth .npy or None, meta) of a kept frame, or None."""
        row = self.db.execute(
            "SELECT image, depth, meta FROM frames WHERE session=? AND bite=? AND attempt=?",
            (session, bite, attempt),
        ).fetchone()
        return None if row is None else (bytes(row[0]), row[1], json.loads(row[2]))

    def frame_count(self, session: str) -> int:
        """How many frames ``session`` has kept."""
        row = self.db.execute("SELECT COUNT(*) FROM frames WHERE session=?", (session,)).fetchone()
        return int(row[0])

    def bite_outcome(self, session: str, outcome: Mapping[str, Any]) -> None:
        """:meth:`bite` from an episode's outcome row (``bite``, ``success``,
        ``queries``, ``executions``, ``query_cost``, ``reason``)."""
        self.bite(
            session,
            int(outcome["bite"]),
            success=bool(outcome["success"]),
            queries=int(outcome["queries"]),
            executions=int(outcome["executions"]),
            query_cost=float(outcome["query_cost"]),
            reason=str(outcome["reason"]),
        )

    def end_session(self, session: str, status: str = "completed") -> None:
        self.db.execute(
            "UPDATE sessions SET ended = ?, status = ? WHERE id = ?", (time.time(), status, session)
        )

    def questionnaire(
        self,
        participant: str,
        method: str,
        scores: Mapping[str, int | None],
        study: str | None = None,
        modelled: bool = False,
    ) -> None:
        """The four Likert answers (1-5, or None where not asked) after a method block;
        ``modelled``: scores from a response model (a simulated study), not a person."""
        unknown = set(scores) - set(LIKERT)
        if unknown:
            raise ValueError(f"unknown questionnaire item {sorted(unknown)[0]!r}")
        values = []
        for k in LIKERT:
            v = scores.get(k)
            if v is not None and (isinstance(v, bool) or v not in (1, 2, 3, 4, 5)):
                raise ValueError(f"{k} must be an integer from 1 to 5, got {v!r}")
            values.append(v)
        self.db.execute(
            "INSERT OR REPLACE INTO questionnaires (study, participant, method, "
            + ", ".join(LIKERT)
            + ", at, modelled) VALUES (?,?,?,?,?,?,?,?,?)",
            (study or "", participant, method, *values, time.time(), int(modelled)),
        )

    # -- reading -------------------------------------------------------------------
    def sessions(self) -> list[dict[str, Any]]:
        cur = self.db.execute("SELECT * FROM sessions ORDER BY started, id")
        cols = [c[0] for c in cur.description]
        return [dict(zip(cols, row, strict=True)) for row in cur]

    def bites(self) -> list[dict[str, Any]]:
        cur = self.db.execute(
            "SELECT s.study, s.participant, s.method, s.plate, s.heterogeneity, b.* "
            "FROM bites b JOIN sessions s ON s.id = b.session ORDER BY s.started, b.bite"
        )
        cols = [c[0] for c in cur.description]
        return [dict(zip(cols, row, strict=True)) for row in cur]

    def session(self, session: str) -> dict[str, Any] | None:
        cur = self.db.execute("SELECT * FROM sessions WHERE id = ?", (session,))
        cols = [c[0] for c in cur.description]
        row = cur.fetchone()
        return None if row is None else dict(zip(cols, row, strict=True))

    def events_by_bite(self, session: str) -> dict[int, list[dict[str, Any]]]:
        """The session's events grouped by bite, each bite's in the order written."""
        out: dict[int, list[dict[str, Any]]] = {}
        for bite, data in self.db.execute(
            "SELECT bite, data FROM events WHERE session = ? ORDER BY seq", (session,)
        ):
            out.setdefault(int(bite), []).append(json.loads(data))
        return out

    def session_bites(self, session: str) -> list[dict[str, Any]]:
        """The recorded per-bite outcomes of ``session``, by bite."""
        cur = self.db.execute(
            "SELECT bite, success, queries, executions, query_cost, reason FROM bites "
            "WHERE session = ? ORDER BY bite",
            (session,),
        )
        cols = [c[0] for c in cur.description]
        return [dict(zip(cols, row, strict=True)) for row in cur]

    def bite_numbers(self, session: str) -> set[int]:
        """The bites of ``session`` whose outcome is recorded."""
        return {
            int(b)
            for (b,) in self.db.execute("SELECT bite FROM bites WHERE session = ?", (session,))
        }

    def has_questionnaire(self, participant: str, method: str, study: str | None = None) -> bool:
        row = self.db.execute(
            "SELECT satisfaction FROM questionnaires WHERE study = ? AND participant = ? AND "
            "method = ?",
            (study or "", participant, method),
        ).fetchone()
        return row is not None and row[0] is not None

    def events(self, session: str) -> Iterator[dict[str, Any]]:
        for (data,) in self.db.execute(
            "SELECT data FROM events WHERE session = ? ORDER BY seq", (session,)
        ):
            yield json.loads(data)

    def questionnaires(self) -> list[dict[str, Any]]:
        cur = self.db.execute("SELECT * FROM questionnaires ORDER BY study, participant, method")
        cols = [c[0] for c in cur.description]
        return [dict(zip(cols, row, strict=True)) for row in cur]
