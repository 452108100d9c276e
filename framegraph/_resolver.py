"""The resolver: the path between two frames, and the one cache of resolved answers.

Paths. Lookups walk tree edges only, so the path between two frames is unique: climb
from the source to its root noting each frame, then from the target until a noted frame
(their common ancestor). An image frame is reached through its one camera. A path given
by the caller (``path=[...]``) is walked as given, over edges of any role.

The cache, and its one invalidation rule. A resolved answer (a :class:`Plan`: the path,
its static runs multiplied out, and for an all-static path the finished
:class:`LookupResult`) is registered on every edge of its path. **A change to an edge --
a new static value, a change of kind or role, its removal -- drops the answers
registered on it**, and, for a tree edge, the anchors of the frames below it. Nothing
else drops anything: a new sample changes no plan (plans read histories at the time
asked), and a new edge changes no existing path (the tree edges form a forest, so a new
leaf or a join of two trees adds paths without changing any). Failed lookups are never
cached.

The walk. A pair not cached whose frames have no anchor yet and whose path is static
and rigid is composed by ``framegraph._speedups.walk_static`` (``_walk.c``) in one pass
along its path, as ``hops`` + ``build_plan`` would (the Python reference, which answers
whenever the walk declines: a dynamic or non-rigid edge, an edge walked against its
direction drifted past the rigid limit, two trees, a frame more than 64 edges deep). It
fills nothing: a one-off pair in a big tree costs its hops in C.

Anchors. While the edges above a frame are static and rigid, the frame keeps
``W = T_anchor_frame`` (the anchor: the top of that run), so a pair never seen before
below one anchor costs one product ``W_target^-1 W_source``. A rigid edge whose
rotation is not orthonormal to 1e-13 ends a run (a 1e-6 calibration error would
otherwise spread to every pair below it), and so does a frame more than 1e4 units from
its anchor (the anchor product's rounding grows with the distance).

The cache is bounded in bytes (``max_bytes``, an estimate that counts the plan, the
answer and its registrations): past the bound the oldest answers go first.
"""

from __future__ import annotations

import functools

import numpy as np

from ._evaluate import Plan, build_plan, evaluate
from ._scalar import invert_flat
from ._topology import Edge, Frame, Topology
from .errors import EdgeNotFoundError, NoPathError, NotInvertibleError
from .records import EdgeRole, FrameKind, LookupResult, _LazyPath
from .transform import Transform, TransformKind

try:  # optional C walk of an all-static rigid tree path (the Python path is the reference)
    from ._speedups import bind_slots as _bind_slots
    from ._speedups import walk_static as _walk_static
except ImportError:  # pragma: no cover - built without a C compiler
    _walk_static = None
else:  # the walk makes a first answer's _LazyPath itself (see framegraph/_walk.c)
    _bind_slots("lazypath", _LazyPath)

__all__ = ["Resolver"]

_SPATIAL, _IMAGE = FrameKind.SPATIAL, FrameKind.IMAGE
_RIGID = TransformKind.RIGID
_TREE = EdgeRole.TREE
_ANCHOR_REACH = 1e4
_CHAIN_MAX = 64  # names kept per anchor chain (deeper: the path is walked when asked)
_ENTRY_BYTES = 1500  # a cached answer: plan, result, transform, matrix, key, dict slot
_HOP_BYTES = 200  # per edge of its path: path, steps, registration (measured ~130, +slack)
_ANCHOR_BYTES = 700  # per frame with an anchor (W, W^-1, chain)
_SEEN_MAX = 100_000
_LAST_ROW = (0.0, 0.0, 0.0, 1.0)
_empty44 = functools.partial(np.empty, (4, 4))


