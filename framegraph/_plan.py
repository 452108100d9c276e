"""Plans: resolved paths between two frames, and their evaluation at a time.

A :class:`Plan` is the path a lookup walks, with each run of static edges multiplied
out once (left to right, by post-multiplication) and the dynamic edges left as steps
to interpolate at the time asked. :func:`evaluate` composes them: a quaternion loop
for rigid and similarity steps (:func:`evaluate_quat`, run in C by
``framegraph._speedups`` when it was built), a flat 3x4 float loop for affine and
projection steps (:func:`evaluate_flat`), and 4x4 products otherwise. The graph
(:mod:`framegraph.graph`) owns the edges, finds the paths and caches the plans; this
module is its internal machinery, not public API.
"""

from __future__ import annotations

import functools
import math
import time as _time

import numpy as np

from .errors import ExtrapolationError, NotInvertibleError, StaleTransformError
from .history import EdgeHistory, _quat_of
from .transform import Transform, TransformKind

try:  # optional C build of evaluate_quat's loop; the Python loop is the same float math
    from ._speedups import compose_quat as _compose_quat
except ImportError:  # pragma: no cover - built without a C compiler
    _compose_quat = None

__all__ = ["Edge", "Plan", "build_plan", "edge_matrix", "evaluate", "invert_flat", "multiply"]

_PROJ = TransformKind.PROJECTION
_RIGID, _SIMILARITY = TransformKind.RIGID, TransformKind.SIMILARITY
RANK = {k: k.rank for k in TransformKind}
LAST_ROW = (0.0, 0.0, 0.0, 1.0)
_empty44 = functools.partial(np.empty, (4, 4))
_sqrt = math.sqrt


class Edge:
    __slots__ = ("parent", "child", "static", "history", "ttl", "last_arrival", "inverse",
                 "plan_keys", "plan_gen")

    def __init__(self, parent: str, child: str):
        self.parent, self.child = parent, child
        self.static: Transform | None = None
        self.history: EdgeHistory | None = None
        self.ttl: float | None = None
        self.last_arrival = 0.0
        self.inverse = None  # (static Transform, its inverse's matrix, kind), cached
        self.plan_keys: set | None = None  # cached plans holding this static value...
        self.plan_gen = -1  # ...as of this generation of the plan cache

    @property
    def name(self) -> str:
        return f"{self.parent} -> {self.child}"

    def value(self) -> Transform:
        return self.static if self.static is not None else self.history.newest.transform

    def hold(self, key, gen: int) -> None:
        """Note that the cached plan ``key`` (plan-cache generation ``gen``) holds this
        edge's static value, so that a new value drops it."""
        if self.plan_gen == gen:
            self.plan_keys.add(key)
        else:
            self.plan_keys, self.plan_gen = {key}, gen


class Plan:
    """A resolved path: runs of static edges pre-multiplied, dynamic edges left to evaluate."""

    __slots__ = ("path", "steps", "dynamic", "matrix", "kind", "transform", "result",
                 "flat_steps", "quat_steps")

    def __init__(self, path, steps, fresh=False):
        self.path = path
        self.steps = steps  # list of (matrix, kind) or (Edge, inverted)
        self.flat_steps = None  # built by evaluate_flat on first use
        self.quat_steps = None  # built by evaluate_quat on first use
        self.dynamic = [s[0] for s in steps if isinstance(s[0], Edge)]
        if not self.dynamic:
            m, k = multiply(steps)
            # a product of several edges is a new array; one edge's matrix is copied
            self._finish(m if fresh and len(steps) == 1 else np.array(m), k)
        else:
            self.matrix = self.kind = self.transform = self.result = None

    def _finish(self, m: np.ndarray, kind: TransformKind) -> None:
        """Hold the finished product ``m`` (owned); the graph adds the answer (``result``)
        every lookup of this static plan returns."""
        self.transform = Transform._trusted(m, kind)
        self.matrix, self.kind = m, kind
        self.result = None

    @classmethod
    def product(cls, path, m: np.ndarray, kind: TransformKind) -> Plan:
        """A static plan whose product ``m`` (owned) was computed another way."""
        plan = cls.__new__(cls)  # no steps: a static plan is never evaluated (and few
        plan.path, plan.steps, plan.dynamic = path, None, ()  # objects for the GC to scan)
        plan.flat_steps = plan.quat_steps = None
        plan._finish(m, kind)
        return plan


