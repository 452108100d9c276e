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
    """The store for a location: ``":memory:"`` keeps nothing (None), anything else a file."""
    if location in ("", ":memory:"):
        return None
    from .sqlite import SQLiteStore

    return SQLiteStore(location)
