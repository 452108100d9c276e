"""Review findings on FrameGraph: per-item reparent in batches, cheap error paths, a
validating ``from_dict``, a consistent ``lookup_at`` and the fields ``backproject`` names.

Expected values are computed here with numpy from the edge matrices the tests put in.
"""

from __future__ import annotations

import difflib
import json
import threading

import networkx as nx
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from framegraph import (
    FrameGraph,
    FrameKind,
    FrameNotFoundError,
    InvalidFrameNameError,
    InvalidInputError,
    InvalidTransformError,
    NoPathError,
    NotInvertibleError,
    Transform,
)


def rigid(rotvec=(0.0, 0.0, 0.0), t=(0.0, 0.0, 0.0)) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    m[:3, 3] = t
    return m


def K_matrix(fx=500.0, fy=520.0, cx=320.0, cy=240.0) -> np.ndarray:
    P = np.zeros((3, 4))
    P[:, :3] = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    return P


def close(a, b, atol=1e-9):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=atol, rtol=0)


def item(parent, child, t, **extra):
    return {"parent": parent, "child": child, "transform": rigid(t=t), **extra}


# --------------------------------------------------------------------------- 1. reparent
@pytest.fixture
def two_parents():
    g = FrameGraph()
    g.set_transform("A", "q", rigid(t=[1, 0, 0]))
    g.set_transform("B", "q", rigid(t=[2, 0, 0]))
    g.set_transform("x", "y", rigid(t=[3, 0, 0]))
    g.set_transform("z", "y", rigid(t=[4, 0, 0]))
    return g


def test_a_batch_item_may_carry_its_own_reparent_flag(two_parents):
    g = two_parents
    g.set_transforms([item("A", "q", [5, 0, 0], reparent=False),
                      item("x", "y", [6, 0, 0], reparent=True)])
    assert g.frame("q").parents == ("A", "B")  # B -> q survives
    assert g.frame("y").parents == ("x",)
    close(g.lookup("A", "q").matrix, rigid(t=[5, 0, 0]))
    close(g.lookup("B", "q").matrix, rigid(t=[2, 0, 0]))
    assert g.edge_count == 3


def test_an_item_flag_overrides_the_keyword_and_tuples_follow_the_keyword(two_parents):
    g = two_parents
    # keyword True: the dict item opts out, the tuple item reparents
    g.set_transforms([item("A", "q", [5, 0, 0], reparent=False),
                      ("x", "y", rigid(t=[6, 0, 0]))], reparent=True)
    assert g.frame("q").parents == ("A", "B")
    assert g.frame("y").parents == ("x",)
    # keyword False: the dict item opts in, an item without the key follows the keyword
    g.set_transforms([item("C", "q", [7, 0, 0], reparent=True),
                      item("w", "y", [8, 0, 0])])
    assert g.frame("q").parents == ("C",)
    assert g.frame("y").parents == ("w", "x")
    # None means "as the keyword"
    g.set_transforms([item("D", "q", [9, 0, 0], reparent=None)], reparent=True)
    assert g.frame("q").parents == ("D",)


@pytest.mark.parametrize("flags", [(False, True, False), (True, False, True),
                                   (True, True, False), (False, False, True)])
def test_per_item_flags_match_the_same_writes_one_by_one(flags):
    writes = [("a", "c"), ("b", "c"), ("d", "c")]
    mats = {p: rigid(t=[i + 1.0, 0, 0]) for i, p in enumerate("abdx")}
    g, seq = FrameGraph(), FrameGraph()
    for h in (g, seq):
        h.set_transform("x", "c", mats["x"])
    g.set_transforms([{"parent": p, "child": c, "transform": mats[p], "reparent": f}
                      for (p, c), f in zip(writes, flags, strict=True)])
    for (p, c), f in zip(writes, flags, strict=True):
        seq.set_transform(p, c, mats[p], reparent=f)
    assert g.frame("c").parents == seq.frame("c").parents
    assert g.edge_count == seq.edge_count
    for p in g.frame("c").parents:
        close(g.lookup(p, "c").matrix, mats[p])


def test_a_bad_reparent_flag_is_refused_and_nothing_is_written(two_parents):
    g = two_parents
    version = g.version
    with pytest.raises(InvalidInputError) as ei:
        g.set_transforms([item("x", "y", [6, 0, 0], reparent=True),
                          item("A", "q", [5, 0, 0], reparent="yes")])
    assert ei.value.details["field"] == "transforms[1].reparent"
    assert g.version == version and g.frame("y").parents == ("x", "z")


