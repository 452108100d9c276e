"""lookup_at (tf2's advanced lookup): both halves from one state of the graph."""

from __future__ import annotations

import threading

import numpy as np
import pytest
from graph_helpers import close, rigid

from framegraph import (
    FrameGraph,
    FrameNotFoundError,
)


# --------------------------------------------------------------------------- 4. lookup_at
class _CountingLock:
    """A lock that counts how often it was taken."""

    def __init__(self):
        self._lock = threading.Lock()
        self.holds = 0

    def acquire(self, *args, **kwargs):
        got = self._lock.acquire(*args, **kwargs)
        if got:
            self.holds += 1
        return got

    def release(self):
        self._lock.release()

    def locked(self):
        return self._lock.locked()

    def __enter__(self):
        self.acquire()
        return self

    def __exit__(self, *exc):
        self.release()


M0, M1 = rigid([0, 0, 0.1], [0, 0, 0]), rigid([0, 0, 0.5], [4, 0, 0])
C_OLD, C_NEW = rigid([0.2, 0, 0.1], [0.1, 0, 0.3]), rigid([0, 0.4, 0], [0, 1, 0])


def _moving_robot():
    g = FrameGraph()
    g.set_transform("world", "robot", M0, 0.0)
    g.set_transform("world", "robot", M1, 4.0)
    g.set_transform("robot", "cam", C_OLD, 0.0)
    g.set_transform("robot", "cam", C_OLD, 4.0)
    return g


def test_lookup_at_reads_both_halves_under_one_lock_hold(monkeypatch):
    g = _moving_robot()
    lock = g._lock = _CountingLock()
    calls = []
    resolver = type(g._resolver)
    real_lookup = resolver.lookup

    def lookup(self, target, source, t, default_ttl):
        calls.append((target, source, lock.holds, lock.locked()))
        return real_lookup(self, target, source, t, default_ttl)

    monkeypatch.setattr(resolver, "lookup", lookup)
    res = g.lookup_at("cam", 1.0, "cam", 3.0, "world")
    assert [c[:2] for c in calls] == [("cam", "world"), ("world", "cam")]
    assert all(c[3] for c in calls)  # resolved with the lock held...
    assert calls[0][2] == calls[1][2]  # ...and held once for both halves
    g._lock = threading.Lock()
    expected = g.lookup("cam", "world", 1.0).matrix @ g.lookup("world", "cam", 3.0).matrix
    close(res.matrix, expected)


def test_lookup_at_never_mixes_a_write_between_its_halves(monkeypatch):
    g = _moving_robot()
    expected = g.lookup("cam", "world", 1.0).matrix @ g.lookup("world", "cam", 3.0).matrix
    real_lookup = g.lookup

    def lookup_then_write(*args, **kwargs):
        res = real_lookup(*args, **kwargs)
        g.set_transform("robot", "cam", C_NEW, 2.0)  # a write from another client
        return res

    monkeypatch.setattr(g, "lookup", lookup_then_write)
    close(g.lookup_at("cam", 1.0, "cam", 3.0, "world").matrix, expected)


def test_lookup_at_under_concurrent_writes_sees_one_state_or_the_other():
    g = FrameGraph()
    g.set_transform("world", "robot", M0, 0.0)
    g.set_transform("world", "robot", M1, 4.0)
    g.set_transform("robot", "cam", C_OLD)
    states = []
    for C in (C_OLD, C_NEW):
        g.set_transform("robot", "cam", C)
        states.append(g.lookup("cam", "world", 1.0).matrix @ g.lookup("world", "cam", 3.0).matrix)
    stop = threading.Event()

    def writer():
        while not stop.is_set():
            for C in (C_OLD, C_NEW):
                g.set_transform("robot", "cam", C)

    t = threading.Thread(target=writer)
    t.start()
    try:
        for _ in range(3000):
            m = g.lookup_at("cam", 1.0, "cam", 3.0, "world").matrix
            assert any(np.allclose(m, s, atol=1e-9, rtol=0) for s in states)
    finally:
        stop.set()
        t.join()


def test_lookup_at_names_the_field_of_an_unknown_frame():
    g = _moving_robot()
    for args, field in ((("nope", 1.0, "cam", 2.0, "world"), "target"),
                        (("cam", 1.0, "nope", 2.0, "world"), "source"),
                        (("cam", 1.0, "cam", 2.0, "nope"), "fixed")):
        with pytest.raises(FrameNotFoundError) as ei:
            g.lookup_at(*args)
        assert ei.value.details["field"] == field and ei.value.details["frame"] == "nope"