def multiply(parts) -> tuple[np.ndarray, TransformKind]:
    if not parts:
        return np.eye(4), TransformKind.RIGID
    m, kind = parts[0]
    for m2, k2 in parts[1:]:
        m = m.dot(m2)  # ndarray.dot: the same product as @, with less call overhead
        if RANK[k2] > RANK[kind]:
            kind = k2
    return m, kind


def build_plan(succ, path: tuple[str, ...], key=None, gen: int = 0) -> Plan:
    """The plan along ``path`` through networkx's adjacency dicts ``succ``; registered as
    ``key`` (unless None) on the static edges it holds, for plan-cache generation ``gen``
    (see :meth:`FrameGraph._drop_plans_through`)."""
    steps: list = []
    m = mk = None  # the product of the current run of static edges, and its kind
    fresh = False  # whether m is a new array (not an edge's own matrix)
    rank = RANK
    for a, b in zip(path, path[1:], strict=False):
        data = succ[a].get(b)
        inverted = data is None
        e: Edge = (succ[b][a] if inverted else data)["edge"]
        if e.static is not None:
            if key is not None:  # (None: not cached, for check_consistency)
                e.hold(key, gen)
            if inverted:
                inv = e.inverse
                if inv is None or inv[0] is not e.static:  # cached per static value
                    inv = e.inverse = (e.static, *edge_matrix(e, e.static, True))
                _, m2, k2 = inv
            else:
                m2, k2 = e.static._matrix, e.static._kind
            if m is None:
                m, mk = m2, k2
            else:  # left to right, as multiply
                m, fresh = m.dot(m2), True
                if rank[k2] > rank[mk]:
                    mk = k2
        else:
            if e.history.newest.transform.kind is _PROJ and inverted:
                edge_matrix(e, e.history.newest.transform, inverted)  # raises
            if m is not None:
                steps.append((m, mk))
                m, fresh = None, False
            steps.append((e, inverted))
    if m is not None:
        steps.append((m, mk))
    elif not steps:
        m, fresh = np.eye(4), True
        steps.append((m, TransformKind.RIGID))
    return Plan(path, steps, fresh)

def edge_matrix(e: Edge, T: Transform, inverted: bool) -> tuple[np.ndarray, TransformKind]:
    """``T`` as the step of a path through edge ``e``: inverted when walked backwards."""
    if not inverted:
        return T.matrix, T.kind
    try:
        inv = T.inverse()
    except NotInvertibleError as exc:
        raise NotInvertibleError(
            f"the path needs the inverse of edge {e.name} ({T.kind.value}), which has none: "
            f"{exc.message}", parent=e.parent, child=e.child, kind=T.kind.value) from None
    return inv.matrix, inv.kind


def evaluate(plan: Plan, time: float | None, default_ttl: float | None = None):
    """``(matrix, kind, time)`` of a plan with dynamic edges at ``time`` (None: the
    latest common time of its edges), raising the stale and extrapolation errors."""
    now = None
    for e in plan.dynamic:
        ttl = e.ttl if e.ttl is not None else default_ttl
        if ttl is None:
            continue
        if now is None:
            now = _time.monotonic()
        if now - e.last_arrival > ttl:
            age = now - e.last_arrival
            raise StaleTransformError(
                f"edge {e.name} is stale: its last sample arrived {age:.3f} s ago, longer "
                f"than its time-to-live of {ttl:g} s", parent=e.parent, child=e.child,
                age=age, ttl=ttl)
    if time is None:
        dynamic = plan.dynamic
        time = dynamic[0].history.stamps[-1]
        for e in dynamic:
            last = e.history.stamps[-1]
            if last < time:
                time = last
        for e in dynamic:
            if e.history.stamps[0] > time:
                raise ExtrapolationError(
                    f"edges on the path {' -> '.join(plan.path)} have no common time: "
                    f"edge {e.name} has data only from {e.history.first} to "
                    f"{e.history.last}, but another edge ends at {time}",
                    parent=e.parent, child=e.child, time=time,
                    available=[e.history.first, e.history.last])
    if len(plan.dynamic) > 1:  # several interpolations: float math, one array
        flat = evaluate_quat(plan, time)
        if flat is None:
            flat = evaluate_flat(plan, time)
        if flat is not None:
            return (*flat, time)
    parts = []
    for step in plan.steps:
        e = step[0]
        if not isinstance(e, Edge):
            parts.append(step)
            continue
        h = e.history
        if not (h.stamps and h.stamps[0] <= time <= h.stamps[-1]):
            side = "past" if time < h.first else "future"
            raise ExtrapolationError(
                f"lookup at time {time} would require extrapolation into the {side} on "
                f"edge {e.name}: its samples span [{h.first}, {h.last}]",
                parent=e.parent, child=e.child, time=time, available=[h.first, h.last])
        m, k = h.at(time)
        if step[1]:
            m, k = edge_matrix(e, Transform._trusted(np.array(m), k), True)
        parts.append((m, k))
    m, kind = multiply(parts)
    if m is parts[0][0]:
        m = np.array(m)
    return m, kind, time

