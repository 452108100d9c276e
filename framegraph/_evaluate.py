"""Plans and their evaluation: the one place a path's edges are composed.

A :class:`Plan` is the path a lookup walks as steps: each run of static edges multiplied
out once (left to right, by post-multiplication), each dynamic edge left as
``(edge, inverted)`` to be read at the time asked. :func:`evaluate` composes the steps
in one pass: 4x4 products of the static runs and of the samples found at that time
(the common case of a lookup at the latest time, every sample exact), or, when some
edge must be interpolated and every step is rigid or similarity, the quaternion loop
(:func:`compose_quat`, run in C by ``framegraph._speedups`` when it was built; the
Python loop is the same float math and the reference).

Internal machinery of :mod:`framegraph._resolver`, not public API.
"""

from __future__ import annotations

import functools
import math
import time as _time
from bisect import bisect_left

import numpy as np

from ._topology import Edge
from .errors import ExtrapolationError, NotInvertibleError, StaleTransformError
from .history import qts_matrix
from .quaternion import _quat_from_rows as _quat_of
from .stamps import NS_PER_S
from .transform import Transform, TransformKind

try:  # optional C build of compose_quat's loop; the Python loop is the same float math
    from ._speedups import compose_quat as _compose_quat_c
except ImportError:  # pragma: no cover - built without a C compiler
    _compose_quat_c = None

__all__ = ["Plan", "build_plan", "evaluate", "static_step", "speedups_enabled"]

_PROJ = TransformKind.PROJECTION
_RIGID, _SIMILARITY = TransformKind.RIGID, TransformKind.SIMILARITY
_RANK = {k: k.rank for k in TransformKind}
_empty44 = functools.partial(np.empty, (4, 4))
_sqrt = math.sqrt
_monotonic = _time.monotonic


def speedups_enabled() -> bool:
    """Whether the optional C evaluator was built and is in use."""
    return _compose_quat_c is not None


class Plan:
    """A resolved path: static runs pre-multiplied, dynamic edges left to evaluate.

    ``edges``: every edge on the path (the cache registers the plan on them);
    ``result``: the finished answer of an all-static plan (set by the resolver).
    """

    __slots__ = ("path", "steps", "dynamic", "matrix", "kind", "result", "qsteps", "edges")

    def __init__(self, path, steps, dynamic, edges):
        self.path, self.steps, self.dynamic, self.edges = path, steps, dynamic, edges
        self.matrix = self.kind = self.result = None
        self.qsteps = None  # compose_quat's steps, built on first use


def static_step(e: Edge, inverted: bool) -> tuple[np.ndarray, TransformKind]:
    """A static edge's matrix as a step of a path (its inverse, cached, when walked
    against its direction; a projection has none)."""
    T = e.static
    if not inverted:
        return T._matrix, T._kind
    inv = e.inverse
    if inv is None or inv[0] is not T:
        inv = e.inverse = (T, *_inverse(e, T))
    return inv[1], inv[2]


def _inverse(e: Edge, T: Transform) -> tuple[np.ndarray, TransformKind]:
    try:
        inv = T.inverse()
    except NotInvertibleError as exc:
        raise NotInvertibleError(
            f"the path needs the inverse of edge {e.name} ({T.kind.value}), which has none: "
            f"{exc.message}", parent=e.parent, child=e.child, kind=T.kind.value) from None
    return inv._matrix, inv._kind


def build_plan(path: tuple, hops) -> Plan:
    """The plan for ``path`` walked over ``hops``: ``(edge, inverted)`` per step."""
    steps: list = []
    dynamic: list = []
    m = mk = None  # the product of the current run of static edges, and its kind
    rank = _RANK
    for e, inverted in hops:
        if e.static is not None:
            m2, k2 = static_step(e, inverted)
            if m is None:
                m, mk = m2, k2
            else:
                m = m.dot(m2)
                if rank[k2] > rank[mk]:
                    mk = k2
        else:
            if inverted and e.projection:
                raise NotInvertibleError(
                    f"the path needs the inverse of edge {e.name} (projection), which has "
                    "none: a 3x4 projection has no inverse (a pixel is a ray, not a point)",
                    parent=e.parent, child=e.child, kind="projection")
            if m is not None:
                steps.append((m, mk))
                m = None
            steps.append((e, inverted))
            dynamic.append(e)
    plan = Plan(path, steps, dynamic, [e for e, _ in hops])
    if not dynamic:
        if m is None:
            m, mk = np.eye(4), _RIGID
        elif len(hops) == 1:
            m = np.array(m)  # the edge's own matrix, copied (a product is a new array)
        m.flags.writeable = False
        plan.matrix, plan.kind = m, mk
    elif m is not None:
        steps.append((m, mk))
    return plan


