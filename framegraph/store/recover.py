"""Recovering a damaged store: what can still be read, copied into a new file.

Nothing is deleted or modified; see :func:`recover`. (Apart from :mod:`.check`, which
only reads, because it writes through :class:`~framegraph.store.sqlite.SQLiteStore`.)
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from pathlib import Path

from ..errors import StoreError
from ..stamps import to_ns
from .check import _readable_rows

__all__ = ["recover"]


def recover(path: str, out: str | None = None) -> tuple[str, int, int]:
    """Copy what can be read of the store at ``path`` into a new store; nothing is deleted.

    Returns ``(new path, frames, edges)``. The new file is ``<path>.recovered-<time>.db``
    unless ``out`` is given (it must not exist). The WAL's readable frames are included.
    """
    from ..changes import AddFrame, SetEdge
    from .sqlite import SQLiteStore

    src = Path(path)
    if not src.exists():
        raise StoreError(f"store file {path} does not exist", path=path)
    out = out or f"{path}.recovered-{time.strftime('%Y%m%d-%H%M%S')}.db"
    if os.path.exists(out):
        raise StoreError(f"{out} exists already; give another --output", path=out)
    with tempfile.TemporaryDirectory(prefix="framegraph-recover-") as tmp:
        copy = Path(tmp) / "copy.db"
        shutil.copyfile(src, copy)
        wal = Path(f"{path}-wal")
        if wal.exists():
            shutil.copyfile(wal, f"{copy}-wal")
        frames, edges = _readable_rows(str(copy))
    store = SQLiteStore(out)
    try:
        changes = [AddFrame(n, k if k in ("spatial", "image") else "spatial", d)
                   for n, k, d in frames]
        known = {n for n, _k, _d in frames}
        for parent, child, matrix, kind, stamp, ttl in edges:
            if parent in known and child in known:
                # (the row's float seconds; its role, if redundant, is found again on load)
                changes.append(SetEdge(parent, child, matrix, kind,
                                       None if stamp is None else to_ns(float(stamp)), ttl))
        store.write(changes)
    finally:
        store.close()
    return out, len(frames), sum(1 for c in changes if isinstance(c, SetEdge))


