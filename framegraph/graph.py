"""The :class:`FrameGraph`: named frames, static and time-stamped edges, and lookups.

An edge ``parent -> child`` holds ``T_parent_child``: it maps coordinates in the child
frame to the parent frame (the notes' ``^A N = ^A_B T ^B N``). A lookup
``lookup(target, source)`` returns ``T_target_source`` by composing the edges along the
path with the fewest edges, by post-multiplication; an edge walked against its
direction is inverted (closed form when rigid), and a 3x4 projection is only walked
forward, into its image frame.

The graph is not limited to a tree: a frame may have several parents (a camera
calibrated to both the robot and the table); :meth:`FrameGraph.check_consistency`
reports how well such loops close.
"""

from __future__ import annotations

import contextlib
import math
import threading
import time as _time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from enum import StrEnum
from operator import itemgetter as _itemgetter

import networkx as nx
import numpy as np

from . import camera
from ._paths import bfs_path, no_path, tree_fill, tree_path
from ._plan import LAST_ROW, Edge, Plan, build_plan, evaluate, invert_flat
from ._validation import as_scalar
from .changes import AddFrame, Change, Journal, RemoveEdge, RemoveFrame, SetEdge
from .errors import (
    EdgeNotFoundError,
    ExtrapolationError,
    FrameNotFoundError,
    InvalidInputError,
    InvalidTransformError,
    LimitExceededError,
    NoPathError,
    NotInvertibleError,
)
from .history import EdgeHistory, Sample
from .names import _CACHE as _NAMES  # validated name -> normalized name
from .names import close_names, normalize_frame_name
from .transform import Transform, TransformKind

__all__ = ["FrameGraph", "FrameKind", "FrameInfo", "EdgeInfo", "LookupResult"]

_PROJ = TransformKind.PROJECTION
_EMPTY: dict = {}
_isfinite = math.isfinite
_tuple_new = tuple.__new__


class FrameKind(StrEnum):
    """``spatial`` frames hold 3D coordinates; ``image`` frames hold 2D pixels."""

    SPATIAL = "spatial"
    IMAGE = "image"


_SPATIAL, _IMAGE = FrameKind.SPATIAL, FrameKind.IMAGE


@dataclass(frozen=True)
class FrameInfo:
    """A frame, its kind and its neighbours (sorted by name)."""

    name: str
    kind: FrameKind
    parents: tuple[str, ...]
    children: tuple[str, ...]
    description: str | None = None


@dataclass(frozen=True)
class EdgeInfo:
    """An edge ``parent -> child``: its static value, or the newest of its samples."""

    parent: str
    child: str
    transform: Transform
    static: bool
    samples: int
    first_stamp: float | None
    last_stamp: float | None
    ttl: float | None
    age: float | None
    stale: bool


class LookupResult(tuple):
    """``T_target_source``, the path it was composed along, and the time it used.

    ``time`` is ``None`` when every edge on the path is static. An immutable record (a
    tuple ``(transform, target, source, path, time)`` underneath, as a named tuple): a
    repeated lookup of a static path may return the same object again.
    """

    __slots__ = ()

    def __new__(cls, transform: Transform, target: str, source: str,
                path: tuple[str, ...], time: float | None):
        return _tuple_new(cls, (transform, target, source, path, time))

    def __getnewargs__(self):
        return tuple(self)

    transform = property(_itemgetter(0), doc="The transform ``T_target_source``.")
    target = property(_itemgetter(1), doc="The target frame (normalized name).")
    source = property(_itemgetter(2), doc="The source frame (normalized name).")
    path = property(_itemgetter(3), doc="The frames walked, from target to source.")
    time = property(_itemgetter(4), doc="The time used; None for an all-static path.")

    @property
    def matrix(self) -> np.ndarray:
        return self.transform.matrix

    @property
    def kind(self) -> TransformKind:
        return self.transform.kind

    def __repr__(self) -> str:
        return (f"LookupResult(target={self.target!r}, source={self.source!r}, "
                f"path={self.path!r}, time={self.time!r}, transform={self.transform!r})")


