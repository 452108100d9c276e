"""The time-stamped history of a dynamic edge, and interpolation between its samples.

Samples are kept sorted by stamp (they may arrive out of order; a sample at an existing
stamp replaces it), within ``cache_duration`` seconds of the newest stamp and at most
``max_samples`` of them (the oldest go first), as tf2's time cache does.

Interpolation at a time ``t`` between the samples around it: for rigid and similarity
samples, slerp along the shortest arc for the rotation (``q`` and ``-q`` are one
rotation), linear for translation and scale; for any other kind, element-wise on the
matrices. A time outside ``[first, last]`` is outside the history (a sample exactly at
either end is inside).
"""

from __future__ import annotations

import math
from bisect import bisect_left

import numpy as np

from .quaternion import _quat_from_rows as _quat_of  # Shepperd on one 3x3, float math
from .transform import Transform, TransformKind

__all__ = ["EdgeHistory", "Sample"]

_ROTATIONAL = (TransformKind.RIGID, TransformKind.SIMILARITY)
_PROJECTIVE = TransformKind.PROJECTIVE
_sin, _acos, _sqrt = math.sin, math.acos, math.sqrt


class Sample:
    """One time-stamped value of an edge.

    Its rotation, translation and scale are decomposed lazily, the first time an
    interpolation needs them, so a high-rate stream of samples costs little.
    """

    __slots__ = ("stamp", "transform", "arrival", "_parts", "_flat", "_next")

    def __init__(self, stamp: float, transform: Transform, arrival: float):
        self.stamp = stamp
        self.transform = transform
        self.arrival = arrival
        self._parts = None
        self._flat = None
        self._next = None  # (next sample, slerp constants of the interval up to it)

    def flat(self) -> tuple[float, ...] | None:
        """The top three rows as 12 floats (row-major), or None for a projective 4x4."""
        f = self._flat
        if f is None:
            T = self.transform
            f = False if T.kind is _PROJECTIVE else tuple(T.matrix[:3].ravel().tolist())
            self._flat = f
        return f or None

    def parts(self):
        """``(q, t, s)`` as float tuples for rigid/similarity samples, else None."""
        if self._parts is None:
            T = self.transform
            if T.kind in _ROTATIONAL:
                m = T.matrix
                s = T.scale
                self._parts = (_quat_of(m[:3, :3].tolist(), s), tuple(m[:3, 3].tolist()), s)
            else:
                self._parts = False
        return self._parts or None


class EdgeHistory:
    """Bounded, sorted samples of one dynamic edge."""

    __slots__ = ("stamps", "samples", "cache_duration", "max_samples")

    def __init__(self, cache_duration: float, max_samples: int):
        self.stamps: list[float] = []
        self.samples: list[Sample] = []
        self.cache_duration = cache_duration
        self.max_samples = max_samples

    def __len__(self) -> int:
        return len(self.stamps)

    @property
    def first(self) -> float:
        return self.stamps[0]

    @property
    def last(self) -> float:
        return self.stamps[-1]

    @property
    def newest(self) -> Sample:
        return self.samples[-1]

    @property
    def last_arrival(self) -> float:
        return max(s.arrival for s in self.samples)

    def too_old(self, stamp: float) -> bool:
        """Whether a sample at ``stamp`` would fall outside the cache window at once."""
        return bool(self.stamps) and stamp < self.stamps[-1] - self.cache_duration

    def insert(self, sample: Sample) -> bool:
        """Insert (or replace at an equal stamp); prune by age and count. True if new stamp."""
        stamps = self.stamps
        stamp = sample.stamp
        if stamps and stamp > stamps[-1]:  # the usual case: a newer sample, appended
            stamps.append(stamp)
            self.samples.append(sample)
            if stamps[0] < stamp - self.cache_duration or len(stamps) > self.max_samples:
                drop = max(bisect_left(stamps, stamp - self.cache_duration),
                           len(stamps) - self.max_samples)
                del stamps[:drop]
                del self.samples[:drop]
            return True
        i = bisect_left(self.stamps, sample.stamp)
        if i < len(self.stamps) and self.stamps[i] == sample.stamp:
            self.samples[i] = sample
            added = False
        else:
            self.stamps.insert(i, sample.stamp)
            self.samples.insert(i, sample)
            added = True
        horizon = self.stamps[-1] - self.cache_duration
        drop = bisect_left(self.stamps, horizon)
        drop = max(drop, len(self.stamps) - self.max_samples)
        if drop > 0:
            del self.stamps[:drop]
            del self.samples[:drop]
        return added

    def covers(self, t: float) -> bool:
        return bool(self.stamps) and self.stamps[0] <= t <= self.stamps[-1]

    def _bracket(self, t: float):
        """``(sample, None, 0.0)`` at an exact stamp, else ``(a, b, u)``: the samples around
        ``t`` and its fraction of the way from ``a`` to ``b`` (caller checked ``covers(t)``)."""
        i = bisect_left(self.stamps, t)
        if self.stamps[i] == t:
            return self.samples[i], None, 0.0
        a, b = self.samples[i - 1], self.samples[i]
        return a, b, (t - a.stamp) / (b.stamp - a.stamp)

    def at(self, t: float) -> tuple[np.ndarray, TransformKind]:
        """The interpolated matrix and kind at time ``t`` (caller checked ``covers(t)``)."""
        a, b, u = self._bracket(t)
        if b is None:
            return a.transform.matrix, a.transform.kind
        kind = _wider(a.transform.kind, b.transform.kind)
        pa, pb = a.parts(), b.parts()
        if pa is not None and pb is not None:
            return _interpolate_rigid(pa, pb, u), kind
        ma, mb = a.transform.matrix, b.transform.matrix
        return ma + u * (mb - ma), kind

    def at_qts(self, t: float):
        """:meth:`at` as ``(x, y, z, w, tx, ty, tz, s, kind)`` -- unit quaternion,
        translation, scale -- for rigid and similarity samples; None otherwise. The
        slerp constants of each interval are computed once and kept on its first sample.
        """
        stamps = self.stamps
        i = bisect_left(stamps, t)
        samples = self.samples
        if stamps[i] == t:
            smp = samples[i]
            p = smp.parts()
            if p is None:
                return None
            (x, y, z, w), (tx, ty, tz), sc = p
            return x, y, z, w, tx, ty, tz, sc, smp.transform.kind
        a, b = samples[i - 1], samples[i]
        nxt = a._next
        if nxt is None or nxt[0] is not b:
            pa, pb = a.parts(), b.parts()
            if pa is None or pb is None:
                return None
            nxt = a._next = (b, _interval(a, b, pa, pb))
        (s0, inv_dt, ax, ay, az, aw, bx, by, bz, bw, omega, inv_so,
         px, py, pz, dx, dy, dz, sa, ds, kind) = nxt[1]
        u = (t - s0) * inv_dt
        if omega is None:
            wa, wb = 1.0 - u, u
        else:
            wa, wb = _sin((1.0 - u) * omega) * inv_so, _sin(u * omega) * inv_so
        x, y, z, w = wa * ax + wb * bx, wa * ay + wb * by, wa * az + wb * bz, wa * aw + wb * bw
        n = 1.0 / _sqrt(x * x + y * y + z * z + w * w)
        return (x * n, y * n, z * n, w * n, px + u * dx, py + u * dy, pz + u * dz,
                sa + u * ds, kind)

    def at_flat(self, t: float):
        """:meth:`at` as ``(12 floats, kind)``: the top three rows, row-major (a 3x4
        projection whole); None for projective samples. Plain float math, no arrays."""
        a, b, u = self._bracket(t)
        if b is None:
            f = a.flat()
            return None if f is None else (f, a.transform.kind)
        kind = _wider(a.transform.kind, b.transform.kind)
        pa, pb = a.parts(), b.parts()
        if pa is not None and pb is not None:
            return _interpolate_rigid_flat(pa, pb, u), kind
        fa, fb = a.flat(), b.flat()
        if fa is None or fb is None:
            return None
        return tuple([x + u * (y - x) for x, y in zip(fa, fb, strict=True)]), kind


