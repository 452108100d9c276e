"""EdgeHistory (framegraph/history.py): the bounded, sorted samples of a dynamic edge.

Dropped samples are kept before ``head`` until a compaction, so that a steady stream does
not shift both lists at every insert. These tests check the live samples against a plain
reference model (a dict pruned by age, then by count, after every insert), and that a
lookup through a history whose ``head`` moved gives, in C and in Python, the same answer
as through a history that never dropped anything.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation, Slerp

import framegraph._evaluate as evaluate_module
import framegraph.history as history_module
from framegraph import ExtrapolationError, FrameGraph, Transform
from framegraph.history import EdgeHistory, Sample


def _reference(events, duration, max_samples):
    """The live stamps after each insert, by the rule of the module docstring."""
    kept: dict[int, int] = {}
    out = []
    for stamp in events:
        if kept and stamp < max(kept) - duration:
            out.append(sorted(kept))  # too old: callers refuse it before insert
            continue
        kept[stamp] = stamp
        newest = max(kept)
        for s in [s for s in kept if s < newest - duration]:
            del kept[s]
        while len(kept) > max_samples:
            del kept[min(kept)]
        out.append(sorted(kept))
    return out


@settings(max_examples=200, deadline=None)
@given(steps=st.lists(st.integers(-30, 40), min_size=1, max_size=400),
       duration=st.integers(0, 200), max_samples=st.integers(1, 60), c_insert=st.booleans())
def test_the_live_samples_are_those_of_the_reference_model(steps, duration, max_samples,
                                                           c_insert):
    """In Python, and with insert's append case in C (framegraph._speedups.append_sample)
    when it was built."""
    with pytest.MonkeyPatch.context() as m:
        if not c_insert:
            m.setattr(history_module, "_append_c", None)
        _check_against_reference(steps, duration, max_samples)


def _check_against_reference(steps, duration, max_samples):
    # mostly a forward stream (positive steps), with late, equal and repeated stamps
    events, t = [], 1000
    for d in steps:
        t += d
        events.append(t)
    h = EdgeHistory(duration, max_samples)
    expected = _reference(events, duration, max_samples)
    for stamp, want in zip(events, expected, strict=True):
        if not h.too_old(stamp):
            h.insert(Sample(stamp, Transform.identity()))
        live = [s.stamp for s in h.live()]
        assert live == want
        assert h.stamps[h.head:] == want and len(h) == len(want)
        assert (h.first, h.last) == (want[0], want[-1])
        assert h.covers(want[0]) and h.covers(want[-1]) and not h.covers(want[0] - 1)
        assert h.head * 8 <= max(len(h.stamps), 16 * 8)  # the dead prefix stays bounded
        if h.dropped_by is not None:
            assert h.dropped_from <= h.dropped_until < h.first


def test_a_long_stream_drops_its_oldest_samples_without_a_shift_per_insert():
    h = EdgeHistory(99, 10_000)
    for stamp in range(1000):
        h.insert(Sample(stamp, Transform.identity()))
        assert len(h) == min(stamp + 1, 100)
        # compacted at most once per 1/8 of the list (the amortized shift)
        assert h.head < max(16, len(h.stamps) // 8 + 1)
    assert (h.first, h.last, h.dropped_by) == (900, 999, "cache_duration")
    assert h.why_missing(899).startswith("older samples were dropped by cache_duration")
    h.clear()
    assert (len(h), h.head, h.stamps, h.samples) == (0, 0, [], [])


def _rotations(n, seed):
    return Rotation.random(n, random_state=seed)


def _stream(g, rot, stamps, offset):
    for i, stamp in enumerate(stamps):
        m = np.eye(4)
        m[:3, :3] = rot[i].as_matrix()
        m[:3, 3] = (i * 0.01, offset, 0.0)
        g.set_transform("world", "arm", m, stamp_ns=stamp)


@pytest.mark.parametrize("c_loop", [True, False])
def test_lookups_through_a_moved_head_match_slerp_and_refuse_dropped_times(c_loop, monkeypatch):
    if not c_loop:
        monkeypatch.setattr(evaluate_module, "_compose_quat_c", None)
    elif evaluate_module._compose_quat_c is None:
        pytest.skip("built without a C compiler")
    n, step = 500, 10_000_000  # 100 Hz for 5 s, a 1 s window
    stamps = [10**9 + i * step for i in range(n)]
    rot = _rotations(n, 7)
    g = FrameGraph(cache_duration=1.0)
    _stream(g, rot, stamps, 0.5)
    g.set_transform("arm", "tool", Transform.from_translation([0, 0, 0.1]))
    h = g._topo.edges[("world", "arm")].history
    assert h.dropped_by == "cache_duration" and h.dropped_until < h.first  # (4 s dropped)
    live = [s for s in stamps if s >= stamps[-1] - 10**9]
    assert g.edge("world", "arm").samples == len(live) == len(h)
    assert [s for s, _ in g.samples("world", "arm")] == live
    # between two live samples: slerp of the two rotations, the translation's lerp
    rng = np.random.default_rng(3)
    for t in rng.integers(live[0], live[-1], 20).tolist():
        i = (t - stamps[0]) // step
        u = (t - stamps[i]) / step
        want = Slerp([0.0, 1.0], rot[[i, i + 1]])([u]).as_matrix()[0]
        r = g.lookup("world", "tool", time_ns=t)
        assert np.allclose(r.transform.rotation, want, atol=1e-12)
        expect_t = np.array([(i + u) * 0.01, 0.5, 0.0]) + want @ [0, 0, 0.1]
        assert np.allclose(r.transform.translation, expect_t, atol=1e-12)
    with pytest.raises(ExtrapolationError, match="dropped by cache_duration"):
        g.lookup("world", "tool", time_ns=live[0] - 1)
    assert g.lookup("world", "tool", time_ns=live[0]).time_ns == live[0]


@pytest.mark.parametrize("c_insert", [True, False])
def test_joint_samples_build_their_transform_from_their_parts_when_read(c_insert, monkeypatch):
    if not c_insert:
        monkeypatch.setattr(history_module, "_joint_samples_c", None)
        monkeypatch.setattr(history_module, "_append_c", None)
    rot = _rotations(30, 11)
    parts = [(tuple(r.as_quat().tolist()), (0.1 * i, -0.2, 0.3), 1.0) for i, r in enumerate(rot)]
    h = EdgeHistory(10**8, 10_000)
    made = []
    for i, p in enumerate(parts):
        made += history_module.insert_joint_samples([h], 10**9 + i * 10**7, [p])
    assert len(h) == 11 and [s.stamp for s in h.live()] == [10**9 + i * 10**7
                                                            for i in range(19, 30)]
    s = h.newest
    assert s is made[-1] and s.kind is s.transform.kind and s.parts() == parts[-1]
    T = s.transform
    assert T is s.transform  # built once
    assert np.allclose(T.rotation, rot[-1].as_matrix(), atol=1e-15)
    assert np.allclose(T.translation, parts[-1][1], atol=0)
    with pytest.raises(AttributeError):
        s.transform = T  # (read-only: a joint sample's value is its parts)
