"""FrameGraph and time: interpolation, extrapolation, histories, latest common time, TTL.

Interpolated values are checked against ``scipy.spatial.transform.Slerp`` for rotation
and plain linear interpolation for translation; products along paths are formed here.
"""

from __future__ import annotations

import time as _time

import numpy as np
import pytest
from hypothesis import assume, given
from scipy.spatial.transform import Rotation, Slerp
from strategies import floats, rigid_transforms

from framegraph import (
    EdgeKindConflictError,
    ExtrapolationError,
    FrameGraph,
    StaleTransformError,
    StampTooOldError,
)
from framegraph.stamps import to_ns


def rigid(rotvec=(0.0, 0.0, 0.0), t=(0.0, 0.0, 0.0)) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    m[:3, 3] = t
    return m


def close(a, b, atol=1e-9):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=atol, rtol=0)


def oracle(stamps, mats, t) -> np.ndarray:
    """Slerp of the rotations and lerp of the translations of rigid samples at ``t``."""
    stamps = np.asarray(stamps, float)
    order = np.argsort(stamps)
    stamps = stamps[order]
    mats = [mats[i] for i in order]
    R = Slerp(stamps, Rotation.from_matrix([m[:3, :3] for m in mats]))([t]).as_matrix()[0]
    trans = np.array([np.interp(t, stamps, [m[i, 3] for m in mats]) for i in range(3)])
    out = np.eye(4)
    out[:3, :3], out[:3, 3] = R, trans
    return out


M0 = rigid([0.1, -0.4, 0.3], [1.0, 2.0, -1.0])
M1 = rigid([1.2, 0.5, -0.7], [3.0, -2.0, 0.5])


@pytest.fixture
def moving():
    g = FrameGraph()
    g.set_transform("world", "robot", M0, 10.0)
    g.set_transform("world", "robot", M1, 12.0)
    return g


# --------------------------------------------------------------------------- interpolation
@pytest.mark.parametrize("t", [10.5, 11.0, 11.3, 11.999])
def test_interpolation_matches_slerp_and_lerp(moving, t):
    expected = oracle([10.0, 12.0], [M0, M1], t)
    res = moving.lookup("world", "robot", t)
    close(res.matrix, expected)
    assert res.time == t
    close(moving.lookup("robot", "world", t).matrix, np.linalg.inv(expected))


@given(rigid_transforms(), rigid_transforms(), floats(0.0, 1.0), floats(0.01, 100.0))
def test_interpolation_matches_scipy_for_any_pair(A, B, u, span):
    a, b = np.array(A.matrix), np.array(B.matrix)
    rel = Rotation.from_matrix(a[:3, :3]).inv() * Rotation.from_matrix(b[:3, :3])
    assume(rel.magnitude() < np.deg2rad(179.0))   # at 180 deg the short arc is ambiguous
    g = FrameGraph(cache_duration=1000.0)
    g.set_transform("w", "r", a, 3.0)
    g.set_transform("w", "r", b, 3.0 + span)
    t = 3.0 + u * span
    assume(3.0 <= t <= 3.0 + span)
    # stamps are whole nanoseconds (as in tf2): the oracle sees the same rounded times
    t0, t1, tt = (to_ns(x) / 1e9 for x in (3.0, 3.0 + span, t))
    close(g.lookup("w", "r", t).matrix, oracle([t0, t1], [a, b], tt), atol=1e-8)


def test_interpolation_takes_the_short_arc():
    # 170 deg and -170 deg about z are 20 deg apart through 180, not 340 through 0
    a = rigid([0, 0, np.deg2rad(170)])
    b = rigid([0, 0, np.deg2rad(-170)])
    g = FrameGraph()
    g.set_transform("w", "r", a, 0.0)
    g.set_transform("w", "r", b, 1.0)
    close(g.lookup("w", "r", 0.5).matrix, rigid([0, 0, np.pi]))
    close(g.lookup("w", "r", 0.25).matrix, oracle([0.0, 1.0], [a, b], 0.25))


