"""The robots' lock (:mod:`framegraph.robots`), which also applies what a replica's
follower queued for the robot models (:mod:`framegraph._robot_replica`)."""

from __future__ import annotations

import logging
import threading
from collections import deque

__all__ = ["ModelLock"]

log = logging.getLogger("framegraph")


class ModelLock:
    """The robots' lock (reentrant). Records a replica applied (framegraph._robot_replica)
    queue in ``pending`` and are applied in order, under it, by whoever holds it next:
    as it takes the lock and as it lets it go. So a replica's follower never waits for
    the lock, which a local write may hold while it waits for that follower."""

    def __init__(self):
        self._lock = threading.RLock()
        self._depth = 0  # the owner's holds (changed only under _lock)
        self.pending: deque = deque()
        self.drain = None  # applies one pending item (set by framegraph._robot_replica)

    def acquire(self, blocking: bool = True) -> bool:
        if not self._lock.acquire(blocking):
            return False
        self._depth += 1
        if self._depth == 1:
            self._drain()
        return True

    def release(self) -> None:
        outer = self._depth == 1
        if outer:
            self._drain()
        self._depth -= 1
        self._lock.release()
        if outer and self.pending and self.acquire(blocking=False):
            self.release()  # queued after the drain above, before the release: ours too

    def _drain(self) -> None:
        while self.pending and self.drain is not None:
            item = self.pending.popleft()
            try:
                self.drain(item)
            except Exception:  # a model left as it was: the graph holds the records
                log.exception("robot models of a replicated write")

    __enter__ = acquire

    def __exit__(self, *exc) -> None:
        self.release()
