"""The time cache of a dynamic edge: its samples, and the value between them.

Samples are kept sorted by stamp (integer nanoseconds; they may arrive out of order; a
sample at an existing stamp replaces it), within ``cache_duration_ns`` of the newest
stamp and at most ``max_samples`` of them (the oldest go first), as tf2's time cache
does. When a bound drops samples the history remembers which bound and up to which
stamp, so that a lookup of that time can say why the data is gone.

Interpolation at a time ``t`` between the samples around it: for rigid and similarity
samples, slerp along the shortest arc for the rotation (``q`` and ``-q`` are one
rotation), linear for translation and scale; for any other kind, element-wise on the
matrices. A time outside ``[first, last]`` is outside the history (a sample exactly at
either end is inside).

The layout the optional C evaluator (``framegraph/_speedups.c``) reads, and nothing
else may change without changing it:

* ``EdgeHistory.stamps``: a list of ``int`` (nanoseconds), sorted; ``EdgeHistory.samples``
  the list of :class:`Sample` at those stamps; ``EdgeHistory.head`` (an ``int``) the
  index of the first live sample: ``stamps[head:]`` and ``samples[head:]`` are the
  history, the items before ``head`` were dropped by a bound and are kept only until the
  next compaction (so that a steady stream drops its oldest sample without shifting both
  lists by one at every insert). A non-empty ``stamps`` always has a live sample (the
  newest is never dropped);
* ``Sample._parts``: ``((x, y, z, w), (tx, ty, tz), s)`` of floats once decomposed
  (None before, False for kinds without a quaternion); ``Sample.kind``, its transform's
  kind; ``Sample.transform``, read only when ``_parts`` is not a tuple (a
  :class:`JointSample` has parts from the start and its transform slot is empty until
  first read);
* ``Sample._next``: ``(next_sample, constants)`` once the interval up to the next sample
  was needed, ``constants`` the 21-tuple of :func:`_interval` (its item 0 the int stamp).
"""

from __future__ import annotations

import math
from bisect import bisect_left

import numpy as np

from ._scalar import qts_to_flat12, slerp_constants
from .quaternion import _quat_from_rows as _quat_of  # Shepperd on one 3x3, float math
from .stamps import NS_PER_S
from .transform import Transform, TransformKind

try:  # optional C build of insert's append case (framegraph/_append.c); same steps
    from ._speedups import append_sample as _append_c
    from ._speedups import bind_slots as _bind_slots
    from ._speedups import joint_samples as _joint_samples_c
except ImportError:  # pragma: no cover - built without a C compiler
    _append_c = _bind_slots = _joint_samples_c = None

__all__ = ["EdgeHistory", "JointSample", "Sample", "insert_joint_samples", "qts_matrix"]

_LAST_ROW = (0.0, 0.0, 0.0, 1.0)

_RIGID, _SIMILARITY = TransformKind.RIGID, TransformKind.SIMILARITY
_PROJECTIVE = TransformKind.PROJECTIVE
_sin, _sqrt = math.sin, math.sqrt
# dropped samples are forgotten (both lists shifted) once there are at least this many,
# and at least 1 / _COMPACT_RATIO of the lists: amortized, a few ns per dropped sample,
# for at most 1 / _COMPACT_RATIO more list slots than live samples
_COMPACT_MIN, _COMPACT_RATIO = 16, 8


class Sample:
    """One time-stamped value of an edge (``stamp`` in integer nanoseconds).

    Its rotation, translation and scale are decomposed lazily, the first time an
    interpolation needs them, so a high-rate stream of samples costs little.
    """

    __slots__ = ("stamp", "transform", "kind", "_parts", "_flat", "_next")

    def __init__(self, stamp: int, transform: Transform):
        self.stamp = stamp
        self.transform = transform
        self.kind = transform._kind
        self._parts = None
        self._flat = None
        self._next = None  # (next sample, slerp constants of the interval up to it)

    def flat(self) -> tuple[float, ...] | None:
        """The top three rows as 12 floats (row-major), or None for a projective 4x4."""
        f = self._flat
        if f is None:
            T = self.transform
            f = False if T._kind is _PROJECTIVE else tuple(T._matrix[:3].ravel().tolist())
            self._flat = f
        return f or None

    def parts(self):
        """``(q, t, s)`` as float tuples for rigid/similarity samples, else None."""
        if self._parts is None:
            T = self.transform
            if T._kind is _RIGID or T._kind is _SIMILARITY:
                m = T._matrix
                s = T.scale if T._kind is _SIMILARITY else 1.0
                self._parts = (_quat_of(m[:3, :3].tolist(), s), tuple(m[:3, 3].tolist()), s)
            else:
                self._parts = False
        return self._parts or None


