"""The embedded default store: SQLite (standard library), WAL mode, ``synchronous=FULL``.

What is kept: every frame (kind, description), every edge with its role, every static
edge's value, and the newest sample of each dynamic edge (its stamp in integer
nanoseconds, its time-to-live, and the wall-clock time it arrived, so that ages are true
after a restart), and every robot (its URDF and options, in the ``robots`` table,
which older stores gain when first opened). Older samples are transient by design, as in tf2. Each
:meth:`SQLiteStore.write` is one transaction, committed (fsync'd) before it
returns, so a write the service acknowledged survives a crash, a kill or a power cut.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import sqlite3
import threading
import weakref
from pathlib import Path

import numpy as np

from ..changes import (
    AddFrame,
    AddRobot,
    Change,
    ClearDynamic,
    RemoveEdge,
    RemoveFrame,
    RemoveRobot,
    RobotJointHints,
    SetEdge,
)
from ..errors import StoreError
from ..transform import Transform
from .check import check_files, recovery_advice

__all__ = ["SQLiteStore", "SCHEMA_VERSION"]

SCHEMA_VERSION = 2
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
    stamp_ns INTEGER,
    role TEXT NOT NULL DEFAULT 'tree' CHECK (role IN ('tree', 'redundant')),
    dynamic INTEGER NOT NULL DEFAULT 0,
    arrival REAL,
    PRIMARY KEY (parent, child)
);
"""
# Added without a schema bump: older framegraphs ignore the table, older stores gain it.
_ROBOTS = """CREATE TABLE IF NOT EXISTS robots (
    name TEXT PRIMARY KEY,
    urdf TEXT NOT NULL,
    options TEXT NOT NULL,
    position INTEGER NOT NULL
)"""

