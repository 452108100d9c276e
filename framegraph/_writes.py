"""Writes, validated: edge items parsed, checked against the graph, turned into changes.

:func:`parse_items` checks each item on its own (names, transform, stamp, flags);
:func:`prepare_edges` checks the items together against the topology as it will be
after the items before them (an overlay, so nothing is changed until every item
passed), and returns the change records that the facade journals, then applies. The
rules, each with its error:

* a frame has at most one tree parent: a tree edge ``P -> C`` when ``C`` has the tree
  parent ``Q != P`` is a :class:`ParentConflictError`, unless ``reparent`` (which
  removes ``Q -> C``); an image frame has one camera, likewise;
* tree edges never close a cycle (:class:`CycleError`, naming its frames);
* an edge keeps its kind and role: a stamped write onto a static edge, a static write
  onto a dynamic one, or another role is an :class:`EdgeKindConflictError` unless
  ``replace`` (which drops the edge, history and all, and writes it anew);
* a sample older than the edge's newest minus ``cache_duration`` is a
  :class:`StampTooOldError`;
* the image rules: a 3x4 projection goes from an image frame into a spatial one, no
  other edge touches an image frame, and a redundant edge joins two spatial frames.
"""

from __future__ import annotations

import time as _time
from collections.abc import Iterable

import numpy as np

from ._validation import as_scalar
from .changes import AddFrame, Change, RemoveEdge, SetEdge
from .errors import (
    CycleError,
    EdgeKindConflictError,
    InvalidInputError,
    InvalidTransformError,
    ParentConflictError,
    StampTooOldError,
)
from .names import normalize_frame_name
from .records import EdgeRole, FrameKind
from .stamps import INT64_MAX, INT64_MIN, NS_PER_S, seconds_to_ns, to_ns
from .transform import Transform, TransformKind

__all__ = ["Item", "parse_items", "parse_role", "parse_stamp", "parse_time", "prepare_edges"]

_PROJ = TransformKind.PROJECTION
_SPATIAL, _IMAGE = FrameKind.SPATIAL, FrameKind.IMAGE
_TREE, _REDUNDANT = EdgeRole.TREE, EdgeRole.REDUNDANT
_KEYS = {"parent", "child", "transform", "stamp", "stamp_ns", "ttl", "reparent", "role",
         "replace"}


class Item:
    """One parsed edge write."""

    __slots__ = ("parent", "child", "T", "stamp_ns", "ttl", "role", "reparent", "replace")

    def __init__(self, parent, child, T, stamp_ns, ttl, role, reparent, replace):
        self.parent, self.child, self.T = parent, child, T
        self.stamp_ns, self.ttl, self.role = stamp_ns, ttl, role
        self.reparent, self.replace = reparent, replace


def parse_role(role, field: str = "role") -> EdgeRole | None:
    if role is None or isinstance(role, EdgeRole):
        return role
    try:
        return EdgeRole(str(role).lower())
    except ValueError:
        raise InvalidInputError(f"{field} must be 'tree' or 'redundant'; got {role!r}",
                                field=field, value=str(role)) from None


def _flag(value, default: bool, field: str) -> bool:
    if value is None:
        return default
    if not isinstance(value, (bool, np.bool_)):
        raise InvalidInputError(f"{field} must be true or false; got {value!r}", field=field)
    return bool(value)


def parse_stamp(stamp, stamp_ns, field: str = "stamp") -> int | None:
    """The stamp in integer nanoseconds from ``stamp`` (seconds or a ROS stamp) or
    ``stamp_ns`` (an int); at most one of them."""
    if stamp_ns.__class__ is int and stamp is None and INT64_MIN <= stamp_ns <= INT64_MAX:
        return stamp_ns  # the common case, checked at once
    if stamp_ns is not None:
        if stamp is not None:
            raise InvalidInputError(f"give {field} or {field}_ns, not both", field=field)
        if isinstance(stamp_ns, bool) or not isinstance(stamp_ns, (int, np.integer)):
            raise InvalidInputError(f"{field}_ns must be an integer of nanoseconds; got "
                                    f"{stamp_ns!r}", field=f"{field}_ns")
        if not INT64_MIN <= int(stamp_ns) <= INT64_MAX:
            raise InvalidInputError(f"{field}_ns {stamp_ns} is outside the int64 range",
                                    field=f"{field}_ns")
        return int(stamp_ns)
    return None if stamp is None else to_ns(stamp, field)


