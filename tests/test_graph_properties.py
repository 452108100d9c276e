"""FrameGraph properties: lookups against explicit products along networkx paths, and
loop consistency residuals.

The hypothesis profile of ``tests/conftest.py`` applies (derandomised, no deadline).
Expected paths come from networkx (fewest edges; among equals the lexicographically
smallest frame sequence from the target) and expected values from multiplying the edge
matrices along them here, inverting an edge walked backwards with ``numpy.linalg.inv``.
"""

from __future__ import annotations

import networkx as nx
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation
from strategies import rigid_transforms, similarity_transforms, spatial_transforms

from framegraph import (
    CycleError,
    FrameGraph,
    FrameNotFoundError,
    NoPathError,
    ParentConflictError,
)


def random_rigid(rng, scale=1.0) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    m[:3, 3] = rng.uniform(-scale, scale, 3)
    return m


def expected_path(edges, target, source):
    und = nx.Graph()
    und.add_nodes_from({f for e in edges for f in e})
    und.add_edges_from(edges)
    return tuple(min(nx.all_shortest_paths(und, target, source)))


def product_along(edges, path) -> np.ndarray:
    """``T_path[0]_path[-1]`` from the edge matrices ``edges[(parent, child)]``."""
    m = np.eye(4)
    for a, b in zip(path, path[1:], strict=False):
        m = m @ (edges[a, b] if (a, b) in edges else np.linalg.inv(edges[b, a]))
    return m


def build(edges) -> FrameGraph:
    g = FrameGraph()
    g.set_transforms([(p, c, m) for (p, c), m in edges.items()])
    return g


def close(a, b, atol):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=atol, rtol=0)


# --------------------------------------------------------------------------- big random trees
def random_tree(n, seed, flip=0.3):
    """A random tree of ``n`` frames; about ``flip`` of the frames are the tree parent of
    the frame they hang from (the edge points up the generating tree), as long as that
    keeps one tree parent per frame."""
    rng = np.random.default_rng(seed)
    edges, has_parent = {}, set()
    for i in range(1, n):
        p = int(rng.integers(0, i))
        a, b = f"f{p:03d}", f"f{i:03d}"
        if rng.random() < flip and a not in has_parent:
            a, b = b, a
        has_parent.add(b)
        edges[a, b] = random_rigid(rng)
    return edges, rng


@pytest.mark.parametrize("flip", [0.0, 0.3])
def test_every_lookup_in_a_500_frame_tree_is_the_product_along_its_path(flip):
    edges, rng = random_tree(500, seed=11 + int(flip * 10), flip=flip)
    g = build(edges)
    assert len(g) == 500 and g.edge_count == 499
    und = nx.Graph(list(edges))
    names = sorted(und)
    for _ in range(300):
        target, source = rng.choice(names, 2)
        path = tuple(nx.shortest_path(und, target, source))   # unique in a tree
        res = g.lookup(target, source)
        assert res.path == path
        close(res.matrix, product_along(edges, path), atol=1e-9)
    # one lookup from the root to every frame
    for f in names[::7]:
        close(g.lookup(names[0], f).matrix,
              product_along(edges, nx.shortest_path(und, names[0], f)), atol=1e-9)


def test_many_redundant_edges_never_change_a_tree_path():
    edges, rng = random_tree(300, seed=5)
    names = sorted({f for e in edges for f in e})
    g = build(edges)
    tree = nx.Graph(list(edges))
    extra = {}
    while len(extra) < 60:  # second measurements: loops and shortcuts, none walked
        a, b = rng.choice(names, 2)
        if a != b and (a, b) not in edges and (b, a) not in edges and (a, b) not in extra:
            extra[a, b] = random_rigid(rng)
    g.set_transforms([{"parent": a, "child": b, "transform": m, "role": "redundant"}
                      for (a, b), m in extra.items()])
    for _ in range(200):
        target, source = rng.choice(names, 2)
        path = tuple(nx.shortest_path(tree, target, source))
        res = g.lookup(target, source)
        assert res.path == path
        close(res.matrix, product_along(edges, path), atol=1e-9)
    assert len(g.check_consistency()) == len(extra)


