"""The change records a :class:`~framegraph.graph.FrameGraph` writes to its journal.

A write is validated first, then described by these records and handed to the journal
(the durable store) *before* it is applied in memory, so an acknowledged write is always
on disk and a write the journal refused never happened. Replaying the records in order
rebuilds the graph.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

__all__ = ["AddFrame", "RemoveFrame", "SetEdge", "RemoveEdge", "ClearDynamic", "AddRobot",
           "RemoveRobot", "RobotJointHints", "Change", "Journal"]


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


@dataclass(frozen=True)
class AddRobot:
    """Register the robot ``name`` of a URDF (its frames and edges are SetEdge records).

    The graph itself keeps no robot state: :mod:`framegraph.robots` rebuilds its model
    from this record (``transform`` is ``T_parent_root`` as a (4, 4) array, or None;
    ``initial`` the joint positions it started at, by URDF joint name; ``root_existed``
    whether the root link's frame was in the graph before, so removing the robot leaves
    it; ``hints`` the latest :class:`RobotJointHints`).
    """

    name: str
    urdf: str
    prefix: str = ""
    parent: str | None = None
    transform: np.ndarray | None = None
    initial: dict | None = None
    root_existed: bool = False
    hints: dict | None = None


@dataclass(frozen=True)
class RemoveRobot:
    """Forget the robot ``name`` (its frames go as RemoveFrame records)."""

    name: str


@dataclass(frozen=True)
class RobotJointHints:
    """Angles of robot ``name``'s joints (by URDF joint name) that its joint edges alone
    cannot tell from one 2 pi apart: written only when a joint moves more than pi from
    its last hint, so a restart reads the angle nearest the hint back from the edge."""

    name: str
    positions: dict


Change = (AddFrame | RemoveFrame | SetEdge | RemoveEdge | ClearDynamic | AddRobot
          | RemoveRobot | RobotJointHints)


class Journal(Protocol):
    """Anything that can durably record a batch of changes (all or nothing)."""

    def write(self, changes: list[Change]) -> None:
        """Commit ``changes`` as one transaction, or raise and commit nothing."""


def after_write_conflict(journal, attempt: int) -> None:
    """What a writer does before trying again a write its journal refused as validated
    against a stale version (``attempt``: 0 for the first retry): catch up with the
    store (a shared store's journal has ``catch_up``), and in a hot contest (from the
    fourth retry on) wait a little, so that the other replicas' writers get through."""
    catch_up = getattr(journal, "catch_up", None)
    if catch_up is not None:
        catch_up()
    if attempt >= 3:
        time.sleep(0.0005 * attempt)