def parse_time(time, time_ns) -> int | None:
    """A lookup's time in integer nanoseconds: ``time`` (seconds or a ROS stamp) or
    ``time_ns``; None for the latest."""
    if time_ns is not None:
        return parse_stamp(None, time_ns, "time")
    if time is None:
        return None
    if type(time) is float:
        return seconds_to_ns(time, "time")
    return to_ns(time, "time")


def parse_items(items: Iterable, reparent: bool = False, replace: bool = False,
                role=None) -> list[Item]:
    """Each item checked on its own: tuples ``(parent, child, transform[, stamp[, ttl]])``
    or dicts with the keys of :data:`_KEYS`; a dict's ``reparent``, ``replace`` and
    ``role`` override the keywords for that item."""
    out = []
    for i, item in enumerate(items):
        where = f"transforms[{i}]"
        flags = (reparent, replace, role)
        if isinstance(item, dict):
            unknown = set(item) - _KEYS
            if unknown:
                raise InvalidInputError(f"{where} has unknown keys {sorted(map(str, unknown))}",
                                        field=where)
            try:
                parent, child, T = item["parent"], item["child"], item["transform"]
            except KeyError as exc:
                raise InvalidInputError(f"{where} is missing {exc.args[0]!r}",
                                        field=where) from None
            stamp = parse_stamp(item.get("stamp"), item.get("stamp_ns"), "stamp")
            ttl = item.get("ttl")
            flags = (_flag(item.get("reparent"), reparent, f"{where}.reparent"),
                     _flag(item.get("replace"), replace, f"{where}.replace"),
                     parse_role(item["role"], f"{where}.role") if item.get("role") is not None
                     else role)
        else:
            try:
                parent, child, T, *rest = item
            except (TypeError, ValueError):
                raise InvalidInputError(f"{where} must be (parent, child, transform[, stamp"
                                        "[, ttl]]) or a dict", field=where) from None
            if len(rest) > 2:
                raise InvalidInputError(f"{where} has too many fields", field=where)
            stamp = parse_stamp(rest[0] if rest else None, None)
            ttl = rest[1] if len(rest) > 1 else None
        parent = normalize_frame_name(parent, "parent")
        child = normalize_frame_name(child, "child")
        if parent == child:
            raise InvalidInputError(f"an edge needs two different frames; got {parent!r} -> "
                                    f"{child!r}", field="child", frame=child)
        if type(T) is not Transform:
            T = T if isinstance(T, Transform) else Transform(T)
        if ttl is not None:
            ttl = as_scalar(ttl, "ttl", positive=True)
        out.append(Item(parent, child, T, stamp, ttl, flags[2], *flags[:2]))
    return out


class _Overlay:
    """The topology as it will be after the items checked so far (nothing is changed)."""

    __slots__ = ("topo", "frames", "edges", "parents", "cameras", "newest", "new_parents")

    def __init__(self, topo):
        self.topo = topo
        self.frames: dict[str, FrameKind] = {}  # frames the write creates
        self.edges: dict[tuple[str, str], tuple | None] = {}  # (role, dynamic) or None: gone
        self.parents: dict[str, str | None] = {}  # child -> tree parent
        self.cameras: dict[str, str | None] = {}  # image -> camera
        self.newest: dict[tuple[str, str], int] = {}
        self.new_parents: set[str] = set()  # frames that gain a tree child

    def kind(self, name):
        k = self.frames.get(name)
        if k is not None:
            return k
        f = self.topo.frames.get(name)
        return None if f is None else f.kind

    def edge(self, key):
        if key in self.edges:
            return self.edges[key]
        e = self.topo.edges.get(key)
        return None if e is None else (e.role, e.static is None)

    def parent(self, name):
        if name in self.parents:
            return self.parents[name]
        f = self.topo.frames.get(name)
        return None if f is None or f.parent is None else f.parent.name

    def camera(self, image):
        if image in self.cameras:
            return self.cameras[image]
        f = self.topo.frames.get(image)
        return None if f is None or f.camera is None else f.camera.name

    def may_have_children(self, name) -> bool:
        f = self.topo.frames.get(name)
        return bool(f is not None and f.children) or name in self.new_parents