class Resolver:
    """Paths, plans and the cache of answers over a :class:`Topology`."""

    __slots__ = ("topo", "cache", "nbytes", "max_bytes", "seen", "anchored", "anchor_bytes")

    def __init__(self, topo: Topology, max_bytes: int):
        self.topo = topo
        self.cache: dict[tuple[str, str], Plan] = {}
        self.nbytes = 0
        self.max_bytes = max_bytes
        self.seen: set = set()  # pairs answered once by an anchor product (not cached yet)
        self.anchored = 0  # frames holding an anchor entry
        self.anchor_bytes = 0

    # ------------------------------------------------------------------ paths
    def hops(self, target: str, source: str):
        """``(path, hops)`` of the tree path from ``target`` to ``source``: the frames,
        and ``(edge, inverted)`` per step. Raises NoPathError / NotInvertibleError."""
        frames = self.topo.frames
        t, s = frames[target], frames[source]
        if s.kind is _IMAGE and t is not s:
            cam = s.camera
            edge = f"edge {source} -> {cam.name} (projection)" if cam else "its projection"
            raise NotInvertibleError(
                f"the path needs the inverse of {edge}, which has none: a lookup from image "
                f"frame {source!r} would map pixels back to points, but a pixel is a ray "
                "(use backproject)", frame=source, source=source, target=target,
                parent=source, child=None if cam is None else cam.name, kind="projection")
        head = []
        if t.kind is _IMAGE and t is not s:
            cam = t.camera
            if cam is None:
                raise NoPathError(f"no path from {target!r} to {source!r}: image frame "
                                  f"{target!r} has no camera (no projection out of it)",
                                  target=target, source=source)
            head = [(t.out[cam.name], False)]
            t = cam
        marks = {}
        f, i = s, 0
        while f is not None:
            marks[f.name] = i
            f, i = f.parent, i + 1
        up = []  # target -> ... -> common ancestor
        f = t
        while f.name not in marks:
            up.append(f)
            if f.parent is None:
                raise self._no_path(target, source)
            f = f.parent
        down = []  # source -> ... below the common ancestor
        g = s
        for _ in range(marks[f.name]):
            down.append(g)
            g = g.parent
        path = [target] if head else []
        path += [x.name for x in up] + [f.name] + [x.name for x in reversed(down)]
        hops = head + [(x.up, True) for x in up] + [(x.up, False) for x in reversed(down)]
        return tuple(path), hops

    def explicit_hops(self, path) -> list:
        """``(edge, inverted)`` per step of a path given frame by frame: the edge in the
        walking direction if there is one, else the edge against it (any role)."""
        frames = self.topo.frames
        hops = []
        for i, (a, b) in enumerate(zip(path, path[1:], strict=False)):
            e = frames[a].out.get(b)
            if e is not None:
                hops.append((e, False))
                continue
            e = frames[b].out.get(a)
            if e is None:
                raise EdgeNotFoundError(
                    f"path[{i}:{i + 2}]: there is no edge between {a!r} and {b!r} (either way)",
                    parent=a, child=b, field="path")
            hops.append((e, True))
        return hops

    def _no_path(self, target: str, source: str) -> NoPathError:
        topo = self.topo
        rt, rs = topo.root(target), topo.root(source)
        if topo.frames[target].kind is _IMAGE:
            cam = topo.frames[target].camera
            rt = topo.root(cam.name) if cam else target
        hint = ""
        for e in topo.redundant_edges():
            ends = {topo.root(e.parent), topo.root(e.child)}
            if ends == {rt, rs}:
                hint = (f"; the redundant edge {e.name} links them, but lookups walk tree "
                        "edges only (pass path=[...] to walk it)")
                break
        return NoPathError(
            f"no path from {target!r} to {source!r}: they are in separate trees (roots "
            f"{rt!r} vs {rs!r}){hint}", target=target, source=source,
            target_roots=[rt], source_roots=[rs])

    # ------------------------------------------------------------------ answers
    def lookup(self, target: str, source: str, t: int | None,
               default_ttl: float | None) -> LookupResult:
        key = (target, source)
        plan = self.cache.get(key)
        if plan is None:
            r = self._shortcut(key)
            if r is not None:
                return r
            plan = self._resolve(key)
        if plan.result is not None:
            return plan.result
        m, kind, used = evaluate(plan, t, default_ttl)
        return LookupResult(Transform._trusted(m, kind), target, source, plan.path, used)

    def lookup_path(self, path: tuple, t: int | None, default_ttl: float | None):
        plan = build_plan(path, self.explicit_hops(path))  # (not cached)
        if plan.matrix is not None:
            return LookupResult(Transform._trusted(plan.matrix, plan.kind), path[0], path[-1],
                                path, None)
        m, kind, used = evaluate(plan, t, default_ttl)
        return LookupResult(Transform._trusted(m, kind), path[0], path[-1], path, used)

    def _resolve(self, key) -> Plan:
        """The plan of a pair not cached: its tree path, built and cached."""
        path, hops = self.hops(*key)
        plan = build_plan(path, hops)
        if plan.matrix is not None:
            plan.result = LookupResult(Transform._trusted(plan.matrix, plan.kind), key[0],
                                       key[1], path, None)
        self._store(key, plan)
        return plan

    def _shortcut(self, key) -> LookupResult | None:
        """The answer of a pair not cached whose path is static and rigid, without a plan:
        walked in C (frames not met yet) or an anchor product; None when the pair needs
        its plan (a dynamic or non-rigid edge, two trees, one edge: its own matrix)."""
        frames = self.topo.frames
        t, s = frames[key[0]], frames[key[1]]
        if (t is s or t.kind is not _SPATIAL or s.kind is not _SPATIAL
                or s.parent is t or t.parent is s):
            return None
        if _walk_static is not None and (t.anchor is None or s.anchor is None):
            m = _empty44()  # its matrix, left read-only
            if key not in self.seen:  # met the first time: the walk makes the answer itself
                r = _walk_static(t, s, m, _RIGID, LookupResult)
                if r is not None:
                    self._remember(key)
                    return r
            else:
                chains = _walk_static(t, s, m, _RIGID)
                if chains is not None:
                    return self._answer(key, m, chains)
        r = self._anchor_product(t, s)
        if r is None:
            return None
        m, chains = r
        m.setflags(write=False)
        return self._answer(key, m, chains)

    def _answer(self, key, m: np.ndarray, chains) -> LookupResult:
        """The answer of a static rigid pair (``m`` read-only); cached from its second
        lookup on (one-off pairs in a big tree would fill the cache, and the GC's scans
        with it)."""
        if key not in self.seen:
            self._remember(key)
            path = _LazyPath(*chains) if chains else self.hops(*key)[0]
            return LookupResult(Transform._frozen(m, _RIGID), key[0], key[1], path, None)
        self.seen.discard(key)
        path = _LazyPath(*chains).resolve() if chains else self.hops(*key)[0]
        plan = Plan(path, None, (), self._path_edges(path))
        plan.matrix, plan.kind = m, _RIGID
        plan.result = LookupResult(Transform._frozen(m, _RIGID), key[0], key[1], path, None)
        self._store(key, plan)
        return plan.result

    def _remember(self, key) -> None:
        """Note a pair answered once without a plan (a bounded set: past ``_SEEN_MAX``
        pairs it starts again, and a pair then forgotten is cached one lookup later)."""
        seen = self.seen
        if len(seen) >= _SEEN_MAX:
            seen.clear()
        seen.add(key)

    def _path_edges(self, path) -> list[Edge]:
        frames = self.topo.frames
        out = []
        for a, b in zip(path, path[1:], strict=False):
            fa, fb = frames[a], frames[b]
            out.append(fb.up if fb.parent is fa else fa.up)
        return out

    def _store(self, key, plan: Plan) -> None:
        for e in plan.edges:
            h = e.holders
            if h is None:
                e.holders = {key}
            else:
                h.add(key)
        self.cache[key] = plan
        self.nbytes += _ENTRY_BYTES + _HOP_BYTES * len(plan.edges)
        if self.nbytes + self.anchor_bytes > self.max_bytes:
            self._evict()

    def _evict(self) -> None:
        """Drop the oldest answers until the cache holds at most 3/4 of its bound (and
        every anchor, if they alone exceed half of it)."""
        if self.anchor_bytes > self.max_bytes // 2:
            self.clear_anchors()
        goal = self.max_bytes * 3 // 4 - self.anchor_bytes
        cache = self.cache
        while cache and self.nbytes > goal:
            key = next(iter(cache))
            self._drop(key, cache.pop(key))

    def _drop(self, key, plan: Plan) -> None:
        for e in plan.edges:
            if e.holders is not None:
                e.holders.discard(key)
        self.nbytes -= _ENTRY_BYTES + _HOP_BYTES * len(plan.edges)

    # ------------------------------------------------------------------ invalidation
    def edge_changed(self, e: Edge) -> None:
        """The one invalidation rule (see the module docstring): ``e`` got a new static
        value, kind or role, or is about to be removed."""
        holders = e.holders
        if holders:
            cache = self.cache
            e.holders = None
            for key in holders:
                plan = cache.pop(key, None)
                if plan is not None:
                    self._drop(key, plan)
        if e.role is _TREE and self.anchored:
            f = self.topo.frames.get(e.child)
            if f is not None:
                self.drop_anchors_below(f)

    def clear(self) -> None:
        for plan in self.cache.values():
            for e in plan.edges:
                e.holders = None
        self.cache.clear()
        self.nbytes = 0
        self.seen.clear()
        self.clear_anchors()

    def drop_anchors_below(self, f: Frame) -> None:
        """Forget the anchors of ``f`` and of the frames below it that have one (an entry
        implies one for each frame above it, up to its anchor)."""
        stack = [f]
        n = 0
        while stack:
            x = stack.pop()
            if x.anchor is not None:
                x.anchor = None
                n += 1
                stack.extend(x.children.values())
        self.anchored -= n
        self.anchor_bytes -= n * _ANCHOR_BYTES

    def clear_anchors(self) -> None:
        if self.anchored:
            for f in self.topo.frames.values():
                f.anchor = None
        self.anchored = self.anchor_bytes = 0

    # ------------------------------------------------------------------ anchors
    def _anchor_product(self, t: Frame, s: Frame):
        """``(T_target_source, chains)`` when both frames hang below one anchor by static
        rigid edges, else None; ``chains`` the two frames' name chains up to the anchor
        (None when one is too deep to keep)."""
        a = t.anchor or self._fill_anchor(t)
        b = s.anchor or self._fill_anchor(s)
        if a[0] != b[0] or not a[3] + b[3] <= _ANCHOR_REACH:
            return None  # (not <=: a NaN reach, from an overflow, is no shortcut either)
        W = a[1]
        if W is None:  # the target is the anchor
            m = np.array(b[1])
        else:
            inv = a[2]
            if inv is None:  # W^-1 = [R^T, -R^T t], once per frame used as a target
                inv = _rigid_inverse(W)
                t.anchor = (a[0], W, inv, a[3], a[4])
            m = np.array(inv) if b[1] is None else inv.dot(b[1])
        ca, cb = a[4], b[4]
        return m, (None if ca is None or cb is None else (ca, cb))

    def _fill_anchor(self, f: Frame):
        """The anchor entry of ``f`` and of its ancestors up to one that has an entry:
        ``(anchor frame's name, W or None (identity), W^-1 or None, reach, chain or
        None)``: only names, floats and arrays, so that the collector stops tracking the
        entry after its first scan (a big tree's anchors would otherwise make every full
        collection longer, and more frequent while they fill)."""
        chain = []
        n = f
        while True:
            a = n.anchor
            if a is not None:
                break
            e = n.up
            T = None if e is None else e.static
            if T is None or T._kind is not _RIGID or not _orthonormal(T._matrix):
                a = n.anchor = (n.name, None, None, 0.0, (n.name,))  # an anchor: W = identity
                self.anchored += 1
                self.anchor_bytes += _ANCHOR_BYTES
                break
            chain.append((n, T._matrix))
            n = n.parent
        anchor, W, names = a[0], a[1], a[4]
        for x, m in reversed(chain):
            W = m if W is None else W.dot(m)
            tx, ty, tz = W[:3, 3].tolist()
            names = None if names is None or len(names) >= _CHAIN_MAX else (x.name, *names)
            a = x.anchor = (anchor, W, None, abs(tx) + abs(ty) + abs(tz), names)
        self.anchored += len(chain)
        self.anchor_bytes += len(chain) * _ANCHOR_BYTES
        return a


def _rigid_inverse(W: np.ndarray) -> np.ndarray:
    """``W^-1`` of an anchor's rigid ``W`` (orthonormal: see the module docstring), by the
    closed form of :func:`framegraph._scalar.invert_flat`."""
    return np.array(invert_flat(W[:3].ravel().tolist()) + _LAST_ROW).reshape(4, 4)


def _orthonormal(m: np.ndarray) -> bool:
    """Whether the rotation of a rigid matrix is orthonormal to 1e-13 (see the module
    docstring: such an edge ends an anchor's run otherwise)."""
    a, b, c, _, d, e, f, _, g, h, i, _ = m[:3].ravel().tolist()
    return (abs(a * a + d * d + g * g - 1.0) <= 1e-13 and abs(b * b + e * e + h * h - 1.0) <= 1e-13
            and abs(c * c + f * f + i * i - 1.0) <= 1e-13 and abs(a * b + d * e + g * h) <= 1e-13
            and abs(a * c + d * f + g * i) <= 1e-13 and abs(b * c + e * f + h * i) <= 1e-13)
