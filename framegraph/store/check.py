"""Checks of a store's files before SQLite reads them, and a recovery that deletes nothing.

SQLite is forgiving where a store must not be: it opens a 0-byte file as a new empty
database, reads a WAL (``<store>-wal``) only up to its first damaged frame, and reads the
main file alone when the WAL is gone. Each would serve an empty or an older graph as if it
were the store. :func:`check_files` refuses those cases, with one line that says what is
wrong and how to recover:

* a 0-byte or too-short file, or one whose header is not SQLite's;
* a WAL whose header is damaged, or in which a commit follows a damaged frame (frames
  SQLite would silently skip; a torn tail after a crash holds no commit and is fine);
* a missing or empty WAL while the main file says the store is open (see :mod:`.sqlite`:
  the store writes ``state = 'open'`` into the main file when it opens, a write that
  leaves frames in the WAL, and ``'closed'`` when it closes cleanly, and SQLite deletes
  the WAL only on a clean close);
* a WAL shorter than the store's own index of it says (``<store>-shm``, SQLite's
  WAL-index, which a process killed while serving leaves behind with the number of the
  last committed frame): the WAL was cut, and the writes past its end are gone. Without
  the index (deleted too) a WAL cut between two commits cannot be told from a whole one.

:func:`recover` copies the files aside, reads what SQLite can read of the copy, and
writes it into a new store beside the original. Nothing is ever deleted or modified.
"""

from __future__ import annotations

import os
import sqlite3
import struct
from dataclasses import dataclass
from pathlib import Path

from ..errors import StoreError

__all__ = ["check_files", "scan_wal", "wal_index", "WalScan", "SQLITE_MAGIC",
           "recovery_advice"]

SQLITE_MAGIC = b"SQLite format 3\x00"
_WAL_MAGIC = (0x377F0682, 0x377F0683)
_WAL_HEADER = 32
_FRAME_HEADER = 24


def recovery_advice(path: str) -> str:
    return (f"run 'framegraph store recover {path}' to copy what is readable into a new file "
            "beside it (nothing is deleted), or restore a backup")


@dataclass(frozen=True)
class WalScan:
    """What a WAL file holds: ``valid`` frames SQLite reads, ``lost_commits`` it would skip."""

    header_ok: bool
    page_size: int
    frames: int
    valid: int
    lost_commits: int
    salt: bytes = b""  # the header's two salts, as stored (they name the WAL's generation)


def _checksum(data: bytes, s0: int, s1: int, big: bool) -> tuple[int, int]:
    words = struct.unpack(f"{'>' if big else '<'}{len(data) // 4}I", data)
    it = iter(words)
    for x0, x1 in zip(it, it, strict=True):
        s0 = (s0 + x0 + s1) & 0xFFFFFFFF
        s1 = (s1 + x1 + s0) & 0xFFFFFFFF
    return s0, s1