class FrameGraph:
    """A thread-safe graph of named frames whose edges hold homogeneous transforms.

    Parameters
    ----------
    cache_duration : float
        Seconds of history kept per dynamic edge, behind its newest stamp (tf2: 10 s).
    max_samples : int
        Bound on samples per dynamic edge (the oldest are dropped first).
    default_ttl : float, optional
        Time-to-live in seconds for dynamic edges without their own: an edge that has
        received no sample for longer (on this process's monotonic clock) is stale.
    max_frames, max_edges : int, optional
        Limits on the size of the graph (:class:`LimitExceededError` beyond).
    journal : Journal, optional
        Durable store; every write is committed to it before it is applied.

    Examples
    --------
    >>> import numpy as np
    >>> from framegraph import FrameGraph, Transform
    >>> g = FrameGraph()
    >>> g.set_transform("world", "robot", Transform.from_translation([1, 0, 0]))
    True
    >>> g.set_transform("robot", "camera", Transform.from_rpy([0, 0, 90], degrees=True))
    True
    >>> g.transform_points("world", "camera", [[1.0, 0.0, 0.0]]).round(12)
    array([[1., 1., 0.]])
    >>> g.lookup("world", "camera").path
    ('world', 'robot', 'camera')
    """

    def __init__(self, *, cache_duration: float = 10.0, max_samples: int = 1000,
                 default_ttl: float | None = None, max_frames: int | None = None,
                 max_edges: int | None = None, journal: Journal | None = None):
        self.cache_duration = as_scalar(cache_duration, "cache_duration", positive=True)
        if int(max_samples) < 1:
            raise InvalidInputError(f"max_samples must be >= 1; got {max_samples}",
                                    field="max_samples")
        self.max_samples = int(max_samples)
        self.default_ttl = (None if default_ttl is None
                            else as_scalar(default_ttl, "default_ttl", positive=True))
        self.max_frames = max_frames
        self.max_edges = max_edges
        self.journal = journal
        self._g = nx.DiGraph()
        # Writers serialise on _write_lock (validate, journal, apply); _lock guards the
        # in-memory state only while a write is applied, so readers never wait on I/O.
        self._write_lock = threading.Lock()
        self._lock = threading.Lock()
        self._plans: dict[tuple[str, str], Plan] = {}
        # Paths go only when the topology changes; a plan also goes when a static value
        # on its path changes (edge.plan_keys), so a republished static transform
        # recomputes the products through it and leaves every other plan alone.
        self._paths: dict[tuple[str, str], tuple[str, ...]] = {}
        self._plan_gen = 0  # bumped whenever every plan is dropped at once
        # frames with more than one spatial parent (the tree walk is off while > 0); an
        # image frame, the parent of a projection into its camera, does not count
        self._multi_parent = 0
        self._projections = 0  # edges out of image frames (they may link separate trees)
        self._edge_total = 0  # networkx counts edges in O(frames); limits need it per write
        # frame -> (parent, depth) while every frame has at most one parent, filled lazily
        # by the tree walk; False for a frame above which parents form a cycle
        self._tree_info: dict = {}
        # frame -> (anchor, W, W^-1 or None, reach, chain) while every frame has at most one
        # parent: W = T_anchor_frame along a run of static rigid edges (None: the anchor
        # itself), chain = (frame, parent, ..., anchor) (None past _CHAIN_MAX frames), so
        # a new pair below one anchor costs one product (see _anchor_product). Dropped
        # whole on any change of a static value or of the parents; samples keep it.
        self._anchors: dict = {}
        self._seen_once: set = set()  # pairs looked up once (see _plan)
        self._version = 0
        self._listeners: list[Callable[[int], None]] = []

    # ------------------------------------------------------------------ inspection
    @property
    def version(self) -> int:
        """Increases by one with every applied write."""
        return self._version

    def __len__(self) -> int:
        return self._g.number_of_nodes()

    def __contains__(self, name) -> bool:
        try:
            return normalize_frame_name(name) in self._g
        except InvalidInputError:
            return False

    @property
    def edge_count(self) -> int:
        """The number of edges (kept by every write: O(1))."""
        return self._edge_total

    def frames(self) -> list[FrameInfo]:
        """Every frame, sorted by name."""
        with self._lock:
            return [self._frame_info(n) for n in sorted(self._g)]

    # HOOK(hardening): names and edge keys without building every FrameInfo/EdgeInfo under
    # the lock, so the service can page through a big graph (api/routers/_pages.py)
    def frame_names(self) -> list[str]:
        """Every frame name (unsorted), copied under the lock."""
        with self._lock:
            return list(self._g)

    def edge_keys(self) -> list[tuple[str, str]]:
        """Every edge as ``(parent, child)`` (unsorted), copied under the lock."""
        with self._lock:
            return list(self._g.edges())

    def frame(self, name: str) -> FrameInfo:
        """One frame (:class:`FrameNotFoundError` if unknown)."""
        name = normalize_frame_name(name)
        with self._lock:
            self._require_frame(name)
            return self._frame_info(name)

    def edges(self) -> list[EdgeInfo]:
        """Every edge, sorted by ``(parent, child)``."""
        with self._lock:
            now = _time.monotonic()
            return [self._edge_info(d["edge"], now)
                    for _, _, d in sorted(self._g.edges(data=True), key=lambda e: e[:2])]

    def edge(self, parent: str, child: str) -> EdgeInfo:
        """One edge (:class:`EdgeNotFoundError` if there is none)."""
        parent, child = normalize_frame_name(parent, "parent"), normalize_frame_name(child, "child")
        with self._lock:
            return self._edge_info(self._require_edge(parent, child), _time.monotonic())

    def stale_edges(self) -> list[EdgeInfo]:
        """Dynamic edges whose newest sample is older than their time-to-live."""
        return [e for e in self.edges() if e.stale]

    def path(self, target: str, source: str) -> list[str]:
        """The frames from ``target`` to ``source`` a lookup composes along."""
        target, source = self._names(target, source)
        with self._lock:
            return list(self._plan(target, source).path)

    def subscribe(self, listener: Callable[[int], None]) -> Callable[[], None]:
        """Call ``listener(version)`` after every applied write; returns an unsubscribe."""
        self._listeners.append(listener)
        return lambda: self._listeners.remove(listener) if listener in self._listeners else None

    # ------------------------------------------------------------------ writes
    def add_frame(self, name: str, kind: str | FrameKind = FrameKind.SPATIAL,
                  description: str | None = None) -> bool:
        """Create a frame (True) or replace its kind and description (False)."""
        return self._add_frames([(name, kind, description)])[0]

    def _add_frames(self, frames) -> list[bool]:
        """:meth:`add_frame` for many ``(name, kind, description)`` at once, atomically
        (all are validated before any is written); per frame, whether it is new."""
        parsed = []
        for name, kind, description in frames:
            name = normalize_frame_name(name)
            kind = _frame_kind(kind)
            if description is not None and not isinstance(description, str):
                raise InvalidInputError(f"description of frame {name!r} must be a string",
                                        field="description", frame=name)
            parsed.append((name, kind, description))
        with self._write_lock:
            g = self._g
            created, new = [], set()
            for name, kind, _ in parsed:
                if name in g:
                    if kind != g.nodes[name]["kind"]:
                        self._check_kind_change(name, kind)
                    created.append(False)
                else:
                    created.append(name not in new)
                    new.add(name)
            if new:
                self._check_limit("frames", len(g) + len(new), self.max_frames)
            self._commit([AddFrame(name, kind.value, d) for name, kind, d in parsed])
        return created

    def remove_frame(self, name: str) -> None:
        """Remove a frame and every edge touching it."""
        name = normalize_frame_name(name)
        with self._write_lock:
            self._require_frame(name)
            self._commit([RemoveFrame(name)])

    def remove_transform(self, parent: str, child: str) -> None:
        """Remove the edge ``parent -> child`` (its frames stay)."""
        parent, child = normalize_frame_name(parent, "parent"), normalize_frame_name(child, "child")
        with self._write_lock:
            self._require_edge(parent, child)
            self._commit([RemoveEdge(parent, child)])

    def set_transform(self, parent: str, child: str, transform, stamp: float | None = None, *,
                      ttl: float | None = None, reparent: bool = False) -> bool:
        """Set ``T_parent_child``: static when ``stamp`` is None, else add a sample.

        Parameters
        ----------
        parent, child : str
            Frame names; unknown frames are created (``image`` for the parent of a
            projection, ``spatial`` otherwise).
        transform : Transform or array_like (4, 4) / (3, 4)
            Maps child coordinates to parent coordinates.
        stamp : float, optional
            Seconds. Given: the edge is dynamic and this is one sample of its history
            (a static edge becomes dynamic). None: the edge is static (a dynamic edge
            becomes static and forgets its history).
        ttl : float, optional
            Time-to-live of a dynamic edge (seconds on the service clock).
        reparent : bool
            Remove the child's other parent edges first (tf2's single-parent semantics).

        Returns
        -------
        bool
            True when the edge is new.
        """
        if self.journal is None:  # the common case: an update of an existing edge
            done = self._set_existing(parent, child, transform, stamp, ttl, reparent)
            if done is not None:
                return done
        return self.set_transforms([(parent, child, transform, stamp, ttl)],
                                   reparent=reparent)[0]

    def _set_existing(self, parent, child, transform, stamp, ttl, reparent):
        """Fast path of :meth:`set_transform`: a new value (static -> static) or a new
        sample (dynamic -> dynamic) of an edge that exists, with nothing to journal.

        Returns False (not a new edge) when it applied the write, None when the write
        is anything else (a new edge or frame, a change between static and dynamic, a
        limit to check, an error to raise): :meth:`set_transforms` then does it.
        """
        try:
            parent, child = _NAMES[parent], _NAMES[child]  # names validated before
        except (KeyError, TypeError):
            return None
        if parent == child:
            return None
        T = transform if type(transform) is Transform else Transform(transform)
        if stamp is not None:
            if type(stamp) is not float and type(stamp) is not int:
                return None
            stamp = float(stamp)
            if not _isfinite(stamp):
                return None
        if ttl is not None:
            ttl = as_scalar(ttl, "ttl", positive=True)
        g = self._g
        with self._write_lock:
            data = g._succ.get(parent, _EMPTY).get(child)  # networkx's adjacency dicts
            if data is None:
                return None
            if ((self.max_frames is not None and len(g._node) > self.max_frames)
                    or (self.max_edges is not None and self._edge_total > self.max_edges)):
                return None  # over a limit already (it was lowered): the general path raises
            e = data["edge"]
            if (stamp is None) is (e.static is None):
                return None  # static <-> dynamic: plans change
            if reparent and len(g._pred[child]) != 1:
                return None
            nodes = g._node
            pk, ck = nodes[parent]["kind"], nodes[child]["kind"]
            if ck is not _SPATIAL or pk is not (_IMAGE if T._kind is _PROJ else _SPATIAL):
                return None  # the general path raises the error
            if stamp is None:
                with self._lock:
                    e.static, e.ttl = T, None
                    self._drop_plans_through(e)  # plans hold static products
                    self._drop_anchors_below(child)
                    self._version += 1
            else:
                h = e.history
                if stamp < h.stamps[-1] - self.cache_duration:
                    return None  # too old: the general path raises
                with self._lock:
                    now = _time.monotonic()
                    h.insert(Sample(stamp, T, now))
                    e.last_arrival = now
                    if ttl is not None:
                        e.ttl = ttl
                    self._version += 1
            if self._listeners:
                self._notify()
        return False

    def set_transforms(self, items: Iterable, *, reparent: bool = False) -> list[bool]:
        """Apply many edge updates atomically: all of them, or (on any error) none.

        ``items`` are tuples ``(parent, child, transform[, stamp[, ttl]])`` or dicts with
        those keys. A dict may also carry ``"reparent": True/False``, which overrides the
        ``reparent`` keyword for that item (None or no key: the keyword); tuples follow the
        keyword. Items apply in order. Returns, per item, whether its edge is new.
        """
        parsed, flags = _parse_items(items, reparent)
        with self._write_lock:
            changes, created = self._prepare_edges(parsed, flags)
            self._commit(changes)
        return created

    def clear(self) -> None:
        """Remove every frame and edge."""
        with self._write_lock:
            self._commit([RemoveFrame(n) for n in sorted(self._g)])

    def apply_changes(self, changes: list[Change], *, journal: bool = False) -> None:
        """Replay change records (e.g. from a store); ``journal=False`` skips the journal."""
        with self._write_lock:
            if journal:
                self._commit(changes)
            else:
                with self._lock:
                    self._apply(changes)
                self._notify()

    # ------------------------------------------------------------------ lookups
    def lookup(self, target: str, source: str, time: float | None = None) -> LookupResult:
        """``T_target_source`` at ``time`` (None: the latest common time of the path).

        Raises
        ------
        FrameNotFoundError, NoPathError, NotInvertibleError, ExtrapolationError,
        StaleTransformError
        """
        # The hot path: a plan of static edges holds its finished answer. Plans are
        # built and dropped under the lock and never changed, so one read without it
        # sees the graph as it was before or after any write (never halfway through).
        # Plans are keyed by normalized names: a hit proves the names valid.
        if time is None or (type(time) is float and _isfinite(time)):
            try:
                plan = self._plans.get((target, source))
            except TypeError:  # an unhashable name: the checks below explain it
                plan = None
            if plan is not None and plan.result is not None:
                return plan.result
        try:
            target, source = _NAMES[target], _NAMES[source]  # names validated before
        except (KeyError, TypeError):
            target, source = self._names(target, source)
        if time is not None and (type(time) is not float or not _isfinite(time)):
            time = as_scalar(time, "time")
        with self._lock:
            plan = self._plan(target, source)
            if plan.result is not None:
                return plan.result
            m, kind, used = evaluate(plan, time, self.default_ttl)
        return LookupResult(Transform._trusted(m, kind), target, source, plan.path, used)

    def lookup_at(self, target: str, target_time: float, source: str, source_time: float,
                  fixed: str) -> LookupResult:
        """The source at ``source_time`` seen from the target at ``target_time``.

        Composes ``T_target_fixed(target_time) @ T_fixed_source(source_time)`` through a
        frame ``fixed`` that does not move over the interval (tf2's advanced lookup). The
        reported ``time`` is ``target_time``.
        """
        target, source = self._names(target, source)
        fixed = normalize_frame_name(fixed, "fixed")
        target_time = as_scalar(target_time, "target_time")
        source_time = as_scalar(source_time, "source_time")
        with self._lock:  # both halves from one state of the graph (no write between)
            for name, field in ((target, "target"), (source, "source"), (fixed, "fixed")):
                self._require_frame(name, field)
            a = self._lookup_held(target, fixed, target_time)
            b = self._lookup_held(fixed, source, source_time)
        if b.transform.is_projection:
            raise NotInvertibleError(f"fixed frame {fixed!r} is reached from the source only "
                                     "through a projection", frame=fixed)
        path = a.path + b.path[1:]
        return LookupResult(a.transform @ b.transform, a.target, b.source, path, target_time)

    def _lookup_held(self, target: str, source: str, time: float | None) -> LookupResult:
        """:meth:`lookup` of normalized names and a checked time, with the lock held (so
        a caller composing several lookups reads one state of the graph)."""
        plan = self._plan(target, source)
        if plan.result is not None:
            return plan.result
        m, kind, used = evaluate(plan, time, self.default_ttl)
        return LookupResult(Transform._trusted(m, kind), target, source, plan.path, used)

    def transform_points(self, target: str, source: str, points, time: float | None = None):
        """Points ``(N, 3)`` (or homogeneous ``(N, 4)``) of ``source`` expressed in ``target``."""
        return self.lookup(target, source, time).transform.apply(points)

    def transform_homogeneous(self, target: str, source: str, points, time=None):
        """Homogeneous points ``(N, 4)``; rows with ``h = 0`` are directions."""
        from ._validation import as_batch

        p, single = as_batch(points, "points", 4)
        out = self.lookup(target, source, time).transform._apply(p)
        return out[0] if single else out

    def transform_vectors(self, target: str, source: str, vectors, time=None):
        """Direction vectors ``(N, 3)``: rotated (linear part), never translated."""
        return self.lookup(target, source, time).transform.apply_vectors(vectors)

    def transform_planes(self, target: str, source: str, planes, time=None):
        """Planes ``[nx, ny, nz, d]`` (``n . x + d = 0``) of ``source`` in ``target``."""
        return self.lookup(target, source, time).transform.apply_planes(planes)

    def project(self, image: str, source: str, points, time: float | None = None):
        """Pixels and depth of points of ``source`` in the image frame ``image``.

        Returns a :class:`~framegraph.camera.Projection`: ``pixels (N, 2)`` (NaN where
        not in front), ``depth (N,)`` and ``in_front (N,)``.
        """
        source = normalize_frame_name(source, "source")
        time = None if time is None else as_scalar(time, "time")
        with self._lock:
            res = self._image_lookup(image, source, "source", time)
        return camera.project(res.transform, points, res.time)

    def backproject(self, image: str, pixels, target: str, plane=None,
                    time: float | None = None):
        """Rays (or plane hits) in ``target`` of pixels of ``image``.

        Without ``plane``: :class:`~framegraph.camera.Rays` with the camera centre and
        unit directions in ``target``. With ``plane = (frame, [nx, ny, nz, d])``:
        :class:`~framegraph.camera.PlaneHits` with the intersection points in ``target``
        and ``hit`` False where the ray is parallel to the plane or meets it behind the
        camera (those points are NaN).
        """
        target = normalize_frame_name(target, "target")
        time = None if time is None else as_scalar(time, "time")
        if plane is not None:
            if not isinstance(plane, (tuple, list)) or len(plane) != 2:
                raise InvalidInputError("plane must be (frame, [nx, ny, nz, d])",
                                        field="plane")
            frame, coeffs = plane
            frame = normalize_frame_name(frame, "plane.frame")
        with self._lock:  # the camera and the plane from one state of the graph
            res = self._image_lookup(image, target, "target", time)
            if plane is not None:
                self._require_frame(frame, "plane.frame")
                plane_t = self._lookup_held(target, frame, res.time if time is None else time)
        if plane is None:
            return camera.backproject(res.transform, pixels, res.time)
        plane_in_target = plane_t.transform.apply_planes(coeffs)
        return camera.intersect(res.transform, pixels, plane_in_target, res.time)

    def check_consistency(self, time: float | None = None):
        """Residuals of every independent loop; see :mod:`framegraph.consistency`."""
        from .consistency import check_consistency

        return check_consistency(self, time)

    # ------------------------------------------------------------------ serialisation
    def to_dict(self) -> dict:
        """JSON-safe snapshot (frames, kinds, static values, histories); see :meth:`from_dict`."""
        from .serialize import graph_to_dict

        return graph_to_dict(self)

    @classmethod
    def from_dict(cls, data: dict, **kwargs) -> FrameGraph:
        """Rebuild a graph from :meth:`to_dict` output, validated like ordinary writes
        (frame names and kinds, transform kinds, the image rules): a snapshot they would
        refuse raises, naming the frame or edge, and builds nothing."""
        from .serialize import graph_from_dict

        return graph_from_dict(data, cls, **kwargs)

    def to_node_link(self) -> dict:
        """networkx node-link JSON of the frames and edges."""
        from .serialize import graph_to_node_link

        return graph_to_node_link(self)

    def to_dot(self) -> str:
        """Graphviz DOT text (no Graphviz needed)."""
        from .serialize import graph_to_dot

        return graph_to_dot(self)

    # ================================================================== internals
    def _names(self, target, source) -> tuple[str, str]:
        return normalize_frame_name(target, "target"), normalize_frame_name(source, "source")

    def _require_frame(self, name: str, field: str = "frame") -> None:
        if name not in self._g:
            close = close_names(name, self._g._node)
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise FrameNotFoundError(f"frame {name!r} does not exist{hint}", frame=name,
                                     field=field, suggestions=close)

    def _require_edge(self, parent: str, child: str) -> Edge:
        data = self._g.get_edge_data(parent, child)
        if data is None:
            for f, field in ((parent, "parent"), (child, "child")):
                self._require_frame(f, field)
            raise EdgeNotFoundError(f"there is no edge {parent!r} -> {child!r}",
                                    parent=parent, child=child)
        return data["edge"]

    def _frame_info(self, name: str) -> FrameInfo:
        node = self._g.nodes[name]
        return FrameInfo(name, node["kind"], tuple(sorted(self._g.pred[name])),
                         tuple(sorted(self._g.succ[name])), node.get("description"))

    def _edge_info(self, e: Edge, now: float) -> EdgeInfo:
        if e.static is not None:
            return EdgeInfo(e.parent, e.child, e.static, True, 0, None, None, None, None, False)
        h = e.history
        ttl = e.ttl if e.ttl is not None else self.default_ttl
        age = now - e.last_arrival
        return EdgeInfo(e.parent, e.child, h.newest.transform, False, len(h), h.first, h.last,
                        ttl, age, ttl is not None and age > ttl)

    def _check_limit(self, what: str, count: int, limit: int | None) -> None:
        if limit is not None and count > limit:
            raise LimitExceededError(
                f"the graph may hold at most {limit} {what}; this write would make {count} "
                f"(setting max_{what})", limit=f"max_{what}", maximum=limit)

    def _check_kind_change(self, name: str, kind: FrameKind) -> None:
        if self._g.pred[name] or self._g.succ[name]:
            raise InvalidInputError(
                f"frame {name!r} has edges; remove them before changing its kind to "
                f"{kind.value}", frame=name, field="kind")

    # -- writes ---------------------------------------------------------------
    def _prepare_edges(self, parsed, reparent: list[bool]):
        """The changes for ``parsed`` items; ``reparent[i]`` is item i's reparent flag."""
        g = self._g
        new_frames: dict[str, FrameKind] = {}
        seen_edges: set[tuple[str, str]] = set()
        removed: set[tuple[str, str]] = set()
        pending_newest: dict[tuple[str, str], float] = {}
        changes: list[Change] = []
        created: list[bool] = []
        new_edges = 0

        def kind_of(name):
            if name in new_frames:
                return new_frames[name]
            return g.nodes[name]["kind"] if name in g else None

        for i, (parent, child, T, stamp, ttl) in enumerate(parsed):
            where = f"transforms[{i}] ({parent} -> {child})" if len(parsed) > 1 else \
                f"edge {parent} -> {child}"
            pk, ck = kind_of(parent), kind_of(child)
            if T.kind is _PROJ:
                if pk is FrameKind.SPATIAL:
                    raise InvalidTransformError(
                        f"{where}: a 3x4 projection must have an image frame as its parent; "
                        f"{parent!r} is spatial", parent=parent, child=child, field="parent")
                if ck is FrameKind.IMAGE:
                    raise InvalidTransformError(
                        f"{where}: a projection maps a spatial frame into an image; child "
                        f"{child!r} is an image frame", parent=parent, child=child,
                        field="child")
                pk = pk or FrameKind.IMAGE
            else:
                for f, k, role in ((parent, pk, "parent"), (child, ck, "child")):
                    if k is FrameKind.IMAGE:
                        raise InvalidTransformError(
                            f"{where}: {role} {f!r} is an image frame; an image frame can only "
                            "be the parent of a 3x4 projection", parent=parent, child=child,
                            field=role)
                pk = pk or FrameKind.SPATIAL
            ck = ck or FrameKind.SPATIAL
            for f, k in ((parent, pk), (child, ck)):
                if f not in g and f not in new_frames:
                    new_frames[f] = k
                    changes.append(AddFrame(f, k.value))
            if reparent[i]:
                # the child's parents as of the items so far: the graph's, less those this
                # batch removed, plus those it added
                olds = [p for p in (g.pred[child] if child in g else ())
                        if (p, child) not in removed]
                olds += [p for (p, c) in seen_edges if c == child and p not in olds]
                for old in olds:
                    # a camera's projection into its image is not a spatial parent: keep it
                    if old != parent and kind_of(old) is not FrameKind.IMAGE:
                        removed.add((old, child))
                        seen_edges.discard((old, child))
                        pending_newest.pop((old, child), None)
                        changes.append(RemoveEdge(old, child))
                        new_edges -= 1
            key = (parent, child)
            exists = (g.has_edge(parent, child) and key not in removed) or key in seen_edges
            if not exists:
                new_edges += 1
            created.append(not exists)
            seen_edges.add(key)
            if stamp is not None:
                e = g.get_edge_data(parent, child, {}).get("edge")
                newest = pending_newest.get(key)
                if e is not None and e.history is not None and key not in removed:
                    newest = max(newest or e.history.last, e.history.last)
                if newest is not None and stamp < newest - self.cache_duration:
                    raise ExtrapolationError(
                        f"{where}: sample stamp {stamp} is older than the edge's cache window "
                        f"[{newest - self.cache_duration}, {newest}] ({self.cache_duration} s "
                        "behind its newest sample); it would be dropped at once",
                        parent=parent, child=child, stamp=stamp,
                        available=[newest - self.cache_duration, newest])
                pending_newest[key] = max(stamp, newest if newest is not None else stamp)
            changes.append(SetEdge(parent, child, T.matrix, T.kind.value, stamp, ttl))
        if self.max_frames is not None:
            self._check_limit("frames", len(g) + len(new_frames), self.max_frames)
        if self.max_edges is not None:
            self._check_limit("edges", self._edge_total + new_edges, self.max_edges)
        return changes, created

    def _commit(self, changes: list[Change]) -> None:
        """Journal, then apply under the read lock (caller holds the write lock)."""
        if not changes:
            return
        if self.journal is not None:
            self.journal.write(changes)  # slow I/O: readers keep going meanwhile
        with self._lock:
            self._apply(changes)
        self._notify()

    def _apply(self, changes: list[Change]) -> None:
        g = self._g
        topology = False
        parents = False  # the parent structure changed (the tree walk's cache goes)
        values: list[Edge] = []  # static edges with a new static value
        recount = False
        now = _time.monotonic()
        for c in changes:
            if isinstance(c, SetEdge):
                data = g.get_edge_data(c.parent, c.child)
                if data is None:
                    for f in (c.parent, c.child):
                        if f not in g:
                            kind = FrameKind.IMAGE if (f == c.parent and c.kind == "projection") \
                                else FrameKind.SPATIAL
                            g.add_node(f, kind=kind, description=None)
                    e = Edge(c.parent, c.child)
                    g.add_edge(c.parent, c.child, edge=e)
                    self._edge_total += 1
                    parents = True
                    if g._node[c.parent]["kind"] is _SPATIAL:
                        if self._spatial_parents(c.child) == 2:
                            self._multi_parent += 1
                    else:
                        self._projections += 1
                    topology = True
                else:
                    e = data["edge"]
                m = c.matrix
                if not (isinstance(m, np.ndarray) and not m.flags.writeable
                        and m.dtype == np.float64):
                    m = np.array(m, dtype=np.float64)
                T = Transform._trusted(m, TransformKind(c.kind))
                if c.stamp is None:
                    if e.static is None:
                        topology = True  # dynamic -> static changes the plans
                    else:
                        values.append(e)  # plans through it hold its old value
                    e.static, e.history, e.ttl = T, None, None
                else:
                    if e.history is None:
                        e.history = EdgeHistory(self.cache_duration, self.max_samples)
                        e.static = None
                        topology = True
                    e.history.insert(Sample(float(c.stamp), T, now))
                    e.last_arrival = now
                    if c.ttl is not None:
                        e.ttl = c.ttl
            elif isinstance(c, AddFrame):
                if c.name in g:
                    if (g._node[c.name]["kind"] is not FrameKind(c.kind)
                            and (g._pred[c.name] or g._succ[c.name])):
                        recount = parents = True  # only replayed records get here
                    g.nodes[c.name]["kind"] = FrameKind(c.kind)
                    if c.description is not None:
                        g.nodes[c.name]["description"] = c.description
                else:
                    g.add_node(c.name, kind=FrameKind(c.kind), description=c.description)
                topology = True
            elif isinstance(c, RemoveEdge) and g.has_edge(c.parent, c.child):
                self._forget_parent(c.parent, c.child)
                g.remove_edge(c.parent, c.child)
                self._edge_total -= 1
                topology = parents = True
            elif isinstance(c, RemoveFrame) and c.name in g:
                for child in list(g.succ[c.name]):
                    if child != c.name:  # a self-loop (replayed records) is counted below
                        self._forget_parent(c.name, child)
                if self._spatial_parents(c.name) >= 2:
                    self._multi_parent -= 1
                nodes = g._node
                self._projections -= sum(1 for p in g._pred[c.name]  # projections into it
                                         if nodes[p]["kind"] is not _SPATIAL)
                succ = g._succ[c.name]  # a self-loop (only from replayed records) counts once
                self._edge_total -= len(g._pred[c.name]) + len(succ) - (c.name in succ)
                g.remove_node(c.name)
                topology = parents = True
        if recount:  # a frame with edges changed kind: count both again, from scratch
            self._multi_parent = sum(self._spatial_parents(n) >= 2 for n in g._node)
            self._projections = sum(1 for a, _ in g.edges() if g._node[a]["kind"] is not _SPATIAL)
        if topology:
            self._plans.clear()
            self._paths.clear()
            self._plan_gen += 1
        else:
            for e in values:
                self._drop_plans_through(e)
        if topology or parents:
            self._anchors = {}
        else:
            for e in values:
                self._drop_anchors_below(e.child)
        if parents:
            self._tree_info.clear()
        self._version += 1

    def _notify(self) -> None:
        """Tell listeners about the new version (outside the locks, so they may read)."""
        version = self._version
        for listener in list(self._listeners):
            with contextlib.suppress(Exception):  # a listener must never break a write
                listener(version)

    # -- paths and plans ----------------------------------------------------------
    def _plan(self, target: str, source: str) -> Plan:
        key = (target, source)
        plan = self._plans.get(key)
        if plan is not None:
            return plan
        if len(self._plans) > 100_000:
            self._plans.clear()
            self._plan_gen += 1
        path = self._paths.get(key)
        if path is None:
            self._require_frame(target, "target")
            self._require_frame(source, "source")
            succ = self._g._succ
            if (self._multi_parent == 0 and target != source and source not in succ[target]
                    and target not in succ[source]):  # (one edge: its own matrix, exactly)
                # a new pair below one anchor: one product, and the tree walk for the path
                r = self._anchor_product(target, source)
                if r is not None:
                    m, path = r
                    if path is None:
                        path = self._tree_path(target, source, images=False)
                    plan = _answered(Plan.product(path, m, _RIGID))
                    # cached from a pair's second lookup on: one-off pairs in a big tree
                    # would fill the cache, and the garbage collector's scans with it
                    seen = self._seen_once
                    if key in seen:
                        seen.discard(key)
                        self._plans[key] = plan
                        self._register(key, path)
                    else:
                        if len(seen) > 100_000:
                            seen.clear()
                        seen.add(key)
                    return plan
            path = self._find_path(target, source)
            if len(self._paths) > 100_000:
                self._paths.clear()
            self._paths[key] = path
        plan = self._plans[key] = _answered(build_plan(self._g._succ, path, key, self._plan_gen))
        return plan

    def _anchor_product(self, target: str, source: str):
        """``(T_target_source, path)`` when both frames hang below one anchor by static
        rigid edges (so the tree path between them has only such edges), else None.

        The product is ``W_target^-1 W_source``; the path comes from the frames' chains
        up to the anchor (None for chains too deep to keep: the caller walks the tree).
        Used only while both reaches stay within ``_ANCHOR_REACH`` (frame units):
        composing through the anchor adds a rounding error of about ``eps * (|t_target|
        + |t_source|)``, which that keeps below ~1e-12; farther out (a map frame
        kilometres away) the path product is used instead.
        """
        anchors = self._anchors
        a = anchors.get(target) or self._fill_anchor(target)
        b = anchors.get(source) or self._fill_anchor(source)
        if a is None or b is None or a[0] != b[0] or not a[3] + b[3] <= _ANCHOR_REACH:
            return None  # (not <=: a NaN reach, from an overflow, is no shortcut either)
        W = a[1]
        if W is None:  # the target is the anchor
            m = np.array(b[1])
        else:
            inv = a[2]
            if inv is None:  # W^-1 = [R^T, -R^T t], once per frame used as a target
                flat, _ = invert_flat(W[:3].ravel().tolist(), _RIGID)
                inv = np.array(flat + LAST_ROW).reshape(4, 4)
                anchors[target] = (a[0], W, inv, a[3], a[4])
            m = np.array(inv) if b[1] is None else inv.dot(b[1])
        ca, cb = a[4], b[4]
        if ca is None or cb is None:
            return m, None
        # (frame, parent, ..., anchor) each: the path runs up to the last common frame
        j = 1
        n = min(len(ca), len(cb))
        while j < n and ca[-1 - j] == cb[-1 - j]:
            j += 1
        return m, ca[:len(ca) - j + 1] + cb[:len(cb) - j][::-1]

    def _fill_anchor(self, node: str):
        """The anchor entry of ``node`` and of its ancestors up to a cached one; None
        when the parents above it form a cycle (caller holds the lock)."""
        anchors, info = self._anchors, self._tree_info
        succ, nodes = self._g._succ, self._g._node
        chain = []
        n = node
        while True:
            a = anchors.get(n)
            if a is not None:
                break
            t = info.get(n)
            if t is None:
                t = self._tree_fill(n)
            if t is False:
                return None
            p = t[0]
            T = None if p is None else succ[p][n]["edge"].static
            if (T is None or T._kind is not _RIGID or nodes[p]["kind"] is not _SPATIAL
                    or nodes[n]["kind"] is not _SPATIAL or not _orthonormal(T._matrix)):
                a = anchors[n] = (n, None, None, 0.0, (n,))  # an anchor: W is the identity
                break
            chain.append((n, T._matrix))
            n = p
        anchor, W, names = a[0], a[1], a[4]
        for n, m in reversed(chain):
            W = m if W is None else W.dot(m)
            x, y, z = W[:3, 3].tolist()
            names = None if names is None or len(names) >= _CHAIN_MAX else (n, *names)
            # W^-1 (None): computed by _anchor_product when the frame is first a target
            a = anchors[n] = (anchor, W, None, abs(x) + abs(y) + abs(z), names)
        return a

    def _drop_anchors_below(self, child: str) -> None:
        """Forget the anchor entries that may hold the value of an edge into ``child``:
        those of ``child`` and of the frames below it that have one (an entry implies
        one for each frame above it, up to its anchor). Caller holds the lock."""
        anchors = self._anchors
        if not anchors:
            return
        succ = self._g._succ
        stack = [child]
        while stack:
            n = stack.pop()
            if anchors.pop(n, None) is not None:
                stack.extend(succ[n])

    def _register(self, key, path) -> None:
        """Register the cached plan ``key`` on the static edges of ``path`` (so that a new
        value of any of them drops it, as for the plans of :func:`build_plan`)."""
        succ, gen = self._g._succ, self._plan_gen
        for a, b in zip(path, path[1:], strict=False):
            data = succ[a].get(b)
            (succ[b][a] if data is None else data)["edge"].hold(key, gen)

    def _spatial_parents(self, name: str) -> int:
        nodes = self._g._node
        return sum(1 for p in self._g._pred[name] if nodes[p]["kind"] is _SPATIAL)

    def _forget_parent(self, parent: str, child: str) -> None:
        """Update the counters for the edge ``parent -> child`` about to go."""
        if self._g._node[parent]["kind"] is _SPATIAL:
            if self._spatial_parents(child) == 2:
                self._multi_parent -= 1
        else:
            self._projections -= 1

    def _drop_plans_through(self, e: Edge) -> None:
        """Drop the cached plans holding ``e``'s static value (caller holds the lock)."""
        if e.plan_gen == self._plan_gen and e.plan_keys:
            pop = self._plans.pop
            for key in e.plan_keys:
                pop(key, None)
            e.plan_keys = set()

    def _find_path(self, target: str, source: str) -> tuple[str, ...]:
        if target == source:
            return (target,)
        if self._multi_parent == 0:
            kinds = self._g._node
            if kinds[target]["kind"] is _IMAGE:  # the image of one camera: through it
                cameras = self._g._succ[target]
                if len(cameras) == 1 and kinds[source]["kind"] is _SPATIAL:
                    (camera,) = cameras
                    try:
                        path = self._tree_path(camera, source)
                    except NoPathError:
                        raise self._no_path(target, source) from None  # (names the image)
                    if path is not None:
                        return (target, *path)
            elif kinds[source]["kind"] is _SPATIAL:
                path = self._tree_path(target, source)
                if path is not None:
                    return path
        return self._bfs_path(target, source)

    def _tree_path(self, target: str, source: str, images: bool = True):
        return tree_path(self._g, self._tree_info, target, source, images, self._projections)

    def _tree_fill(self, node: str):
        return tree_fill(self._g, self._tree_info, node)

    def _bfs_path(self, target: str, source: str) -> tuple[str, ...]:
        return bfs_path(self._g, target, source, self._multi_parent, self._projections)

    def _no_path(self, target: str, source: str, roots=None) -> NoPathError:
        return no_path(self._g, target, source, self._multi_parent, roots, self._projections)

    # -- images --------------------------------------------------------------------
    def _image_lookup(self, image: str, other: str, other_field: str, time) -> LookupResult:
        """``P_image_other`` for project / backproject (``other`` normalized, ``time``
        checked; the caller holds the lock)."""
        image = normalize_frame_name(image, "image")
        self._require_frame(image, "image")
        if self._g.nodes[image]["kind"] is not FrameKind.IMAGE:
            raise InvalidInputError(f"frame {image!r} is a spatial frame; project and "
                                    "backproject need an image frame", frame=image,
                                    field="image")
        self._require_frame(other, other_field)
        res = self._lookup_held(image, other, time)
        if not res.transform.is_projection:
            raise InvalidInputError(f"the path from {other!r} to image {image!r} has no "
                                    "projection", frame=image, field="image")
        return res


