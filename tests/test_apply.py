"""framegraph._apply.add_samples: many new samples of existing dynamic edges at one stamp,
in one write (one version, one notification), or none of them."""

from __future__ import annotations

import numpy as np
import pytest

from framegraph import FrameGraph, Transform
from framegraph._apply import add_samples
from framegraph.changes import SetEdge
from framegraph.errors import StampTooOldError
from framegraph.store import SQLiteStore

KEYS = [("base", "a"), ("a", "b"), ("b", "tool")]


def chain(**kwargs) -> FrameGraph:
    """base -> a -> b -> tool, every edge dynamic with one sample at 1 s."""
    g = FrameGraph(**kwargs)
    for i, (p, c) in enumerate(KEYS):
        g.set_transform(p, c, Transform.from_translation([i + 1.0, 0.0, 0.0]), 1.0)
    return g


def moves(x: float) -> list[Transform]:
    return [Transform.from_rpy([0.0, 0.0, x * (i + 1)], translation=[i + 1.0, x, 0.0])
            for i in range(len(KEYS))]


def state(g: FrameGraph):
    return g.version, [[s for s, _ in g.samples(p, c)] for p, c in KEYS]


def test_every_sample_goes_in_as_one_write_with_one_notification():
    g = chain()
    versions, batches = [], []
    g.subscribe(versions.append)
    g.subscribe_changes(lambda v, changes: batches.append((v, changes)))
    before = g.version
    Ts = moves(0.3)
    assert add_samples(g, KEYS, Ts, 2.0) is True
    assert g.version == before + 1
    assert versions == [before + 1]
    assert len(batches) == 1 and batches[0][0] == before + 1
    records = batches[0][1]
    assert [(r.parent, r.child) for r in records] == KEYS
    assert all(r.__class__ is SetEdge and r.stamp_ns == 2_000_000_000 and r.kind == "rigid"
               and r.role == "tree" and r.arrival is not None for r in records)
    for (p, c), T, r in zip(KEYS, Ts, records, strict=True):
        assert [s for s, _ in g.samples(p, c)] == [1_000_000_000, 2_000_000_000]
        assert g.samples(p, c)[-1][1] is T
        np.testing.assert_array_equal(r.matrix, T.matrix)
    expected = Ts[0] @ Ts[1] @ Ts[2]
    np.testing.assert_allclose(g.lookup("base", "tool").matrix, expected.matrix, atol=1e-12)
    assert g.lookup("base", "tool").time_ns == 2_000_000_000
    # and between the two states the lookup interpolates, as between any samples
    assert g.lookup("base", "tool", 1.5).time_ns == 1_500_000_000


def test_an_older_sample_within_the_window_is_inserted_in_order():
    g = chain()
    assert add_samples(g, KEYS, moves(0.1), 3.0) is True
    assert add_samples(g, KEYS, moves(0.2), 2.0) is True
    for p, c in KEYS:
        assert [s for s, _ in g.samples(p, c)] == [1_000_000_000, 2_000_000_000,
                                                   3_000_000_000]


@pytest.mark.parametrize("why", ["unknown edge", "static edge", "older than the window",
                                 "stamp out of range", "int stamp", "journal"])
def test_it_declines_and_changes_nothing_when_the_general_path_must_decide(why, tmp_path):
    g = chain(journal=SQLiteStore(str(tmp_path / "s.db"))) if why == "journal" else chain()
    keys, stamp = list(KEYS), 2.0
    if why == "unknown edge":
        keys[2] = ("b", "nowhere")
    elif why == "static edge":
        g.set_transform("tool", "tip", Transform.identity())
        keys[2] = ("tool", "tip")
    elif why == "older than the window":  # one edge has a sample 20 s newer (window 10 s)
        g.set_transform("b", "tool", Transform.identity(), 25.0)
    elif why == "stamp out of range":
        stamp = 1e300
    elif why == "int stamp":
        stamp = 2
    calls = []
    g.subscribe(calls.append)
    before = state(g)
    assert add_samples(g, keys, moves(0.3), stamp) is None
    assert state(g) == before  # not one of the samples went in
    assert calls == []


def test_the_general_path_then_explains_a_sample_too_old():
    g = chain()
    g.set_transform("b", "tool", Transform.identity(), 25.0)
    before = state(g)
    with pytest.raises(StampTooOldError, match="older than the edge"):
        g.set_transforms([(p, c, T, 2.0) for (p, c), T in zip(KEYS, moves(0.3), strict=True)])
    assert state(g) == before
