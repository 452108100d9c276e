"""The optional C evaluator (framegraph/_speedups.c) against the Python loop it mirrors.

``framegraph._plan.evaluate_quat`` runs the C build of its loop when it is there and the
Python loop otherwise; the two must agree bit for bit (the C code does the same float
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

import framegraph._plan as graph_module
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
    """A chain of dynamic edges (some pointing backwards) with static ones between."""
    rng = np.random.default_rng(seed)
    g = FrameGraph(cache_duration=1e6)
    names = [f"n{i}" for i in range(hops + 1)]
    for i in range(hops):
        a, b = names[i], names[i + 1]
        if rng.random() < 0.4:
            a, b = b, a
        if rng.random() < 0.25:
            g.set_transform(a, b, _value(rng, similarity and rng.random() < 0.5))
            continue
        stamp, last = float(rng.uniform(0, 1)), None
        for _ in range(samples):
            last = _value(rng, similarity and rng.random() < 0.5, last)
            g.set_transform(a, b, last, stamp=stamp)
            stamp += float(rng.uniform(0.5, 1.5))
    return g, names, rng


def _both(g, target, source, t, monkeypatch):
    """The lookup with the C loop, then with the Python loop, each on a fresh plan."""
    g._plans.clear()
    with_c = g.lookup(target, source, t)
    g._plans.clear()
    with monkeypatch.context() as m:
        m.setattr(graph_module, "_compose_quat", None)
        with_py = g.lookup(target, source, t)
    return with_c, with_py


@given(seed=st.integers(0, 2**32 - 1), hops=st.integers(2, 12),
       similarity=st.booleans(), data=st.data())
def test_the_c_loop_gives_the_python_loop_bit_for_bit(seed, hops, similarity, data):
    g, names, rng = _chain(seed, hops, 6, similarity)
    with pytest.MonkeyPatch.context() as monkeypatch:
        try:
            common = g.lookup(names[0], names[-1]).time  # the latest common time
        except ExtrapolationError:
            return  # no common time (the Python path explains; tested below)
        if common is None:
            return  # every edge static
        lo = max(e.history.first for e in g._plans[names[0], names[-1]].dynamic)
        for t in [common, lo, *(float(x) for x in rng.uniform(lo, common, 4))]:
            if data.draw(st.booleans()):
                t = float(np.nextafter(t, lo))
            c, py = _both(g, names[0], names[-1], t, monkeypatch)
            assert c.kind is py.kind
            assert np.array_equal(c.matrix, py.matrix), (t, c.matrix - py.matrix)
            c, py = _both(g, names[-1], names[0], t, monkeypatch)  # the other way round
            assert np.array_equal(c.matrix, py.matrix)


def test_the_c_loop_runs_and_falls_back_where_the_python_loop_must(monkeypatch):
    g, names, _ = _chain(3, 10, 50, False)
    plan_key = (names[0], names[-1])
    res = g.lookup(*plan_key)
    plan = g._plans[plan_key]
    qsteps = plan.quat_steps
    out = np.empty((4, 4))
    kind = graph_module._compose_quat(qsteps, res.time, out, graph_module._SIMILARITY,
                                      graph_module._RIGID)
    assert kind is not None and np.array_equal(out, res.matrix)
    first = max(e.history.first for e in plan.dynamic)
    # outside the histories: None, and the lookup raises the Python path's error
    assert graph_module._compose_quat(qsteps, first - 1.0, out, graph_module._SIMILARITY,
                                      graph_module._RIGID) is None
    with pytest.raises(ExtrapolationError, match="extrapolation into the past"):
        g.lookup(*plan_key, first - 1.0)
    # an interval whose slerp constants were never computed: None, then Python fills them
    t = float(np.mean([first, res.time]))
    fresh = Transform(plan.dynamic[0].history.newest.transform.matrix)
    e = plan.dynamic[0]
    g.set_transform(e.parent, e.child, fresh, stamp=float(np.nextafter(t, np.inf)))
    g.set_transform(e.parent, e.child, fresh, stamp=float(np.nextafter(t, -np.inf)))
    qsteps = g._plan(*plan_key).quat_steps or graph_module._quat_steps(g._plan(*plan_key).steps)
    assert graph_module._compose_quat(qsteps, t, out, graph_module._SIMILARITY,
                                      graph_module._RIGID) is None
    c = g.lookup(*plan_key, t)
    assert graph_module._compose_quat(qsteps, t, out, graph_module._SIMILARITY,
                                      graph_module._RIGID) is not None
    assert np.array_equal(out, c.matrix)
    with monkeypatch.context() as m:
        m.setattr(graph_module, "_compose_quat", None)
        g._plans.clear()
        assert np.array_equal(g.lookup(*plan_key, t).matrix, c.matrix)


def test_a_wrong_output_buffer_is_refused():
    with pytest.raises(ValueError, match="16 float64"):
        graph_module._compose_quat([], 0.0, np.empty(3), graph_module._SIMILARITY,
                                   graph_module._RIGID)
    with pytest.raises(ValueError, match="contiguous"):
        graph_module._compose_quat([], 0.0, np.empty((4, 8))[:, ::2],
                                   graph_module._SIMILARITY, graph_module._RIGID)
    with pytest.raises(TypeError):
        graph_module._compose_quat((), 0.0, np.empty((4, 4)), graph_module._SIMILARITY,
                                   graph_module._RIGID)
