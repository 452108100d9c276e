"""The embedded default store: SQLite (standard library), WAL mode, ``synchronous=FULL``.

What is kept: every frame (kind, description), every static edge, and the newest sample
of each dynamic edge (with its time-to-live). Older samples are transient by design, as
in tf2. Each :meth:`SQLiteStore.write` is one transaction, committed (fsync'd) before it
returns, so a write the service acknowledged survives a crash, a kill or a power cut.
"""

from __future__ import annotations

import contextlib
import json
import os
import sqlite3
import threading
from pathlib import Path

import numpy as np

from ..changes import AddFrame, Change, RemoveEdge, RemoveFrame, SetEdge
from ..errors import StoreError
from ..transform import Transform
from .check import check_files, recovery_advice

__all__ = ["SQLiteStore", "SCHEMA_VERSION"]

SCHEMA_VERSION = 1
APPLICATION = "framegraph"

_SCHEMA = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE frames (
    name TEXT PRIMARY KEY,
    kind TEXT NOT NULL CHECK (kind IN ('spatial', 'image')),
    description TEXT
);
CREATE TABLE edges (
    parent TEXT NOT NULL REFERENCES frames(name),
    child TEXT NOT NULL REFERENCES frames(name),
    matrix TEXT NOT NULL,
    kind TEXT NOT NULL,
    stamp REAL,
    ttl REAL,
    PRIMARY KEY (parent, child)
);
"""


class SQLiteStore:
    """A framegraph store in one SQLite file.

    Raises :class:`~framegraph.errors.StoreError`, naming the file, when the file is not
    a framegraph store, is corrupt or truncated, or was written by a newer schema.
    """

    def __init__(self, path: str):
        self.path = os.path.abspath(path)
        self._lock = threading.Lock()
        #: why the store cannot be written (a permission), or None when it can
        self.read_only: str | None = None
        check_files(self.path)  # what SQLite would misread: 0 bytes, bad header, damaged WAL
        denied = _permission_problem(self.path) if os.path.exists(self.path) else None
        if denied:
            self._open_read_only(denied)
            return
        try:
            self._db = sqlite3.connect(self.path, check_same_thread=False,
                                       isolation_level=None, timeout=10.0)
            self._db.execute("PRAGMA foreign_keys=ON")
            self._check_or_create()
            # only once the file is known to be ours: WAL mode rewrites the file header
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute("PRAGMA synchronous=FULL")
            self._mark("open")
        except sqlite3.Error as exc:
            denied = _permission_problem(self.path)
            if denied:
                raise StoreError(f"store file {self.path} cannot be opened: {exc} ({denied}; "
                                 "fix the permissions, or serve a copy)",
                                 path=self.path) from None
            raise StoreError(f"store file {self.path} cannot be used: {exc} (it is corrupt, "
                             "truncated or not a framegraph store; "
                             f"{recovery_advice(self.path)})", path=self.path) from None

    def _open_read_only(self, denied: str) -> None:
        """Serve a store this process may not write: reads work, every write fails (503)."""
        wal = os.path.exists(f"{self.path}-wal")
        # no WAL: the file is whole, read it as immutable (SQLite then needs no -shm)
        uri = Path(self.path).as_uri() + ("?mode=ro" if wal else "?mode=ro&immutable=1")
        try:
            self._db = sqlite3.connect(uri, uri=True, check_same_thread=False,
                                       isolation_level=None, timeout=10.0)
            self._check_or_create()
        except sqlite3.Error as exc:
            raise StoreError(f"store file {self.path} cannot be opened: {exc} ({denied}; fix "
                             "the permissions, or serve a copy)", path=self.path) from None
        self.read_only = (f"store file {self.path} is read-only ({denied}): reads work, "
                          "writes fail; fix the permissions and restart")

    def _mark(self, state: str) -> None:
        """Record ``state`` in the main file itself (checkpointed), see :mod:`.check`.

        ``'open'`` while a service holds the store: a later start that finds ``'open'``
        in the main file and no WAL beside it knows that the WAL was lost.
        """
        db = self._db
        try:
            db.execute("INSERT INTO meta VALUES ('state', ?) ON CONFLICT(key) DO UPDATE "
                       "SET value = excluded.value", (state,))
            db.execute("PRAGMA wal_checkpoint(FULL)")
        except sqlite3.OperationalError as exc:
            if "readonly" not in str(exc) and "read-only" not in str(exc):
                raise
            denied = _permission_problem(self.path)
            self.read_only = (f"store file {self.path} is read-only ({denied or exc}): reads "
                              "work, writes fail; fix the permissions and restart")

    def _check_or_create(self) -> None:
        db = self._db
        ok = db.execute("PRAGMA quick_check").fetchone()[0]
        if ok != "ok":
            # SQLite's report spans lines ("*** in database main ***\n..."): keep one line
            report = "; ".join(line.strip() for line in str(ok).splitlines()
                               if line.strip() and not line.startswith("***"))
            raise StoreError(f"store file {self.path} failed SQLite's integrity check "
                             f"({report}); it is corrupt or truncated: "
                             f"{recovery_advice(self.path)}", path=self.path)
        tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
        if not tables:
            db.execute("BEGIN IMMEDIATE")  # schema and meta in one transaction
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    db.execute(statement)
            db.execute("INSERT INTO meta VALUES ('application', ?), ('schema_version', ?)",
                       (APPLICATION, str(SCHEMA_VERSION)))
            db.execute("COMMIT")
            return
        if "meta" not in tables:
            raise StoreError(f"store file {self.path} is an SQLite database but not a "
                             f"framegraph store (tables: {', '.join(sorted(tables))})",
                             path=self.path)
        meta = dict(db.execute("SELECT key, value FROM meta"))
        if meta.get("application") != APPLICATION:
            raise StoreError(f"store file {self.path} is not a framegraph store "
                             f"(application {meta.get('application')!r})", path=self.path)
        try:
            version = int(meta.get("schema_version", "0"))
        except ValueError:
            raise StoreError(f"store file {self.path} has an unreadable schema version "
                             f"{meta.get('schema_version')!r}", path=self.path) from None
        if version > SCHEMA_VERSION:
            raise StoreError(f"store file {self.path} has schema version {version}, newer than "
                             f"this framegraph understands ({SCHEMA_VERSION}); upgrade "
                             "framegraph instead of risking a misread", path=self.path,
                             schema_version=version)
        if version < SCHEMA_VERSION:
            self._migrate(version)

    def _migrate(self, version: int) -> None:
        # No older schema has been released; a future version adds its steps here,
        # one transaction per step, each ending with the new schema_version.
        raise StoreError(f"store file {self.path} has schema version {version}, which this "
                         f"framegraph cannot migrate to {SCHEMA_VERSION}", path=self.path,
                         schema_version=version)

    # ------------------------------------------------------------------ journal
    def write(self, changes: list[Change]) -> None:
        """Commit ``changes`` as one transaction (durable on return), or nothing."""
        with self._lock:
            db = self._db
            try:
                db.execute("BEGIN IMMEDIATE")
                for c in changes:
                    self._write_one(db, c)
                db.execute("COMMIT")
            except sqlite3.Error as exc:
                if db.in_transaction:
                    db.execute("ROLLBACK")
                why = self.read_only or _permission_problem(self.path)
                raise StoreError(f"could not write to store file {self.path}: {exc}; nothing "
                                 "was changed" + (f" ({why})" if why else ""),
                                 path=self.path) from None

    @staticmethod
    def _write_one(db: sqlite3.Connection, c: Change) -> None:
        if isinstance(c, AddFrame):
            db.execute("INSERT INTO frames (name, kind, description) VALUES (?, ?, ?) "
                       "ON CONFLICT(name) DO UPDATE SET kind = excluded.kind, description = "
                       "COALESCE(excluded.description, frames.description)",
                       (c.name, c.kind, c.description))
        elif isinstance(c, SetEdge):
            matrix = json.dumps(np.asarray(c.matrix).tolist())
            db.execute(
                "INSERT INTO edges (parent, child, matrix, kind, stamp, ttl) "
                "VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT(parent, child) DO UPDATE SET "
                "matrix = excluded.matrix, kind = excluded.kind, stamp = excluded.stamp, "
                "ttl = CASE WHEN excluded.stamp IS NULL THEN NULL "
                "           ELSE COALESCE(excluded.ttl, edges.ttl) END "
                "WHERE excluded.stamp IS NULL OR edges.stamp IS NULL "
                "   OR excluded.stamp >= edges.stamp",
                (c.parent, c.child, matrix, c.kind, c.stamp, c.ttl))
        elif isinstance(c, RemoveEdge):
            db.execute("DELETE FROM edges WHERE parent = ? AND child = ?", (c.parent, c.child))
        elif isinstance(c, RemoveFrame):
            db.execute("DELETE FROM edges WHERE parent = ? OR child = ?", (c.name, c.name))
            db.execute("DELETE FROM frames WHERE name = ?", (c.name,))

    def load(self) -> list[Change]:
        """The records that rebuild the stored graph: frames first, then edges."""
        with self._lock:
            try:
                frames = self._db.execute(
                    "SELECT name, kind, description FROM frames ORDER BY name").fetchall()
                edges = self._db.execute(
                    "SELECT parent, child, matrix, kind, stamp, ttl FROM edges "
                    "ORDER BY parent, child").fetchall()
            except sqlite3.Error as exc:
                raise StoreError(f"could not read store file {self.path}: {exc}",
                                 path=self.path) from None
        out: list[Change] = [AddFrame(n, k, d) for n, k, d in frames]
        for parent, child, matrix, kind, stamp, ttl in edges:
            try:
                T = Transform(json.loads(matrix), kind)
            except (ValueError, TypeError) as exc:
                raise StoreError(f"store file {self.path} holds an unreadable transform for edge "
                                 f"{parent} -> {child}: {exc}", path=self.path) from None
            out.append(SetEdge(parent, child, T.matrix, T.kind.value, stamp, ttl))
        return out

    def close(self) -> None:
        with self._lock:
            if self.read_only is None:
                # failing, the next start finds 'open' and the WAL beside it: still fine
                with contextlib.suppress(sqlite3.Error):
                    self._mark("closed")
            self._db.close()


def _permission_problem(path: str) -> str | None:
    """A sentence if this process may not write the store file or its directory, else None.

    SQLite needs to write both: the file, and the directory for the ``-wal`` and ``-shm``
    files. (``os.access`` answers for the real user; root passes every check.)
    """
    directory = os.path.dirname(path) or "."
    if os.path.exists(path) and not os.access(path, os.W_OK):
        return f"no write permission on the file {path}"
    if not os.access(directory, os.W_OK):
        return f"no write permission on the directory {directory}"
    for side in (f"{path}-wal", f"{path}-shm"):
        if os.path.exists(side) and not os.access(side, os.W_OK):
            return f"no write permission on {side}"
    return None