# ---------------------------------------------------------------------- evaluation
def evaluate(plan: Plan, t: int | None, default_ttl: float | None):
    """``(matrix, kind, time_ns)`` of a plan with dynamic edges at ``t`` (None: the latest
    common time of its edges), raising the stale and extrapolation errors."""
    dynamic = plan.dynamic
    now = None
    exact = True  # whether every dynamic edge has a sample exactly at t
    if t is None and dynamic and _compose_quat_c is not None and default_ttl is None:
        # the latest common time is the oldest newest sample; the C loop checks every
        # span against it (falling back, None, when they share no time)
        for e in dynamic:
            stamps = e.history.stamps
            if e.ttl is not None or not stamps:
                break
            last = stamps[-1]
            if t is None or last < t:
                t = last
        else:
            r = _compose_c(plan, t)
            if r is not None:
                return r[0], r[1], t
        t = None  # a time-to-live to check, a cleared history, or a fall-back: in full
    if t is None:
        first = None
        for e in dynamic:  # one pass: time-to-live, the latest common time, coverage
            ttl = e.ttl if e.ttl is not None else default_ttl
            if ttl is not None:
                if now is None:
                    now = _monotonic()
                _check_age(e, now, ttl)
            stamps = e.history.stamps
            if not stamps:
                raise _cleared(e)
            last, start = stamps[-1], stamps[e.history.head]
            if t is None:
                t, first = last, start
            else:
                if last != t:
                    exact = False
                    if last < t:
                        t = last
                if start > first:
                    first = start
        if first > t:
            e = next(e for e in dynamic if e.history.first > t)
            h = e.history
            raise ExtrapolationError(
                f"edges on the path {' -> '.join(plan.path)} have no common time: edge "
                f"{e.name} has data only from {_s(h.first)} to {_s(h.stamps[-1])} s, "
                f"but another edge ends at {_s(t)} s", parent=e.parent, child=e.child,
                time=_s(t), time_ns=t, available=[_s(h.first), _s(h.stamps[-1])])
    else:
        if _compose_quat_c is not None and default_ttl is None:
            # the C loop checks each history's span itself and falls back (None) outside
            # it; with no time-to-live to check, nothing else must be looked at first
            for e in dynamic:
                if e.ttl is not None:
                    break
            else:
                r = _compose_c(plan, t)
                if r is not None:
                    return r[0], r[1], t
        for e in dynamic:  # (and after a fall-back: the checks raise the right error)
            ttl = e.ttl if e.ttl is not None else default_ttl
            if ttl is not None:
                if now is None:
                    now = _monotonic()
                _check_age(e, now, ttl)
            h = e.history
            stamps = h.stamps
            if not stamps:
                raise _cleared(e)
            if not stamps[h.head] <= t <= stamps[-1]:
                raise _outside(e, t)
            if exact and stamps[-1] != t and (_compose_quat_c is not None
                                              or stamps[bisect_left(stamps, t, h.head)] != t):
                exact = False  # (with the C loop, which brackets by itself: no bisect here)
    if not exact or _compose_quat_c is not None:
        # interpolated edges: the quaternion loop (C, else Python); every sample exact:
        # the C loop if built (it reads fresh samples from their matrices), else products
        r = compose_quat(plan, t)
        if r is not None:
            return r[0], r[1], t
    m = kind = None
    rank = _RANK
    for step in plan.steps:
        a = step[0]
        if a.__class__ is Edge:
            h = a.history
            if h.stamps[-1] == t:
                T = h.samples[-1].transform
                m2, k2 = T._matrix, T._kind
            else:
                m2, k2 = h.at(t)
            if step[1]:
                m2, k2 = _inverse(a, Transform._trusted(m2, k2))
        else:
            m2, k2 = step
        if m is None:
            m, kind = m2, k2
        else:
            m = m.dot(m2)
            if rank[k2] > rank[kind]:
                kind = k2
    if len(plan.steps) == 1:
        m = np.array(m)  # (a product is a new array; one step's matrix is shared)
    return m, kind, t


