"""The records a :class:`~framegraph.graph.FrameGraph` returns: frames, edges, lookups.

Immutable, and holding names and values only (never the graph's internal objects), so a
record stays true to the moment it was made however the graph changes afterwards.
Times are exact integer nanoseconds (``*_ns``) with float-second twins for convenience.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from .errors import InvalidInputError
from .stamps import NS_PER_S
from .transform import Transform, TransformKind

__all__ = ["FrameKind", "EdgeRole", "FrameInfo", "EdgeInfo", "LookupResult", "frame_kind"]


class FrameKind(StrEnum):
    """``spatial`` frames hold 3D coordinates; ``image`` frames hold 2D pixels."""

    SPATIAL = "spatial"
    IMAGE = "image"


def frame_kind(kind) -> FrameKind:
    """A frame kind from its name (any case) or member; InvalidInputError otherwise."""
    try:
        return FrameKind(str(kind.value if isinstance(kind, FrameKind) else kind).lower())
    except ValueError:
        raise InvalidInputError(f"frame kind must be 'spatial' or 'image'; got {kind!r}",
                                field="kind", value=str(kind)) from None


class EdgeRole(StrEnum):
    """``tree`` edges form the forest every lookup walks (one tree parent per frame, no
    cycles); a ``redundant`` edge is a second measurement of a relation the tree already
    holds (a hand-eye calibration): it never changes a lookup, and
    :meth:`~framegraph.graph.FrameGraph.check_consistency` reports how well it agrees."""

    TREE = "tree"
    REDUNDANT = "redundant"


@dataclass(frozen=True)
class FrameInfo:
    """A frame, its kind, its tree parent and its neighbours (sorted by name).

    ``parent`` is the tree parent (None for a root; a camera's image frames are never its
    parent); ``parents`` and ``children`` list every neighbour, over edges of any role.
    """

    name: str
    kind: FrameKind
    parents: tuple[str, ...]
    children: tuple[str, ...]
    description: str | None = None
    parent: str | None = None


@dataclass(frozen=True)
class EdgeInfo:
    """An edge ``parent -> child``: its static value, or the newest of its samples.

    ``transform`` is None for a dynamic edge whose history was emptied
    (:meth:`~framegraph.graph.FrameGraph.clear_dynamic`). ``age`` is the wall-clock
    seconds since its newest sample arrived (kept across restarts by the store).
    """

    parent: str
    child: str
    transform: Transform | None
    static: bool
    samples: int
    first_stamp_ns: int | None
    last_stamp_ns: int | None
    ttl: float | None
    age: float | None
    stale: bool
    role: EdgeRole = EdgeRole.TREE

    @property
    def first_stamp(self) -> float | None:
        """The oldest sample's stamp in seconds (None for a static edge)."""
        return None if self.first_stamp_ns is None else self.first_stamp_ns / NS_PER_S

    @property
    def last_stamp(self) -> float | None:
        """The newest sample's stamp in seconds (None for a static edge)."""
        return None if self.last_stamp_ns is None else self.last_stamp_ns / NS_PER_S


_tuple_new = tuple.__new__
_get = [property(lambda self, i=i: tuple.__getitem__(self, i)) for i in range(5)]


class LookupResult(tuple):
    """``T_target_source``, the path it was composed along, and the time it used.

    ``time_ns`` (exact) and ``time`` (seconds) are None when every edge on the path is
    static. Immutable: a repeated lookup of a static path may return the same object.
    ``path`` is computed on first access when the lookup did not need it.

    Examples
    --------
    >>> from framegraph import FrameGraph, Transform
    >>> g = FrameGraph()
    >>> _ = g.set_transform("a", "b", Transform.from_translation([1, 0, 0]), stamp_ns=5)
    >>> r = g.lookup("a", "b")
    >>> r.path, r.time_ns, r.time
    (('a', 'b'), 5, 5e-09)
    """

    __slots__ = ()

    def __new__(cls, transform: Transform, target: str, source: str, path,
                time_ns: int | None):
        # path: a tuple, or a _LazyPath resolved (once) on first access
        return _tuple_new(cls, (transform, target, source, [path], time_ns))

    transform = _get[0]
    target = _get[1]
    source = _get[2]
    time_ns = _get[4]

    @property
    def path(self) -> tuple[str, ...]:
        """The frames walked, from target to source."""
        cell = tuple.__getitem__(self, 3)
        p = cell[0]
        if p.__class__ is not tuple:
            p = cell[0] = p.resolve()
        return p

    @property
    def time(self) -> float | None:
        """The time used, in seconds; None for an all-static path."""
        t = tuple.__getitem__(self, 4)
        return None if t is None else t / NS_PER_S

    @property
    def matrix(self) -> np.ndarray:
        return tuple.__getitem__(self, 0).matrix

    @property
    def kind(self) -> TransformKind:
        return tuple.__getitem__(self, 0).kind

    def __iter__(self):  # (transform, target, source, path, time), as the old named tuple
        return iter((self.transform, self.target, self.source, self.path, self.time))

    def __getitem__(self, i):
        return tuple(self)[i]

    def __eq__(self, other) -> bool:
        if not isinstance(other, LookupResult):
            return NotImplemented
        return (self.transform == other.transform and self.target == other.target
                and self.source == other.source and self.path == other.path
                and self.time_ns == other.time_ns)

    def __ne__(self, other):
        eq = self.__eq__(other)
        return eq if eq is NotImplemented else not eq

    __hash__ = None  # type: ignore[assignment]

    def __reduce__(self):
        return (LookupResult, (self.transform, self.target, self.source, self.path,
                               self.time_ns))

    def __repr__(self) -> str:
        return (f"LookupResult(target={self.target!r}, source={self.source!r}, "
                f"path={self.path!r}, time={self.time!r}, transform={self.transform!r})")


class _LazyPath:
    """The path between two frames from their chains up to a common anchor: ``a`` and
    ``b`` are ``(frame, parent, ..., anchor)`` (immutable tuples)."""

    __slots__ = ("a", "b")

    def __init__(self, a: tuple, b: tuple):
        self.a, self.b = a, b

    def resolve(self) -> tuple[str, ...]:
        ca, cb = self.a, self.b
        j, n = 1, min(len(ca), len(cb))
        while j < n and ca[-1 - j] == cb[-1 - j]:
            j += 1
        return ca[:len(ca) - j + 1] + cb[:len(cb) - j][::-1]
