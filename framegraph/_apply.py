"""Writes applied to a graph's state: change records, and the two fast paths.

:func:`apply` applies change records (validated ones, or records replayed from a store)
to the topology, the edges' values and histories, and the resolver's cache, under the
graph's state lock. :func:`set_existing` and :func:`add_leaf` are the fast paths of
``FrameGraph.set_transform`` for the writes no rule can refuse -- a new value or sample
of an existing edge, a new leaf frame -- when there is nothing to journal;
:func:`add_samples` is the same as :func:`set_existing` for many new samples at one stamp
at once (a robot's joint state, :mod:`framegraph.robots`); anything else goes through
:mod:`framegraph._writes`. Internal machinery of the facade
(:mod:`framegraph.graph`), which owns the locks and the listeners.
"""

from __future__ import annotations

import time as _time

import numpy as np

from ._writes import parse_stamp
from .changes import AddFrame, Change, ClearDynamic, RemoveEdge, RemoveFrame, SetEdge
from .errors import InvalidInputError
from .history import EdgeHistory, JointSample, Sample, insert_joint_samples
from .names import _CACHE as _NAMES  # validated name -> normalized name
from .names import normalize_frame_name
from .records import EdgeRole, FrameKind
from .stamps import seconds_to_ns
from .transform import Transform, TransformKind

__all__ = ["apply", "set_existing", "add_leaf", "add_samples", "add_joint_samples",
           "write_joint_state"]

try:  # the C write of a robot's joint state (framegraph/_robot.c), when it was built
    from ._speedups import robot_write as _robot_write
except ImportError:  # pragma: no cover - the pure-Python build
    _robot_write = None

_PROJ = TransformKind.PROJECTION
_RIGID = TransformKind.RIGID
_SPATIAL, _IMAGE = FrameKind.SPATIAL, FrameKind.IMAGE
_TREE, _REDUNDANT = EdgeRole.TREE, EdgeRole.REDUNDANT
_monotonic, _wall = _time.monotonic, _time.time
# enum members by value (a dict lookup: an enum call costs ~10x more on the write path)
_TKIND = {k.value: k for k in TransformKind}
_FKIND = {k.value: k for k in FrameKind}
_ROLES = {k.value: k for k in EdgeRole}


def set_existing(g, parent, child, T: Transform, stamp, stamp_ns):
    """Fast path of :meth:`set_transform`: a new value (static -> static) or a new
    sample (dynamic -> dynamic) of an existing edge, with nothing to journal. False
    when it applied the write; None when the general path must (anything else)."""
    key = (parent, child)
    edges = g._topo.edges
    try:
        e = edges.get(key)  # keys are normalized names: a hit proves the names valid
    except TypeError:  # (an unhashable name: the general path explains)
        return None
    if e is None:  # (a new edge: no exception raised, the miss is the common case too)
        return None
    if (T._kind is _PROJ) is not e.projection:
        return None
    if stamp is None and stamp_ns is None:
        if e.static is None:
            return None
        with g._lock:
            if edges.get(key) is not e:
                return None
            g._resolver.edge_changed(e)
            e.static = T
            g._version += 1
            version = g._version
    else:
        h = e.history
        if h is None:
            return None
        if stamp is None and type(stamp_ns) is int:
            ns = stamp_ns
            if not -0x8000000000000000 <= ns <= 0x7FFFFFFFFFFFFFFF:
                return None
        elif stamp_ns is None and type(stamp) is float:
            try:
                ns = seconds_to_ns(stamp)
            except InvalidInputError:
                return None
        else:
            return None
        with g._lock:
            stamps = h.stamps
            if (stamps and ns < stamps[-1] - g._cache_ns) or edges.get(key) is not e:
                return None  # too old, or removed meanwhile: the general path explains
            h.insert(Sample(ns, T))
            e.last_arrival = _monotonic()
            e.arrival_wall = None
            g._version += 1
            version = g._version
    if g._change_listeners:
        ns = None if e.static is not None else ns
        g._notify(version, [SetEdge(parent, child, T._matrix, T._kind.value, ns, None,
                                       e.role.value, _wall() if ns is not None else None)])
    elif g._listeners:
        g._notify(version, None)
    return False


def add_samples(g, keys, transforms, stamp: float):
    """Fast path of ``set_transforms`` for new samples of existing dynamic edges at one
    stamp: all of them under one lock, one version, one listener notification (one
    batch of ``SetEdge`` records), with nothing to journal.

    Parameters
    ----------
    g : FrameGraph
    keys : list of (str, str)
        ``(parent, child)`` of each edge, normalized names.
    transforms : list of Transform
        ``T_parent_child`` of each new sample (trusted, not projections).
    stamp : float
        Seconds, the stamp of every sample.

    Returns
    -------
    bool or None
        True when it applied every sample; None (nothing changed) when the general path
        must: a journal, an unknown or static edge, a projection mismatch, a stamp out of
        range or older than an edge's cache window (the general path then explains).
    """
    def insert(histories, ns):
        samples = [Sample(ns, T) for T in transforms]
        for h, smp in zip(histories, samples, strict=True):
            h.insert(smp)
        return samples

    return _add(g, keys, stamp, insert, [T._kind is _PROJ for T in transforms])