def _answered(plan: Plan) -> Plan:
    """``plan`` with the answer every lookup of it returns, when all its edges are static."""
    if plan.transform is not None:
        path = plan.path
        plan.result = LookupResult(plan.transform, path[0], path[-1], path, None)
    return plan


def _orthonormal(m: np.ndarray) -> bool:
    """Whether the rotation of a rigid matrix is orthonormal to rounding (|R^T R - I| <=
    1e-13). A rigid edge may be off by up to 1e-6 (calibration data); inverting W by its
    transpose would spread that error to every pair below it, so such an edge ends an
    anchor's run instead."""
    a, b, c, _, d, e, f, _, g, h, i, _ = m[:3].ravel().tolist()
    return (abs(a * a + d * d + g * g - 1.0) <= 1e-13 and abs(b * b + e * e + h * h - 1.0) <= 1e-13
            and abs(c * c + f * f + i * i - 1.0) <= 1e-13 and abs(a * b + d * e + g * h) <= 1e-13
            and abs(a * c + d * f + g * i) <= 1e-13 and abs(b * c + e * f + h * i) <= 1e-13)


_ANCHOR_REACH = 1e4  # see FrameGraph._anchor_product
_CHAIN_MAX = 64  # frames kept per anchor chain (deeper: the tree walk finds the path)
_RIGID = TransformKind.RIGID