class JointSample(Sample):
    """A robot joint's sample (:mod:`framegraph.robots`), made from its rotation and
    translation (``_parts``, rigid): its :class:`Transform` is built from them the first
    time it is read, so a joint state of a whole arm makes no 4x4 array per joint until
    something asks for one (lookups compose the parts)."""

    __slots__ = ()

    def __init__(self, stamp: int, parts):  # (Sample's own slots; no transform yet)
        self.stamp = stamp
        self.kind = _RIGID
        self._parts = parts
        self._flat = None
        self._next = None

    @property
    def transform(self) -> Transform:  # noqa: D102 - Sample.transform, made on first read
        try:
            return _TRANSFORM_SLOT.__get__(self, Sample)
        except AttributeError:
            (x, y, z, w), (tx, ty, tz), s = self._parts
            T = Transform._trusted(qts_matrix(x, y, z, w, tx, ty, tz, s), _RIGID)
            _TRANSFORM_SLOT.__set__(self, T)
            return T


_TRANSFORM_SLOT = Sample.__dict__["transform"]  # the slot under JointSample.transform


def insert_joint_samples(histories, stamp: int, parts) -> list[JointSample]:
    """A new :class:`JointSample` at ``stamp`` (int nanoseconds) from each item of
    ``parts``, inserted into each of ``histories`` (in C when it was built:
    ``framegraph._speedups.joint_samples``, the same steps); the samples made."""
    if _joint_samples_c is not None:
        return _joint_samples_c(histories, JointSample, stamp, _RIGID, parts)
    samples = [JointSample(stamp, p) for p in parts]
    for h, smp in zip(histories, samples, strict=True):
        h.insert(smp)
    return samples


class EdgeHistory:
    """Bounded, sorted samples of one dynamic edge."""

    __slots__ = ("stamps", "samples", "head", "cache_duration_ns", "max_samples",
                 "dropped_by", "dropped_until", "dropped_from")

    def __init__(self, cache_duration_ns: int, max_samples: int):
        self.stamps: list[int] = []
        self.samples: list[Sample] = []
        self.head = 0  # the first live sample (see the module docstring)
        self.cache_duration_ns = cache_duration_ns
        self.max_samples = max_samples
        self.dropped_by: str | None = None  # "cache_duration" or "max_samples"
        self.dropped_until: int | None = None  # the newest stamp a bound dropped
        self.dropped_from: int | None = None  # the oldest stamp a bound dropped

    def __len__(self) -> int:
        return len(self.stamps) - self.head

    @property
    def first(self) -> int:
        return self.stamps[self.head]

    @property
    def last(self) -> int:
        return self.stamps[-1]

    @property
    def newest(self) -> Sample:
        return self.samples[-1]

    def too_old(self, stamp: int) -> bool:
        """Whether a sample at ``stamp`` would fall outside the cache window at once."""
        return bool(self.stamps) and stamp < self.stamps[-1] - self.cache_duration_ns

    def live(self) -> list[Sample]:
        """The samples, oldest first (a new list)."""
        return self.samples[self.head:]

    def clear(self) -> None:
        self.stamps.clear()
        self.samples.clear()
        self.head = 0
        self.dropped_by = self.dropped_until = self.dropped_from = None

    def insert(self, sample: Sample) -> None:
        """Insert (or replace at an equal stamp); prune by age and by count."""
        if _append_c is not None and _append_c(self, sample):
            return  # the append case below, in C
        stamps = self.stamps
        stamp = sample.stamp
        if not stamps or stamp > stamps[-1]:  # the usual case: a newer sample, appended
            stamps.append(stamp)
            self.samples.append(sample)
            head = self.head
            horizon = stamp - self.cache_duration_ns
            if stamps[head] < horizon and stamps[head + 1] >= horizon \
                    and len(stamps) - head <= self.max_samples:
                # a stream at a steady rate: the oldest sample leaves as this one arrives
                self.dropped_by, self.dropped_until = "cache_duration", stamps[head]
                if self.dropped_from is None:
                    self.dropped_from = stamps[head]
                self.head = head = head + 1
                if head >= _COMPACT_MIN and head * _COMPACT_RATIO >= len(stamps):
                    self._compact()
                return
        else:
            head = self.head
            i = bisect_left(stamps, stamp, head)
            if stamps[i] == stamp:
                self.samples[i] = sample
                if i > head:
                    self.samples[i - 1]._next = None
                return
            stamps.insert(i, stamp)
            self.samples.insert(i, sample)
            if i > head:
                self.samples[i - 1]._next = None  # its interval now ends at this sample
        head = self.head
        if stamps[head] < stamps[-1] - self.cache_duration_ns \
                or len(stamps) - head > self.max_samples:
            self._prune()

    def _prune(self) -> None:
        stamps, head = self.stamps, self.head
        by_age = bisect_left(stamps, stamps[-1] - self.cache_duration_ns, head)
        by_count = len(stamps) - self.max_samples
        drop = max(by_age, by_count)
        if drop > head:
            self.dropped_by = "max_samples" if by_count > by_age else "cache_duration"
            self.dropped_until = stamps[drop - 1]
            if self.dropped_from is None:
                self.dropped_from = stamps[head]
            self.head = drop
            if drop >= _COMPACT_MIN and drop * _COMPACT_RATIO >= len(stamps):
                self._compact()

    def _compact(self) -> None:
        """Forget the dropped samples before ``head`` (amortized: see ``insert``)."""
        head = self.head
        del self.stamps[:head]
        del self.samples[:head]
        self.head = 0

    def dropped_at(self, t: int) -> str | None:
        """The bound that dropped the data a time ``t`` before the first sample needs
        (``"cache_duration"`` or ``"max_samples"``; a time between the newest dropped
        sample and the first kept one needed the dropped one), or None if no sample that
        old ever arrived."""
        if self.dropped_until is not None and self.dropped_from <= t:
            return self.dropped_by
        return None

    def why_missing(self, t: int) -> str:
        """Why there is no data at ``t`` before the first sample: the bound that dropped
        it, or that none ever arrived (a sentence for the extrapolation error)."""
        by = self.dropped_at(t)
        if by is not None:
            if by == "max_samples":
                return (f"older samples were dropped by the sample bound max_samples="
                        f"{self.max_samples}")
            return (f"older samples were dropped by cache_duration="
                    f"{self.cache_duration_ns / NS_PER_S:g} s")
        return "no sample that old ever arrived"

    def covers(self, t: int) -> bool:
        stamps = self.stamps
        return bool(stamps) and stamps[self.head] <= t <= stamps[-1]

    # ------------------------------------------------------------------ values at t
    def at_qts(self, t: int):
        """The value at ``t`` as ``(x, y, z, w, tx, ty, tz, s, kind)`` -- unit
        quaternion, translation, scale -- for rigid and similarity samples; None
        otherwise (caller checked ``covers(t)``). The slerp constants of each interval
        are computed once and kept on its first sample."""
        stamps = self.stamps
        i = bisect_left(stamps, t, self.head)
        samples = self.samples
        if stamps[i] == t:
            smp = samples[i]
            p = smp.parts()
            if p is None:
                return None
            (x, y, z, w), (tx, ty, tz), sc = p
            return x, y, z, w, tx, ty, tz, sc, smp.kind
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

    def at(self, t: int) -> tuple[np.ndarray, TransformKind]:
        """The matrix and kind at ``t`` (caller checked ``covers(t)``); a sample's own
        matrix (read-only) at its exact stamp."""
        stamps = self.stamps
        i = bisect_left(stamps, t, self.head)
        if stamps[i] == t:
            T = self.samples[i].transform
            return T._matrix, T._kind
        r = self.at_qts(t)
        if r is not None:
            return qts_matrix(*r[:8]), r[8]
        a, b = self.samples[i - 1], self.samples[i]
        u = (t - a.stamp) / (b.stamp - a.stamp)
        ma, mb = a.transform._matrix, b.transform._matrix
        return ma + u * (mb - ma), _wider(a.transform._kind, b.transform._kind)