def add_joint_samples(g, keys, parts, stamp: float):
    """:func:`add_samples` for a robot's joints (:mod:`framegraph.robots`): each sample a
    :class:`~framegraph.history.JointSample` made from the joint's rotation and
    translation (``parts``, as ``Sample._parts``; rigid), its Transform built only when
    read. Same rules and answer as :func:`add_samples`."""
    return _add(g, keys, stamp, lambda histories, ns: insert_joint_samples(histories, ns, parts),
                None)


def _add(g, keys, stamp: float, insert, projections) -> bool | None:
    """New samples at ``stamp`` of the edges ``keys`` under one lock, every one or none:
    ``insert(histories, ns)`` inserts one into each history and returns them. None (nothing
    changed) when the general path must (see :func:`add_samples`)."""
    if g.journal is not None or type(stamp) is not float:
        return None
    try:
        ns = seconds_to_ns(stamp)
    except InvalidInputError:
        return None
    edges = g._topo.edges
    chosen = []
    with g._lock:  # checked under the lock: every sample goes in, or none
        oldest = ns + g._cache_ns
        for i, key in enumerate(keys):
            e = edges.get(key)  # keys are normalized names: a hit proves the names valid
            if e is None:
                return None
            h = e.history
            if h is None or e.projection is not (projections is not None and projections[i]) \
                    or (h.stamps and oldest < h.stamps[-1]):
                return None
            chosen.append(e)
        samples = insert([e.history for e in chosen], ns)
        mono = _monotonic()
        for e in chosen:
            e.last_arrival = mono
            e.arrival_wall = None
        g._version += 1
        version = g._version
    _told(g, version, chosen, samples, ns)
    return True


def write_joint_state(g, state: tuple, positions, stamp: float) -> bool:
    """A robot's joint state written in one C call (``framegraph._speedups.robot_write``,
    framegraph/_robot.c), the common case of :func:`framegraph.robots.set_joint_positions`:
    the names resolved, the limits checked, each joint's pose and sample, the edges'
    arrival and the model's state (``state``: ``RobotModel.c_state``), under the graph's
    lock, then one version and one notification. False (nothing changed) when it
    declines and the robots' Python path must run: no C build, a journal, a stamp not a
    float in range, or anything the C code leaves to Python (see its comment). The
    caller holds the robots' lock."""
    if _robot_write is None or g.journal is not None or type(stamp) is not float:
        return False
    try:
        ns = seconds_to_ns(stamp)
    except InvalidInputError:
        return False
    with g._lock:
        r = _robot_write(state, positions, stamp, ns, g._topo.edges, ns + g._cache_ns,
                         JointSample, _RIGID, _monotonic())
        if r is None:
            return False
        g._version += 1
        version = g._version
    _told(g, version, *r, ns)
    return True


def _told(g, version: int, edges, samples, ns: int) -> None:
    """The listeners told of new samples at ``ns`` (one batch of ``SetEdge`` records)."""
    if g._change_listeners:
        wall = _wall()
        g._notify(version, [SetEdge(e.parent, e.child, smp.transform._matrix, smp.kind.value,
                                    ns, None, e.role.value, wall)
                            for e, smp in zip(edges, samples, strict=True)])
    elif g._listeners:
        g._notify(version, None)