def scan_wal(wal: str | os.PathLike) -> WalScan:
    """Walk a WAL file as SQLite does, and count the commits after its first bad frame.

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "x.db-wal")
    >>> _ = open(p, "wb").write(b"not a wal")
    >>> scan_wal(p).header_ok
    False
    """
    data = Path(wal).read_bytes()
    if len(data) < _WAL_HEADER:
        return WalScan(len(data) == 0, 0, 0, 0, 0)
    magic, _version, page_size, _seq, salt1, salt2, c1, c2 = struct.unpack(">8I",
                                                                           data[:_WAL_HEADER])
    big = bool(magic & 1)
    ok = magic in _WAL_MAGIC and page_size >= 512 and page_size & (page_size - 1) == 0
    if ok:
        s0, s1 = _checksum(data[:24], 0, 0, big)
        ok = (s0, s1) == (c1, c2)
    if not ok:
        return WalScan(False, 0, 0, 0, 0)
    size = _FRAME_HEADER + page_size
    frames = (len(data) - _WAL_HEADER) // size
    valid = 0
    broken = None
    for i in range(frames):
        off = _WAL_HEADER + i * size
        head = data[off:off + _FRAME_HEADER]
        _page, commit, fs1, fs2, fc1, fc2 = struct.unpack(">6I", head)
        if (fs1, fs2) != (salt1, salt2):
            broken = i
            break
        s0, s1 = _checksum(head[:8], s0, s1, big)
        s0, s1 = _checksum(data[off + _FRAME_HEADER:off + size], s0, s1, big)
        if (s0, s1) != (fc1, fc2):
            broken = i
            break
        if commit:
            valid = i + 1
    lost = 0
    if broken is not None:
        # frames of this WAL generation (same salts) that are commits, past the break:
        # transactions SQLite would never read
        for i in range(broken, frames):
            off = _WAL_HEADER + i * size
            _page, commit, fs1, fs2 = struct.unpack(">4I", data[off:off + 16])
            if (fs1, fs2) == (salt1, salt2) and commit:
                lost += 1
    return WalScan(True, page_size, frames, valid, lost, data[16:24])


_INDEX_VERSION = 3007000
_INDEX_HEADER = struct.Struct("=IIIBBHII8s8s8s")  # SQLite's WalIndexHdr, native order


def wal_index(path: str) -> tuple[int, bytes] | None:
    """``(last committed frame, salts)`` of the WAL generation that SQLite's WAL-index
    (``<path>-shm``) records, when it is readable; else None.

    Read it before the WAL itself: a live writer only adds frames after the index says so,
    or starts a new generation (new salts), so an index read first never claims more than
    the WAL read after it holds.

    Examples
    --------
    >>> import tempfile, os
    >>> wal_index(os.path.join(tempfile.mkdtemp(), "none.db")) is None
    True
    """
    try:
        with open(f"{path}-shm", "rb") as f:
            head = f.read(2 * _INDEX_HEADER.size)
    except OSError:
        return None
    if len(head) < 2 * _INDEX_HEADER.size or head[:48] != head[48:96]:
        return None  # none, or caught mid-update: no claim either way
    version, _unused, _change, init, _big, _page, mx_frame, _pages, _ck, salt, _hc = \
        _INDEX_HEADER.unpack(head[:48])
    if version != _INDEX_VERSION or not init:
        return None
    return mx_frame, salt


def _main_state(path: str) -> str | None:
    """The ``state`` the main file itself records (read without the WAL), or None."""
    try:
        uri = Path(path).resolve().as_uri() + "?mode=ro&immutable=1"
        db = sqlite3.connect(uri, uri=True)
        try:
            row = db.execute("SELECT value FROM meta WHERE key = 'state'").fetchone()
        finally:
            db.close()
    except sqlite3.Error:
        return None  # not ours or damaged: the checks SQLite makes at open will say so
    return row[0] if row else None


