"""Group commit of edge writes to a shared store: many writes, one store call.

A journal that declares ``group_commit = True`` (the Redis store) takes one round trip
(and, with ``appendfsync always``, one fsync) per call, however many changes the call
carries. :meth:`FrameGraph.set_transforms` then hands its parsed items to the graph's
:class:`GroupCommit`: the writes that arrive while a store call is in flight queue up,
and the next call carries all of them. Its leader is the first writer that finds no
call in flight; it takes the queue and, under the graph's write lock,

1. validates the writes together, in arrival order (one :func:`prepare_edges` over all
   their items); when that refuses, it validates them one by one, each on top of those
   accepted before it, so a bad write is refused alone with its own error (its items
   numbered as it sent them) and the others go on;
2. sends the accepted writes' changes as one transaction (one ``EVALSHA``): every write
   of the call is committed, or none is; each write stays all or nothing;
3. applies them to the graph and acknowledges each writer (its ``created`` list) only
   after the store acknowledged the call.

A :class:`~framegraph.errors.WriteConflictError` (another replica wrote first) makes the
leader wait for its follower to catch up and validate the queue again; a store failure
is every accepted writer's error (none of them was acknowledged). Read-your-writes and
the order of application are those of a single write: the call's changes are applied
under the write lock at the version the store gave them, and every replica applies that
stream entry as one write.
"""

from __future__ import annotations

import threading

from ._writes import Item, prepare_edges
from .changes import AddFrame, after_write_conflict
from .errors import CONFLICT_RETRIES, FrameGraphError, WriteConflictError

__all__ = ["GroupCommit", "check_write_limits", "group_for"]

MAX_ITEMS = 4096  # most items in one store call (a larger queue waits for the next)


def check_write_limits(graph, changes: list, new_edges: int) -> None:
    """``max_frames`` and ``max_edges`` for the changes of an edge write."""
    if graph.max_frames is not None:
        adds = sum(1 for c in changes if c.__class__ is AddFrame)
        graph._check_limit("frames", len(graph._topo.frames) + adds, graph.max_frames)
    if graph.max_edges is not None:
        graph._check_limit("edges", len(graph._topo.edges) + new_edges, graph.max_edges)


_MAKE = threading.Lock()


def group_for(graph) -> GroupCommit:
    """The graph's :class:`GroupCommit` (made on first use)."""
    group = graph._group_commit
    if group is None:
        with _MAKE:
            group = graph._group_commit
            if group is None:
                group = graph._group_commit = GroupCommit(graph)
    return group


class _Write:
    """One writer's items and, once done, its outcome."""

    __slots__ = ("items", "created", "error", "done", "event")

    def __init__(self, items: list[Item]):
        self.items = items
        self.created: list[bool] | None = None
        self.error: BaseException | None = None
        self.done = False
        self.event = threading.Event()  # set when done, or when handed the lead

    def finish(self, created=None, error=None) -> None:
        self.created, self.error, self.done = created, error, True
        self.event.set()


class GroupCommit:
    """Commits the edge writes of many threads in shared store calls (module docstring).

    Parameters
    ----------
    graph : FrameGraph
        Its journal must be a store whose ``write`` commits a list of changes atomically.
    max_items : int
        Most items in one store call.

    Attributes
    ----------
    calls, writes : int
        Store calls made and writes committed by them (``writes / calls``: the mean
        group size).
    """

    def __init__(self, graph, max_items: int = MAX_ITEMS):
        self.graph = graph
        self.max_items = int(max_items)
        self.calls = 0
        self.writes = 0
        self._lock = threading.Lock()
        self._queue: list[_Write] = []
        self._busy = False  # a leader is running calls

    def submit(self, items: list[Item]) -> list[bool]:
        """Commit one write's parsed items atomically; per item, whether its edge is new.

        Raises the write's own validation error, or the store's error when the call that
        carried it failed (then it was not acknowledged).
        """
        w = _Write(items)
        with self._lock:
            self._queue.append(w)
            lead = not self._busy
            self._busy = True
        if not lead:
            w.event.wait()  # done, or handed the lead by the previous leader
        if not w.done:
            self._lead(w)
        if w.error is not None:
            raise w.error
        return w.created

    def _lead(self, w: _Write) -> None:
        """Run calls until ``w`` is done, then hand the lead to the oldest waiter (one
        wake-up per write, no herd)."""
        try:
            while not w.done:
                with self._lock:
                    batch = self._take()
                self._run(batch)
        finally:
            with self._lock:
                nxt = self._queue[0] if self._queue else None
                if nxt is None:
                    self._busy = False
            if nxt is not None:
                nxt.event.set()

    def _take(self) -> list[_Write]:
        batch, count, q = [], 0, self._queue
        while q and (not batch or count + len(q[0].items) <= self.max_items):
            w = q.pop(0)
            count += len(w.items)
            batch.append(w)
        return batch

    def _run(self, batch: list[_Write]) -> None:
        """Validate, commit and apply ``batch``; every write of it ends done."""
        g = self.graph
        refused: list = []
        try:
            for attempt in range(CONFLICT_RETRIES):
                try:
                    with g._write_lock:
                        accepted, refused, changes, created = self._validate(batch)
                        if changes:
                            g._commit(changes)  # one store call, then applied
                except WriteConflictError:
                    if attempt == CONFLICT_RETRIES - 1:
                        raise
                    after_write_conflict(g.journal, attempt)
                    continue
                if accepted:
                    self.calls += 1
                    self.writes += len(accepted)
                for w, error in refused:
                    w.finish(error=error)
                i = 0
                for w in accepted:
                    w.finish(created[i:i + len(w.items)])
                    i += len(w.items)
                return
        except BaseException as exc:  # the store failed: no write of the call was acked
            for w, error in refused:  # (refused by validation: their own error)
                w.finish(error=error)
            for w in batch:
                if not w.done:
                    w.finish(error=exc)
            if not isinstance(exc, Exception):
                raise

    def _validate(self, batch: list[_Write]):
        """``(accepted writes, [(refused write, its error)], the accepted writes' changes,
        their created flags)``, under the write lock, against the graph as it is."""
        g = self.graph
        items = [it for w in batch for it in w.items]
        try:
            changes, created, new_edges = prepare_edges(g._topo, items, g._cache_ns)
            check_write_limits(g, changes, new_edges)
            return batch, [], changes, created
        except FrameGraphError as exc:
            if len(batch) == 1:
                return [], [(batch[0], exc)], [], []
        accepted, refused, valid = [], [], []
        changes, created = [], []
        for w in batch:  # one by one, each on top of those accepted before it
            trial = valid + w.items
            try:
                c, cr, new_edges = prepare_edges(g._topo, trial, g._cache_ns, first=len(valid))
                check_write_limits(g, c, new_edges)
            except FrameGraphError as exc:
                refused.append((w, exc))
                continue
            accepted.append(w)
            valid, changes, created = trial, c, cr
        return accepted, refused, changes, created
