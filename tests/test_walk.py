"""The C walk of a static tree path (framegraph/_walk.c) against the Python path it mirrors.

``walk_static(target, source, out, rigid)`` composes a pair's path of static rigid tree
edges in one pass; the Python reference is the resolver's own path (``Resolver.hops``,
then ``build_plan``). They must agree (to rounding: numpy's products sum in another
order), name the same path, and the walk must decline (None, ``out`` untouched) exactly
where the Python path has to answer: a dynamic, non-rigid or drifted edge, two trees, a
frame too deep. Skipped when the package was built without a C compiler.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

import framegraph._resolver as resolver_module
from framegraph import FrameGraph, Transform
from framegraph._evaluate import build_plan
from framegraph.records import _LazyPath
from framegraph.transform import TransformKind

speedups = pytest.importorskip("framegraph._speedups", reason="built without a C compiler")
walk_static = speedups.walk_static
RIGID = TransformKind.RIGID


def _rigid(rng, scale=3.0) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    m[:3, 3] = rng.uniform(-scale, scale, 3)
    return m


def _tree(n: int, seed: int) -> tuple[FrameGraph, list[str], np.random.Generator]:
    rng = np.random.default_rng(seed)
    g = FrameGraph()
    names = [f"f{i}" for i in range(n)]
    for i in range(1, n):
        g.set_transform(names[int(rng.integers(0, i))], names[i], _rigid(rng))
    return g, names, rng


def _walk(g: FrameGraph, target: str, source: str):
    frames = g._topo.frames
    out = np.full((4, 4), np.nan)
    chains = walk_static(frames[target], frames[source], out, RIGID)
    return chains, out


def _reference(g: FrameGraph, target: str, source: str):
    path, hops = g._resolver.hops(target, source)
    return path, build_plan(path, hops).matrix


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10**6), n=st.integers(2, 60), data=st.data())
def test_the_walk_gives_the_python_path_and_its_product(seed, n, data):
    g, names, _ = _tree(n, seed)
    target = data.draw(st.sampled_from(names))
    source = data.draw(st.sampled_from([x for x in names if x != target]))
    chains, out = _walk(g, target, source)
    path, want = _reference(g, target, source)
    assert chains is not None
    assert _LazyPath(*chains).resolve() == path
    assert chains[0][0] == target and chains[1][0] == source and chains[0][-1] == chains[1][-1]
    np.testing.assert_allclose(out, want, rtol=0, atol=1e-12 * max(1.0, len(path)))
    assert not out.flags.writeable  # a Transform's matrix is read-only
    assert np.array_equal(out[3], [0.0, 0.0, 0.0, 1.0])


def test_a_lookup_answers_the_same_with_and_without_the_walk(monkeypatch):
    g, names, rng = _tree(300, 3)
    pairs = [(str(a), str(b)) for a, b in rng.choice(names, (200, 2)) if a != b]
    answered = []

    def counted(*args):
        r = walk_static(*args)
        answered.append(r is not None)
        return r

    monkeypatch.setattr(resolver_module, "_walk_static", counted)
    walked = {p: g.lookup(*p) for p in pairs}
    assert sum(answered) >= len(walked) - 20  # the walk answered (one-edge pairs do not ask)
    monkeypatch.setattr(resolver_module, "_walk_static", None)
    h, _, _ = _tree(300, 3)
    und = nx.Graph([(e.parent, e.child) for e in g.edges()])
    for p, r in walked.items():
        ref = h.lookup(*p)
        assert r.path == ref.path == tuple(nx.shortest_path(und, *p))
        np.testing.assert_allclose(r.matrix, ref.matrix, rtol=0, atol=1e-12)
        assert r.transform.kind is RIGID and r.time_ns is None


def _declines(g, target, source):
    chains, out = _walk(g, target, source)
    assert chains is None and np.isnan(out).all()  # nothing written


def test_the_walk_declines_a_dynamic_or_a_non_rigid_edge_on_the_path():
    rng = np.random.default_rng(1)
    g = FrameGraph()
    g.set_transforms([("w", "a", _rigid(rng)), ("a", "b", _rigid(rng)), ("w", "c", _rigid(rng)),
                      ("c", "d", _rigid(rng))])
    g.set_transform("b", "moving", _rigid(rng), stamp_ns=5)
    scaled = _rigid(rng)
    scaled[:3, :3] *= 2.0
    g.set_transform("c", "zoomed", scaled)
    assert g.edge("c", "zoomed").transform.kind is TransformKind.SIMILARITY
    assert _walk(g, "b", "d")[0] is not None
    _declines(g, "moving", "d")
    _declines(g, "d", "moving")
    _declines(g, "zoomed", "a")
    _declines(g, "a", "zoomed")
    # and the lookups the Python path then answers are right
    for t, s in [("moving", "d"), ("zoomed", "a"), ("a", "zoomed")]:
        path, want = _reference(g, t, s)
        if want is None:  # (dynamic: evaluated at the latest time)
            continue
        np.testing.assert_allclose(g.lookup(t, s).matrix, want, atol=1e-12)


def test_a_drifted_rotation_is_walked_forward_only():
    """An edge whose rotation is off orthonormal (within the rigid tolerance) is inverted
    by Transform.inverse, which renormalises it first: the walk leaves that to Python,
    but composes it when the path walks it in its own direction."""
    rng = np.random.default_rng(2)
    off = _rigid(rng)
    off[0, 1] += 4e-7
    g = FrameGraph()
    g.set_transforms([("w", "a", off), ("a", "b", _rigid(rng)), ("w", "c", _rigid(rng))])
    assert g.edge("w", "a").transform.kind is RIGID
    _declines(g, "b", "c")  # b -> a -> w: the drifted edge walked against its direction
    chains, out = _walk(g, "c", "b")  # c -> w -> a -> b: in its direction
    assert chains is not None
    np.testing.assert_allclose(out, _reference(g, "c", "b")[1], atol=1e-12)


def _drifted(rng, residual: float) -> np.ndarray:
    """A rigid matrix whose rotation is off orthonormal by about ``residual``."""
    m = _rigid(rng)
    m[:3, :3] *= 1.0 + residual / (2.0 * np.sqrt(3.0))  # |R^T R - I|_F ~ residual
    return m


def test_the_walk_follows_transform_inverse_on_the_drift_limit():
    """Walked against its direction, an edge is inverted in closed form exactly when
    Transform.inverse would (its drift within RIGID_DRIFT_LIMIT, 1e-13): just under the
    limit the walk answers, past it Python does (it renormalises first); walked in its
    direction, a drifted edge is used as it is."""
    from framegraph.transform import RIGID_DRIFT_LIMIT

    rng = np.random.default_rng(9)
    for residual, walked in [(0.8 * RIGID_DRIFT_LIMIT, True), (3 * RIGID_DRIFT_LIMIT, False)]:
        g = FrameGraph()
        g.set_transforms([("w", "a", _drifted(rng, residual)), ("w", "c", _rigid(rng))])
        T = g.edge("w", "a").transform
        assert T.kind is RIGID
        assert (T._rigid_drift() <= RIGID_DRIFT_LIMIT) is walked
        T._drift = None  # measured again by the walk itself
        chains, out = _walk(g, "a", "c")  # a -> w: the edge against its direction
        assert (chains is not None) is walked
        np.testing.assert_allclose(g.lookup("a", "c").matrix, _reference(g, "a", "c")[1],
                                   atol=1e-12)
        assert _walk(g, "c", "a")[0] is not None  # c -> w -> a: in its direction
        T._drift = 1.0  # a carried bound past the limit: the inverse would renormalise
        _declines(g, "a", "c")
        assert _walk(g, "c", "a")[0] is not None  # (not inverted: used as it is)


def test_the_walk_declines_two_trees_and_a_frame_too_deep():
    rng = np.random.default_rng(3)
    g = FrameGraph()
    g.set_transforms([("w", "a", _rigid(rng)), ("v", "b", _rigid(rng))])
    _declines(g, "a", "b")
    chain = [f"c{i}" for i in range(70)]
    g.set_transforms([(p, c, _rigid(rng, 0.1)) for p, c in zip(chain, chain[1:], strict=False)])
    assert _walk(g, "c64", "c3")[0] is not None  # 64 edges below its root: within the bound
    _declines(g, "c65", "c3")  # 65: past it
    _declines(g, "c3", "c65")
    np.testing.assert_allclose(g.lookup("c69", "c67").matrix,
                               _reference(g, "c69", "c67")[1], atol=1e-12)  # (anchors)


def test_the_walk_declines_objects_it_does_not_know():
    g, names, _ = _tree(5, 4)

    class Other:
        parent = None

    out = np.full((4, 4), np.nan)
    assert walk_static(Other(), g._topo.frames["f1"], out, RIGID) is None
    assert np.isnan(out).all()


def test_a_wrong_output_array_is_refused():
    g, _, _ = _tree(5, 5)
    frames = g._topo.frames
    with pytest.raises(ValueError, match="16 float64"):
        walk_static(frames["f1"], frames["f4"], np.empty((3, 4)), RIGID)
    with pytest.raises(ValueError, match="16 float64"):  # 16 int64s: not doubles
        walk_static(frames["f1"], frames["f4"], np.empty((4, 4), dtype=np.int64), RIGID)
    with pytest.raises(TypeError):
        walk_static(frames["f1"], frames["f4"], np.empty((4, 4)))


def test_a_walked_answer_is_cached_from_its_second_lookup_and_dropped_with_its_edge():
    g, names, rng = _tree(50, 6)
    first = g.lookup("f40", "f45")
    second = g.lookup("f40", "f45")
    assert g.lookup("f40", "f45") is second and second.path == first.path
    p = g.frame("f45").parent
    g.set_transform(p, "f45", Transform.from_translation([1.0, 2.0, 3.0]))
    again = g.lookup("f40", "f45")
    assert again is not second
    np.testing.assert_allclose(again.matrix, _reference(g, "f40", "f45")[1], atol=1e-12)


def test_the_walk_makes_the_first_answer_as_the_resolver_does():
    import pickle

    from framegraph.records import LookupResult

    g, names, rng = _tree(40, 7)
    frames = g._topo.frames
    for a, b in rng.choice(names, (20, 2)):
        if a == b:
            continue
        a, b = str(a), str(b)
        m = np.empty((4, 4))
        r = walk_static(frames[a], frames[b], m, RIGID, LookupResult)
        path, want = _reference(g, a, b)
        assert type(r) is LookupResult and r.target == a and r.source == b
        assert r.path == path and r.time_ns is None and r.time is None
        assert r.transform.kind is RIGID and r.transform.matrix is m
        np.testing.assert_allclose(r.matrix, want, rtol=0, atol=1e-12)
        assert r.transform.isclose(Transform(want))  # a Transform like any other
        assert (r.transform @ r.transform.inverse()).isclose(Transform.identity())
        back = pickle.loads(pickle.dumps(r))
        assert back.path == path and np.array_equal(back.matrix, r.matrix)
    with pytest.raises(TypeError):  # like any LookupResult (it holds a list)
        hash(r)
    untouched = np.full((4, 4), np.nan)
    with pytest.raises(TypeError, match="tuple subclass"):
        walk_static(frames["f1"], frames["f3"], untouched, RIGID, dict)
    assert np.isnan(untouched).all() and untouched.flags.writeable  # checked first
