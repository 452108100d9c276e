"""The resolver's cache: bounded in bytes, and dropped by its one rule only (a change to an
edge drops the answers through it; a new leaf or a new sample drops nothing)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from framegraph import FrameGraph, Transform


def _rt(rng) -> Transform:
    return Transform.from_quaternion(Rotation.random(random_state=rng).as_quat(),
                                     rng.uniform(-1, 1, 3))


def _chain(n: int, dynamic: bool, cache_bytes: int) -> FrameGraph:
    rng = np.random.default_rng(1)
    g = FrameGraph(cache_bytes=cache_bytes)
    for i in range(n):
        g.set_transform(f"c{i}", f"c{i + 1}", _rt(rng), stamp_ns=1 if dynamic else None)
    return g


@pytest.mark.parametrize("dynamic", [False, True])
def test_the_cache_stays_within_its_byte_bound(dynamic):
    bound = 2 * 1024 * 1024
    g = _chain(300, dynamic, bound)
    rng = np.random.default_rng(2)
    pairs = [(f"c{a}", f"c{b}") for a, b in rng.integers(0, 301, (3000, 2))]
    for t, s in pairs:
        g.lookup(t, s)
        g.lookup(t, s)  # (static answers are cached from their second lookup on)
        assert g.cache_info()["bytes"] <= bound
    info = g.cache_info()
    assert 0 < info["entries"] < 3000  # it evicted, and kept a useful part
    holders = sum(len(e.holders or ()) for e in g._topo.edges.values())
    held = sum(len(p.edges) for p in g._resolver.cache.values())
    assert holders == held  # an evicted answer is unregistered from its edges too
    for t, s in pairs[-50:]:  # answers after evictions are still right
        m = np.eye(4)
        res = g.lookup(t, s)
        for a, b in zip(res.path, res.path[1:], strict=False):
            m = m @ g.lookup(a, b).matrix  # one edge, or its inverse
        np.testing.assert_allclose(res.matrix, m, atol=1e-9)


def test_a_new_leaf_and_a_new_sample_drop_no_cached_answer():
    rng = np.random.default_rng(3)
    g = FrameGraph()
    for i in range(1, 200):
        g.set_transform(f"f{int(rng.integers(0, i))}", f"f{i}", _rt(rng))
    g.set_transform("f0", "moving", _rt(rng), stamp_ns=1)
    pairs = [(f"f{a}", f"f{b}") for a, b in rng.integers(0, 200, (50, 2)) if a != b]
    cached = {p: (g.lookup(*p), g.lookup(*p))[1] for p in pairs}
    entries = g.cache_info()["entries"]
    for k in range(20):
        g.set_transform(f"f{int(rng.integers(0, 200))}", f"leaf{k}", _rt(rng))
        g.set_transform("f0", "moving", _rt(rng), stamp_ns=k + 2)
    assert g.cache_info()["entries"] >= entries
    for p, before in cached.items():
        assert g.lookup(*p) is before  # the very same cached answer


def test_a_static_write_drops_only_the_answers_through_its_edge():
    g = FrameGraph()
    g.set_transforms([("w", "a", np.eye(4)), ("a", "b", np.eye(4)), ("w", "c", np.eye(4))])
    ab, wc = (g.lookup("w", "b"), g.lookup("w", "b"))[1], (g.lookup("c", "w"),
                                                             g.lookup("c", "w"))[1]
    g.set_transform("a", "b", Transform.from_translation([0, 0, 1]))
    assert g.lookup("c", "w") is wc
    assert g.lookup("w", "b") is not ab and g.lookup("w", "b").matrix[2, 3] == 1.0
