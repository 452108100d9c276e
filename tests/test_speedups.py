"""The optional C evaluator (framegraph/_speedups.c) against the Python loop it mirrors.

``framegraph._evaluate.compose_quat`` runs the C build of its loop when it is there and
the Python loop otherwise; the two must agree bit for bit (the C code does the same float
operations in the same order, built without fused multiply-adds), fall back to Python
in the same cases, and leave the errors to the Python path. Skipped when the package
was built without a C compiler (then only the Python loop exists).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import framegraph._evaluate as graph_module
from framegraph import ExtrapolationError, FrameGraph, Transform

pytest.importorskip("framegraph._speedups", reason="built without a C compiler")


def _value(rng, similarity: bool, near=None):
    if near is not None and rng.random() < 0.3:  # nearly equal rotations: normalized lerp
        R = near[:3, :3] @ Rotation.from_rotvec(rng.normal(size=3) * 1e-5).as_matrix()
    else:
        R = Rotation.random(random_state=rng).as_matrix()
    m = np.eye(4)
    s = float(rng.uniform(0.5, 2.0)) if similarity else 1.0
    m[:3, :3] = s * R
    m[:3, 3] = rng.uniform(-3, 3, 3)
    return m


def _chain(seed: int, hops: int, samples: int, similarity: bool):
    """A chain of dynamic edges (some pointing backwards) with static ones between; an
    edge into a frame that has a parent already is redundant (lookups walk the chain
    with ``path=``)."""
    rng = np.random.default_rng(seed)
    g = FrameGraph(cache_duration=1e6)
    names = [f"n{i}" for i in range(hops + 1)]
    has_parent = set()
    for i in range(hops):
        a, b = names[i], names[i + 1]
        if rng.random() < 0.4:
            a, b = b, a
        role = "redundant" if b in has_parent else "tree"
        has_parent.add(b)
        if rng.random() < 0.25:
            g.set_transform(a, b, _value(rng, similarity and rng.random() < 0.5), role=role)
            continue
        stamp, last = int(rng.integers(0, 10**9)), None
        for _ in range(samples):
            last = _value(rng, similarity and rng.random() < 0.5, last)
            g.set_transform(a, b, last, stamp_ns=stamp, role=role)
            stamp += int(rng.integers(5 * 10**8, 15 * 10**8))
    return g, names, rng


class _Result:
    def __init__(self, m, kind):
        self.matrix, self.kind = m, kind


def _both(g, path, t, monkeypatch):
    """The quaternion loop along ``path`` at ``t`` in C, then in Python (fresh plans: no
    sample decomposed by the other; the lookup first, so its errors come out)."""
    g.lookup(path[0], path[-1], time_ns=t, path=path)
    with_c = graph_module.compose_quat(_plan(g, path), t)
    with monkeypatch.context() as m:
        m.setattr(graph_module, "_compose_quat_c", None)
        with_py = graph_module.compose_quat(_plan(g, path), t)
    assert with_c is not None and with_py is not None
    return _Result(*with_c), _Result(*with_py)


def _plan(g, names):
    return graph_module.build_plan(tuple(names), g._resolver.explicit_hops(names))


@given(seed=st.integers(0, 2**32 - 1), hops=st.integers(2, 12),
       similarity=st.booleans(), data=st.data())
def test_the_c_loop_gives_the_python_loop_bit_for_bit(seed, hops, similarity, data):
    g, names, rng = _chain(seed, hops, 6, similarity)
    with pytest.MonkeyPatch.context() as monkeypatch:
        try:
            common = g.lookup(names[0], names[-1], path=names).time_ns  # latest common time
        except ExtrapolationError:
            return  # no common time (the Python path explains; tested below)
        if common is None:
            return  # every edge static
        lo = max(e.history.first for e in _plan(g, names).dynamic)
        for t in [common, lo, *(int(x) for x in rng.integers(lo, common + 1, 4))]:
            if data.draw(st.booleans()) and t > lo:
                t -= 1
            c, py = _both(g, names, t, monkeypatch)
            assert c.kind is py.kind
            assert np.array_equal(c.matrix, py.matrix), (t, c.matrix - py.matrix)
            c, py = _both(g, names[::-1], t, monkeypatch)  # the other way round
            assert np.array_equal(c.matrix, py.matrix)


def test_the_c_loop_runs_and_falls_back_where_the_python_loop_must(monkeypatch):
    g, names, _ = _chain(3, 10, 50, False)
    plan_key = (names[0], names[-1])
    res = g.lookup(*plan_key, path=names)
    plan = _plan(g, names)
    qsteps = plan.qsteps or graph_module._quat_steps(plan.steps)
    out = np.empty((4, 4))
    first = max(e.history.first for e in plan.dynamic)
    t = (first + res.time_ns) // 2 + 1  # between samples
    c = g.lookup(*plan_key, time_ns=t, path=names)  # the Python loop fills the constants
    kind = graph_module._compose_quat_c(qsteps, t, out, graph_module._SIMILARITY,
                                        graph_module._RIGID)
    assert kind is not None and np.array_equal(out, c.matrix)
    # outside the histories: None, and the lookup raises the Python path's error
    assert graph_module._compose_quat_c(qsteps, first - 1, out, graph_module._SIMILARITY,
                                        graph_module._RIGID) is None
    with pytest.raises(ExtrapolationError, match="extrapolation into the past"):
        g.lookup(*plan_key, time_ns=first - 1, path=names)
    # an interval whose slerp constants were never computed: None, then Python fills them
    e = plan.dynamic[0]
    fresh = Transform(e.history.newest.transform.matrix)
    t = (first + res.time_ns) // 2
    g.set_transform(e.parent, e.child, fresh, stamp_ns=t + 1)
    g.set_transform(e.parent, e.child, fresh, stamp_ns=t - 1)
    qsteps = graph_module._quat_steps(_plan(g, names).steps)
    assert graph_module._compose_quat_c(qsteps, t, out, graph_module._SIMILARITY,
                                        graph_module._RIGID) is None
    c = g.lookup(*plan_key, time_ns=t, path=names)
    assert graph_module._compose_quat_c(qsteps, t, out, graph_module._SIMILARITY,
                                        graph_module._RIGID) is not None
    assert np.array_equal(out, c.matrix)
    with monkeypatch.context() as m:
        m.setattr(graph_module, "_compose_quat_c", None)
        assert np.array_equal(g.lookup(*plan_key, time_ns=t, path=names).matrix, c.matrix)


def test_stamps_are_read_as_exact_nanoseconds():
    """Two samples 1 ns apart near an epoch time of 1.7e9 s: float seconds could not tell
    them apart; the C loop brackets them exactly, as the Python loop does."""
    g = FrameGraph()
    base = 1_700_000_000_123_456_789
    for k in range(3):
        g.set_transform("a", "b", Transform.from_translation([k, 0, 0]), stamp_ns=base + k)
        g.set_transform("b", "c", Transform.from_rotvec([0, 0, 0.1 * k]), stamp_ns=base + k)
    r = g.lookup("a", "c", time_ns=base + 1)
    assert r.time_ns == base + 1 and r.matrix[0, 3] == 1.0


def test_a_wrong_output_buffer_is_refused():
    with pytest.raises(ValueError, match="16 float64"):
        graph_module._compose_quat_c([], 0, np.empty(3), graph_module._SIMILARITY,
                                     graph_module._RIGID)
    with pytest.raises(ValueError, match="contiguous"):
        graph_module._compose_quat_c([], 0, np.empty((4, 8))[:, ::2],
                                     graph_module._SIMILARITY, graph_module._RIGID)
    with pytest.raises(TypeError):
        graph_module._compose_quat_c((), 0, np.empty((4, 4)), graph_module._SIMILARITY,
                                     graph_module._RIGID)