def prepare_edges(topo, items: list[Item], cache_duration_ns: int, *, first: int = 0
                  ) -> tuple[list[Change], list[bool], int]:
    """The changes for ``items``: ``(changes, created per item, net new edges)``.

    ``first``: the items before it were validated already (earlier writes of a group
    commit, :mod:`framegraph._group`); messages number the items from it, as the write
    that sent them does.
    """
    ov = _Overlay(topo)
    changes: list[Change] = []
    created: list[bool] = []
    new_edges = 0
    now = _time.time()
    many = len(items) - first > 1
    for i, it in enumerate(items):
        P, C, T = it.parent, it.child, it.T
        where = f"transforms[{i - first}] ({P} -> {C})" if many else f"edge {P} -> {C}"
        pk, ck = ov.kind(P), ov.kind(C)
        proj = T._kind is _PROJ
        if proj:
            if pk is _SPATIAL:
                raise InvalidTransformError(
                    f"{where}: a 3x4 projection must have an image frame as its parent; "
                    f"{P!r} is spatial", parent=P, child=C, field="parent")
            if ck is _IMAGE:
                raise InvalidTransformError(
                    f"{where}: a projection maps a spatial frame into an image; child "
                    f"{C!r} is an image frame", parent=P, child=C, field="child")
            pk = pk or _IMAGE
        else:
            for f, k, side in ((P, pk, "parent"), (C, ck, "child")):
                if k is _IMAGE:
                    raise InvalidTransformError(
                        f"{where}: {side} {f!r} is an image frame; an image frame can only be "
                        "the parent of a 3x4 projection", parent=P, child=C, field=side)
            pk = pk or _SPATIAL
        ck = ck or _SPATIAL
        for f, k in ((P, pk), (C, ck)):
            if ov.kind(f) is None:
                ov.frames[f] = k
                changes.append(AddFrame(f, k.value))
        key = (P, C)
        cur = ov.edge(key)
        dynamic = it.stamp_ns is not None
        role = it.role
        if cur is not None:
            cur_role, cur_dynamic = cur
            role = role or cur_role
            if (role is not cur_role or dynamic is not cur_dynamic) and not it.replace:
                raise _kind_conflict(where, P, C, cur_role, cur_dynamic, role, dynamic)
            if it.replace:
                changes.append(RemoveEdge(P, C))
                ov.edges[key] = None
                ov.newest.pop(key, None)
                if cur_role is _TREE:
                    if pk is _IMAGE:
                        ov.cameras[P] = None
                    else:
                        ov.parents[C] = None
                cur = None
                new_edges -= 1
        if cur is None:
            role = role or _TREE
            if role is _TREE:
                new_edges -= _tree_rules(ov, changes, where, it, P, C, pk)
            elif proj or pk is not _SPATIAL or ck is not _SPATIAL:
                raise InvalidInputError(f"{where}: a redundant edge links two spatial frames "
                                        "(a second measurement of a rigid relation)",
                                        parent=P, child=C, field="role")
            ov.edges[key] = (role, dynamic)
            new_edges += 1
            created.append(True)
        else:
            created.append(False)
        if dynamic:
            newest = ov.newest.get(key)
            e = topo.edges.get(key)
            if newest is None and cur is not None and e is not None and e.history is not None \
                    and e.history.stamps:
                newest = e.history.stamps[-1]
            if newest is not None and it.stamp_ns < newest - cache_duration_ns:
                raise StampTooOldError(
                    f"{where}: sample stamp {it.stamp_ns / NS_PER_S} s is older than the edge's "
                    f"newest ({newest / NS_PER_S} s) minus cache_duration "
                    f"({cache_duration_ns / NS_PER_S:g} s); it would be dropped at once (tf2 "
                    "drops such data with a warning). After a clock jump (or a stamp far in "
                    "the future), empty the histories: clear_dynamic() (REST: DELETE "
                    "/transforms?dynamic=true), or replace this edge (replace=True)",
                    parent=P, child=C,
                    stamp=it.stamp_ns / NS_PER_S, stamp_ns=it.stamp_ns,
                    newest=newest / NS_PER_S, cache_duration=cache_duration_ns / NS_PER_S)
            ov.newest[key] = it.stamp_ns if newest is None else max(newest, it.stamp_ns)
        changes.append(SetEdge(P, C, T._matrix, T._kind.value, it.stamp_ns,
                               it.ttl if dynamic else None, role.value,
                               now if dynamic else None))
    return changes, created, new_edges


