"""The :class:`FrameGraph`: named frames, static and time-stamped edges, and lookups.

An edge ``parent -> child`` holds ``T_parent_child``: it maps coordinates in the child
frame to the parent frame (the notes' ``^A N = ^A_B T ^B N``). A lookup
``lookup(target, source)`` returns ``T_target_source`` by composing the edges along the
path between them, by post-multiplication; an edge walked against its direction is
inverted (closed form when rigid), and a 3x4 projection is only walked forward, into
its image frame.

Every edge has a role. **Tree** edges (the default) form a forest: a frame has at most
one tree parent and tree edges never close a cycle, so every lookup path is unique (tf2's
model). A **redundant** edge is a second measurement of a relation the tree already
holds (a hand-eye calibration, a camera calibrated to both the robot and the table): it
never changes a lookup; :meth:`FrameGraph.check_consistency` reports how well it agrees,
and ``lookup(..., path=[...])`` walks it when asked to.

This module is the facade: it validates (:mod:`framegraph._writes`), journals, applies
to the topology (:mod:`framegraph._topology`) and asks the resolver
(:mod:`framegraph._resolver`) for answers; it tells listeners about each write
(:mod:`framegraph._listeners`) and retries a write a shared store refused as stale
(:mod:`framegraph._conflict_retry`).
"""

from __future__ import annotations

import threading
from collections.abc import Callable, Iterable

from ._apply import add_leaf, apply, set_existing
from ._conflict_retry import retry_conflicts
from ._evaluate import evaluate
from ._graph_methods import GeometryMethods, RobotMethods
from ._graph_reads import ReadMethods
from ._group import check_write_limits, group_for
from ._listeners import ListenerMethods
from ._resolver import Resolver
from ._topology import Topology
from ._validation import as_scalar
from ._writes import parse_items, parse_time, prepare_edges
from .changes import AddFrame, Change, ClearDynamic, Journal, RemoveEdge, RemoveFrame
from .errors import (
    EdgeNotFoundError,
    FrameNotFoundError,
    InvalidInputError,
    LimitExceededError,
)
from .names import _CACHE as _NAMES  # validated name -> normalized name
from .names import NameIndex, normalize_frame_name
from .records import EdgeInfo, EdgeRole, FrameInfo, FrameKind, LookupResult, frame_kind
from .stamps import duration_ns
from .transform import Transform

__all__ = ["FrameGraph", "FrameKind", "FrameInfo", "EdgeInfo", "EdgeRole", "LookupResult"]

DEFAULT_CACHE_BYTES = 64 * 1024 * 1024


