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

    def __init__(self, graph, max_delay: float, max_items: int):
        self.graph = graph
        self.max_delay = float(max_delay)
        self.max_items = int(max_items)
        self._queue: deque[tuple[list, asyncio.Future]] = deque()
        self._queued_items = 0
        self._wake: asyncio.Event | None = None
        self._last_submit = -1e9  # loop time of the latest submit
        self._dense = False       # the latest submit came within 2 * max_delay of the one before
        self._task: asyncio.Task | None = None
        # one thread: transactions are serial anyway, and REST keeps the shared pool
        self._executor = ThreadPoolExecutor(1, thread_name_prefix="framegraph-commit")
        self.transactions = 0
        self.messages = 0

    def start(self) -> None:
        if self._task is None:
            self._wake = asyncio.Event()
            self._task = asyncio.get_running_loop().create_task(self._run())

    async def stop(self) -> None:
        if self._task is not None:
            self._task.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._task
            self._task = None
        self._executor.shutdown(wait=False)

    def submit(self, items: list) -> asyncio.Future:
        """Queue one message's items (applied atomically); the future gives, per item,
        whether its edge is new, or raises the message's error."""
        loop = asyncio.get_running_loop()
        fut = loop.create_future()
        now = loop.time()
        self._dense = now - self._last_submit < 2 * self.max_delay
        self._last_submit = now
        self._queue.append((items, fut))
        self._queued_items += len(items)
        self._wake.set()
        return fut

    async def _run(self) -> None:
        loop = asyncio.get_running_loop()
        while True:
            await self._wake.wait()
            self._wake.clear()
            if not self._queue:
                continue
            if self._dense and self._queued_items < self.max_items:
                await asyncio.sleep(self.max_delay)  # idle: let a few more arrive
            while self._queue:
                batch = self._take()
                try:
                    outcomes = await loop.run_in_executor(self._executor, self._commit, batch)
                except Exception as exc:  # pragma: no cover - _commit catches what it can
                    outcomes = [exc] * len(batch)
                for (_, fut), outcome in zip(batch, outcomes, strict=True):
                    if fut.done():
                        continue
                    if isinstance(outcome, BaseException):
                        fut.set_exception(outcome)
                    else:
                        fut.set_result(outcome)
                # what arrived during that commit waited for it already: commit it now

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
