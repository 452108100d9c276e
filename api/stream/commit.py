"""Group commit: the stream's writes share store transactions (one fsync for many acks).

Every ``publish`` of every socket (and rosbridge ``/tf`` message) goes to one
:class:`GroupCommitter`. Messages that arrive while a commit is in flight wait for it and
then go together, as one :meth:`FrameGraph.set_transforms` call (one store transaction);
a message arriving when the committer is idle waits at most ``max_delay`` seconds for
company, but only while messages come densely (the one before it arrived less than
``2 * max_delay`` earlier): an isolated message (a 100 Hz publisher) has no company to
wait for and commits at once. If the combined call fails, each message of it is applied
alone, so one bad message fails only itself. A message's future resolves once its
transaction is committed: an ack is as durable as a REST answer.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
from collections import deque
from concurrent.futures import ThreadPoolExecutor

from framegraph.errors import FrameGraphError

__all__ = ["GroupCommitter"]

log = logging.getLogger("framegraph.api")


class GroupCommitter:
    """Collects write messages and commits them in shared transactions.

    Parameters
    ----------
    graph : FrameGraph
    max_delay : float
        Longest wait (s) of a message that finds the committer idle, when the message
        before it came less than ``2 * max_delay`` earlier; 0 always commits at once.
    max_items : int
        Most items in one transaction (the rest wait for the next).
    """

    def __init__(self, graph, max_delay: float, max_items: int, hub=None):
        self.graph = graph
        self.hub = hub  # a ChangeHub: its records of a commit come back with the outcome
        self.max_delay = float(max_delay)
        self.max_items = int(max_items)
        self._queue: deque[tuple[list, asyncio.Future]] = deque()
        self._queued_items = 0
        self._loop: asyncio.AbstractEventLoop | None = None
        self._last_submit = -1e9  # loop time of the latest submit
        self._in_flight = False   # a transaction is being committed
        self._timer: asyncio.TimerHandle | None = None  # a dense message waiting for company
        # one thread: transactions are serial anyway, and REST keeps the shared pool
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="framegraph-commit")
        self.transactions = 0
        self.messages = 0

    def start(self) -> None:
        if self._loop is None:
            self._loop = asyncio.get_running_loop()

    async def stop(self) -> None:
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self._loop = None
        self._executor.shutdown(wait=False)

    def submit(self, items: list) -> asyncio.Future:
        """Queue one message's items (applied atomically); the future gives, per item,
        whether its edge is new, or raises the message's error.

        A message that finds the committer idle is handed to the commit thread at once
        (no task in between: one wake-up of that thread), or after ``max_delay`` when the
        message before it came less than ``2 * max_delay`` earlier."""
        loop = self._loop
        fut = loop.create_future()
        now = loop.time()
        dense = now - self._last_submit < 2 * self.max_delay
        self._last_submit = now
        self._queue.append((items, fut))
        self._queued_items += len(items)
        if not self._in_flight:
            if self._timer is None and dense and self._queued_items < self.max_items:
                self._timer = loop.call_later(self.max_delay, self._start)
            elif self._timer is None or self._queued_items >= self.max_items:
                self._start()
        return fut

    def run(self, fn, *args) -> asyncio.Future:
        """``fn(*args)`` in the commit thread, after the transactions handed to it already
        (a write that is not a ``set_transforms`` call: a robot's joint states). Messages
        still waiting for a transaction go after it: order holds per kind of write (one
        socket's ``/tf`` messages, its ``/joint_states`` messages), not across them."""
        return asyncio.wrap_future(self._executor.submit(fn, *args), loop=self._loop)

    def _start(self) -> None:
        """Hand the queue's head (up to ``max_items``) to the commit thread."""
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        if self._in_flight or not self._queue or self._loop is None:
            return
        self._in_flight = True
        self._executor.submit(self._work, self._take(), self._loop)

    def _work(self, batch: list, loop: asyncio.AbstractEventLoop) -> None:
        """In the commit thread: commit, then one hand-back to the loop (with the change
        records the commit made, so the subscribers' fan-out needs no wake-up of its own)."""
        if self.hub is not None:
            self.hub.hold()
        try:
            outcomes = self._commit(batch)
        except Exception as exc:  # pragma: no cover - _commit catches what it can
            outcomes = [exc] * len(batch)
        with contextlib.suppress(RuntimeError):  # the loop closed meanwhile (shutdown)
            loop.call_soon_threadsafe(self._done, batch, outcomes)

    def _done(self, batch: list, outcomes: list) -> None:
        """On the loop: the commit's change records to the hub (its fan-out follows in
        this loop pass); what arrived during that commit waited for it already, so it
        goes to the commit thread next (its fsync overlaps the acks); then the futures."""
        if self.hub is not None:
            self.hub.release()
        self._in_flight = False
        if self._queue:
            self._start()
        for (_, fut), outcome in zip(batch, outcomes, strict=True):
            if fut.done():
                continue
            if isinstance(outcome, BaseException):
                fut.set_exception(outcome)
            else:
                fut.set_result(outcome)

    def _take(self) -> list[tuple[list, asyncio.Future]]:
        batch, count = [], 0
        while self._queue and (not batch or count + len(self._queue[0][0]) <= self.max_items):
            items, fut = self._queue.popleft()
            count += len(items)
            batch.append((items, fut))
        self._queued_items -= count
        return batch

    def _commit(self, batch: list) -> list:
        """In the commit thread: one transaction for all, else each message alone."""
        self.transactions += 1
        self.messages += len(batch)
        if len(batch) > 1:
            merged = [item for items, _ in batch for item in items]
            try:
                created = self.graph.set_transforms(merged)
            except FrameGraphError:
                pass  # some message is bad (or the store failed): try each alone
            except Exception:
                log.exception("group commit failed")
            else:
                out, i = [], 0
                for items, _ in batch:
                    out.append(created[i:i + len(items)])
                    i += len(items)
                return out
        outcomes = []
        for items, _ in batch:
            if len(batch) > 1:
                self.transactions += 1
            try:
                outcomes.append(self.graph.set_transforms(items))
            except FrameGraphError as exc:
                outcomes.append(exc)
            except Exception as exc:
                log.exception("stream write failed")
                outcomes.append(exc)
        return outcomes