def _frame_kind(kind) -> FrameKind:
    try:
        return FrameKind(str(kind.value if isinstance(kind, FrameKind) else kind).lower())
    except ValueError:
        raise InvalidInputError(f"frame kind must be 'spatial' or 'image'; got {kind!r}",
                                field="kind", value=str(kind)) from None


def _parse_items(items: Iterable, reparent: bool) -> tuple[list[tuple], list[bool]]:
    """Parsed ``(parent, child, T, stamp, ttl)`` items and each item's reparent flag.

    A dict item's ``"reparent"`` (True/False) overrides the keyword; None or no key, and
    tuples, follow it.
    """
    parsed, flags = [], []
    for i, item in enumerate(items):
        flag = reparent
        if isinstance(item, dict) and "reparent" in item:
            own = item["reparent"]
            if own is not None:
                if not isinstance(own, (bool, np.bool_)):
                    raise InvalidInputError(
                        f"transforms[{i}].reparent must be true or false; got {own!r}",
                        field=f"transforms[{i}].reparent")
                flag = bool(own)
            item = {k: v for k, v in item.items() if k != "reparent"}
        parsed.append(_parse_item(i, item))
        flags.append(bool(flag))
    return parsed, flags


def _parse_item(i: int, item):
    if isinstance(item, dict):
        unknown = set(item) - {"parent", "child", "transform", "stamp", "ttl"}
        if unknown:
            raise InvalidInputError(f"transforms[{i}] has unknown keys {sorted(unknown)}",
                                    field=f"transforms[{i}]")
        try:
            parent, child, T = item["parent"], item["child"], item["transform"]
        except KeyError as exc:
            raise InvalidInputError(f"transforms[{i}] is missing {exc.args[0]!r}",
                                    field=f"transforms[{i}]") from None
        stamp, ttl = item.get("stamp"), item.get("ttl")
    else:
        try:
            parent, child, T, *rest = item
        except (TypeError, ValueError):
            raise InvalidInputError(f"transforms[{i}] must be (parent, child, transform"
                                    "[, stamp[, ttl]]) or a dict", field=f"transforms[{i}]"
                                    ) from None
        if len(rest) > 2:
            raise InvalidInputError(f"transforms[{i}] has too many fields",
                                    field=f"transforms[{i}]")
        stamp = rest[0] if rest else None
        ttl = rest[1] if len(rest) > 1 else None
    parent = normalize_frame_name(parent, "parent")
    child = normalize_frame_name(child, "child")
    if parent == child:
        raise InvalidInputError(f"an edge needs two different frames; got {parent!r} -> "
                                f"{child!r}", field="child", frame=child)
    if not isinstance(T, Transform):
        T = Transform(T)
    if stamp is not None:
        stamp = as_scalar(stamp, "stamp")
    if ttl is not None:
        ttl = as_scalar(ttl, "ttl", positive=True)
    return parent, child, T, stamp, ttl
