"""Durable stores behind a small interface, so another engine can replace SQLite later.

A store is a :class:`~framegraph.changes.Journal` (``write(changes)`` commits a batch as
one transaction, or raises and commits nothing) that can also ``load()`` the change
records that rebuild the graph, and ``close()``. SQLite (:class:`SQLiteStore`) is the
embedded default; ``redis://host:port/db`` opens a store shared by many replicas
(:mod:`framegraph.store.redis_store`; redis-py is imported only then).
"""

from __future__ import annotations

from .base import Store, open_store
from .redis_store import RedisStore  # (redis-py itself is imported when one is opened)
from .sqlite import SCHEMA_VERSION, SQLiteStore

__all__ = ["Store", "SQLiteStore", "RedisStore", "open_store", "SCHEMA_VERSION"]
