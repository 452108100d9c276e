"""The topology: frames, edges, the tree of tree edges, and the adjacency of all edges.

Plain dicts and slotted objects keyed by frame name (no networkx): a :class:`Frame`
knows its tree parent (``up``: the tree edge into it, and ``parent``: the frame it comes
from), its tree children, and every edge in and out of it whatever its role; an image
frame knows its camera (the one tree projection out of it). The tree edges between
spatial frames form a forest, so the path between two frames is unique and found by
walking up from both ends.

This module only records what it is told: the facade validates a write (one tree
parent, no cycle, the image rules) before it reaches here. It raises nothing.
"""

from __future__ import annotations

from .history import EdgeHistory, _bind_slots
from .records import EdgeInfo, EdgeRole, FrameInfo, FrameKind
from .transform import Transform

__all__ = ["Frame", "Edge", "Topology"]

_TREE = EdgeRole.TREE
_SPATIAL = FrameKind.SPATIAL


class Edge:
    """An edge ``parent -> child``: its role and its value, static or a history.

    ``static`` (a :class:`Transform`) or ``history`` (an :class:`EdgeHistory`) is set,
    never both. ``holders``: the keys of cached answers that hold this edge (see
    :mod:`framegraph._resolver`); ``inverse``: the inverse of the static value, cached.
    """

    __slots__ = ("parent", "child", "role", "projection", "static", "history", "ttl",
                 "last_arrival", "arrival_wall", "inverse", "holders")

    def __init__(self, parent: str, child: str, role: EdgeRole, projection: bool):
        self.parent, self.child = parent, child
        self.role = role
        self.projection = projection  # parent is an image frame
        self.static: Transform | None = None
        self.history: EdgeHistory | None = None
        self.ttl: float | None = None
        self.last_arrival = 0.0  # monotonic seconds of the newest sample's arrival
        self.arrival_wall: float | None = None  # the same, wall clock (kept by the store)
        self.inverse = None  # (static Transform, matrix of its inverse, kind)
        self.holders: set | None = None

    @property
    def name(self) -> str:
        return f"{self.parent} -> {self.child}"

    @property
    def dynamic(self) -> bool:
        return self.static is None

    def info(self, now: float, default_ttl: float | None) -> EdgeInfo:
        """The edge as an :class:`EdgeInfo` record (``now``: the monotonic clock)."""
        if self.static is not None:
            return EdgeInfo(self.parent, self.child, self.static, True, 0, None, None, None,
                            None, False, self.role)
        h = self.history
        ttl = self.ttl if self.ttl is not None else default_ttl
        if not h.stamps:
            return EdgeInfo(self.parent, self.child, None, False, 0, None, None, ttl, None,
                            False, self.role)
        age = now - self.last_arrival
        return EdgeInfo(self.parent, self.child, h.samples[-1].transform, False, len(h),
                        h.first, h.stamps[-1], ttl, age, ttl is not None and age > ttl,
                        self.role)


if _bind_slots is not None:  # the C code reads Edge.history and .static at their offsets
    _bind_slots("edge", Edge)


class Frame:
    """A frame: kind, description, its tree links and every edge touching it."""

    __slots__ = ("name", "kind", "description", "up", "parent", "children", "out", "inc",
                 "camera", "anchor")

    def __init__(self, name: str, kind: FrameKind, description: str | None):
        self.name, self.kind, self.description = name, kind, description
        self.up: Edge | None = None  # the tree edge into this frame
        self.parent: Frame | None = None  # the frame it comes from
        self.children: dict[str, Frame] = {}  # tree children
        self.out: dict[str, Edge] = {}  # child name -> edge, every role
        self.inc: dict[str, Edge] = {}  # parent name -> edge, every role
        self.camera: Frame | None = None  # an image frame's camera (its tree projection)
        self.anchor = None  # the resolver's cached transform to its anchor

    def info(self) -> FrameInfo:
        """The frame as a :class:`FrameInfo` record."""
        return FrameInfo(self.name, self.kind, tuple(sorted(self.inc)), tuple(sorted(self.out)),
                         self.description, None if self.parent is None else self.parent.name)


if _bind_slots is not None:  # the C tree walk reads Frame.name, .up and .parent
    _bind_slots("frame", Frame)


class Topology:
    """Frames by name and edges by ``(parent, child)``."""

    __slots__ = ("frames", "edges")

    def __init__(self):
        self.frames: dict[str, Frame] = {}
        self.edges: dict[tuple[str, str], Edge] = {}

    # ------------------------------------------------------------------ queries
    def tree_parent(self, name: str) -> str | None:
        f = self.frames.get(name)
        return None if f is None or f.parent is None else f.parent.name

    def ancestors(self, name: str) -> list[str]:
        """``name`` and its tree ancestors, up to its root."""
        out = []
        f = self.frames.get(name)
        while f is not None:
            out.append(f.name)
            f = f.parent
        return out

    def root(self, name: str) -> str:
        f = self.frames[name]
        while f.parent is not None:
            f = f.parent
        return f.name

    def tree_edges(self):
        return (e for e in self.edges.values() if e.role is _TREE)

    def redundant_edges(self):
        return (e for e in self.edges.values() if e.role is not _TREE)

    # ------------------------------------------------------------------ changes
    def add_frame(self, name: str, kind: FrameKind, description: str | None) -> Frame:
        f = self.frames[name] = Frame(name, kind, description)
        return f

    def add_edge(self, parent: str, child: str, role: EdgeRole) -> Edge:
        p, c = self.frames[parent], self.frames[child]
        e = Edge(parent, child, role, p.kind is not _SPATIAL)
        self.edges[(parent, child)] = e
        p.out[child] = e
        c.inc[parent] = e
        if role is _TREE:
            if p.kind is _SPATIAL:
                c.up, c.parent = e, p
                p.children[child] = c
            else:
                p.camera = c
        return e

    def remove_edge(self, parent: str, child: str) -> Edge:
        e = self.edges.pop((parent, child))
        p, c = self.frames[parent], self.frames[child]
        del p.out[child]
        del c.inc[parent]
        if c.up is e:
            c.up = c.parent = None
            del p.children[child]
        if p.camera is c and e.role is _TREE:
            p.camera = None
        return e

    def remove_frame(self, name: str) -> list[Edge]:
        """Remove a frame and every edge touching it; the edges removed."""
        f = self.frames[name]
        gone = [self.remove_edge(name, c) for c in list(f.out)]
        gone += [self.remove_edge(p, name) for p in list(f.inc)]
        del self.frames[name]
        return gone