class FrameGraph(ReadMethods, GeometryMethods, RobotMethods, ListenerMethods):
    """A thread-safe graph of named frames whose edges hold homogeneous transforms.

    Parameters
    ----------
    cache_duration : float
        Seconds of history kept per dynamic edge, behind its newest stamp (tf2: 10 s).
        This is what bounds a history; a sample older than the newest minus this is
        refused (:class:`~framegraph.errors.StampTooOldError`).
    max_samples : int
        A cap on samples per dynamic edge, for memory only: the default holds 10 s at
        1.2 kHz (the oldest are dropped first).
    default_ttl : float, optional
        Time-to-live in seconds for dynamic edges without their own: an edge that has
        received no sample for longer (wall clock) is stale.
    max_frames, max_edges : int, optional
        Limits on the size of the graph (:class:`LimitExceededError` beyond).
    journal : Journal, optional
        Durable store; every write is committed to it before it is applied.
    cache_bytes : int
        Bound, in bytes, of the cache of resolved answers (an estimate; oldest first out).

    Examples
    --------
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

    def __init__(self, *, cache_duration: float = 10.0, max_samples: int = 12_000,
                 default_ttl: float | None = None, max_frames: int | None = None,
                 max_edges: int | None = None, journal: Journal | None = None,
                 cache_bytes: int = DEFAULT_CACHE_BYTES):
        self.cache_duration = as_scalar(cache_duration, "cache_duration", positive=True)
        self._cache_ns = duration_ns(self.cache_duration, "cache_duration")
        if isinstance(max_samples, bool) or int(max_samples) < 1:
            raise InvalidInputError(f"max_samples must be >= 1; got {max_samples}",
                                    field="max_samples")
        self.max_samples = int(max_samples)
        self.default_ttl = (None if default_ttl is None
                            else as_scalar(default_ttl, "default_ttl", positive=True))
        self.max_frames = max_frames
        self.max_edges = max_edges
        self.journal = journal
        if isinstance(cache_bytes, bool) or int(cache_bytes) < 0:
            raise InvalidInputError(f"cache_bytes must be >= 0; got {cache_bytes}",
                                    field="cache_bytes")
        self._topo = Topology()
        self._resolver = Resolver(self._topo, int(cache_bytes))
        self._cache = self._resolver.cache  # read without the lock by lookup's hot path
        self._names = NameIndex(self._topo.frames)
        # Writers serialise on _write_lock (validate, journal, apply); _lock guards the
        # in-memory state only while a write is applied, so readers never wait on I/O.
        self._write_lock = threading.Lock()
        self._lock = threading.Lock()
        self._version = 0
        #: the shared store's version the graph reflects (its journal's ``applied``, taken
        #: with each write applied; None for a journal without one: SQLite, none)
        self.journal_position: int | None = None
        self._group_commit = None  # a journal with group_commit: see _group.py
        self._listeners: list[Callable[[int], None]] = []
        self._change_listeners: list[Callable[[int, list], None]] = []

    # ------------------------------------------------------------------ inspection
    @property
    def version(self) -> int:
        """Increases by one with every applied write."""
        return self._version

    def __len__(self) -> int:
        return len(self._topo.frames)

    def __contains__(self, name) -> bool:
        try:
            return normalize_frame_name(name) in self._topo.frames
        except InvalidInputError:
            return False

    @property
    def edge_count(self) -> int:
        """The number of edges."""
        return len(self._topo.edges)

    @property
    def cache_bytes(self) -> int:
        """The bound of the answer cache, in bytes (see the constructor)."""
        return self._resolver.max_bytes

    def cache_info(self) -> dict:
        """``{"entries", "bytes", "max_bytes", "anchors"}`` of the answer cache."""
        r = self._resolver
        return {"entries": len(r.cache), "bytes": r.nbytes + r.anchor_bytes,
                "max_bytes": r.max_bytes, "anchors": r.anchored}

    # ------------------------------------------------------------------ writes
    def add_frame(self, name: str, kind: str | FrameKind = FrameKind.SPATIAL,
                  description: str | None = None) -> bool:
        """Create a frame (True) or replace its kind and description (False)."""
        return self._add_frames([(name, kind, description)])[0]

    @retry_conflicts
    def _add_frames(self, frames) -> list[bool]:
        """:meth:`add_frame` for many ``(name, kind, description)`` at once, atomically
        (all are validated before any is written); per frame, whether it is new."""
        parsed = []
        for name, kind, description in frames:
            name = normalize_frame_name(name)
            kind = frame_kind(kind)
            if description is not None and not isinstance(description, str):
                raise InvalidInputError(f"description of frame {name!r} must be a string",
                                        field="description", frame=name)
            parsed.append((name, kind, description))
        with self._write_lock:
            topo = self._topo
            created, new = [], set()
            for name, kind, _ in parsed:
                f = topo.frames.get(name)
                if f is not None:
                    if kind is not f.kind and (f.inc or f.out):
                        raise InvalidInputError(
                            f"frame {name!r} has edges; remove them before changing its kind "
                            f"to {kind.value}", frame=name, field="kind")
                    created.append(False)
                else:
                    created.append(name not in new)
                    new.add(name)
            if new:
                self._check_limit("frames", len(topo.frames) + len(new), self.max_frames)
            self._commit([AddFrame(name, kind.value, d) for name, kind, d in parsed])
        return created

    @retry_conflicts
    def remove_frame(self, name: str) -> None:
        """Remove a frame and every edge touching it."""
        name = normalize_frame_name(name)
        with self._write_lock:
            self._require_frame(name)
            self._commit([RemoveFrame(name)])

    @retry_conflicts
    def remove_transform(self, parent: str, child: str) -> None:
        """Remove the edge ``parent -> child`` (its frames stay)."""
        parent, child = normalize_frame_name(parent, "parent"), normalize_frame_name(child, "child")
        with self._write_lock:
            self._require_edge(parent, child)
            self._commit([RemoveEdge(parent, child)])

    def set_transform(self, parent: str, child: str, transform, stamp=None, *,
                      ttl: float | None = None, reparent: bool = False, role=None,
                      replace: bool = False, stamp_ns: int | None = None) -> bool:
        """Set ``T_parent_child``: static when no stamp is given, else add a sample.

        Parameters
        ----------
        parent, child : str
            Frame names; unknown frames are created (``image`` for the parent of a
            projection, ``spatial`` otherwise).
        transform : Transform or array_like (4, 4) / (3, 4)
            Maps child coordinates to parent coordinates.
        stamp : float or dict, optional
            Seconds (or a ROS stamp ``{"sec", "nanosec"}``); ``stamp_ns``: the same as
            integer nanoseconds, exactly. Given: the edge is dynamic and this is one
            sample of its history. Neither: the edge is static.
        ttl : float, optional
            Time-to-live of a dynamic edge (seconds).
        reparent : bool
            When ``child`` has another tree parent, move it under ``parent`` (removing
            the old tree edge) instead of refusing (:class:`ParentConflictError`).
        role : {"tree", "redundant"}, optional
            A new edge's role (default ``"tree"``); an existing edge keeps its own.
        replace : bool
            Replace the edge whatever it is (static or dynamic, tree or redundant),
            dropping its history, instead of refusing a change of kind
            (:class:`EdgeKindConflictError`).

        Returns
        -------
        bool
            True when the edge is new.
        """
        if (self.journal is None and ttl is None and role is None and not replace
                and type(transform) is Transform):
            done = set_existing(self, parent, child, transform, stamp, stamp_ns)
            if done is None:
                done = add_leaf(self, parent, child, transform, stamp, stamp_ns)
            if done is not None:
                return done
        item = {"parent": parent, "child": child, "transform": transform, "stamp": stamp,
                "stamp_ns": stamp_ns, "ttl": ttl, "role": role}
        return self.set_transforms([item], reparent=reparent, replace=replace)[0]

    def set_transforms(self, items: Iterable, *, reparent: bool = False,
                       replace: bool = False) -> list[bool]:
        """Apply many edge updates atomically: all of them, or (on any error) none.

        ``items`` are tuples ``(parent, child, transform[, stamp[, ttl]])`` or dicts with
        the keys ``parent, child, transform, stamp, stamp_ns, ttl, role, reparent,
        replace``; a dict's ``reparent`` / ``replace`` (True/False) override the keywords
        for that item. Items apply in order. Returns, per item, whether its edge is new.
        With a journal that groups commits (the Redis store), concurrent calls share
        store transactions (:mod:`framegraph._group`); each call stays all or nothing.
        """
        parsed = parse_items(items, reparent, replace)
        if getattr(self.journal, "group_commit", False):
            return group_for(self).submit(parsed)
        return self._set_parsed(parsed)

    @retry_conflicts
    def _set_parsed(self, parsed) -> list[bool]:
        with self._write_lock:
            changes, created, new_edges = prepare_edges(self._topo, parsed, self._cache_ns)
            check_write_limits(self, changes, new_edges)
            self._commit(changes)
        return created

    @retry_conflicts
    def clear(self) -> None:
        """Remove every frame and edge."""
        with self._write_lock:
            self._commit([RemoveFrame(n) for n in sorted(self._topo.frames)])

    @retry_conflicts
    def clear_dynamic(self) -> None:
        """Empty the history of every dynamic edge at once (the edges stay, dynamic):
        for bag replays and clock jumps, after which older stamps are accepted again."""
        with self._write_lock:
            self._commit([ClearDynamic()])

    @retry_conflicts
    def apply_changes(self, changes: list[Change], *, journal: bool = False) -> None:
        """Replay change records (e.g. from a store); ``journal=False`` skips the journal.

        Records from a store written before edges had roles may give a frame two
        parents or close a loop: such an edge is kept as a ``redundant`` edge.
        """
        with self._write_lock:
            if journal:
                self._commit(changes)
            else:
                with self._lock:
                    apply(self, changes, replay=True)
                    version = self._version
                self._notify(version, changes)

    def apply_replicated(self, changes: list[Change], *, replace: bool = False,
                         gate: Callable[[], bool] | None = None) -> bool:
        """Apply records another replica committed to a shared store (never journaled).

        Runs under the write lock, so it never interleaves with a write's validation and
        commit; ``gate()``, called under that lock first, may refuse (False: nothing is
        applied). ``replace`` empties the graph first (a resync from a snapshot).
        Robot models follow the records (:func:`framegraph._robot_replica.replicated`).
        Listeners are told as for any write. Returns whether the records were applied.
        """
        with self._write_lock:
            if gate is not None and not gate():
                return False
            if replace:
                changes = [RemoveFrame(n) for n in sorted(self._topo.frames)] + list(changes)
            with self._lock:
                apply(self, changes, replay=replace)
                version = self._version
                self._mark_position()
        from ._robot_replica import replicated  # robot models follow (outside the write

        try:                                # lock: the robots' lock is always taken first)
            replicated(self, changes, replace)
        finally:  # the graph holds the records whatever the models make of them
            self._notify(version, changes)
        return True

    # ------------------------------------------------------------------ lookups
    def lookup(self, target: str, source: str, time=None, *, path=None,
               time_ns: int | None = None) -> LookupResult:
        """``T_target_source`` at ``time`` (None: the latest common time of the path).

        Parameters
        ----------
        target, source : str
            The frames: the answer maps ``source`` coordinates to ``target``.
        time : float or dict, optional
            Seconds (or a ROS stamp); ``time_ns``: integer nanoseconds. Neither: the
            latest time every dynamic edge on the path has data for.
        path : sequence of str, optional
            Walk exactly these frames, ``target`` first and ``source`` last, over edges
            of any role (e.g. through a redundant calibration); without it, the tree path.

        Raises
        ------
        FrameNotFoundError, NoPathError, EdgeNotFoundError, NotInvertibleError,
        ExtrapolationError, StaleTransformError
        """
        # The hot path: a cached static plan holds its finished answer. Plans are built
        # and dropped under the lock and never changed, so one read without it sees the
        # graph as it was before or after any write. Keys are normalized names: a hit
        # proves the names valid.
        if path is None:
            try:
                plan = self._cache.get((target, source))
            except TypeError:  # an unhashable name: the checks below explain it
                plan = None
            if plan is not None:
                r = plan.result
                if r is not None:
                    return r
                # a cached dynamic plan: the names are valid; evaluate it at once
                t = None if time is None and time_ns is None else parse_time(time, time_ns)
                with self._lock:
                    if self._cache.get((target, source)) is plan:  # (still current)
                        m, kind, used = evaluate(plan, t, self.default_ttl)
                        return LookupResult(Transform._trusted(m, kind), target, source,
                                            plan.path, used)
        try:
            target, source = _NAMES[target], _NAMES[source]  # names validated before
        except (KeyError, TypeError):
            target, source = self._pair(target, source)
        t = parse_time(time, time_ns)
        with self._lock:
            return self._lookup_held(target, source, t, path)

    def _lookup_held(self, target: str, source: str, t: int | None, path=None) -> LookupResult:
        """:meth:`lookup` of normalized names and a time in ns, with the lock held (so a
        caller composing several lookups reads one state of the graph)."""
        frames = self._topo.frames
        if target not in frames or source not in frames:
            self._require_frame(target, "target")
            self._require_frame(source, "source")
        if path is None:
            return self._resolver.lookup(target, source, t, self.default_ttl)
        return self._resolver.lookup_path(self._path_arg(path, target, source), t,
                                          self.default_ttl)

    def _path_arg(self, path, target: str, source: str) -> tuple[str, ...]:
        if isinstance(path, str) or not hasattr(path, "__iter__"):
            raise InvalidInputError("path must be a list of frame names, target first and "
                                    "source last", field="path")
        names = tuple(normalize_frame_name(n, f"path[{i}]") for i, n in enumerate(path))
        if len(names) < 1 or names[0] != target or names[-1] != source:
            raise InvalidInputError(
                f"path must start at the target {target!r} and end at the source {source!r}; "
                f"got {list(names)}", field="path")
        for i, n in enumerate(names):
            self._require_frame(n, f"path[{i}]")
        return names

    # ================================================================== internals
    def _pair(self, target, source) -> tuple[str, str]:
        return normalize_frame_name(target, "target"), normalize_frame_name(source, "source")

    def _require_frame(self, name: str, field: str = "frame") -> None:
        if name not in self._topo.frames:
            close = self._names.close(name)
            hint = f"; did you mean {', '.join(repr(c) for c in close)}?" if close else ""
            raise FrameNotFoundError(f"frame {name!r} does not exist{hint}", frame=name,
                                     field=field, suggestions=close)

    def _require_edge(self, parent: str, child: str):
        e = self._topo.edges.get((parent, child))
        if e is None:
            for f, field in ((parent, "parent"), (child, "child")):
                self._require_frame(f, field)
            raise EdgeNotFoundError(f"there is no edge {parent!r} -> {child!r}",
                                    parent=parent, child=child)
        return e

    def _frame_info(self, f) -> FrameInfo:
        return f.info()

    def _edge_info(self, e, now: float) -> EdgeInfo:
        return e.info(now, self.default_ttl)

    def _check_limit(self, what: str, count: int, limit: int | None) -> None:
        if limit is not None and count > limit:
            raise LimitExceededError(
                f"the graph may hold at most {limit} {what}; this write would make {count} "
                f"(setting max_{what})", limit=f"max_{what}", maximum=limit)

    def _commit(self, changes: list[Change]) -> None:
        """Journal, then apply under the state lock (caller holds the write lock)."""
        if not changes:
            return
        if self.journal is not None:
            self.journal.write(changes)  # slow I/O: readers keep going meanwhile
        with self._lock:
            apply(self, changes)
            version = self._version
            self._mark_position()
        self._notify(version, changes)

    def _mark_position(self) -> None:
        """Under the state lock, after a write applied: :attr:`journal_position`."""
        if self.journal is not None:
            self.journal_position = getattr(self.journal, "applied", None)