def add_leaf(g, parent, child, T: Transform, stamp, stamp_ns):
    """Fast path of :meth:`set_transform`: a new frame ``child`` under a spatial
    ``parent`` (new or not), with nothing to journal: no rule can refuse it (a new
    frame has no parent and no child). True when it applied the write; None when the
    general path must."""
    names = _NAMES
    try:  # names validated before (a new child's name, usually, is not)
        p_name, c_name = names.get(parent), names.get(child)
    except TypeError:
        return None
    try:
        parent = p_name if p_name is not None else normalize_frame_name(parent, "parent")
        child = c_name if c_name is not None else normalize_frame_name(child, "child")
    except InvalidInputError:
        return None
    frames = g._topo.frames
    if child in frames or parent == child or T._kind is _PROJ:
        return None
    ns = None
    if stamp_ns is not None or stamp is not None:
        try:
            ns = parse_stamp(stamp, stamp_ns)
        except InvalidInputError:
            return None
    p = frames.get(parent)
    if p is not None and p.kind is not _SPATIAL:
        return None
    if ((g.max_frames is not None and len(frames) + 1 + (p is None) > g.max_frames)
            or (g.max_edges is not None and len(g._topo.edges) >= g.max_edges)):
        return None
    with g._write_lock, g._lock:
        if child in frames or frames.get(parent) is not p:
            return None
        topo = g._topo
        if p is None:
            topo.add_frame(parent, _SPATIAL, None)
            g._names.changed(parent)
        topo.add_frame(child, _SPATIAL, None)
        g._names.changed(child)
        e = topo.add_edge(parent, child, _TREE)
        if ns is None:
            e.static = T
        else:
            e.history = EdgeHistory(g._cache_ns, g.max_samples)
            e.history.insert(Sample(ns, T))
            e.last_arrival = _monotonic()
        g._version += 1
        version = g._version
    if g._change_listeners:
        changes = [AddFrame(parent, "spatial")] if p is None else []
        changes += [AddFrame(child, "spatial"),
                    SetEdge(parent, child, T._matrix, T._kind.value, ns, None, "tree",
                            None if ns is None else _wall())]
        g._notify(version, changes)
    elif g._listeners:
        g._notify(version, None)
    return True


def apply(g, changes: list[Change], replay: bool = False) -> None:
    topo, resolver = g._topo, g._resolver
    mono, wall = _monotonic(), _wall()
    for c in changes:
        cls = c.__class__
        if cls is SetEdge:
            key = (c.parent, c.child)
            e = topo.edges.get(key)
            if e is None:
                e = _new_edge(g, c, replay)
            T = Transform._trusted(_readonly(c.matrix), _TKIND[c.kind])
            if c.stamp_ns is None:
                if e.static is not None:
                    resolver.edge_changed(e)  # answers through it hold the old value
                elif e.history is not None:  # (only replayed records)
                    resolver.edge_changed(e)
                e.static, e.history, e.ttl = T, None, None
            else:
                if e.history is None:
                    if e.static is not None:  # (only replayed records)
                        resolver.edge_changed(e)
                    e.history = EdgeHistory(g._cache_ns, g.max_samples)
                    e.static = None
                e.history.insert(Sample(int(c.stamp_ns), T))
                arrival = c.arrival
                e.arrival_wall = arrival
                e.last_arrival = mono if arrival is None else mono - max(0.0, wall - arrival)
                if c.ttl is not None:
                    e.ttl = c.ttl
        elif cls is AddFrame:
            f = topo.frames.get(c.name)
            kind = _FKIND[c.kind]
            if f is None:
                topo.add_frame(c.name, kind, c.description)
                g._names.changed(c.name)
            else:
                if kind is not f.kind and (f.inc or f.out):  # (only replayed records)
                    for e in [*f.inc.values(), *f.out.values()]:
                        resolver.edge_changed(e)
                        topo.remove_edge(e.parent, e.child)
                f.kind = kind
                if c.description is not None:
                    f.description = c.description
        elif cls is RemoveEdge:
            e = topo.edges.get((c.parent, c.child))
            if e is not None:
                resolver.edge_changed(e)
                topo.remove_edge(c.parent, c.child)
        elif cls is RemoveFrame:
            f = topo.frames.get(c.name)
            if f is not None:
                for e in [*f.inc.values(), *f.out.values()]:
                    resolver.edge_changed(e)
                topo.remove_frame(c.name)
                g._names.changed(c.name)
        elif cls is ClearDynamic:
            chosen = (topo.edges.values() if c.edges is None
                      else [topo.edges[k] for k in c.edges if k in topo.edges])
            for e in chosen:
                if e.history is not None:
                    e.history.clear()
    g._version += 1

def _new_edge(g, c: SetEdge, replay: bool):
    """The edge a SetEdge record creates (its frames too, for replayed records)."""
    topo = g._topo
    for name in (c.parent, c.child):
        if name not in topo.frames:
            kind = _IMAGE if name == c.parent and c.kind == "projection" else _SPATIAL
            topo.add_frame(name, kind, None)
            g._names.changed(name)
    role = _ROLES[c.role]
    p, ch = topo.frames[c.parent], topo.frames[c.child]
    # a store from before roles: a second parent, or a loop, becomes redundant
    if (role is _TREE and replay and p.kind is _SPATIAL
            and (ch.parent is not None or c.child in topo.ancestors(c.parent))):
        role = _REDUNDANT
    e = topo.add_edge(c.parent, c.child, role)
    if role is _TREE and ch.children and ch.parent is p:
        g._resolver.drop_anchors_below(ch)  # its subtree hangs below a new anchor
    return e



def _readonly(m) -> np.ndarray:
    if isinstance(m, np.ndarray) and not m.flags.writeable and m.dtype == np.float64:
        return m
    out = np.array(m, dtype=np.float64)
    out.flags.writeable = False
    return out