def _wider(ka: TransformKind, kb: TransformKind) -> TransformKind:
    """The more general of two kinds (the kind of an interpolation between them)."""
    return ka if ka.rank >= kb.rank else kb


def _interpolate_rigid(a, b, u: float) -> np.ndarray:
    """Slerp (shortest arc) the rotations, lerp translation and scale: the 4x4 matrix."""
    return np.array((*_interpolate_rigid_flat(a, b, u), 0.0, 0.0, 0.0, 1.0)).reshape(4, 4)


def _interpolate_rigid_flat(a, b, u: float) -> tuple[float, ...]:
    """Slerp (shortest arc) the rotations, lerp translation and scale; scalar math.

    The top three rows of the interpolated matrix as 12 floats (no array).
    """
    (ax, ay, az, aw), ta, sa = a
    (bx, by, bz, bw), tb, sb = b
    dot = ax * bx + ay * by + az * bz + aw * bw
    if dot < 0.0:  # q and -q are one rotation: take the short way round
        bx, by, bz, bw, dot = -bx, -by, -bz, -bw, -dot
    if dot > 0.9999999:
        wa, wb = 1.0 - u, u
    else:
        omega = _acos(min(dot, 1.0))
        so = _sin(omega)
        wa, wb = _sin((1.0 - u) * omega) / so, _sin(u * omega) / so
    x, y, z, w = wa * ax + wb * bx, wa * ay + wb * by, wa * az + wb * bz, wa * aw + wb * bw
    n = _sqrt(x * x + y * y + z * z + w * w)
    x, y, z, w = x / n, y / n, z / n, w / n
    s = sa + u * (sb - sa)
    xx, yy, zz = x * x, y * y, z * z
    xy, xz, yz = x * y, x * z, y * z
    wx, wy, wz = w * x, w * y, w * z
    return (s * (1 - 2 * (yy + zz)), s * 2 * (xy - wz), s * 2 * (xz + wy),
            ta[0] + u * (tb[0] - ta[0]),
            s * 2 * (xy + wz), s * (1 - 2 * (xx + zz)), s * 2 * (yz - wx),
            ta[1] + u * (tb[1] - ta[1]),
            s * 2 * (xz - wy), s * 2 * (yz + wx), s * (1 - 2 * (xx + yy)),
            ta[2] + u * (tb[2] - ta[2]))


def _interval(a: Sample, b: Sample, pa, pb) -> tuple:
    """Slerp constants between two rigid/similarity samples (see :meth:`at_qts`)."""
    (ax, ay, az, aw), ta, sa = pa
    (bx, by, bz, bw), tb, sb = pb
    dot = ax * bx + ay * by + az * bz + aw * bw
    if dot < 0.0:  # q and -q are one rotation: take the short way round
        bx, by, bz, bw, dot = -bx, -by, -bz, -bw, -dot
    if dot > 0.9999999:
        omega = inv_so = None
    else:
        omega = _acos(min(dot, 1.0))
        inv_so = 1.0 / _sin(omega)
    ka, kb = a.transform.kind, b.transform.kind
    return (a.stamp, 1.0 / (b.stamp - a.stamp), ax, ay, az, aw, bx, by, bz, bw, omega, inv_so,
            ta[0], ta[1], ta[2], tb[0] - ta[0], tb[1] - ta[1], tb[2] - ta[2], sa, sb - sa,
            ka if ka.rank >= kb.rank else kb)
