"""The change hub: one sequence-numbered window of change records per service.

Fed only by :meth:`FrameGraph.subscribe_changes` (so writes from REST, the stream,
rosbridge and, later, other replicas all arrive the same way). The listener runs in the
writer's thread and only hands the records to the event loop
(``loop.call_soon_threadsafe``; while the stream's commit thread has a commit under way,
they wait for the one wake-up that hands its outcome back, in their order: see
:meth:`ChangeHub.hold`); it never blocks a writer. On the loop each record gets
the next sequence number and joins a bounded window, from which change subscribers read
by cursor (no per-subscriber queue) and resume with ``since``.
"""

from __future__ import annotations

import asyncio
import json
import logging
import secrets
import threading
from collections import deque
from collections.abc import Callable
from itertools import islice

from framegraph.wire import change_to_wire

__all__ = ["ChangeHub", "Entry"]

log = logging.getLogger("framegraph.api")


class Entry:
    """One change record in the window: its sequence number, graph version and JSON."""

    __slots__ = ("seq", "version", "change", "_text")

    def __init__(self, seq: int, version: int, change):
        self.seq, self.version, self.change, self._text = seq, version, change, None

    @property
    def text(self) -> str:
        """The record as JSON (:func:`~framegraph.wire.change_to_wire`), built once."""
        if self._text is None:
            self._text = json.dumps(change_to_wire(self.change), allow_nan=False,
                                    separators=(",", ":"))
        return self._text


class ChangeHub:
    """Sequence numbers, the change window and the wake-ups of every stream subscriber.

    Parameters
    ----------
    graph : FrameGraph
        Its :meth:`subscribe_changes` feeds the hub once :meth:`start` runs.
    window : int
        Records kept for ``since`` resumes (the oldest go first).

    Examples
    --------
    >>> import asyncio
    >>> from framegraph import FrameGraph, Transform
    >>> async def main():
    ...     g = FrameGraph()
    ...     hub = ChangeHub(g, window=100)
    ...     hub.start()
    ...     g.set_transform("world", "robot", Transform.from_translation([1, 0, 0]))
    ...     await asyncio.sleep(0)
    ...     return [type(e.change).__name__ for e in hub.entries_after(0)]
    >>> asyncio.run(main())
    ['AddFrame', 'AddFrame', 'SetEdge']
    """

    def __init__(self, graph, window: int):
        self.graph = graph
        self.window = int(window)
        self.epoch = secrets.token_hex(8)  # a new server run starts a new numbering
        self.seq = 0
        self.version = graph.version
        self._log: deque[Entry] = deque()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._unsubscribe: Callable[[], None] | None = None
        self._on_entries: set[Callable[[], None]] = set()
        self._on_tick: set[Callable[[int], None]] = set()
        self._tick_scheduled = False
        self._hold_lock = threading.Lock()
        self._held: list | None = None  # records waiting for a hand-back (hold())

    # ------------------------------------------------------------------ lifecycle
    def start(self) -> None:
        """Subscribe to the graph's change records (call on the serving event loop)."""
        if self._unsubscribe is None:
            self._loop = asyncio.get_running_loop()
            self._unsubscribe = self.graph.subscribe_changes(self._from_writer)

    def stop(self) -> None:
        if self._unsubscribe is not None:
            self._unsubscribe()
            self._unsubscribe = None

    def _from_writer(self, version: int, changes: list) -> None:
        """The graph's change listener: runs in the writer's thread, never blocks it
        (graph writers call it in version order, under the graph's write lock)."""
        record = (version, tuple(changes))
        with self._hold_lock:
            if self._held is not None:  # a hand-back is coming: these records go with it
                self._held.append(record)
                return
            loop = self._loop
            if loop is not None and not loop.is_closed():
                loop.call_soon_threadsafe(self._append, *record)

    def hold(self) -> None:
        """Called by a writer thread that will wake the loop anyway once its write is
        done (the stream's commit thread): until :meth:`release` runs on the loop in that
        wake-up, every writer's records (in their order) wait for it, instead of waking
        the loop once more."""
        with self._hold_lock:
            if self._held is None:
                self._held = []

    def release(self) -> None:
        """On the loop: the records held since :meth:`hold`, in order; then records go
        to the loop directly again."""
        with self._hold_lock:
            records, self._held = self._held, None
        for version, changes in records or ():
            self._append(version, changes)

    # ------------------------------------------------------------------ on the loop
    def _append(self, version: int, changes: tuple) -> None:
        for change in changes:
            self.seq += 1
            self._log.append(Entry(self.seq, version, change))
        while len(self._log) > self.window:
            self._log.popleft()
        self.version = max(self.version, version)
        for wake in list(self._on_entries):
            wake()
        if not self._tick_scheduled:  # many writes in one loop pass: lookups evaluate once
            self._tick_scheduled = True
            self._loop.call_soon(self._tick)

    def _tick(self) -> None:
        self._tick_scheduled = False
        for fn in list(self._on_tick):
            try:
                fn(self.version)
            except Exception:  # one broken subscriber must not starve the others
                log.exception("stream watcher failed")

    def on_entries(self, fn: Callable[[], None]) -> Callable[[], None]:
        """Call ``fn()`` whenever records join the window; returns a remover."""
        self._on_entries.add(fn)
        return lambda: self._on_entries.discard(fn)

    def on_tick(self, fn: Callable[[int], None]) -> Callable[[], None]:
        """Call ``fn(version)`` once per loop pass in which the graph changed."""
        self._on_tick.add(fn)
        return lambda: self._on_tick.discard(fn)

    # ------------------------------------------------------------------ reading
    @property
    def oldest(self) -> int:
        """The sequence number of the oldest record kept (``seq + 1`` when none is)."""
        return self._log[0].seq if self._log else self.seq + 1

    def entries_after(self, since: int, limit: int | None = None) -> list[Entry] | None:
        """The records after sequence number ``since`` (at most ``limit``, oldest first);
        None when some of them left the window already (the reader must resync)."""
        missing = self.seq - since
        if missing <= 0:
            return []
        if since < self.oldest - 1:
            return None
        start = len(self._log) - missing
        stop = None if limit is None else start + limit
        return list(islice(self._log, start, stop))