def evaluate_quat(plan: Plan, time: float):
    """:func:`evaluate`'s product for paths of rigid and similarity steps only, as
    unit quaternion, translation and scale in float math (one matrix at the end);
    None when a step is of another kind. Errors are the general path's."""
    qsteps = plan.quat_steps
    if qsteps is None:
        qsteps = plan.quat_steps = _quat_steps(plan.steps)
    if qsteps is False:
        return None
    if _compose_quat is not None:  # the loop below, in C (framegraph/_speedups.c)
        out = _empty44()
        kind = _compose_quat(qsteps, time, out, _SIMILARITY, _RIGID)
        if kind is not None:
            return out, kind
    qx = qy = qz = tx = ty = tz = 0.0
    qw = sc = 1.0
    kind = _RIGID
    for step in qsteps:
        e = step[0]
        if e.__class__ is Edge:
            h = e.history
            stamps = h.stamps
            if not (stamps[0] <= time <= stamps[-1]):
                return None  # the general path raises the extrapolation error
            r = h.at_qts(time)
            if r is None:
                return None
            x, y, z, w, vx, vy, vz, s, k = r
            if step[1]:  # walked against its direction: q*, -R(q*) v / s, 1 / s
                cx, cy, cz = y * vz - z * vy, z * vx - x * vz, x * vy - y * vx
                s = 1.0 / s
                vx = -s * (vx - 2.0 * (w * cx - y * cz + z * cy))
                vy = -s * (vy - 2.0 * (w * cy - z * cx + x * cz))
                vz = -s * (vz - 2.0 * (w * cz - x * cy + y * cx))
                x, y, z = -x, -y, -z
        else:
            x, y, z, w, vx, vy, vz, s, k = step
        if k is not kind and k is _SIMILARITY:
            kind = k
        # acc = acc o step: t += sc R(q) v, q = q q_step, sc = sc s
        cx, cy, cz = qy * vz - qz * vy, qz * vx - qx * vz, qx * vy - qy * vx
        tx += sc * (vx + 2.0 * (qw * cx + qy * cz - qz * cy))
        ty += sc * (vy + 2.0 * (qw * cy + qz * cx - qx * cz))
        tz += sc * (vz + 2.0 * (qw * cz + qx * cy - qy * cx))
        qx, qy, qz, qw = (qw * x + qx * w + qy * z - qz * y, qw * y - qx * z + qy * w + qz * x,
                          qw * z + qx * y - qy * x + qz * w, qw * w - qx * x - qy * y - qz * z)
        sc *= s
    n = 1.0 / _sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
    x, y, z, w = qx * n, qy * n, qz * n, qw * n
    xx, yy, zz, xy, xz, yz = x * x, y * y, z * z, x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return np.array((
        sc * (1 - 2 * (yy + zz)), sc * 2 * (xy - wz), sc * 2 * (xz + wy), tx,
        sc * 2 * (xy + wz), sc * (1 - 2 * (xx + zz)), sc * 2 * (yz - wx), ty,
        sc * 2 * (xz - wy), sc * 2 * (yz + wx), sc * (1 - 2 * (xx + yy)), tz,
        0.0, 0.0, 0.0, 1.0)).reshape(4, 4), kind