def test_non_rigid_samples_interpolate_element_wise():
    a = np.eye(4)
    a[:3, :3] = [[2.0, 0.3, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 0.5]]
    b = np.eye(4)
    b[:3, :3] = [[1.0, 0.0, 0.0], [0.1, 4.0, 0.0], [0.0, 0.0, 1.5]]
    b[:3, 3] = [1, 2, 3]
    g = FrameGraph()
    g.set_transform("w", "warp", a, 0.0)
    g.set_transform("w", "warp", b, 4.0)
    close(g.lookup("w", "warp", 1.0).matrix, 0.75 * a + 0.25 * b)


def test_similarity_samples_slerp_rotation_and_lerp_scale():
    a, b = rigid([0, 0.2, 0], [0, 0, 0]), rigid([0, 1.0, 0], [2, 0, 0])
    a[:3, :3] *= 2.0
    b[:3, :3] *= 4.0
    g = FrameGraph()
    g.set_transform("w", "s", a, 0.0)
    g.set_transform("w", "s", b, 1.0)
    m = g.lookup("w", "s", 0.5).matrix
    R = Rotation.from_rotvec([0, 0.6, 0]).as_matrix()
    close(m[:3, :3], 3.0 * R)
    close(m[:3, 3], [1, 0, 0])


def test_static_and_dynamic_edges_mix():
    S1, S2 = rigid([0.3, 0, 0], [0, 0, 1]), rigid([0, 0, 0.9], [0.2, 0, 0])
    g = FrameGraph()
    g.set_transform("map", "odom", S1)
    g.set_transform("odom", "base", M0, 0.0)
    g.set_transform("odom", "base", M1, 2.0)
    g.set_transform("base", "laser", S2)
    for t in (0.0, 0.7, 2.0):
        expected = S1 @ oracle([0, 2], [M0, M1], t) @ S2
        res = g.lookup("map", "laser", t)
        close(res.matrix, expected)
        assert res.time == t and res.path == ("map", "odom", "base", "laser")
        close(g.lookup("laser", "map", t).matrix, np.linalg.inv(expected))
    # the static part alone reports no time
    assert g.lookup("base", "laser", 1.0).time is None
    close(g.lookup("laser", "base", 123.0).matrix, np.linalg.inv(S2))


# --------------------------------------------------------------------------- extrapolation
def test_exactly_at_either_end_is_inside(moving):
    close(moving.lookup("world", "robot", 10.0).matrix, M0, atol=1e-12)
    close(moving.lookup("world", "robot", 12.0).matrix, M1, atol=1e-12)
    close(moving.lookup("robot", "world", 12.0).matrix, np.linalg.inv(M1))


@pytest.mark.parametrize("t, side", [(10.0 - 1e-6, "past"), (9.0, "past"),
                                      (12.0 + 1e-6, "future"), (100.0, "future")])
def test_just_outside_the_history_raises_extrapolation(moving, t, side):
    for target, source in (("world", "robot"), ("robot", "world")):
        with pytest.raises(ExtrapolationError) as ei:
            moving.lookup(target, source, t)
        msg = str(ei.value)
        assert "world -> robot" in msg and str(t) in msg and side in msg
        assert "10.0" in msg and "12.0" in msg
        assert ei.value.details["available"] == [10.0, 12.0]
        assert ei.value.details["time"] == t
        assert isinstance(ei.value, LookupError)


def test_a_single_sample_is_valid_only_at_its_stamp():
    g = FrameGraph()
    g.set_transform("w", "r", M0, 5.0)
    close(g.lookup("w", "r", 5.0).matrix, M0)
    assert g.lookup("w", "r").time == 5.0
    for t in (4.999, 5.001):
        with pytest.raises(ExtrapolationError):
            g.lookup("w", "r", t)


# --------------------------------------------------------------------------- histories
def test_out_of_order_samples_are_sorted():
    mats = [rigid([0, 0, 0.1 * k], [k, 0, 0]) for k in range(4)]
    g = FrameGraph()
    for k in (3, 0, 2, 1):
        g.set_transform("w", "r", mats[k], float(k))
    e = g.edge("w", "r")
    assert (e.samples, e.first_stamp, e.last_stamp) == (4, 0.0, 3.0)
    close(e.transform.matrix, mats[3])
    for t in (0.25, 1.5, 2.9):
        close(g.lookup("w", "r", t).matrix, oracle(range(4), mats, t))


