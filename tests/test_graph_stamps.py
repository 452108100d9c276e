"""Time, exactly: integer nanosecond stamps, the cache window, cleared histories, and the
bound that dropped data."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from framegraph import (
    ExtrapolationError,
    FrameGraph,
    InvalidInputError,
    StampTooOldError,
    Transform,
)
from framegraph.stamps import INT64_MAX, ros_time, seconds, to_ns


@given(sec=st.integers(-9_000_000_000, 9_000_000_000), nanosec=st.integers(0, 10**9 - 1))
def test_ros_stamps_round_trip_exactly(sec, nanosec):
    ns = to_ns({"sec": sec, "nanosec": nanosec})
    assert ns == sec * 10**9 + nanosec
    assert ros_time(ns) == {"sec": sec, "nanosec": nanosec}
    assert to_ns({"secs": sec, "nsecs": nanosec}) == ns


@given(st.floats(-9e9, 9e9, allow_nan=False))
def test_float_seconds_become_the_nearest_nanosecond(x):
    ns = to_ns(x)
    from fractions import Fraction

    assert abs(Fraction(ns, 10**9) - Fraction(x)) <= Fraction(1, 2 * 10**9) + Fraction(1, 10**12)
    assert abs(seconds(ns) - x) <= 1e-9 + abs(x) * 2e-16


@pytest.mark.parametrize("bad", [1e300, -1e300, 9.3e9, float("nan"), float("inf"), True, "1",
                                 {"sec": 1, "nanosec": 10**9}, {"sec": 1.5, "nanosec": 0},
                                 {"sec": INT64_MAX, "nanosec": 0}])
def test_stamps_outside_the_int64_range_or_malformed_are_refused(bad):
    g = FrameGraph()
    with pytest.raises(InvalidInputError):
        g.set_transform("a", "b", Transform.identity(), stamp=bad)
    assert len(g) == 0


def test_nanoseconds_are_kept_exactly_at_epoch_times():
    g = FrameGraph()
    base = 1_700_000_000 * 10**9 + 123_456_789
    g.set_transform("a", "b", Transform.from_translation([0, 0, 0]), stamp_ns=base)
    g.set_transform("a", "b", Transform.from_translation([2, 0, 0]), stamp_ns=base + 2)
    res = g.lookup("a", "b", time_ns=base + 1)
    assert res.time_ns == base + 1 and res.matrix[0, 3] == pytest.approx(1.0)
    assert g.edge("a", "b").last_stamp_ns == base + 2
    assert g.lookup("a", "b", {"sec": 1_700_000_000, "nanosec": 123_456_790}).matrix[0, 3] == \
        pytest.approx(1.0)


def test_a_sample_older_than_the_cache_window_is_refused():
    g = FrameGraph(cache_duration=10.0)
    g.set_transform("a", "b", Transform.identity(), stamp=100.0)
    g.set_transform("a", "b", Transform.identity(), stamp=90.0)  # the edge of the window
    with pytest.raises(StampTooOldError) as info:
        g.set_transform("a", "b", Transform.identity(), stamp=89.999)
    assert info.value.code == "stamp_too_old" and "cache_duration" in info.value.message
    assert g.edge("a", "b").samples == 2


def test_clear_dynamic_empties_every_history_and_accepts_old_stamps_again():
    g = FrameGraph()
    g.set_transform("w", "s", Transform.identity())
    for t in (100.0, 101.0):
        g.set_transform("w", "d", Transform.from_translation([t, 0, 0]), stamp=t)
    g.clear_dynamic()
    e = g.edge("w", "d")
    assert not e.static and e.samples == 0 and e.transform is None
    with pytest.raises(ExtrapolationError, match="no samples"):
        g.lookup("w", "d")
    assert g.lookup("w", "s").time is None  # static edges keep their values
    g.set_transform("w", "d", Transform.from_translation([1, 0, 0]), stamp=1.0)  # a replay
    assert g.lookup("w", "d").time == 1.0


def test_the_extrapolation_error_names_the_bound_that_dropped_the_data():
    g = FrameGraph(cache_duration=1000.0, max_samples=5)
    for t in range(10):
        g.set_transform("a", "b", Transform.from_translation([t, 0, 0]), stamp=float(t))
    with pytest.raises(ExtrapolationError, match="max_samples=5") as info:
        g.lookup("a", "b", 2.0)
    assert info.value.details["dropped_by"] == "max_samples"
    g = FrameGraph(cache_duration=3.0)
    for t in range(10):
        g.set_transform("a", "b", Transform.from_translation([t, 0, 0]), stamp=float(t))
    with pytest.raises(ExtrapolationError, match=r"cache_duration=3 s"):
        g.lookup("a", "b", 2.0)
    with pytest.raises(ExtrapolationError, match="no sample that old ever arrived"):
        g.lookup("a", "b", -5.0)


def test_the_default_sample_bound_holds_ten_seconds_at_one_kilohertz():
    g = FrameGraph()
    assert g.max_samples >= 10 * 1000 and g.cache_duration == 10.0
    T = Transform.identity()
    for k in range(12_000):
        g.set_transform("a", "b", T, stamp_ns=k * 1_000_000)
    e = g.edge("a", "b")
    assert e.last_stamp_ns - e.first_stamp_ns == 10 * 10**9  # the window bounds it, not count
    assert e.samples == 10_001
    with pytest.raises(ExtrapolationError, match="cache_duration=10 s"):
        g.lookup("a", "b", 1.5)