def check_files(path: str) -> None:
    """Raise :class:`StoreError` (one line) if the store files at ``path`` must not be read.

    A path that does not exist passes (a new store is created there).

    Examples
    --------
    >>> import tempfile, os
    >>> p = os.path.join(tempfile.mkdtemp(), "empty.db")
    >>> open(p, "wb").close()
    >>> try:
    ...     check_files(p)
    ... except StoreError as exc:
    ...     print("the file is empty (0 bytes)" in exc.message)
    True
    """
    wal = f"{path}-wal"
    if not os.path.exists(path):
        if os.path.exists(wal) and os.path.getsize(wal) > 0:
            raise StoreError(f"store file {path}: missing, but its WAL {wal} holds data; "
                             f"restore the main file from a backup", path=path)
        return
    size = os.path.getsize(path)
    if size == 0:
        if os.path.exists(wal) and os.path.getsize(wal) > 0:
            raise StoreError(f"store file {path}: the file is empty (0 bytes) but its WAL "
                             f"holds data; {recovery_advice(path)}", path=path)
        raise StoreError(f"store file {path}: the file is empty (0 bytes), so it is no store; "
                         "if you meant a new store, remove the empty file or give another "
                         "path, else restore a backup", path=path)
    with open(path, "rb") as f:
        head = f.read(100)
    if not head.startswith(SQLITE_MAGIC):
        raise StoreError(f"store file {path}: not an SQLite database (bad header); it is not "
                         "a framegraph store, or its start was overwritten: "
                         f"{recovery_advice(path)}", path=path)
    if len(head) < 100:
        raise StoreError(f"store file {path}: truncated ({size} bytes, shorter than its "
                         f"header); {recovery_advice(path)}", path=path)
    if os.path.exists(wal):
        index = wal_index(path)  # (first: see wal_index)
        scan = scan_wal(wal)
        if not scan.header_ok:
            raise StoreError(f"store file {path}: its WAL {wal} has a damaged header, so the "
                             "writes it holds would be skipped; " + recovery_advice(path),
                             path=path)
        if scan.lost_commits:
            raise StoreError(f"store file {path}: its WAL {wal} is damaged at frame "
                             f"{scan.valid + 1} and {scan.lost_commits} committed write(s) "
                             "after it would be skipped; " + recovery_advice(path), path=path)
        indexed = index[0] if index is not None and index[1] == scan.salt else None
        if scan.frames and indexed is not None and indexed > scan.valid:
            raise StoreError(f"store file {path}: its WAL {wal} was cut short: it holds "
                             f"{scan.valid} committed frame(s), but the store's WAL index "
                             f"({path}-shm) records {indexed}, so the latest writes are gone; "
                             "copy the whole -wal file back beside it, or "
                             + recovery_advice(path), path=path)
        # (an empty WAL whose index says 0 frames was reset by a TRUNCATE checkpoint,
        # e.g. a backup tool's, after everything was in the main file)
        reset = index is not None and index[0] == 0
        if scan.frames == 0 and not reset and _main_state(path) == "open":
            raise StoreError(f"store file {path}: its WAL {wal} is empty although framegraph "
                             "did not close the store cleanly, so its latest writes are gone; "
                             "copy the whole -wal file back beside it, or "
                             + recovery_advice(path), path=path)
    elif _main_state(path) == "open":
        raise StoreError(f"store file {path}: its WAL {wal} is missing although framegraph "
                         "did not close the store cleanly, so its latest writes may be gone "
                         "(was only the .db file copied?); copy the -wal file back beside it, "
                         "or (if another SQLite program opened and closed it since, which "
                         "merges the WAL) " + recovery_advice(path), path=path)


def _readable_rows(copy: str) -> tuple[list, list]:
    """Every frame and edge row SQLite can still read from ``copy`` (a scratch copy)."""
    import json

    import numpy as np

    from ..transform import Transform

    frames: list = []
    edges: list = []
    try:
        db = sqlite3.connect(copy)
    except sqlite3.Error as exc:
        raise StoreError(f"the copy of the store cannot be opened at all: {exc}") from None
    try:
        for table, sink in (("frames", frames), ("edges", edges)):
            cols = ("name, kind, description" if table == "frames"
                    else "parent, child, matrix, kind, stamp, ttl")
            try:
                rowids = [r[0] for r in db.execute(f"SELECT rowid FROM {table}")]
            except sqlite3.Error:
                rowids = []
            for rowid in rowids:
                try:
                    row = db.execute(f"SELECT {cols} FROM {table} WHERE rowid = ?",
                                     (rowid,)).fetchone()
                except sqlite3.Error:
                    continue
                if row is None:
                    continue
                if table == "edges":
                    try:
                        T = Transform(np.asarray(json.loads(row[2]), dtype=float), row[3])
                    except (ValueError, TypeError):
                        continue
                    row = (row[0], row[1], T.matrix, T.kind.value, row[4], row[5])
                sink.append(row)
    finally:
        db.close()
    return frames, edges