def evaluate_flat(plan: Plan, time: float):
    """:func:`evaluate`'s product in plain float math on the top three rows (no
    4x4 array per edge: one at the end), for paths of rigid, similarity, affine and
    projection steps. None when a step needs the general path (a projective matrix,
    an inverted affine or projection edge); errors are the general path's.
    """
    flats = plan.flat_steps
    if flats is None:
        flats = plan.flat_steps = _flat_steps(plan.steps)
    if flats is False:
        return None
    acc = None
    kind = None
    for step in flats:
        f, k = step
        if isinstance(f, Edge):
            h = f.history
            stamps = h.stamps
            if not (stamps[0] <= time <= stamps[-1]):
                return None  # the general path raises the extrapolation error
            r = h.at_flat(time)
            if r is None:
                return None
            if k:  # walked against its direction
                r = invert_flat(*r)
                if r is None:
                    return None
            f, k = r
        if acc is None:
            acc, kind = f, k
            continue
        if RANK[k] > RANK[kind]:
            kind = k
        a0, a1, a2, a3, a4, a5, a6, a7, a8, a9, a10, a11 = acc
        b0, b1, b2, b3, b4, b5, b6, b7, b8, b9, b10, b11 = f
        acc = (a0 * b0 + a1 * b4 + a2 * b8, a0 * b1 + a1 * b5 + a2 * b9,
               a0 * b2 + a1 * b6 + a2 * b10, a0 * b3 + a1 * b7 + a2 * b11 + a3,
               a4 * b0 + a5 * b4 + a6 * b8, a4 * b1 + a5 * b5 + a6 * b9,
               a4 * b2 + a5 * b6 + a6 * b10, a4 * b3 + a5 * b7 + a6 * b11 + a7,
               a8 * b0 + a9 * b4 + a10 * b8, a8 * b1 + a9 * b5 + a10 * b9,
               a8 * b2 + a9 * b6 + a10 * b10, a8 * b3 + a9 * b7 + a10 * b11 + a11)
    if kind is _PROJ:
        return np.array(acc).reshape(3, 4), kind
    return np.array(acc + LAST_ROW).reshape(4, 4), kind


def _flat_steps(steps):
    """A plan's steps for :func:`evaluate_flat`: ``(12 floats, kind)`` per
    static run, ``(edge, inverted)`` per dynamic edge; False if a run is projective."""
    out = []
    for step in steps:
        if isinstance(step[0], Edge):
            out.append(step)
        elif step[1] is TransformKind.PROJECTIVE:
            return False
        else:
            out.append((tuple(step[0][:3].ravel().tolist()), step[1]))
    return out


def _quat_steps(steps):
    """A plan's steps for :func:`evaluate_quat`: ``(x, y, z, w, tx, ty, tz,
    s, kind)`` per static run, ``(edge, inverted)`` per dynamic edge; False if a static
    run is neither rigid nor similarity."""
    out = []
    for step in steps:
        if isinstance(step[0], Edge):
            out.append(step)
            continue
        m, k = step
        if k is not _RIGID and k is not _SIMILARITY:
            return False
        s = Transform._trusted(np.array(m), k).scale if k is _SIMILARITY else 1.0
        q = _quat_of(m[:3, :3].tolist(), s)
        out.append((*q, *m[:3, 3].tolist(), s, k))
    return out


def invert_flat(f, kind):
    """Closed-form inverse of a rigid or similarity 3x4 (12 floats); None otherwise."""
    if kind is not _RIGID and kind is not _SIMILARITY:
        return None
    r0, r1, r2, tx, r3, r4, r5, ty, r6, r7, r8, tz = f
    if kind is _SIMILARITY:  # A = s R: A^-1 = A^T / s^2, s = cbrt(det A)
        det = (r0 * (r4 * r8 - r5 * r7) - r1 * (r3 * r8 - r5 * r6)
               + r2 * (r3 * r7 - r4 * r6))
        c = 1.0 / math.cbrt(det) ** 2
        r0, r1, r2, r3, r4, r5, r6, r7, r8 = (r0 * c, r1 * c, r2 * c, r3 * c, r4 * c,
                                              r5 * c, r6 * c, r7 * c, r8 * c)
    return ((r0, r3, r6, -(r0 * tx + r3 * ty + r6 * tz),
             r1, r4, r7, -(r1 * tx + r4 * ty + r7 * tz),
             r2, r5, r8, -(r2 * tx + r5 * ty + r8 * tz)), kind)
