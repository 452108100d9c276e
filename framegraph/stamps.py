"""Time stamps: integer nanoseconds inside, float seconds or ROS stamps outside.

A stamp is kept as an ``int`` of nanoseconds (tf2 keeps int64 nanoseconds), so a ROS
stamp ``{sec, nanosec}`` round-trips exactly. Float seconds are accepted everywhere and
converted to the nearest nanosecond of the float's exact value (a float near an epoch
time of 1.7e9 s is itself only good to about 240 ns: send ``{sec, nanosec}`` or
``stamp_ns`` when nanoseconds matter). Stamps outside the int64 nanosecond range (about
+-292 years, +-9.22e9 s) are refused.

Examples
--------
>>> to_ns(1.5)
1500000000
>>> to_ns({"sec": 12, "nanosec": 123456789})
12123456789
>>> ros_time(12123456789)
{'sec': 12, 'nanosec': 123456789}
>>> seconds(12123456789)
12.123456789
"""

from __future__ import annotations

import math
import numbers

from .errors import InvalidInputError

__all__ = ["NS_PER_S", "INT64_MIN", "INT64_MAX", "to_ns", "ns_or_none", "seconds",
           "seconds_or_none", "ros_time", "duration_ns"]

NS_PER_S = 1_000_000_000
INT64_MIN, INT64_MAX = -(2 ** 63), 2 ** 63 - 1
_MAX_SECONDS = INT64_MAX / NS_PER_S  # 9.223372036854776e9
_floor, _isfinite = math.floor, math.isfinite


def _out_of_range(value, field: str) -> InvalidInputError:
    return InvalidInputError(
        f"{field} {value!r} is outside the int64 nanosecond range (|t| <= {_MAX_SECONDS:.6g} s)",
        field=field, value=str(value))


def seconds_to_ns(value: float, field: str = "stamp") -> int:
    """Float seconds to the nearest integer nanosecond (finite, in range)."""
    if not _isfinite(value):
        raise InvalidInputError(f"{field} must be a finite number of seconds; got {value!r}",
                                field=field, value=str(value))
    if not -_MAX_SECONDS <= value <= _MAX_SECONDS:
        raise _out_of_range(value, field)
    whole = _floor(value)
    ns = int(whole) * NS_PER_S + round((value - whole) * 1e9)  # value - whole is exact
    if not INT64_MIN <= ns <= INT64_MAX:
        raise _out_of_range(value, field)
    return ns


def to_ns(value, field: str = "stamp") -> int:
    """A stamp as integer nanoseconds.

    Accepts float or int seconds (not bool), and ROS stamps ``{"sec", "nanosec"}`` (ROS 2)
    or ``{"secs", "nsecs"}`` (ROS 1) with integer parts, ``0 <= nanosec < 1e9``.
    """
    t = type(value)
    if t is float:
        return seconds_to_ns(value, field)
    if t is int:
        ns = value * NS_PER_S
        if not INT64_MIN <= ns <= INT64_MAX:
            raise _out_of_range(value, field)
        return ns
    if isinstance(value, dict):
        return _ros_to_ns(value, field)
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise InvalidInputError(
            f"{field} must be seconds (a number) or {{'sec': int, 'nanosec': int}}; got "
            f"{type(value).__name__}", field=field)
    if isinstance(value, numbers.Integral):
        return to_ns(int(value), field)
    return seconds_to_ns(float(value), field)


def _ros_to_ns(stamp: dict, field: str) -> int:
    keys = ("sec", "nanosec") if ("sec" in stamp or "nanosec" in stamp) else ("secs", "nsecs")
    extra = set(stamp) - {"sec", "nanosec", "secs", "nsecs"}
    if extra:
        raise InvalidInputError(f"{field} has unknown field(s) {sorted(map(str, extra))}; a "
                                "stamp is {sec, nanosec} (ROS 2) or {secs, nsecs} (ROS 1)",
                                field=field)
    parts = []
    for k in keys:
        v = stamp.get(k, 0)
        if v is None:
            v = 0
        if isinstance(v, bool) or not isinstance(v, numbers.Integral):
            raise InvalidInputError(f"{field}.{k} must be an integer; got {v!r}",
                                    field=f"{field}.{k}")
        parts.append(int(v))
    sec, nsec = parts
    if not 0 <= nsec < NS_PER_S:
        raise InvalidInputError(f"{field}.{keys[1]} must be in [0, 1e9); got {nsec}",
                                field=f"{field}.{keys[1]}")
    ns = sec * NS_PER_S + nsec
    if not INT64_MIN <= ns <= INT64_MAX:
        raise _out_of_range(stamp, field)
    return ns


def ns_or_none(value, field: str = "stamp") -> int | None:
    """:func:`to_ns`, with None passing through."""
    return None if value is None else to_ns(value, field)


def duration_ns(value: float, field: str) -> int:
    """A positive duration in seconds as integer nanoseconds (at least 1)."""
    return max(1, seconds_to_ns(value, field))


def seconds(ns: int) -> float:
    """Integer nanoseconds as float seconds (correctly rounded)."""
    return ns / NS_PER_S


def seconds_or_none(ns: int | None) -> float | None:
    return None if ns is None else ns / NS_PER_S


def ros_time(ns: int) -> dict:
    """``{"sec", "nanosec"}`` of integer nanoseconds (``nanosec`` in [0, 1e9))."""
    sec, nanosec = divmod(ns, NS_PER_S)
    return {"sec": sec, "nanosec": nanosec}
