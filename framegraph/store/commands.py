"""``framegraph store check FILE|URL`` and ``store recover FILE``: never delete anything."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import InvalidInputError

__all__ = ["cmd_store_check", "cmd_store_recover"]


def cmd_store_check(args) -> int:
    """Open the store as the service would (read-only); print one line: ok or what is wrong."""
    from .check import check_files
    from .redis_store import is_redis_url

    if is_redis_url(args.file):
        return _check_redis(args.file)
    path = os.path.abspath(args.file)
    if not os.path.exists(path):
        raise InvalidInputError(f"store file {path} does not exist", field="file")
    if not os.path.isfile(path):
        raise InvalidInputError(f"{path} is not a file (a store is one SQLite file); give "
                                "the file's path", field="file")
    check_files(path)
    frames, edges = _count_rows(path)
    print(f"{path}: ok ({frames} frames, {edges} edges)")
    return 0


def _check_redis(url: str) -> int:
    """``store check redis://...``: the snapshot read as a replica reads it (nothing is
    written: a missing store is reported, not created)."""
    from ..changes import AddRobot, SetEdge
    from .redis_store import RedisStore

    store = RedisStore(url, create=False)
    try:
        version, records, _epoch, _token = store.snapshot()
    finally:
        store.close()
    frames = sum(type(c).__name__ == "AddFrame" for c in records)
    edges = sum(isinstance(c, SetEdge) for c in records)
    robots = sum(isinstance(c, AddRobot) for c in records)
    print(f"{store.location}: ok ({frames} frames, {edges} edges, {robots} robots, "
          f"version {version})")
    return 0


def _count_rows(path: str) -> tuple[int, int]:
    """Frames and edges of a checked store, read without writing anything."""
    import shutil
    import sqlite3
    import tempfile

    from ..errors import StoreError
    from .check import recovery_advice
    from .sqlite import refusals

    wal = Path(f"{path}-wal")
    # without a WAL, immutable: SQLite creates no -wal/-shm beside the file; with one, a
    # scratch copy of both is read, so even the -shm beside the original stays as it is
    scratch = tempfile.TemporaryDirectory(prefix="framegraph-check-") if wal.exists() else None
    target = Path(path)
    if scratch is not None:
        target = Path(scratch.name) / "copy.db"
        shutil.copyfile(path, target)
        shutil.copyfile(wal, f"{target}-wal")
    uri = target.resolve().as_uri() + ("?mode=ro" if scratch else "?mode=ro&immutable=1")
    try:
        db = sqlite3.connect(uri, uri=True)
        try:
            version = refusals(db, path)  # the service's own refusals, on the copy
            if version is None:
                raise StoreError(f"store file {path} is an empty SQLite database (the "
                                 "service would make it a new, empty store)", path=path)
            frames = db.execute("SELECT count(*) FROM frames").fetchone()[0]
            edges = db.execute("SELECT count(*) FROM edges").fetchone()[0]
        finally:
            db.close()
    except sqlite3.Error as exc:
        raise StoreError(f"store file {path} cannot be read: {exc}; {recovery_advice(path)}",
                         path=path) from None
    finally:
        if scratch is not None:
            scratch.cleanup()
    return frames, edges


def cmd_store_recover(args) -> int:
    """Copy what is readable into a new store file beside the original (deletes nothing)."""
    from .recover import recover
    from .redis_store import is_redis_url

    if is_redis_url(args.file):
        raise InvalidInputError("store recover copies a damaged SQLite file; a Redis store is "
                                "kept by Redis itself (its append-only file: redis-check-aof)",
                                field="file")
    out, frames, edges = recover(os.path.abspath(args.file), args.output)
    print(f"recovered {frames} frames and {edges} edges into {out}; {args.file} is untouched. "
          f"Check it ('framegraph store check {out}'), then serve it with --store {out}")
    return 0
