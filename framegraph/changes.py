"""The change records a :class:`~framegraph.graph.FrameGraph` writes to its journal.

A write is validated first, then described by these records and handed to the journal
(the durable store) *before* it is applied in memory, so an acknowledged write is always
on disk and a write the journal refused never happened. Replaying the records in order
rebuilds the graph.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["AddFrame", "RemoveFrame", "SetEdge", "RemoveEdge", "ClearDynamic", "Change",
           "Journal"]


@dataclass(frozen=True)
class AddFrame:
    """Create a frame, or replace its kind and description."""

    name: str
    kind: str
    description: str | None = None


@dataclass(frozen=True)
class RemoveFrame:
    """Remove a frame and every edge that touches it."""

    name: str


@dataclass(frozen=True)
class SetEdge:
    """Set the static value of ``parent -> child`` (``stamp_ns is None``) or add a sample.

    ``stamp_ns``: the sample's stamp in integer nanoseconds; ``role``: ``"tree"`` or
    ``"redundant"`` (the edge's role when the record creates it); ``arrival``: the
    wall-clock time (seconds since the epoch) the sample arrived, so ages survive a
    restart.
    """

    parent: str
    child: str
    matrix: np.ndarray
    kind: str
    stamp_ns: int | None = None
    ttl: float | None = None
    role: str = "tree"
    arrival: float | None = None

    @property
    def stamp(self) -> float | None:
        """The stamp in seconds (None for a static value)."""
        return None if self.stamp_ns is None else self.stamp_ns / 1_000_000_000


@dataclass(frozen=True)
class RemoveEdge:
    """Remove the edge ``parent -> child``."""

    parent: str
    child: str


@dataclass(frozen=True)
class ClearDynamic:
    """Empty the history of every dynamic edge, or of the ``(parent, child)`` edges given
    (the edges stay, dynamic, without samples)."""

    edges: tuple[tuple[str, str], ...] | None = None


Change = AddFrame | RemoveFrame | SetEdge | RemoveEdge | ClearDynamic


class Journal(Protocol):
    """Anything that can durably record a batch of changes (all or nothing)."""

    def write(self, changes: list[Change]) -> None:
        """Commit ``changes`` as one transaction, or raise and commit nothing."""