def test_a_sample_at_an_existing_stamp_replaces_it(moving):
    new = rigid([0, 0.5, 0], [7, 7, 7])
    assert moving.set_transform("world", "robot", new, 10.0) is False
    assert moving.edge("world", "robot").samples == 2
    close(moving.lookup("world", "robot", 10.0).matrix, new)
    close(moving.lookup("world", "robot", 11.0).matrix, oracle([10, 12], [new, M1], 11.0))


def test_cache_duration_prunes_old_samples():
    g = FrameGraph(cache_duration=5.0)
    for k in range(11):
        g.set_transform("w", "r", rigid(t=[k, 0, 0]), float(k))
    e = g.edge("w", "r")
    assert (e.first_stamp, e.last_stamp, e.samples) == (5.0, 10.0, 6)
    close(g.lookup("w", "r", 5.0).matrix, rigid(t=[5, 0, 0]))
    with pytest.raises(ExtrapolationError):
        g.lookup("w", "r", 4.5)


def test_max_samples_bounds_the_history():
    g = FrameGraph(max_samples=4)
    for k in range(10):
        g.set_transform("w", "r", rigid(t=[k, 0, 0]), float(k))
    e = g.edge("w", "r")
    assert (e.samples, e.first_stamp, e.last_stamp) == (4, 6.0, 9.0)
    # an old (but in-window) sample arriving late is the oldest, so it goes at once
    g.set_transform("w", "r", rigid(t=[99, 0, 0]), 5.5)
    assert g.edge("w", "r").first_stamp == 6.0


def test_a_stamp_too_old_for_the_cache_window_is_rejected():
    g = FrameGraph(cache_duration=10.0)
    g.set_transform("w", "r", M0, 100.0)
    g.set_transform("w", "r", M1, 101.0)
    before, version = g.to_dict(), g.version
    with pytest.raises(StampTooOldError) as ei:
        g.set_transform("w", "r", M1, 90.0)
    msg = str(ei.value)
    assert "w -> r" in msg and "90.0" in msg and "101.0" in msg and "cache_duration" in msg
    assert g.to_dict() == before and g.version == version
    # exactly at the window's edge is kept
    g.set_transform("w", "r", M1, 91.0)
    assert g.edge("w", "r").first_stamp == 91.0


def test_static_and_dynamic_switch():
    g = FrameGraph()
    g.set_transform("w", "r", M0)
    assert g.lookup("w", "r", 5.0).time is None
    with pytest.raises(EdgeKindConflictError):  # never silently
        g.set_transform("w", "r", M1, 1.0)
    g.set_transform("w", "r", M1, 1.0, replace=True)      # becomes dynamic
    e = g.edge("w", "r")
    assert not e.static and e.samples == 1
    with pytest.raises(ExtrapolationError):
        g.lookup("w", "r", 5.0)
    with pytest.raises(EdgeKindConflictError):
        g.set_transform("w", "r", M0)
    g.set_transform("w", "r", M0, replace=True)           # static again, history forgotten
    assert g.edge("w", "r").static
    close(g.lookup("w", "r", 5.0).matrix, M0)


# --------------------------------------------------------------------------- latest common time
def test_time_none_uses_the_latest_common_time():
    g = FrameGraph()
    A = [rigid([0, 0, 0.2 * k], [k, 0, 0]) for k in range(6)]
    B = [rigid([0.3 * k, 0, 0], [0, k, 0]) for k in range(4)]
    for k in range(6):
        g.set_transform("map", "odom", A[k], float(k))          # [0, 5]
    for k in range(4):
        g.set_transform("odom", "base", B[k], 1.0 + k * 2 / 3)  # [1, 3]
    g.set_transform("base", "laser", rigid(t=[0, 0, 0.4]))
    res = g.lookup("map", "laser")
    assert res.time == 3.0
    expected = oracle(range(6), A, 3.0) @ B[3] @ rigid(t=[0, 0, 0.4])
    close(res.matrix, expected)
    close(g.lookup("laser", "map").matrix, np.linalg.inv(expected))
    assert g.lookup("laser", "map").time == 3.0
    # one dynamic edge: its newest stamp
    assert g.lookup("map", "odom").time == 5.0
    close(g.lookup("map", "odom").matrix, A[5])
    # an all-static path has no time
    g.set_transform("laser", "lens", rigid(t=[0, 0, 0.1]))
    assert g.lookup("base", "lens").time is None