def _tree_rules(ov: _Overlay, changes: list, where: str, it: Item, P: str, C: str, pk) -> int:
    """One tree parent per frame (one camera per image), and no cycle of tree edges; the
    number of edges a reparent removes."""
    if pk is _IMAGE:
        cam = ov.camera(P)
        if cam is not None and cam != C:
            if not it.reparent:
                raise ParentConflictError(
                    f"{where}: image frame {P!r} already projects into camera {cam!r}; an "
                    f"image frame has one camera. Pass reparent=true to move it to {C!r} "
                    f"(removing {P} -> {cam})", parent=P, child=C, current_parent=P,
                    image=P, current_camera=cam)
            changes.append(RemoveEdge(P, cam))
            ov.edges[(P, cam)] = None
            removed = 1
        else:
            removed = 0
        ov.cameras[P] = C
        return removed
    q = ov.parent(C)
    removed = 0
    if q is not None and q != P:
        if not it.reparent:
            raise ParentConflictError(
                f"{where}: frame {C!r} already has the tree parent {q!r}; a frame has one tree "
                f"parent. Pass reparent=true to move {C!r} under {P!r} (removing {q} -> {C}), "
                f"or role='redundant' to add this edge as a second measurement",
                parent=P, child=C, current_parent=q)
        changes.append(RemoveEdge(q, C))
        ov.edges[(q, C)] = None
        ov.newest.pop((q, C), None)
        ov.parents[C] = None
        removed = 1
    if ov.may_have_children(C):
        chain = [P]
        x = ov.parent(P)
        while x is not None:
            chain.append(x)
            if x == C:
                frames = [C, *reversed(chain[:-1])]
                raise CycleError(
                    f"{where}: a tree edge {P} -> {C} would close the cycle "
                    f"{' -> '.join([*frames, C])}; tree edges form a forest. Add it with "
                    "role='redundant' to record it as a second measurement",
                    parent=P, child=C, frames=frames)
            x = ov.parent(x)
    ov.parents[C] = P
    ov.new_parents.add(P)
    return removed


def _kind_conflict(where, P, C, cur_role, cur_dynamic, role, dynamic) -> EdgeKindConflictError:
    def what(r, d):
        return f"{'dynamic' if d else 'static'} {r.value}"

    if role is not cur_role:
        detail = f"it is a {cur_role.value} edge and the write asks for a {role.value} one"
    elif cur_dynamic:
        detail = "it is dynamic (time-stamped samples) and the write has no stamp"
    else:
        detail = "it is static and the write carries a stamp"
    return EdgeKindConflictError(
        f"{where}: {detail}; an edge never changes kind silently. Pass replace=true to "
        f"replace it (its history is dropped)", parent=P, child=C,
        edge=what(cur_role, cur_dynamic), sent=what(role, dynamic))