def _check_age(e: Edge, now: float, ttl: float) -> None:
    age = now - e.last_arrival
    if age > ttl:
        raise StaleTransformError(
            f"edge {e.name} is stale: its last sample arrived {age:.3f} s ago, longer than "
            f"its time-to-live of {ttl:g} s", parent=e.parent, child=e.child, age=age,
            ttl=ttl)


def _s(ns: int) -> float:
    return ns / NS_PER_S


def _cleared(e: Edge) -> ExtrapolationError:
    return ExtrapolationError(
        f"edge {e.name} is dynamic but has no samples (its history was cleared); it needs a "
        "new sample", parent=e.parent, child=e.child, available=None)


def _outside(e: Edge, t: int) -> ExtrapolationError:
    h = e.history
    side = "past" if t < h.first else "future"
    why = f"; {h.why_missing(t)}" if side == "past" else ""
    return ExtrapolationError(
        f"lookup at time {_s(t)} s would require extrapolation into the {side} on edge "
        f"{e.name}: its samples span [{_s(h.first)}, {_s(h.stamps[-1])}] s{why}",
        parent=e.parent, child=e.child, time=_s(t), time_ns=t,
        available=[_s(h.first), _s(h.stamps[-1])],
        dropped_by=h.dropped_at(t) if side == "past" else None)


# ---------------------------------------------------------------------- quaternion loop
def _compose_c(plan: Plan, t: int):
    """The C loop alone, before any check of the histories: ``(matrix, kind)``, or None
    when it falls back (a span that does not cover ``t``, a step of another kind, ...);
    the caller then checks in full and raises or runs the Python loops."""
    qsteps = plan.qsteps
    if qsteps is None:
        qsteps = plan.qsteps = _quat_steps(plan.steps)
    if qsteps is False:
        return None
    out = _empty44()
    kind = _compose_quat_c(qsteps, t, out, _SIMILARITY, _RIGID)
    return None if kind is None else (out, kind)


def compose_quat(plan: Plan, t: int):
    """The plan's product at ``t`` as unit quaternion, translation and scale in float
    math (one matrix at the end), for plans of rigid and similarity steps only; None
    when a step is of another kind (the caller's general loop then runs). The caller
    checked that every history covers ``t``."""
    if _compose_quat_c is not None:  # the loop below, in C (framegraph/_speedups.c)
        r = _compose_c(plan, t)
        if r is not None:
            return r
    qsteps = plan.qsteps
    if qsteps is None:
        qsteps = plan.qsteps = _quat_steps(plan.steps)
    if qsteps is False:
        return None
    qx = qy = qz = tx = ty = tz = 0.0
    qw = sc = 1.0
    kind = _RIGID
    for step in qsteps:
        e = step[0]
        if e.__class__ is Edge:
            r = e.history.at_qts(t)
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
    return qts_matrix(qx * n, qy * n, qz * n, qw * n, tx, ty, tz, sc), kind


def _quat_steps(steps):
    """A plan's steps for :func:`compose_quat`: ``(x, y, z, w, tx, ty, tz, s, kind)``
    per static run, ``(edge, inverted)`` per dynamic edge; False if a static run is
    neither rigid nor similarity, or a dynamic edge's newest sample is neither."""
    out = []
    for step in steps:
        m, k = step
        if m.__class__ is Edge:
            nk = m.history.samples[-1].kind if m.history.samples else None
            if nk is not _RIGID and nk is not _SIMILARITY:
                return False
            out.append(step)
            continue
        if k is not _RIGID and k is not _SIMILARITY:
            return False
        s = Transform._trusted(np.array(m), k).scale if k is _SIMILARITY else 1.0
        q = _quat_of(m[:3, :3].tolist(), s)
        out.append((*q, *m[:3, 3].tolist(), s, k))
    return out