def test_paths_stay_right_through_edits():
    """Adding, removing and re-parenting keep the forest and every tree path right; a
    write that would give a frame two parents or close a cycle is refused."""
    edges, rng = random_tree(60, seed=9)
    names = sorted({f for e in edges for f in e})
    g = build(edges)
    alive = set(names)
    for step in range(120):
        op = rng.integers(0, 4)
        a, b = (str(x) for x in rng.choice(sorted(alive), 2))
        if a == b:
            continue
        if op == 0 and (a, b) not in edges and (b, a) not in edges:
            try:
                g.set_transform(a, b, m := random_rigid(rng))
            except (ParentConflictError, CycleError):
                assert any(k[1] == b for k in edges) or nx.has_path(nx.Graph(list(edges)), a, b)
            else:
                edges[a, b] = m
        elif op == 1 and edges:
            key = list(edges)[int(rng.integers(0, len(edges)))]
            del edges[key]
            g.remove_transform(*key)
        elif op == 2 and step % 10 == 0 and len(alive) > 10:
            alive.discard(a)
            for key in [k for k in edges if a in k]:
                del edges[key]
            g.remove_frame(a)
        elif op == 3 and (b, a) not in edges:
            m = random_rigid(rng)
            try:
                g.set_transform(a, b, m, reparent=True)
            except CycleError:
                continue
            for key in [k for k in edges if k[1] == b]:
                del edges[key]
            edges[a, b] = m
        assert {(e.parent, e.child) for e in g.edges()} == set(edges)
        und = nx.Graph()
        und.add_nodes_from(alive)
        und.add_edges_from(edges)
        assert nx.is_forest(und)
        for _ in range(5):
            t, s = (str(x) for x in rng.choice(sorted(alive), 2))
            if nx.has_path(und, t, s):
                path = tuple(nx.shortest_path(und, t, s))
                res = g.lookup(t, s)
                assert res.path == path, (step, t, s)
                close(res.matrix, product_along(edges, path), atol=1e-9)
            else:
                with pytest.raises(NoPathError):
                    g.lookup(t, s)
    for gone in set(names) - alive:
        with pytest.raises(FrameNotFoundError):
            g.lookup(gone, sorted(alive)[0])


# --------------------------------------------------------------------------- loops
def rigid(rotvec=(0.0, 0.0, 0.0), t=(0.0, 0.0, 0.0), degrees=False) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rotvec, degrees=degrees).as_matrix()
    m[:3, 3] = t
    return m


# --------------------------------------------------------------------------- consistency
def _loop_graph(perturb=None):
    perturb = np.eye(4) if perturb is None else perturb
    rng = np.random.default_rng(3)
    A, B = random_rigid(rng, 2.0), random_rigid(rng, 2.0)
    g = FrameGraph()
    g.set_transform("robot", "arm", A)
    g.set_transform("arm", "cam", B)
    g.set_transform("robot", "cam", A @ B @ perturb, role="redundant")  # the calibration
    return g


def test_a_consistent_loop_has_zero_residual():
    reports = _loop_graph().check_consistency()
    assert len(reports) == 1
    r = reports[0]
    assert set(r.frames) == {"robot", "arm", "cam"} and len(r.frames) == 3
    assert r.error is None and r.time is None
    assert r.translation_error < 1e-9 and r.rotation_error_deg < 1e-9