@pytest.mark.parametrize("stamp", [None, 3.0])
def test_set_transform_reparent_on_an_existing_edge_drops_the_other_parents(stamp):
    g = FrameGraph()
    g.set_transform("A", "q", rigid(t=[1, 0, 0]), None if stamp is None else 1.0)
    g.set_transform("B", "q", rigid(t=[2, 0, 0]))
    g.set_transform("img", "q", K_matrix())
    assert g.set_transform("A", "q", rigid(t=[5, 0, 0]), stamp, reparent=True) is False
    assert g.frame("q").parents == ("A", "img")  # the projection into its image stays
    close(g.lookup("A", "q").matrix, rigid(t=[5, 0, 0]))
    # and again, now that A is the only spatial parent (the update may take a fast path)
    g.set_transform("A", "q", rigid(t=[6, 0, 0]), None if stamp is None else 4.0,
                    reparent=True)
    assert g.frame("q").parents == ("A", "img")
    close(g.lookup("A", "q").matrix, rigid(t=[6, 0, 0]))


# --------------------------------------------------------------------------- 2a. suggestions
def _record_difflib(monkeypatch):
    seen = []
    real = difflib.get_close_matches

    def spy(word, possibilities, *args, **kwargs):
        possibilities = list(possibilities)
        seen.append(len(possibilities))
        return real(word, possibilities, *args, **kwargs)

    monkeypatch.setattr(difflib, "get_close_matches", spy)
    return seen


