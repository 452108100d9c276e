"""Staged uploads: a batch bigger than ``max_batch``, sent in parts, applied as one write.

One ``POST /transforms/batch`` carries at most ``max_batch`` transforms. A calibration file
with more (``framegraph load`` of a big file) opens an upload, sends its transforms in
parts of at most ``max_batch`` each, and commits: the commit is one
:meth:`~framegraph.graph.FrameGraph.set_transforms` call, so one store transaction, all or
nothing, and readers never see a part of it. Until the commit nothing is applied; parts
are validated as they arrive (a malformed part is refused and the upload keeps the parts
before it).

Bounds (``Settings``): at most ``max_uploads`` uploads open at once, at most
``max_upload_items`` transforms staged in all of them together, and an upload not touched
for ``upload_ttl`` seconds is dropped. An upload lives in the process that opened it: with
``--workers N`` or replicas behind a load balancer, send its parts over one connection
(httpx's and the CLI's clients do).

Examples
--------
>>> uploads = Uploads(ttl=60.0, max_open=2, max_items=10)
>>> uid = uploads.open()
>>> uploads.add(uid, [{"parent": "a", "child": "b"}])
1
>>> len(uploads.take(uid))
1
"""

from __future__ import annotations

import secrets
import threading
import time

from framegraph.errors import LimitExceededError, UploadNotFoundError

__all__ = ["Uploads"]


class _Upload:
    __slots__ = ("items", "touched")

    def __init__(self, now: float):
        self.items: list[dict] = []
        self.touched = now


class Uploads:
    """The open uploads of one application (thread-safe: the routes run in a pool)."""

    def __init__(self, ttl: float, max_open: int, max_items: int, clock=time.monotonic):
        self.ttl = float(ttl)
        self.max_open = int(max_open)
        self.max_items = int(max_items)
        self._clock = clock
        self._open: dict[str, _Upload] = {}
        self._staged = 0
        self._lock = threading.Lock()

    def _expire(self, now: float) -> None:
        for uid in [u for u, up in self._open.items() if now - up.touched > self.ttl]:
            self._staged -= len(self._open.pop(uid).items)

    def _get(self, uid: str, now: float) -> _Upload:
        self._expire(now)
        up = self._open.get(uid)
        if up is None:
            raise UploadNotFoundError(
                f"no open upload {uid!r}: it was committed, discarded, expired after "
                f"{self.ttl:g} s without a part, or opened by another process of the service "
                "(send every part over one connection); open a new one with POST "
                "/transforms/uploads", upload=uid)
        return up

    def open(self) -> str:
        """Open an upload; its id (a random token) names it in the later calls."""
        with self._lock:
            now = self._clock()
            self._expire(now)
            if len(self._open) >= self.max_open:
                raise LimitExceededError(
                    f"{len(self._open)} uploads are open already, the limit is "
                    f"{self.max_open} (setting max_uploads); commit or discard one (DELETE "
                    "/transforms/uploads/{id}), or wait for one to expire",
                    limit="max_uploads", maximum=self.max_open)
            uid = secrets.token_hex(16)
            self._open[uid] = _Upload(now)
            return uid

    def add(self, uid: str, items: list[dict]) -> int:
        """Stage ``items`` (parsed and validated already) in ``uid``; the upload's total."""
        with self._lock:
            now = self._clock()
            up = self._get(uid, now)
            if self._staged + len(items) > self.max_items:
                raise LimitExceededError(
                    f"staging {len(items)} more transforms would hold "
                    f"{self._staged + len(items)} in open uploads, the limit is "
                    f"{self.max_items} (setting max_upload_items); nothing was staged",
                    limit="max_upload_items", maximum=self.max_items)
            up.items.extend(items)
            up.touched = now
            self._staged += len(items)
            return len(up.items)

    def take(self, uid: str) -> list[dict]:
        """Close ``uid`` and give its items, for the one write of the commit."""
        with self._lock:
            up = self._get(uid, self._clock())
            del self._open[uid]
            self._staged -= len(up.items)
            return up.items

    def discard(self, uid: str) -> None:
        """Close ``uid`` without applying anything."""
        self.take(uid)