@pytest.mark.parametrize("d, axis, angle", [
    ([0.01, -0.02, 0.005], [0, 0, 1], 0.0),
    ([0.0, 0.0, 0.0], [1, 2, 3], 2.5),
    ([0.3, 0.1, 0.0], [0, 1, 0], 40.0),
])
def test_a_perturbed_loop_shows_the_perturbation(d, axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    delta = rigid(axis * angle, d, degrees=True)
    r = _loop_graph(delta).check_consistency()[0]
    assert r.rotation_error_deg == pytest.approx(angle, abs=1e-7)
    if angle == 0.0:
        # a pure translation anywhere on a rigid loop is conjugated by a rotation: |d| kept
        assert r.translation_error == pytest.approx(np.linalg.norm(d), abs=1e-9)
    assert r.matrix_error > 0 if (angle or any(d)) else r.matrix_error < 1e-9


def test_two_independent_loops_give_two_reports():
    g = _loop_graph()
    g.set_transform("world", "table", rigid(t=[1, 0, 0]))
    g.set_transform("table", "marker", rigid([0, 0, 0.3], [0, 1, 0]))
    g.set_transform("world", "marker", rigid(t=[1, 0, 0]) @ rigid([0, 0, 0.3], [0, 1, 0])
                    @ rigid(t=[0.5, 0, 0]), role="redundant")
    reports = g.check_consistency()
    assert len(reports) == 2
    by_frames = {frozenset(r.frames): r for r in reports}
    assert set(by_frames) == {frozenset({"robot", "arm", "cam"}),
                              frozenset({"world", "table", "marker"})}
    assert by_frames[frozenset({"robot", "arm", "cam"})].translation_error < 1e-9
    assert by_frames[frozenset({"world", "table", "marker"})].translation_error == \
        pytest.approx(0.5, abs=1e-9)


def test_two_way_calibrations_are_a_loop_of_two():
    g = FrameGraph()
    A = rigid([0.1, 0.2, 0.3], [1, 2, 3])
    d = np.array([0.0, 0.003, -0.004])
    g.set_transform("robot", "cam", A)
    g.set_transform("cam", "robot", np.linalg.inv(A @ rigid(t=d)), role="redundant")
    reports = g.check_consistency()
    assert [r.frames for r in reports] == [("robot", "cam")]
    assert reports[0].edge == ("cam", "robot") and reports[0].tree_path == ("cam", "robot")
    assert reports[0].translation_error == pytest.approx(0.005, abs=1e-12)
    assert reports[0].rotation_error_deg < 1e-9


# --------------------------------------------------------------------------- hypothesis
@st.composite
def chains(draw, transforms, min_size=1, max_size=5):
    """Frames c0..cn in a line, their root anywhere on it: the edges before it point
    back along the line, the others forward (one tree parent per frame)."""
    ts = draw(st.lists(transforms, min_size=min_size, max_size=max_size))
    root = draw(st.integers(0, len(ts)))
    edges = {}
    for i, T in enumerate(ts):
        key = (f"c{i + 1}", f"c{i}") if i < root else (f"c{i}", f"c{i + 1}")
        edges[key] = np.array(T.matrix)
    return edges, len(ts)


@st.composite
def trees(draw, transforms, max_frames=10):
    n = draw(st.integers(2, max_frames))
    edges = {}
    has_parent = set()
    for i in range(1, n):
        p = draw(st.integers(0, i - 1))
        flip = draw(st.booleans()) and f"t{p}" not in has_parent
        key = (f"t{i}", f"t{p}") if flip else (f"t{p}", f"t{i}")
        has_parent.add(key[1])
        edges[key] = np.array(draw(transforms).matrix)
    return edges, n


def _scale_of(edges) -> float:
    return max(1.0, *(np.abs(m).max() for m in edges.values()))


@given(chains(spatial_transforms(), max_size=4))
def test_a_lookup_times_its_inverse_lookup_is_identity(data):
    edges, n = data
    g = build(edges)
    a, e = "c0", f"c{n}"
    fwd, back = g.lookup(a, e).matrix, g.lookup(e, a).matrix
    close(fwd @ back, np.eye(4), atol=1e-6 * _scale_of(edges) ** 2)
    close(back @ fwd, np.eye(4), atol=1e-6 * _scale_of(edges) ** 2)
    close(fwd, product_along(edges, tuple(f"c{i}" for i in range(n + 1))),
          atol=1e-6 * _scale_of(edges) ** n)


@given(trees(st.one_of(rigid_transforms(), similarity_transforms())), st.data())
def test_lookups_compose_through_any_connected_frame(tree, data):
    edges, n = tree
    g = build(edges)
    a, b, c = (data.draw(st.integers(0, n - 1)) for _ in range(3))
    A, B, C = f"t{a}", f"t{b}", f"t{c}"
    lhs = g.lookup(A, C).matrix
    rhs = g.lookup(A, B).matrix @ g.lookup(B, C).matrix
    scale = _scale_of(edges) ** 3
    close(lhs, rhs, atol=1e-7 * scale)


@given(trees(rigid_transforms()), st.data())
def test_a_lookup_is_the_product_along_its_path(tree, data):
    edges, n = tree
    g = build(edges)
    # a few redundant edges between existing frames make loops a lookup never walks
    extra = data.draw(st.lists(st.tuples(st.integers(0, n - 1), st.integers(0, n - 1),
                                         rigid_transforms()), max_size=3))
    for i, j, T in extra:
        key = (f"t{i}", f"t{j}")
        if i != j and key not in edges and key[::-1] not in edges:
            g.set_transform(*key, T, role="redundant")
    target = f"t{data.draw(st.integers(0, n - 1))}"
    source = f"t{data.draw(st.integers(0, n - 1))}"
    path = expected_path(edges, target, source) if target != source else (target,)
    res = g.lookup(target, source)
    assert res.path == path
    close(res.matrix, product_along(edges, path), atol=1e-8 * _scale_of(edges) ** 2)


@given(chains(st.one_of(rigid_transforms(), similarity_transforms()), min_size=2,
              max_size=6), st.booleans(), st.booleans())
def test_a_loop_built_consistent_has_zero_residual(data, closing_flip, dynamic):
    edges, n = data
    # close the loop c0 .. cn -> c0 with the exact product, so it is consistent
    path = tuple(f"c{i}" for i in range(n + 1))
    T_0n = product_along(edges, path)
    key = (f"c{n}", "c0") if closing_flip else ("c0", f"c{n}")
    closing = np.linalg.inv(T_0n) if closing_flip else T_0n
    # snap the closing edge's linear block to s R exactly, so it keeps its kind
    U, S, Vt = np.linalg.svd(closing[:3, :3])
    closing[:3, :3] = np.cbrt(np.prod(S)) * (U @ Vt)
    g = build(edges)
    if dynamic:
        g.set_transform(*key, closing, 5.0, role="redundant")
        g.set_transform(*key, closing, 6.0)
    else:
        g.set_transform(*key, closing, role="redundant")
    reports = g.check_consistency()
    assert len(reports) == 1
    r = reports[0]
    assert set(r.frames) == set(path) and len(r.frames) == n + 1
    assert r.error is None
    assert r.time == (6.0 if dynamic else None)
    tol = 1e-9 * max(1.0, np.abs(T_0n[:3, 3]).max())
    assert r.translation_error < tol
    assert r.rotation_error_deg < 1e-9


# --------------------------------------------------------------------------- anchors
def test_lookups_follow_republished_static_values():
    """New pairs in a tree of static rigid edges are composed from cached transforms to
    a common anchor; every way a static value changes must reach them."""
    edges, rng = random_tree(80, seed=21, flip=0.0)
    names = sorted({f for e in edges for f in e})
    g = build(edges)
    stamp = 1.0
    for step in range(150):
        how = step % 5
        if how != 3:  # 3 turns the edge made dynamic by 2 back into a static one
            key = list(edges)[int(rng.integers(0, len(edges)))]
        value = random_rigid(rng)
        if how == 0:
            g.set_transform(*key, value)  # the fast path for an existing edge
        elif how == 1:
            g.set_transforms([(*key, value)])  # the general path
        elif how == 2:
            g.set_transform(*key, value, stamp=stamp, replace=True)  # static -> dynamic ...
            stamp += 1.0
        elif how == 3:
            g.set_transform(*key, value, replace=True)  # ... and back
        else:
            g.set_transform(*key, value, reparent=True)
        edges[key] = value  # a dynamic edge's one sample is its value at the latest time
        for _ in range(4):
            t, s = (str(x) for x in rng.choice(names, 2))
            res = g.lookup(t, s)
            path = tuple(nx.shortest_path(nx.Graph(list(edges)), t, s))
            assert res.path == path
            close(res.matrix, product_along(edges, path), atol=1e-9)


@pytest.mark.parametrize("offset", [1e6, 1e8])
def test_frames_far_from_their_anchor_keep_full_precision(offset):
    """A map frame far away (GPS, UTM) must not cost precision between frames near each
    other: composing through it would lose about eps * offset."""
    rng = np.random.default_rng(4)
    edges = {("earth", "map"): random_rigid(rng)}
    edges["earth", "map"][:3, 3] = [offset, -offset / 3, offset / 7]
    edges["map", "base"] = random_rigid(rng)
    for i in range(6):
        edges["base", f"arm{i}"] = random_rigid(rng, 0.5)
        edges[f"arm{i}", f"tool{i}"] = random_rigid(rng, 0.2)
    g = build(edges)
    und = nx.Graph(list(edges))
    for i in range(6):
        for j in range(6):
            if i != j:
                path = tuple(nx.shortest_path(und, f"tool{i}", f"tool{j}"))
                res = g.lookup(f"tool{i}", f"tool{j}")
                assert res.path == path
                close(res.matrix, product_along(edges, path), atol=1e-13)


def test_a_lookup_result_is_immutable_and_pickles():
    import pickle

    g = build({("a", "b"): np.eye(4), ("b", "c"): np.eye(4)})
    r = g.lookup("a", "c")
    with pytest.raises(AttributeError):
        r.time = 1.0
    with pytest.raises(AttributeError):
        r.path = ("x",)
    again = g.lookup("a", "c")  # a pair is cached from its second lookup on...
    assert again == r and g.lookup("a", "c") is again  # ...and its answer shared safely
    back = pickle.loads(pickle.dumps(r))
    assert back.path == r.path and back.transform == r.transform and back.time is None


def test_one_off_pairs_do_not_fill_the_plan_cache():
    edges, rng = random_tree(300, seed=8, flip=0.0)
    g = build(edges)
    names = sorted({f for e in edges for f in e})
    pairs = {(str(a), str(b)) for a, b in rng.choice(names, (400, 2)) if a != b}
    for t, s in pairs:
        g.lookup(t, s)
    assert len(g._resolver.cache) < 50  # edges' own plans at most; no one-off pair stays
    for t, s in pairs:
        g.lookup(t, s)
    assert len(g._resolver.cache) >= len(pairs)  # looked up again: now they are kept


def test_an_imprecise_rigid_edge_does_not_spread_to_the_pairs_below_it():
    """A rigid edge may be off orthonormal by up to 1e-6 (7-digit calibration data).
    Pairs below it whose own path does not hold it must not see that error."""
    rng = np.random.default_rng(12)
    off = random_rigid(rng)
    off[0, 1] += 4e-7  # not orthonormal, but still rigid within the 1e-6 tolerance
    edges = {("map", "A"): off, ("A", "C"): random_rigid(rng), ("A", "D"): random_rigid(rng),
             ("D", "E"): random_rigid(rng)}
    g = build(edges)
    assert g.edge("map", "A").transform.kind.value == "rigid"
    und = nx.Graph(list(edges))
    for t, s in [("C", "D"), ("C", "E"), ("E", "C"), ("A", "E"), ("map", "E"), ("E", "map")]:
        path = tuple(nx.shortest_path(und, t, s))
        for _ in range(2):  # computed, then cached
            res = g.lookup(t, s)
            assert res.path == path
            close(res.matrix, product_along(edges, path), atol=1e-12 if "map" not in path
                  else 1e-6)


def test_a_lookup_of_one_edge_is_its_matrix_exactly():
    edges, rng = random_tree(40, seed=13, flip=0.0)
    g = build(edges)
    g.lookup("f000", "f020")  # anchors filled
    for (p, c), m in list(edges.items())[::3]:
        assert np.array_equal(g.lookup(p, c).matrix, m)


def test_an_overflowing_anchor_does_not_poison_the_pairs_below_it():
    c = s = np.sqrt(0.5)
    A = np.eye(4)
    A[0, 3] = -1e308
    B = np.eye(4)
    B[:2, :2] = [[c, -s], [s, c]]
    B[0, 3] = -1e308  # W_B overflows ...
    C = np.eye(4)
    C[:2, 3] = [1.5e308, -1.5e308]  # ... and W_C is inf - inf
    D = np.eye(4)
    D[:2, 3] = [1.5e308, -1.5e308 + 1e293]
    edges = {("root", "A"): A, ("A", "B"): B, ("B", "C"): C, ("B", "D"): D}
    g = build(edges)
    with np.errstate(all="ignore"):
        res = g.lookup("C", "D")
        want = product_along(edges, ("C", "B", "D"))
    assert np.isfinite(res.matrix).all()
    np.testing.assert_array_equal(res.matrix, want)


def test_a_static_write_keeps_the_cached_answers_that_do_not_hold_it():
    edges, rng = random_tree(300, seed=14, flip=0.0)
    g = build(edges)
    und = nx.Graph(list(edges))
    names = sorted(und)
    pairs = [(str(a), str(b)) for a, b in rng.choice(names, (60, 2)) if a != b]
    first = {p: (g.lookup(*p), g.lookup(*p))[1] for p in pairs}  # cached from the 2nd on
    key = list(edges)[int(rng.integers(0, len(edges)))]
    edges[key] = random_rigid(rng)
    g.set_transform(*key, edges[key])  # one static edge, republished
    kept = 0
    for p, before in first.items():
        path = tuple(nx.shortest_path(und, *p))
        res = g.lookup(*p)
        close(res.matrix, product_along(edges, path), atol=1e-9)
        held = any({a, b} == set(key) for a, b in zip(path, path[1:], strict=False))
        if not held:
            assert res is before  # untouched: still the cached answer
            kept += 1
        else:
            assert res is not before
    assert kept > 0