@pytest.fixture(scope="module")
def big_graph():
    g = FrameGraph()
    T = Transform.from_translation([0.1, 0, 0])
    names = [f"link_{i:05d}" for i in range(6000)]
    items = [("world", n, T) for n in names[:100]]
    items += [(names[i // 60], n, T) for i, n in enumerate(names[100:], start=100)]
    items += [("world", "robot7/camera_left", T), ("robot7/camera_left", "gripper", T)]
    g.set_transforms(items)
    return g


@pytest.mark.parametrize("typo, expected", [
    ("robot7/camera_lef", "robot7/camera_left"),
    ("robot7/camra_left", "robot7/camera_left"),
    ("Robot7/camera_left", "robot7/camera_left"),
    ("gripperr", "gripper"),
    ("link_0123x", "link_01234"),
    ("xink_04321", "link_04321"),
])
def test_suggestions_in_a_large_graph_look_at_few_names(big_graph, monkeypatch, typo, expected):
    seen = _record_difflib(monkeypatch)
    with pytest.raises(FrameNotFoundError) as ei:
        big_graph.lookup("world", typo)
    assert len(big_graph) > 6000
    assert seen and max(seen) <= 500, seen  # never every one of the 6000 names
    suggestions = ei.value.details["suggestions"]
    assert 1 <= len(suggestions) <= 3
    assert expected in suggestions or any(s.startswith(expected[:-1]) for s in suggestions), \
        suggestions
    assert ei.value.details["field"] == "source"


def test_suggestions_in_a_small_graph_still_consider_every_name():
    g = FrameGraph()
    for p, c in (("world", "base_link"), ("base_link", "camera_left"), ("world", "table")):
        g.set_transform(p, c, rigid(t=[1, 0, 0]))
    with pytest.raises(FrameNotFoundError) as ei:
        g.lookup("world", "camera_lefft")
    assert ei.value.details["suggestions"] == ["camera_left"]
    with pytest.raises(FrameNotFoundError) as ei:
        g.frame("tabel")
    assert ei.value.details["suggestions"] == ["table"]
    with pytest.raises(FrameNotFoundError) as ei:
        g.frame("zzzzzz")
    assert ei.value.details["suggestions"] == [] and "did you mean" not in str(ei.value)


# --------------------------------------------------------------------------- 2b. no path
def _no_whole_component(monkeypatch):
    def boom(*args, **kwargs):
        raise AssertionError("the whole connected component was walked")

    monkeypatch.setattr(nx, "node_connected_component", boom)
    monkeypatch.setattr(nx, "connected_components", boom)


def test_no_path_roots_come_from_the_ancestors_only(monkeypatch):
    _no_whole_component(monkeypatch)
    g = FrameGraph()
    for p, c in (("r1", "x"), ("r2", "x"), ("r2", "y"), ("y", "leaf"),
                 ("dock", "charger"), ("pad", "charger"), ("pad", "other")):
        g.set_transform(p, c, rigid(t=[1, 0, 0]))
    with pytest.raises(NoPathError) as ei:
        g.lookup("leaf", "charger")
    d = ei.value.details
    assert d["target_roots"] == ["r2"]  # r1 is in the component, but not above 'leaf'
    assert d["source_roots"] == ["dock", "pad"]
    msg = str(ei.value)
    for word in ("leaf", "charger", "r2", "dock", "pad"):
        assert repr(word) in msg, (word, msg)
    assert "'r1'" not in msg and "separate trees" in msg


def test_no_path_in_a_forest_does_not_search_the_whole_tree(monkeypatch):
    _no_whole_component(monkeypatch)
    g = FrameGraph()
    T = Transform.from_translation([1, 0, 0])
    g.set_transforms([("map", "f0", T)] + [(f"f{i}", f"f{i + 1}", T) for i in range(300)])
    g.set_transform("dock", "charger", T)

    def no_bfs(*args):
        raise AssertionError("breadth-first search over the tree")

    monkeypatch.setattr(g, "_bfs_path", no_bfs)
    for target, source in (("f300", "charger"), ("charger", "f300"), ("map", "dock")):
        with pytest.raises(NoPathError) as ei:
            g.lookup(target, source)
        d = ei.value.details
        roots = {"f300": ["map"], "map": ["map"], "charger": ["dock"], "dock": ["dock"]}
        assert (d["target_roots"], d["source_roots"]) == (roots[target], roots[source])
        assert repr(target) in str(ei.value) and repr(source) in str(ei.value)


def test_no_path_through_an_image_frame_is_still_explained(monkeypatch):
    _no_whole_component(monkeypatch)
    # single parents: both cameras hang from one image frame
    g = FrameGraph()
    g.set_transform("img", "cam1", K_matrix())
    g.set_transform("img", "cam2", K_matrix())
    with pytest.raises(NoPathError, match="only through an image frame"):
        g.lookup("cam1", "cam2")
    # several parents: the link through the image is below both frames, not above
    g = FrameGraph()
    g.set_transform("world", "cam1", rigid(t=[0, 0, 1]))
    g.set_transform("world2", "cam2", rigid(t=[0, 0, 2]))
    g.set_transform("img", "cam1", K_matrix())
    g.set_transform("img", "cam2", K_matrix())
    for a, b in (("world", "world2"), ("cam2", "world"), ("cam1", "cam2")):
        with pytest.raises(NoPathError, match="only through an image frame") as ei:
            g.lookup(a, b)
        assert (ei.value.details["target"], ei.value.details["source"]) == (a, b)
    g.set_transform("dock", "charger", rigid(t=[1, 0, 0]))
    with pytest.raises(NoPathError, match="separate trees") as ei:
        g.lookup("charger", "cam1")
    assert ei.value.details["source_roots"] == ["img", "world"]


def test_no_path_above_a_cycle_of_parents_says_none(monkeypatch):
    _no_whole_component(monkeypatch)
    g = FrameGraph()
    g.set_transform("a", "b", rigid(t=[1, 0, 0]))
    g.set_transform("b", "a", rigid(t=[-1, 0, 0]))
    g.set_transform("dock", "charger", rigid(t=[1, 0, 0]))
    with pytest.raises(NoPathError) as ei:
        g.lookup("a", "charger")
    assert ei.value.details["target_roots"] == []
    assert "none" in str(ei.value)


# --------------------------------------------------------------------------- 2c. edge count
def test_edge_count_is_kept_not_counted(monkeypatch):
    g = FrameGraph()

    def boom():
        raise AssertionError("edges counted by walking the graph")

    monkeypatch.setattr(g._g, "number_of_edges", boom)
    T = rigid(t=[1, 0, 0])
    expected = []
    g.set_transforms([("w", "a", T), ("a", "b", T), ("w", "b", T), ("img", "b", K_matrix())])
    expected.append(4)
    g.set_transform("c", "b", T, reparent=True)  # drops w -> b, a -> b
    expected.append(3)
    g.set_transform("w", "a", T, 1.0)  # static -> dynamic: no new edge
    expected.append(3)
    g.remove_transform("c", "b")
    expected.append(2)
    g.set_transform("b", "d", T)
    g.remove_frame("b")  # img -> b and b -> d go
    expected.append(1)
    counts = [g.edge_count]
    g.clear()
    expected.append(0)
    counts.append(g.edge_count)
    assert counts == expected[-2:]
    monkeypatch.undo()
    assert g.edge_count == g._g.number_of_edges() == 0


# --------------------------------------------------------------------------- 3. from_dict
def _snapshot():
    g = FrameGraph(cache_duration=30.0, max_samples=50, default_ttl=60.0)
    g.add_frame("world", description="the fixed frame")
    g.add_frame("spare_image", "image", "an image with no camera yet")
    g.set_transform("world", "robot", rigid([0, 0, 0.2], [1, 0, 0]), 1.0, ttl=5.0)
    g.set_transform("world", "robot", rigid([0, 0, 0.3], [2, 0, 0]), 2.0)
    g.set_transform("robot", "cam", rigid([0.1, 0, 0], [0, 0, 0.5]))
    g.set_transform("cam_image", "cam", K_matrix(), 1.5)
    g.set_transform("cam_image", "cam", K_matrix(fx=510.0), 2.5)
    return g


def test_from_dict_still_round_trips_exactly():
    g = _snapshot()
    d = g.to_dict()
    h = FrameGraph.from_dict(json.loads(json.dumps(d)))
    assert h.to_dict() == d
    assert h.frame("spare_image").kind is FrameKind.IMAGE
    assert h.default_ttl == 60.0 and h.edge("world", "robot").ttl == 5.0
    close(h.lookup("cam_image", "world", 2.0).matrix, g.lookup("cam_image", "world", 2.0).matrix,
          atol=0)


def _edge(d, parent, child):
    return next(e for e in d["edges"] if (e["parent"], e["child"]) == (parent, child))


class _Recorder:
    def __init__(self):
        self.writes = []

    def write(self, changes):
        self.writes.append(list(changes))


def _refused(d, exc_type, *words, field=None):
    journal = _Recorder()
    with pytest.raises(exc_type) as ei:
        FrameGraph.from_dict(d, journal=journal)
    for word in words:
        assert word in str(ei.value), (word, str(ei.value))
    if field is not None:
        assert ei.value.details.get("field") == field, ei.value.details
    assert journal.writes == []  # nothing was built into the journal either
    return ei.value


def test_from_dict_refuses_an_invalid_frame_name():
    d = _snapshot().to_dict()
    d["frames"].append({"name": "a b", "kind": "spatial", "description": None})
    _refused(d, InvalidFrameNameError, "'a b'")
    d = _snapshot().to_dict()
    _edge(d, "robot", "cam")["child"] = "cam 2"
    _refused(d, InvalidFrameNameError, "'cam 2'", "robot")


def test_from_dict_refuses_an_unknown_frame_kind():
    d = _snapshot().to_dict()
    d["frames"][0]["kind"] = "volumetric"
    _refused(d, InvalidInputError, "volumetric", field="kind")


def test_from_dict_refuses_a_projection_under_a_spatial_parent():
    d = _snapshot().to_dict()
    e = _edge(d, "robot", "cam")
    e["transform"] = Transform(K_matrix()).to_dict()
    err = _refused(d, InvalidTransformError, "robot", "cam", "projection")
    assert (err.details["parent"], err.details["child"]) == ("robot", "cam")


def test_from_dict_refuses_edges_that_break_the_image_rules():
    d = _snapshot().to_dict()
    d["edges"].append({"parent": "spare_image", "child": "world", "static": True,
                       "transform": Transform(rigid(t=[1, 0, 0])).to_dict()})
    _refused(d, InvalidTransformError, "spare_image", "image frame")
    d = _snapshot().to_dict()
    d["frames"] = [f if f["name"] != "cam" else {**f, "kind": "image"} for f in d["frames"]]
    _refused(d, InvalidTransformError, "cam", "image frame")


def test_from_dict_refuses_a_transform_of_the_wrong_kind():
    d = _snapshot().to_dict()
    e = _edge(d, "robot", "cam")
    e["transform"] = {"matrix": np.diag([2.0, 2, 2, 1]).tolist(), "kind": "rigid"}
    _refused(d, InvalidTransformError, "robot", "cam")
    d = _snapshot().to_dict()
    _edge(d, "world", "robot")["samples"][0]["kind"] = "projection"
    _refused(d, InvalidTransformError, "world", "robot")


def test_from_dict_refuses_bad_stamps_and_ttl():
    d = _snapshot().to_dict()
    _edge(d, "world", "robot")["samples"][1]["stamp"] = float("nan")
    _refused(d, InvalidInputError, "world", "robot", field="stamp")
    d = _snapshot().to_dict()
    _edge(d, "world", "robot")["ttl"] = -1.0
    _refused(d, InvalidInputError, "world", "robot", field="ttl")


def test_from_dict_with_a_journal_leaves_it_attached_and_unwritten():
    journal = _Recorder()
    h = FrameGraph.from_dict(_snapshot().to_dict(), journal=journal)
    assert journal.writes == [] and h.journal is journal
    h.set_transform("world", "extra", rigid(t=[0, 1, 0]))
    assert len(journal.writes) == 1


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
    real_plan = g._plan

    def plan(target, source):
        calls.append((target, source, lock.holds, lock.locked()))
        return real_plan(target, source)

    monkeypatch.setattr(g, "_plan", plan)
    res = g.lookup_at("cam", 1.0, "cam", 3.0, "world")
    assert [c[:2] for c in calls] == [("cam", "world"), ("world", "cam")]
    assert all(c[3] for c in calls)  # planned with the lock held...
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


# --------------------------------------------------------------------------- 5. backproject
@pytest.fixture
def camera_graph():
    g = FrameGraph()
    g.set_transform("world", "robot", rigid([0, 0, 0.4], [2, 1, 0]))
    g.set_transform("robot", "cam", rigid([np.pi, 0, 0], [0.1, 0, 1.2]))  # looking down
    g.set_transform("cam_image", "cam", K_matrix())
    return g


def test_backproject_onto_a_plane_of_an_unknown_frame_names_the_plane(camera_graph):
    with pytest.raises(FrameNotFoundError) as ei:
        camera_graph.backproject("cam_image", [[320.0, 240.0]], "world",
                                 plane=("florr", [0, 0, 1, 0]))
    d = ei.value.details
    assert (d["field"], d["frame"]) == ("plane.frame", "florr")
    assert "'florr'" in str(ei.value)
    with pytest.raises(InvalidFrameNameError) as ei:
        camera_graph.backproject("cam_image", [[320.0, 240.0]], "world",
                                 plane=("a b", [0, 0, 1, 0]))
    assert ei.value.details["field"] == "plane.frame"


def test_backproject_into_an_unknown_target_names_the_target(camera_graph):
    for plane in (None, ("world", [0, 0, 1, 0])):
        with pytest.raises(FrameNotFoundError) as ei:
            camera_graph.backproject("cam_image", [[320.0, 240.0]], "wrld", plane=plane)
        assert (ei.value.details["field"], ei.value.details["frame"]) == ("target", "wrld")
    with pytest.raises(FrameNotFoundError) as ei:
        camera_graph.project("cam_image", "wrld", [[0.0, 0.0, 1.0]])
    assert ei.value.details["field"] == "source"
    with pytest.raises(FrameNotFoundError) as ei:
        camera_graph.backproject("cam_imag", [[320.0, 240.0]], "world")
    assert ei.value.details["field"] == "image"


def test_backproject_onto_a_known_plane_still_hits_it(camera_graph):
    hits = camera_graph.backproject("cam_image", [[320.0, 240.0]], "world",
                                    plane=("world", [0, 0, 1, 0]))
    assert hits.hit.all()
    close(hits.points[:, 2], [0.0])


def test_a_camera_projection_keeps_the_tree_walk(monkeypatch):
    """An image frame is the parent of its camera (the projection edge), but not a parent
    on any path between spatial frames: one camera must not switch the tree walk off."""
    g = FrameGraph()
    for i in range(1, 60):
        g.set_transform(f"f{(i - 1) // 2}", f"f{i}", rigid(t=[0.1 * i, 0, 0]))
    g.set_transform("f10_image", "f10", K_matrix())
    g.set_transform("f11_image", "f11", K_matrix())

    def no_bfs(target, source):
        raise AssertionError(f"searched for {target} -> {source}")

    monkeypatch.setattr(g, "_bfs_path", no_bfs)
    und = nx.Graph([(e.parent, e.child) for e in g.edges()])
    for t, s in [("f40", "f55"), ("f10", "f3"), ("f10_image", "f41"), ("f11_image", "f11")]:
        res = g.lookup(t, s)
        assert res.path == tuple(nx.shortest_path(und, t, s))
    monkeypatch.undo()
    with pytest.raises((NoPathError, NotInvertibleError), match="projection"):
        g.lookup("f41", "f10_image")  # into the camera from its pixels: no inverse
    with pytest.raises(NotInvertibleError, match="f11_image -> f11 .projection."):
        g.lookup("f10_image", "f11_image")  # pixels of one camera from another's


def test_removing_a_frame_with_a_replayed_self_loop_keeps_the_parent_count():
    from framegraph.changes import RemoveFrame, SetEdge

    g = FrameGraph()
    g.set_transform("p", "x", rigid(t=[1, 0, 0]))
    g.apply_changes([SetEdge("x", "x", np.eye(4), "rigid")])  # only from replayed records
    g.apply_changes([RemoveFrame("x")])
    # a frame with two parents: the fewest edges, not a walk up one parent
    g.set_transform("w", "a", rigid(t=[1, 0, 0]))
    g.set_transform("a", "m", rigid(t=[0, 1, 0]))
    g.set_transform("w", "b", rigid(t=[0, 0, 1]))
    g.set_transform("b", "m", rigid(t=[2, 0, 0]))
    g.set_transform("m", "z", rigid(t=[0, 3, 0]))
    assert g.lookup("z", "b").path == ("z", "m", "b")
    assert g.lookup("b", "z").path == ("b", "m", "z")


def _recount(g):
    nodes = g._g._node
    spatial_parents = {n: sum(nodes[p]["kind"] == "spatial" for p in g._g._pred[n])
                       for n in nodes}
    return (sum(c >= 2 for c in spatial_parents.values()),
            sum(nodes[a]["kind"] == "image" for a, _ in g._g.edges()))


@pytest.mark.parametrize("seed", range(4))
def test_the_parent_and_projection_counts_survive_every_write(seed):
    """The tree walk is on while no frame has two spatial parents, and the "linked through
    an image" check while there are projections: both counts are kept per write."""
    rng = np.random.default_rng(seed)
    g = FrameGraph()
    spatial = [f"s{i}" for i in range(12)]
    images = [f"img{i}" for i in range(3)]
    for step in range(250):
        op = int(rng.integers(0, 7))
        a, b = (str(x) for x in rng.choice(spatial, 2, replace=False))
        if op in (0, 1):
            g.set_transform(a, b, rigid(t=rng.normal(size=3)), reparent=bool(op))
        elif op == 2:
            g.set_transform(str(rng.choice(images)), b, K_matrix())
        elif op == 3 and g.edge_count:
            e = g.edges()[int(rng.integers(0, g.edge_count))]
            g.remove_transform(e.parent, e.child)
        elif op == 4:
            victim = str(rng.choice(spatial + images))
            if victim in g:
                g.remove_frame(victim)
        elif op == 5:
            g.set_transforms([(a, b, rigid(t=[1, 0, 0])), (str(rng.choice(images)), a,
                                                           K_matrix())], reparent=True)
        elif step % 50 == 49:
            g.clear()
        assert (g._multi_parent, g._projections) == _recount(g), step


def test_no_path_errors_name_the_image_and_its_links():
    g = FrameGraph()
    g.set_transform("robot", "camA", rigid(t=[1, 0, 0]))
    g.set_transform("table", "camB", rigid(t=[0, 1, 0]))
    g.set_transform("stereo", "camA", K_matrix())  # one image frame seeing both cameras
    g.set_transform("stereo", "camB", K_matrix())
    g.set_transform("imgB", "camB", K_matrix())
    g.set_transform("dock", "charger", rigid(t=[0, 0, 1]))
    g.set_transform("imgC", "charger", K_matrix())
    with pytest.raises(NoPathError, match="'imgC' to 'table': they are in separate trees") as ei:
        g.lookup("imgC", "table")  # the image of one camera: the error names the image
    assert ei.value.details["target"] == "imgC"
    for t, s in (("camA", "imgB"), ("robot", "table"), ("camA", "camB")):
        with pytest.raises(NoPathError, match="only through an image frame"):
            g.lookup(t, s)
