"""The store interface."""

from __future__ import annotations

from typing import Protocol

from ..changes import Change

__all__ = ["Store", "open_store"]


class Store(Protocol):
    """What the graph and the service need of a durable store."""

    def write(self, changes: list[Change]) -> None:
        """Commit ``changes`` durably as one transaction, or raise and commit nothing."""

    def load(self) -> list[Change]:
        """The change records that rebuild the stored graph, in order."""

    def close(self) -> None:
        """Release the store."""


def open_store(location: str) -> Store | None:
    """The store for a location: ``":memory:"`` keeps nothing (None), ``redis://host:port/db``
    is a Redis store shared by replicas (:class:`~framegraph.store.redis_store.RedisStore`),
    anything else an SQLite file.

    Examples
    --------
    >>> open_store(":memory:") is None
    True
    """
    if location in ("", ":memory:"):
        return None
    from .redis_store import is_redis_url

    if is_redis_url(location):
        from .redis_store import RedisStore

        return RedisStore(location)
    from .sqlite import SQLiteStore

    return SQLiteStore(location)