def test_time_none_without_a_common_time_raises():
    g = FrameGraph()
    g.set_transform("a", "b", M0, 0.0)
    g.set_transform("a", "b", M1, 1.0)
    g.set_transform("b", "c", M0, 2.0)
    g.set_transform("b", "c", M1, 3.0)
    with pytest.raises(ExtrapolationError) as ei:
        g.lookup("a", "c")
    assert "b -> c" in str(ei.value) or "a -> b" in str(ei.value)


# --------------------------------------------------------------------------- time travel
def test_lookup_at_goes_through_the_fixed_frame():
    g = FrameGraph()
    C = rigid([0.2, 0, 0.1], [0.1, 0, 0.3])
    g.set_transform("world", "robot", M0, 0.0)
    g.set_transform("world", "robot", M1, 4.0)
    g.set_transform("robot", "cam", C)
    t1, t2 = 1.0, 3.0
    res = g.lookup_at("cam", t1, "cam", t2, "world")
    explicit = g.lookup("cam", "world", t1).matrix @ g.lookup("world", "cam", t2).matrix
    close(res.matrix, explicit)
    independent = (np.linalg.inv(oracle([0, 4], [M0, M1], t1) @ C)
                   @ oracle([0, 4], [M0, M1], t2) @ C)
    close(res.matrix, independent)
    assert res.time == t1 and res.path[0] == "cam" and res.path[-1] == "cam"
    assert "world" in res.path
    # the same time on both sides is an ordinary lookup
    close(g.lookup_at("cam", 2.0, "robot", 2.0, "world").matrix,
          g.lookup("cam", "robot", 2.0).matrix)
    with pytest.raises(ExtrapolationError):
        g.lookup_at("cam", 1.0, "cam", 5.0, "world")


# --------------------------------------------------------------------------- TTL
def _fresh_lookup(g, refresh, attempts=20):
    """Refresh then look up at once; a very slow machine may need another try."""
    for _ in range(attempts):
        refresh()
        try:
            return g.lookup("w", "r")
        except StaleTransformError:
            continue
    raise AssertionError("edge never looked fresh right after a new sample")


def test_an_edge_without_samples_for_longer_than_its_ttl_is_stale():
    g = FrameGraph()
    g.set_transform("w", "base", rigid(t=[1, 0, 0]))
    stamp = [0.0]

    def refresh():
        stamp[0] += 1.0
        g.set_transform("w", "r", M0, stamp[0], ttl=0.05)

    res = _fresh_lookup(g, refresh)
    close(res.matrix, M0)
    _time.sleep(0.15)
    for target, source in (("w", "r"), ("r", "w"), ("base", "r")):
        with pytest.raises(StaleTransformError) as ei:
            g.lookup(target, source)
        msg = str(ei.value)
        assert "w -> r" in msg and "s ago" in msg
        assert ei.value.details["age"] > 0.05 and ei.value.details["ttl"] == 0.05
        assert isinstance(ei.value, ExtrapolationError)
    stale = g.stale_edges()
    assert [(e.parent, e.child) for e in stale] == [("w", "r")]
    assert stale[0].age > 0.05 and stale[0].stale
    # static edges never go stale, and a path without the stale edge still works
    close(g.lookup("w", "base").matrix, rigid(t=[1, 0, 0]))
    # a new sample makes it fresh
    res = _fresh_lookup(g, refresh)
    close(res.matrix, M0)
    assert res.time == stamp[0]


def test_default_ttl_applies_to_edges_without_their_own():
    g = FrameGraph(default_ttl=0.05)
    g.set_transform("w", "r", M0, 1.0)
    g.set_transform("w", "q", M0, 1.0, ttl=60.0)
    _time.sleep(0.15)
    assert [(e.parent, e.child) for e in g.stale_edges()] == [("w", "r")]
    with pytest.raises(StaleTransformError):
        g.lookup("w", "r")
    close(g.lookup("w", "q").matrix, M0)
