"""Writes refused as stale by a shared store, re-validated and retried.

A graph on a shared store (the Redis store) is one replica among several. A write is
validated against this replica's state, then committed to the store conditionally: when
another replica committed first, the store refuses it with a
:class:`~framegraph.errors.WriteConflictError`. :func:`retry_conflicts` wraps a write
method of :class:`~framegraph.graph.FrameGraph` so that it then asks the journal to
``catch_up()`` (outside the locks: the other replicas' writes are applied) and runs
again on the newer state, validation included, up to :data:`CONFLICT_RETRIES` times.

Notes
-----
From a write's fourth conflict on, each retry waits a little first (0.5 ms times the
attempt's index) to let the other replicas' writers through. An iterator argument (a
generator of items) is read into a list before the first attempt, so every attempt sees
the same items. The last conflict is the caller's error.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator

from .changes import after_write_conflict
from .errors import CONFLICT_RETRIES, WriteConflictError

__all__ = ["retry_conflicts", "CONFLICT_RETRIES"]


def retry_conflicts(method):
    """Re-validate and retry a write its journal refused as validated against a stale
    version (another replica of a shared store wrote first): after the journal's
    ``catch_up()`` (outside the locks) the write runs again on the newer state."""

    @functools.wraps(method)
    def retrying(self, *args, **kwargs):
        # a generator of items is read once: keep its items for the retries
        args = tuple(list(a) if isinstance(a, Iterator) else a for a in args)
        for attempt in range(CONFLICT_RETRIES):
            try:
                return method(self, *args, **kwargs)
            except WriteConflictError:
                if attempt == CONFLICT_RETRIES - 1:
                    raise
                after_write_conflict(self.journal, attempt)
        raise AssertionError("unreachable")  # pragma: no cover

    return retrying