def qts_matrix(x, y, z, w, tx, ty, tz, s) -> np.ndarray:
    """``[s R(q) | t; 0 0 0 1]`` of a unit quaternion (4x4 array): the entries of
    :func:`framegraph._scalar.qts_to_flat12`."""
    return np.array(qts_to_flat12(x, y, z, w, tx, ty, tz, s) + _LAST_ROW).reshape(4, 4)


def _wider(ka: TransformKind, kb: TransformKind) -> TransformKind:
    """The more general of two kinds (the kind of an interpolation between them)."""
    return ka if ka.rank >= kb.rank else kb


def _interval(a: Sample, b: Sample, pa, pb) -> tuple:
    """Slerp constants between two rigid/similarity samples (see :meth:`EdgeHistory.at_qts`).

    ``(s0, 1 / dt, qa, qb, omega, 1 / sin omega, ta, tb - ta, sa, sb - sa, kind)``
    flattened; ``omega`` and ``1 / sin omega`` are None when the rotations are so close
    that the linear blend is exact to rounding.
    """
    (ax, ay, az, aw), ta, sa = pa
    qb, tb, sb = pb
    # b flipped to the short arc; omega = inv_so = None above NLERP_ABOVE (one formula)
    bx, by, bz, bw, omega, inv_so = slerp_constants((ax, ay, az, aw), qb)
    return (a.stamp, 1.0 / (b.stamp - a.stamp), ax, ay, az, aw, bx, by, bz, bw, omega, inv_so,
            ta[0], ta[1], ta[2], tb[0] - ta[0], tb[1] - ta[1], tb[2] - ta[2], sa, sb - sa,
            _wider(a.kind, b.kind))


if _bind_slots is not None:  # the C code reads these classes' slots at their offsets
    _bind_slots("history", EdgeHistory)
    _bind_slots("sample", Sample)
    _bind_slots("sample", JointSample)
    _bind_slots("transform", Transform)
