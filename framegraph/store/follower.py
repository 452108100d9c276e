"""The follower: one thread per replica that applies the writes of the Redis stream.

It reads the stream from the version the graph holds (``XREAD BLOCK``) and applies each
entry with :meth:`FrameGraph.apply_replicated` under the graph's write lock, in version
order, skipping the entries this replica wrote itself (already applied). It resyncs from
a fresh snapshot when

* the next entry is not the next version (the stream was trimmed past its position: a gap),
* the store went back (a version below the graph's, or a new epoch: the keys were wiped),
* an entry cannot be read.

While Redis cannot be reached it retries with a growing pause (at most 1 s) and says why
in :attr:`Follower.problem`, which ``/health`` reports as ``degraded``.
"""

from __future__ import annotations

import logging
import threading

from ..errors import FrameGraphError
from .records import loads_records

__all__ = ["Follower"]

log = logging.getLogger("framegraph.store")

BLOCK_MS = 1000  # longest XREAD wait; the thread notices stop() within about this
BATCH = 512  # entries per XREAD


class Follower(threading.Thread):
    """Applies the store's stream to ``graph``; see the module docstring."""

    def __init__(self, store, graph):
        super().__init__(name="framegraph-follower", daemon=True)
        self.store = store
        self.graph = graph
        self.problem: str | None = None
        self.resyncs = 0
        self._stopping = threading.Event()
        self._conn = None
        self._connects = 0  # connects of the follower's connection so far
        self._checked = 0  # ... of which the position was checked after the last

    def _on_connect(self, connection) -> None:
        """redis-py's hook on every connect, its own silent reconnects included (its pool
        reconnects a connection the server closed while it was idle, before the next
        command): counted, so that entries read on a new connection are never applied
        before the position is checked (a Redis restart may have lost writes)."""
        connection.on_connect()
        self._connects += 1

    @property
    def stopping(self) -> bool:
        return self._stopping.is_set()

    def stop(self, timeout: float = 5.0) -> None:
        self._stopping.set()
        if self.is_alive() and threading.current_thread() is not self:
            self.join(timeout)
        if self._conn is not None:
            self._conn.close()

    # ------------------------------------------------------------------ the loop
    def run(self) -> None:
        errors = self.store._redis_mod.RedisError
        pause = 0.05
        resync_reason: str | None = None
        while not self._stopping.is_set():
            try:
                if self._conn is None or self._connects != self._checked:
                    if self._conn is None:
                        self._conn = self.store.new_connection(on_connect=self._on_connect)
                        self._conn.ping()
                    self._checked = self._connects
                    resync_reason = resync_reason or self._check_position()
                if resync_reason is not None:
                    self._resync(resync_reason)
                    resync_reason = None
                if self.problem is not None:
                    log.warning("replica in step with %s again", self.store.location)
                self.problem = None
                pause = 0.05
                resync_reason = self._follow()
            except errors as exc:
                problem = f"waiting for Redis at {self.store.location}: {exc}"
                if problem != self.problem:  # once per outage, not once per retry
                    log.warning("replica %s", problem)
                self.problem = problem
                if self._conn is not None:
                    self._conn.close()
                    self._conn = None
                self._stopping.wait(pause)
                pause = min(pause * 2, 1.0)
            except (FrameGraphError, ValueError, KeyError) as exc:
                resync_reason = f"an unreadable stream entry ({exc})"
                self._stopping.wait(pause)
            except Exception as exc:  # never die: a dead follower is a silent split brain
                log.exception("replica follower error")
                resync_reason = f"a follower error ({type(exc).__name__}: {exc})"
                self._stopping.wait(pause)

    def _check_position(self) -> str | None:
        """After (re)connecting: why the graph cannot simply follow on, or None."""
        r, k = self._conn, self.store.keys
        # the replica's position first, both parts together (local writes move it while
        # this runs): the store's version read after it is never below it unless the
        # store went back
        applied, token = self.store.position()
        version, epoch = r.get(k["version"]), r.hget(k["meta"], "epoch")
        version = int(version or 0)
        epoch = (epoch or b"").decode()
        if epoch != self.store.epoch:
            return "the store was wiped or replaced (a new epoch)"
        if version < applied:
            return f"the store went back to version {version} (this replica had {applied})"
        if applied > 0 and token:
            # the entry of the version this replica holds must be the write it applied
            # (a store that lost writes, e.g. without appendfsync always, and took new ones
            # since, reuses their versions)
            entry = r.xrange(k["stream"], f"{applied}-0", f"{applied}-0")
            if entry and entry[0][1].get(b"w", b"").decode() != token:
                return f"the store's write at version {applied} is not the one this " \
                    "replica applied (it lost writes)"
        return None

    def _follow(self) -> str | None:
        """Apply stream entries until an error or a reason to resync (returned)."""
        r, k = self._conn, self.store.keys
        stream = k["stream"]
        while not self._stopping.is_set():
            applied = self.store.applied or 0
            reply = r.xread({stream: f"{applied}-0"}, count=BATCH, block=BLOCK_MS)
            if self._stopping.is_set() or self._connects != self._checked:
                return None  # (reconnected: the position is checked before any is applied)
            entries = reply[0][1] if reply else []
            if not entries:
                # nothing new: a stream that lost its entries (deleted) leaves the version
                # ahead with nothing to read; a version behind is a store that went back
                version = int(r.get(k["version"]) or 0)
                if version < applied:
                    return f"the store went back to version {version} (this replica had " \
                        f"{applied})"
                if version > applied and not r.xread({stream: f"{applied}-0"}, count=1):
                    return f"the stream holds no entry after version {applied}"
                continue
            for _id, fields in entries:
                v = int(fields[b"v"])
                applied = self.store.applied or 0
                if v <= applied:
                    continue  # this replica's own write, applied when it was committed
                if v != applied + 1:
                    return f"a stream gap (next entry is version {v}, this replica had " \
                        f"{applied}; the stream was trimmed past it)"
                changes = loads_records(fields[b"c"])
                token = fields.get(b"w", b"").decode()
                self.graph.apply_replicated(
                    changes, gate=lambda v=v, t=token: self.store._gate_entry(v, t))
        return None

    def _resync(self, reason: str) -> None:
        self.problem = f"resyncing from a fresh snapshot: {reason}"
        log.warning("replica %s", self.problem)
        self.store._set_applied(-1)  # every local write conflicts until the snapshot is in
        while not self._stopping.is_set():
            version, records, epoch, token = self.store.snapshot()
            if self.graph.apply_replicated(records, replace=True,
                                           gate=lambda v=version, t=token, e=epoch:
                                           self.store._gate_snapshot(v, t, e)):
                break  # (else a local write landed after the snapshot: take another)
        self.store.epoch = epoch
        self.resyncs += 1