# version 1 -> 2: roles (every old edge is a tree edge; the graph keeps an old second
# parent or loop as redundant when it loads), exact stamps, arrival times
_MIGRATE_1 = """
ALTER TABLE edges ADD COLUMN stamp_ns INTEGER;
ALTER TABLE edges ADD COLUMN role TEXT NOT NULL DEFAULT 'tree';
ALTER TABLE edges ADD COLUMN dynamic INTEGER NOT NULL DEFAULT 0;
ALTER TABLE edges ADD COLUMN arrival REAL;
UPDATE edges SET dynamic = (stamp IS NOT NULL),
                 stamp_ns = CASE WHEN stamp IS NULL THEN NULL
                            ELSE CAST(round(stamp * 1000000000.0) AS INTEGER) END;
UPDATE meta SET value = '2' WHERE key = 'schema_version'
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
            # a refused store is left exactly as it was (a hot rollback journal, from a kill
            # during a new store's first transaction, needs the read-write connection)
            inspected = os.path.exists(self.path) and not _hot_journal(self.path)
            if inspected:
                self._inspect_read_only()
            self._db = sqlite3.connect(self.path, check_same_thread=False,
                                       isolation_level=None, timeout=10.0)
            try:
                self._db.execute("PRAGMA foreign_keys=ON")
                self._check_or_create(checked=inspected)
                self._db.execute(_ROBOTS)
                # only once the file is known to be ours: WAL mode rewrites the file header
                self._db.execute("PRAGMA journal_mode=WAL")
                self._db.execute("PRAGMA synchronous=FULL")
                self._mark("open")
            except BaseException:
                self._db.close()
                raise
            if self.read_only is None:
                # a process that ends (or drops the store) without close() still closes it
                # cleanly: else SQLite merges and deletes the WAL as the connection goes,
                # the main file keeps 'open', and the next start refuses it as a lost WAL
                self._finalizer = weakref.finalize(self, _close_at_exit, self._db,
                                                   self._lock)
        except sqlite3.Error as exc:
            denied = _permission_problem(self.path)
            if denied:
                advice = "" if "does not exist" in denied else \
                    "; fix the permissions, or serve a copy"
                raise StoreError(f"store file {self.path} cannot be opened: {exc} ({denied}"
                                 f"{advice})", path=self.path) from None
            raise StoreError(f"store file {self.path} cannot be used: {exc} (it is corrupt, "
                             "truncated or not a framegraph store; "
                             f"{recovery_advice(self.path)})", path=self.path) from None

    def _inspect_read_only(self) -> None:
        """Run the refusals of :meth:`_check_or_create` on a read-only connection first.

        SQLite checkpoints the WAL into the main file and deletes it when the last
        read-write connection closes, so a store refused on such a connection (a newer
        schema, another program's database, a main file that fails the integrity check)
        would be changed on the way out; a read-only connection never writes (and with no
        WAL beside the file, reading it as immutable makes SQLite create no -wal or -shm)."""
        wal = os.path.exists(f"{self.path}-wal")
        uri = Path(self.path).as_uri() + ("?mode=ro" if wal else "?mode=ro&immutable=1")
        db = sqlite3.connect(uri, uri=True, isolation_level=None, timeout=10.0)
        try:
            refusals(db, self.path)
        finally:
            db.close()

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
        try:
            _write_state(self._db, state)
        except sqlite3.OperationalError as exc:
            if "readonly" not in str(exc) and "read-only" not in str(exc):
                raise
            denied = _permission_problem(self.path)
            self.read_only = (f"store file {self.path} is read-only ({denied or exc}): reads "
                              "work, writes fail; fix the permissions and restart")

    def _check_or_create(self, checked: bool = False) -> None:
        """``checked``: :func:`refusals` ran on a read-only connection already (then its
        integrity check, which reads the whole file, is not run twice)."""
        db = self._db
        version = refusals(db, self.path, integrity=not checked)
        if version is None:
            db.execute("BEGIN IMMEDIATE")  # schema and meta in one transaction
            for statement in _SCHEMA.split(";"):
                if statement.strip():
                    db.execute(statement)
            db.execute("INSERT INTO meta VALUES ('application', ?), ('schema_version', ?)",
                       (APPLICATION, str(SCHEMA_VERSION)))
            db.execute("COMMIT")
        elif version < SCHEMA_VERSION:
            self._migrate(version)

    def _migrate(self, version: int) -> None:
        """Each step one transaction, ending with the new schema_version."""
        if version == 1:
            db = self._db
            db.execute("BEGIN IMMEDIATE")
            try:
                for statement in _MIGRATE_1.split(";"):
                    if statement.strip():
                        db.execute(statement)
                db.execute("COMMIT")
            except sqlite3.Error:
                db.execute("ROLLBACK")
                raise
            return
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
                for c in _coalesce(changes):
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
            dynamic = c.stamp_ns is not None
            db.execute(
                "INSERT INTO edges (parent, child, matrix, kind, stamp, ttl, stamp_ns, role, "
                "dynamic, arrival) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?) "
                "ON CONFLICT(parent, child) DO UPDATE SET "
                "matrix = excluded.matrix, kind = excluded.kind, stamp = excluded.stamp, "
                "stamp_ns = excluded.stamp_ns, dynamic = excluded.dynamic, "
                "arrival = excluded.arrival, "
                "ttl = CASE WHEN excluded.dynamic = 0 THEN NULL "
                "           ELSE COALESCE(excluded.ttl, edges.ttl) END "
                "WHERE excluded.dynamic = 0 OR edges.stamp_ns IS NULL "
                "   OR excluded.stamp_ns >= edges.stamp_ns",
                (c.parent, c.child, matrix, c.kind, c.stamp, c.ttl, c.stamp_ns, c.role,
                 int(dynamic), c.arrival))
        elif isinstance(c, ClearDynamic):
            if c.edges is None:
                db.execute("UPDATE edges SET stamp_ns = NULL, stamp = NULL WHERE dynamic = 1")
            else:
                db.executemany("UPDATE edges SET stamp_ns = NULL, stamp = NULL "
                               "WHERE dynamic = 1 AND parent = ? AND child = ?", c.edges)
        elif isinstance(c, RemoveEdge):
            db.execute("DELETE FROM edges WHERE parent = ? AND child = ?", (c.parent, c.child))
        elif isinstance(c, RemoveFrame):
            db.execute("DELETE FROM edges WHERE parent = ? OR child = ?", (c.name, c.name))
            db.execute("DELETE FROM frames WHERE name = ?", (c.name,))
        elif isinstance(c, AddRobot):
            options = {f.name: _jsonable(getattr(c, f.name)) for f in dataclasses.fields(c)
                       if f.name not in ("name", "urdf")}
            db.execute("INSERT INTO robots (name, urdf, options, position) VALUES (?, ?, ?, "
                       "(SELECT COALESCE(MAX(position), 0) + 1 FROM robots)) "
                       "ON CONFLICT(name) DO UPDATE SET urdf = excluded.urdf, "
                       "options = excluded.options, position = excluded.position",
                       (c.name, c.urdf, json.dumps(options)))
        elif isinstance(c, RemoveRobot):
            db.execute("DELETE FROM robots WHERE name = ?", (c.name,))
        elif isinstance(c, RobotJointHints):
            row = db.execute("SELECT options FROM robots WHERE name = ?", (c.name,)).fetchone()
            if row is not None:
                options = json.loads(row[0])
                options["hints"] = {**(options.get("hints") or {}), **c.positions}
                db.execute("UPDATE robots SET options = ? WHERE name = ?",
                           (json.dumps(options), c.name))

    def load(self) -> list[Change]:
        """The records that rebuild the stored graph: frames, then edges, then robots."""
        with self._lock:
            try:
                frames = self._db.execute(
                    "SELECT name, kind, description FROM frames ORDER BY name").fetchall()
                edges = self._db.execute(
                    "SELECT parent, child, matrix, kind, stamp_ns, ttl, role, dynamic, arrival "
                    "FROM edges ORDER BY (role = 'redundant'), parent, child").fetchall()
                robots = self._db.execute(
                    "SELECT name, urdf, options FROM robots ORDER BY position").fetchall()
            except sqlite3.Error as exc:
                raise StoreError(f"could not read store file {self.path}: {exc}",
                                 path=self.path) from None
        out: list[Change] = [AddFrame(n, k, d) for n, k, d in frames]
        cleared = []
        for parent, child, matrix, kind, stamp_ns, ttl, role, dynamic, arrival in edges:
            try:
                T = Transform(json.loads(matrix), kind)
            except (ValueError, TypeError) as exc:
                raise StoreError(f"store file {self.path} holds an unreadable transform for edge "
                                 f"{parent} -> {child}: {exc}", path=self.path) from None
            if dynamic and stamp_ns is None:  # a cleared history: an edge without samples
                cleared.append((parent, child))
                stamp_ns = 0
            out.append(SetEdge(parent, child, T.matrix, T.kind.value,
                               stamp_ns if dynamic else None, ttl if dynamic else None, role,
                               arrival))
        if cleared:
            out.append(ClearDynamic(tuple(cleared)))
        known = {f.name for f in dataclasses.fields(AddRobot)}
        for name, urdf, options in robots:
            try:
                opts = {k: v for k, v in json.loads(options).items() if k in known}
                if opts.get("transform") is not None:
                    opts["transform"] = Transform(opts["transform"], "rigid").matrix
            except (ValueError, TypeError, AttributeError) as exc:
                raise StoreError(f"store file {self.path} holds unreadable options for robot "
                                 f"{name!r}: {exc}", path=self.path) from None
            out.append(AddRobot(name, urdf, **opts))
        return out

    _finalizer: weakref.finalize | None = None

    def close(self) -> None:
        if self._finalizer is not None:
            self._finalizer.detach()  # closed here: nothing left for the exit to do
        with self._lock:
            _close_db(self._db, mark=self.read_only is None)


def _write_state(db: sqlite3.Connection, state: str) -> None:
    """The store's ``state`` in its meta table, checkpointed into the main file."""
    db.execute("INSERT INTO meta VALUES ('state', ?) ON CONFLICT(key) DO UPDATE "
               "SET value = excluded.value", (state,))
    db.execute("PRAGMA wal_checkpoint(FULL)")


def _close_at_exit(db: sqlite3.Connection, lock: threading.Lock) -> None:
    """What :meth:`SQLiteStore.close` does, for a store never closed: at the interpreter's
    exit, or when the store object is dropped. A lock still held after 5 s at exit (a
    write stuck in a daemon thread) is left alone, and the store with it, as before this
    hook: rather a store the next start may refuse (``framegraph store recover`` keeps
    everything) than a mark written beside a write in flight."""
    if not lock.acquire(timeout=5.0):
        return
    try:
        _close_db(db, mark=True)
    finally:
        lock.release()


def _close_db(db: sqlite3.Connection, *, mark: bool) -> None:
    """Mark the store closed (``mark``: it is writable) and close its connection. Failing
    to mark, the next start finds 'open' and the WAL beside it: still fine."""
    if mark:
        with contextlib.suppress(sqlite3.Error):
            _write_state(db, "closed")
    db.close()


def refusals(db: sqlite3.Connection, path: str, integrity: bool = True) -> int | None:
    """Raise :class:`StoreError` if the database ``db`` (the store file ``path``) must not be
    served; else its schema version (None: an empty database, to be made a store). Reads
    only: the service (before it writes anything) and ``framegraph store check`` ask it."""
    ok = db.execute("PRAGMA quick_check").fetchone()[0] if integrity else "ok"
    if ok != "ok":
        # SQLite's report spans lines ("*** in database main ***\n..."): keep one line
        report = "; ".join(line.strip() for line in str(ok).splitlines()
                           if line.strip() and not line.startswith("***"))
        raise StoreError(f"store file {path} failed SQLite's integrity check "
                         f"({report}); it is corrupt or truncated: "
                         f"{recovery_advice(path)}", path=path)
    tables = {r[0] for r in db.execute("SELECT name FROM sqlite_master WHERE type='table'")}
    if not tables:
        return None
    if "meta" not in tables:
        raise StoreError(f"store file {path} is an SQLite database but not a "
                         f"framegraph store (tables: {', '.join(sorted(tables))})",
                         path=path)
    meta = dict(db.execute("SELECT key, value FROM meta"))
    if meta.get("application") != APPLICATION:
        raise StoreError(f"store file {path} is not a framegraph store "
                         f"(application {meta.get('application')!r})", path=path)
    try:
        version = int(meta.get("schema_version", "0"))
    except ValueError:
        raise StoreError(f"store file {path} has an unreadable schema version "
                         f"{meta.get('schema_version')!r}", path=path) from None
    if version > SCHEMA_VERSION:
        raise StoreError(f"store file {path} has schema version {version}, newer than "
                         f"this framegraph understands ({SCHEMA_VERSION}); upgrade "
                         "framegraph instead of risking a misread", path=path,
                         schema_version=version)
    if version < 1:
        raise StoreError(f"store file {path} has schema version {version}, which no "
                         f"framegraph wrote; {recovery_advice(path)}", path=path,
                         schema_version=version)
    return version


def _coalesce(changes: list[Change]) -> list[Change]:
    """``changes`` with repeated samples of one dynamic edge reduced to the one the store
    keeps, so a group commit of many stream messages writes each edge once.

    Applied one by one, the edge row ends with the sample of the largest stamp (the last
    of equal ones: the upsert takes ``>=``), and a sample without a ``ttl`` keeps the
    row's. So when every record of an edge in the batch is such a sample (a stamp, no
    ttl) and nothing in the batch removes edges or frames, that one sample, written where
    the edge first appears (its frames exist by then), leaves the same row.
    """
    if len(changes) < 2 or any(isinstance(c, (RemoveEdge, RemoveFrame)) for c in changes):
        return changes
    best: dict[tuple[str, str], SetEdge | None] = {}
    for c in changes:
        if isinstance(c, SetEdge):
            key = (c.parent, c.child)
            if c.stamp is None or c.ttl is not None:
                best[key] = None  # a static value or a ttl: keep every record of this edge
            elif key not in best:
                best[key] = c
            else:
                prev = best[key]
                if prev is not None and c.stamp >= prev.stamp:
                    best[key] = c
    if all(v is None for v in best.values()) or len(best) == sum(
            isinstance(c, SetEdge) for c in changes):
        return changes
    out: list[Change] = []
    written: set = set()
    for c in changes:
        if isinstance(c, SetEdge):
            key = (c.parent, c.child)
            chosen = best[key]
            if chosen is not None:
                if key not in written:
                    written.add(key)
                    out.append(chosen)
                continue
        out.append(c)
    return out


def _jsonable(value):
    """A record field as JSON (arrays as nested lists)."""
    return value.tolist() if isinstance(value, np.ndarray) else value


def _hot_journal(path: str) -> bool:
    """Whether a rollback journal with content lies beside ``path`` (only a read-write
    connection can roll it back)."""
    try:
        return os.path.getsize(f"{path}-journal") > 0
    except OSError:
        return False


def _permission_problem(path: str) -> str | None:
    """A sentence if this process may not write the store file or its directory, else None.

    SQLite needs to write both: the file, and the directory for the ``-wal`` and ``-shm``
    files. (``os.access`` answers for the real user; root passes every check.)
    """
    directory = os.path.dirname(path) or "."
    if not os.path.isdir(directory):
        return (f"the directory {directory} does not exist; create it, or give a path in "
                "an existing one")
    if os.path.exists(path) and not os.access(path, os.W_OK):
        return f"no write permission on the file {path}"
    if not os.access(directory, os.W_OK):
        return f"no write permission on the directory {directory}"
    for side in (f"{path}-wal", f"{path}-shm"):
        if os.path.exists(side) and not os.access(side, os.W_OK):
            return f"no write permission on {side}"
    return None
