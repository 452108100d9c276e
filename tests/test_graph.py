"""FrameGraph structure: tf2-style chains, graph rules, errors, journal, export.

Expected values are computed here with numpy and ``scipy.spatial.transform`` from the
edge matrices the tests put in, never read back from the implementation.
"""

from __future__ import annotations

import json

import networkx as nx
import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from framegraph import (
    EdgeNotFoundError,
    FrameGraph,
    FrameGraphError,
    FrameKind,
    FrameNotFoundError,
    InvalidFrameNameError,
    InvalidInputError,
    InvalidTransformError,
    LimitExceededError,
    NoPathError,
    NotInvertibleError,
    ParentConflictError,
    StampTooOldError,
    Transform,
    TransformKind,
)

ATOL = 1e-12


def rigid(rotvec=(0.0, 0.0, 0.0), t=(0.0, 0.0, 0.0), degrees=False) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.from_rotvec(rotvec, degrees=degrees).as_matrix()
    m[:3, 3] = t
    return m


def random_rigid(rng) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = Rotation.random(random_state=rng).as_matrix()
    m[:3, 3] = rng.uniform(-2.0, 2.0, 3)
    return m


def K_matrix(fx=500.0, fy=520.0, cx=320.0, cy=240.0) -> np.ndarray:
    P = np.zeros((3, 4))
    P[:, :3] = [[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]]
    return P


def close(a, b, atol=1e-9):
    np.testing.assert_allclose(np.asarray(a), np.asarray(b), atol=atol, rtol=0)


@pytest.fixture
def chain():
    rng = np.random.default_rng(7)
    mats = {("world", "base"): random_rigid(rng), ("base", "arm"): random_rigid(rng),
            ("arm", "hand"): random_rigid(rng), ("world", "table"): random_rigid(rng)}
    g = FrameGraph()
    for (p, c), m in mats.items():
        assert g.set_transform(p, c, m) is True
    return g, mats


# --------------------------------------------------------------------------- tf2 basics
def test_chain_composes_by_post_multiplication(chain):
    g, m = chain
    expected = m["world", "base"] @ m["base", "arm"] @ m["arm", "hand"]
    res = g.lookup("world", "hand")
    close(res.matrix, expected)
    assert res.path == ("world", "base", "arm", "hand")
    assert (res.target, res.source, res.time) == ("world", "hand", None)
    assert g.path("world", "hand") == ["world", "base", "arm", "hand"]
    # the inverse lookup walks every edge backwards
    inv = g.lookup("hand", "world")
    close(inv.matrix, np.linalg.inv(expected))
    assert inv.path == ("hand", "arm", "base", "world")
    # a point of the hand lands where the explicit product puts it
    p = np.array([0.3, -0.2, 1.5])
    close(g.transform_points("world", "hand", p), (expected @ np.append(p, 1.0))[:3])


def test_sibling_lookup_goes_through_the_common_parent(chain):
    g, m = chain
    res = g.lookup("table", "arm")
    close(res.matrix, np.linalg.inv(m["world", "table"]) @ m["world", "base"] @ m["base", "arm"])
    assert res.path == ("table", "world", "base", "arm")


def test_lookup_of_a_frame_to_itself_is_identity(chain):
    g, _ = chain
    for f in ("world", "hand"):
        res = g.lookup(f, f)
        close(res.matrix, np.eye(4), atol=0)
        assert res.path == (f,)
        assert res.time is None
    g.add_frame("lonely")
    assert g.lookup("lonely", "lonely").path == ("lonely",)
    close(g.lookup("lonely", "lonely").matrix, np.eye(4), atol=0)


def test_leading_slash_names_the_same_frame(chain):
    g, m = chain
    close(g.lookup("/world", "/base").matrix, m["world", "base"])
    assert "/hand" in g and "hand" in g and "nope" not in g and "a b" not in g


def test_unknown_frame_suggests_close_names(chain):
    g, _ = chain
    with pytest.raises(FrameNotFoundError) as ei:
        g.lookup("world", "hnad")
    assert "hnad" in str(ei.value) and "hand" in str(ei.value)
    assert "hand" in ei.value.details["suggestions"]


def test_disconnected_trees_raise_no_path_naming_frames_and_roots():
    g = FrameGraph()
    g.set_transform("map", "odom", rigid(t=[1, 0, 0]))
    g.set_transform("odom", "base", rigid(t=[0, 1, 0]))
    g.set_transform("dock", "charger", rigid(t=[0, 0, 1]))
    with pytest.raises(NoPathError) as ei:
        g.lookup("base", "charger")
    msg = str(ei.value)
    for word in ("base", "charger", "map", "dock"):
        assert repr(word) in msg, (word, msg)
    assert ei.value.details["target_roots"] == ["map"]
    assert ei.value.details["source_roots"] == ["dock"]
    assert isinstance(ei.value, LookupError)


# --------------------------------------------------------------------------- graph rules
def test_setting_an_edge_creates_unknown_frames_with_their_kinds():
    g = FrameGraph()
    assert g.set_transform("robot", "cam", rigid(t=[0, 0, 1])) is True
    assert g.set_transform("robot", "cam", rigid(t=[0, 0, 2])) is False
    assert g.set_transform("cam_image", "cam", K_matrix()) is True
    kinds = {f.name: f.kind for f in g.frames()}
    assert kinds == {"robot": FrameKind.SPATIAL, "cam": FrameKind.SPATIAL,
                     "cam_image": FrameKind.IMAGE}
    assert g.frame("cam").parents == ("cam_image", "robot")
    assert g.frame("robot").children == ("cam",)
    assert g.edge_count == 2 and len(g) == 3


@pytest.mark.parametrize("parent, child, make, culprit", [
    ("robot", "x", "projection", "robot"),      # projection from a spatial parent
    ("img", "img2", "projection", "img2"),      # projection into an image
    ("img", "x", "rigid", "img"),               # rigid edge leaving an image
    ("x", "img", "rigid", "img"),               # rigid edge into an image
    ("robot", "img", "rigid", "img"),
])
def test_image_frames_only_take_projection_edges(parent, child, make, culprit):
    g = FrameGraph()
    g.set_transform("robot", "cam", rigid(t=[0, 0, 1]))
    g.set_transform("img", "cam", K_matrix())
    g.add_frame("img2", "image")
    before = g.to_dict()
    T = K_matrix() if make == "projection" else rigid(t=[1, 0, 0])
    with pytest.raises(InvalidTransformError) as ei:
        g.set_transform(parent, child, T)
    assert repr(culprit) in str(ei.value)
    assert g.to_dict() == before


def test_a_second_parent_is_refused_or_recorded_as_redundant(chain):
    g, m = chain
    T = rigid([0.1, 0.2, 0.3], [1, 2, 3])
    with pytest.raises(ParentConflictError):
        g.set_transform("table", "arm", Transform(T, "rigid"))
    g.set_transform("table", "arm", Transform(T, "rigid"), role="redundant")
    assert g.edge("table", "arm").transform.kind is TransformKind.RIGID
    assert g.frame("arm").parents == ("base", "table") and g.frame("arm").parent == "base"
    assert g.path("table", "arm") == ["table", "world", "base", "arm"]  # the tree path
    close(g.lookup("table", "arm", path=["table", "arm"]).matrix, T)


def test_a_diamond_keeps_its_tree_path_whatever_the_order():
    """a -> b -> d and a -> c -> d: the second edge into d is refused as a tree edge;
    as a redundant one it never changes a lookup."""
    mats = {("a", "b"): rigid(t=[1, 0, 0]), ("b", "d"): rigid(t=[0, 1, 0]),
            ("a", "c"): rigid(t=[5, 0, 0]), ("c", "d"): rigid([0, 0, 0.5], [0, 0, 7])}
    g = FrameGraph()
    for key in (("a", "b"), ("b", "d"), ("a", "c")):
        g.set_transform(*key, mats[key])
    with pytest.raises(ParentConflictError):
        g.set_transform("c", "d", mats["c", "d"])
    g.set_transform("c", "d", mats["c", "d"], role="redundant")
    assert g.lookup("a", "d").path == ("a", "b", "d")
    assert g.lookup("c", "b").path == ("c", "a", "b")
    close(g.lookup("a", "d").matrix, mats["a", "b"] @ mats["b", "d"])
    close(g.lookup("d", "a").matrix, np.linalg.inv(mats["a", "b"] @ mats["b", "d"]))
    close(g.lookup("a", "d", path=["a", "c", "d"]).matrix, mats["a", "c"] @ mats["c", "d"])


def test_walking_a_projection_backwards_names_the_edge():
    g = FrameGraph()
    g.set_transform("world", "cam", rigid(t=[0, 0, 1]))
    g.set_transform("cam_image", "cam", K_matrix())
    close(g.lookup("cam_image", "world").matrix, K_matrix() @ np.linalg.inv(rigid(t=[0, 0, 1])))
    for target in ("cam", "world"):
        with pytest.raises(NotInvertibleError) as ei:
            g.lookup(target, "cam_image")
        assert "cam_image -> cam" in str(ei.value)
        assert (ei.value.details["parent"], ei.value.details["child"]) == ("cam_image", "cam")


def test_walking_a_singular_affine_edge_backwards_names_the_edge():
    g = FrameGraph()
    flat = np.diag([2.0, 1.0, 0.0, 1.0])
    flat[:3, 3] = [1, 2, 3]
    g.set_transform("world", "flat", flat)
    close(g.lookup("world", "flat").matrix, flat)
    with pytest.raises(NotInvertibleError) as ei:
        g.lookup("flat", "world")
    assert "world -> flat" in str(ei.value)
    assert ei.value.details["parent"] == "world" and ei.value.details["child"] == "flat"


def test_remove_transform_keeps_the_frames(chain):
    g, _ = chain
    g.remove_transform("base", "arm")
    assert "arm" in g and "base" in g
    assert g.frame("arm").parents == ()
    with pytest.raises(NoPathError):
        g.lookup("world", "hand")
    with pytest.raises(EdgeNotFoundError) as ei:
        g.remove_transform("base", "arm")
    assert "'base'" in str(ei.value) and "'arm'" in str(ei.value)
    with pytest.raises(FrameNotFoundError) as ei:
        g.remove_transform("wrold", "base")
    assert "world" in ei.value.details["suggestions"]


def test_remove_frame_takes_its_edges(chain):
    g, m = chain
    n_edges = g.edge_count
    g.remove_frame("arm")
    assert "arm" not in g
    assert g.edge_count == n_edges - 2
    assert g.frame("hand").parents == () and g.frame("base").children == ()
    assert {(e.parent, e.child) for e in g.edges()} == {("world", "base"), ("world", "table")}
    with pytest.raises(FrameNotFoundError) as ei:
        g.remove_frame("arm")
    with pytest.raises(FrameNotFoundError) as ei:
        g.remove_frame("tabel")
    assert "table" in ei.value.details["suggestions"] and "table" in str(ei.value)
    close(g.lookup("table", "base").matrix, np.linalg.inv(m["world", "table"]) @ m["world", "base"])


def test_reparent_replaces_the_old_parent_edge(chain):
    g, m = chain
    T = rigid([0, 0, 1.0], [0, 1, 0])
    g.set_transform("table", "arm", T, reparent=True)
    assert g.frame("arm").parents == ("table",)
    assert ("base", "arm") not in {(e.parent, e.child) for e in g.edges()}
    close(g.lookup("world", "hand").matrix, m["world", "table"] @ T @ m["arm", "hand"])
    # without reparent a second tree parent is refused, and nothing changes
    with pytest.raises(ParentConflictError, match="reparent"):
        g.set_transform("base", "arm", m["base", "arm"])
    assert g.frame("arm").parents == ("table",)


@pytest.mark.parametrize("existing", [[("x", "c")], [("a", "c")], []])
@pytest.mark.parametrize("batch", [[("a", "c"), ("b", "c")], [("b", "c"), ("a", "c")],
                                   [("a", "c"), ("b", "c"), ("a", "c")]])
def test_a_reparenting_batch_leaves_one_parent_like_the_items_in_order(existing, batch):
    mats = {p: rigid(t=[i + 1.0, 0, 0]) for i, p in enumerate("abx")}
    g, seq = FrameGraph(), FrameGraph()
    for p, c in existing:
        g.set_transform(p, c, mats[p])
        seq.set_transform(p, c, mats[p])
    g.set_transforms([(p, c, mats[p]) for p, c in batch], reparent=True)
    for p, c in batch:
        seq.set_transform(p, c, mats[p], reparent=True)
    last = batch[-1][0]
    assert g.frame("c").parents == seq.frame("c").parents == (last,)
    assert g.edge_count == seq.edge_count
    close(g.lookup(last, "c").matrix, mats[last])


@pytest.mark.parametrize("bad", ["", "x" * 129, "a b", "tab\there", "a*b", "/", 5, None,
                                 b"bytes", ["a"]])
def test_invalid_frame_names_change_nothing(chain, bad):
    g, _ = chain
    before, version = g.to_dict(), g.version
    calls = [lambda: g.set_transform(bad, "base", rigid()),
             lambda: g.set_transform("world", bad, rigid()),
             lambda: g.set_transform(bad, "newframe", rigid(), 1.0),
             lambda: g.add_frame(bad),
             lambda: g.lookup(bad, "world"),
             lambda: g.remove_frame(bad)]
    for call in calls:
        with pytest.raises(InvalidFrameNameError):
            call()
    assert g.to_dict() == before and g.version == version


def test_name_length_limit_is_inclusive():
    g = FrameGraph()
    name = "n" * 128
    g.set_transform("root", name, rigid())
    assert name in g and g.lookup(name, "root").path == (name, "root")
    assert g.add_frame("/" + "m" * 128) is True  # one leading slash is stripped first


@pytest.mark.parametrize("last", [
    ("world", "bad name", np.eye(4)),
    ("world", "x", np.full((4, 4), np.nan)),
    ("world", "x", np.ones((2, 2))),
    ("img", "x", np.eye(4)),                    # a rigid edge leaving an image frame
    ("world", "world", np.eye(4)),
    ("world", "dyn", rigid(), -100.0),          # too old for the cache window
])
def test_set_transforms_is_atomic(last):
    g = FrameGraph()
    g.set_transform("world", "dyn", rigid(), 0.0)
    g.set_transform("img", "cam", K_matrix())
    before, version = g.to_dict(), g.version
    batch = [("world", "a", rigid(t=[1, 0, 0])), ("a", "b", rigid(t=[0, 1, 0]), 3.0),
             {"parent": "world", "child": "dyn", "transform": rigid(t=[0, 0, 1]),
              "stamp": 1.0}, last]
    with pytest.raises(FrameGraphError) as ei:
        g.set_transforms(batch)
    assert isinstance(ei.value, (InvalidInputError, StampTooOldError))
    assert g.to_dict() == before and g.version == version
    assert "a" not in g
    # the same batch without its bad last item goes through, all of it
    assert g.set_transforms(batch[:-1]) == [True, True, False]
    assert g.edge("world", "dyn").samples == 2


def test_limits_refuse_and_change_nothing():
    g = FrameGraph(max_frames=3, max_edges=2)
    g.set_transform("a", "b", rigid())
    g.set_transform("b", "c", rigid())
    before = g.to_dict()
    with pytest.raises(LimitExceededError):
        g.add_frame("d")
    with pytest.raises(LimitExceededError):
        g.set_transform("c", "d", rigid())
    with pytest.raises(LimitExceededError):   # no new frame, but a third edge
        g.set_transform("a", "c", rigid(), role="redundant")
    with pytest.raises(LimitExceededError):   # the batch as a whole is too big
        g.set_transforms([("a", "b", rigid(t=[1, 0, 0])),
                          {"parent": "c", "child": "a", "transform": rigid(),
                           "role": "redundant"}])
    assert g.to_dict() == before
    # replacing values and re-parenting within the limits are fine
    assert g.set_transform("a", "c", rigid(t=[0, 1, 0]), reparent=True) is True
    assert g.edge_count == 2 and g.frame("c").parents == ("a",)


# --------------------------------------------------------------------------- journal
class RecordingJournal:
    def __init__(self, graph_ref):
        self.graph_ref = graph_ref
        self.batches = []
        self.seen_before = []

    def write(self, changes):
        g = self.graph_ref[0]
        if g is not None:
            self.seen_before.append(g.to_dict())
        self.batches.append(list(changes))


class FailingJournal:
    def write(self, changes):
        raise OSError("disk full")


def test_journal_sees_changes_before_they_are_applied():
    ref = [None]
    j = RecordingJournal(ref)
    g = FrameGraph(journal=j)
    ref[0] = g
    g.set_transform("a", "b", rigid(t=[1, 0, 0]))
    assert len(j.batches) == 1
    assert j.seen_before[0]["frames"] == [] and j.seen_before[0]["edges"] == []
    kinds = [type(c).__name__ for c in j.batches[0]]
    assert kinds == ["AddFrame", "AddFrame", "SetEdge"]
    edge = j.batches[0][-1]
    assert (edge.parent, edge.child, edge.stamp) == ("a", "b", None)
    close(edge.matrix, rigid(t=[1, 0, 0]), atol=0)
    snapshot = g.to_dict()
    g.remove_transform("a", "b")
    assert j.seen_before[-1] == snapshot
    assert [type(c).__name__ for c in j.batches[-1]] == ["RemoveEdge"]


def test_a_failing_journal_leaves_the_graph_unchanged():
    g = FrameGraph()
    g.set_transform("a", "b", rigid(t=[1, 0, 0]))
    g.journal = FailingJournal()
    before, version = g.to_dict(), g.version
    for call in (lambda: g.set_transform("a", "b", rigid(t=[9, 9, 9])),
                 lambda: g.set_transform("b", "c", rigid(), 1.0),
                 lambda: g.remove_frame("a"), lambda: g.remove_transform("a", "b"),
                 lambda: g.add_frame("z"), g.clear):
        with pytest.raises(OSError):
            call()
    assert g.to_dict() == before and g.version == version
    close(g.lookup("a", "b").matrix, rigid(t=[1, 0, 0]))


# --------------------------------------------------------------------------- serialisation
def _rich_graph():
    g = FrameGraph(cache_duration=30.0, max_samples=50)
    g.add_frame("world", description="the fixed frame")
    g.set_transform("world", "robot", rigid([0, 0, 0.1], [1, 2, 3]), 1.0, ttl=5.0)
    g.set_transform("world", "robot", rigid([0, 0, 0.2], [1.5, 2, 3]), 2.0)
    g.set_transform("world", "robot", rigid([0, 0, 0.4], [2, 2, 3]), 1.5)
    g.set_transform("robot", "cam", rigid([0.1, 0, 0], [0, 0, 0.5]))
    g.set_transform("cam_image", "cam", K_matrix())
    sim = rigid([0, 0.3, 0], [1, 0, 0])
    sim[:3, :3] *= 2.5
    g.set_transform("world", "map", sim)
    aff = np.eye(4)
    aff[:3, :3] = [[1, 0.2, 0], [0, 3, 0], [0, 0, 0.5]]
    g.set_transform("map", "warped", aff, 4.0)
    return g


def test_to_dict_is_json_and_round_trips_exactly():
    g = _rich_graph()
    d = g.to_dict()
    text = json.dumps(d)
    h = FrameGraph.from_dict(json.loads(text))
    assert h.to_dict() == d
    assert (h.cache_duration, h.max_samples) == (30.0, 50)
    edges = {(e.parent, e.child): e for e in h.edges()}
    robot = edges["world", "robot"]
    assert (robot.static, robot.samples, robot.first_stamp, robot.last_stamp, robot.ttl) == \
        (False, 3, 1.0, 2.0, 5.0)
    assert edges["robot", "cam"].static and edges["cam_image", "cam"].transform.is_projection
    assert [str(edges[k].transform.kind) for k in (("world", "map"), ("map", "warped"))] == \
        ["similarity", "affine"]
    assert h.frame("world").description == "the fixed frame"
    assert h.frame("cam_image").kind is FrameKind.IMAGE
    for args in (("warped", "map", 4.0), ("world", "robot", 1.25), ("cam_image", "map", 1.75)):
        close(h.lookup(*args).matrix, g.lookup(*args).matrix, atol=0)


def test_node_link_rebuilds_with_networkx():
    g = _rich_graph()
    data = json.loads(json.dumps(g.to_node_link()))
    h = nx.node_link_graph(data, edges="edges")
    assert h.is_directed()
    assert set(h.nodes) == {f.name for f in g.frames()}
    assert set(h.edges) == {(e.parent, e.child) for e in g.edges()}
    assert h.nodes["cam_image"]["kind"] == "image"
    assert h.edges["robot", "cam"]["static"] is True
    assert h.edges["world", "robot"]["static"] is False
    assert h.edges["cam_image", "cam"]["kind"] == "projection"
    close(h.edges["cam_image", "cam"]["matrix"], K_matrix(), atol=0)


def test_dot_names_every_frame_and_edge():
    g = _rich_graph()
    dot = g.to_dot()
    assert dot.startswith("digraph")
    for f in g.frames():
        assert f'"{f.name}"' in dot
    for e in g.edges():
        assert f'"{e.parent}" -> "{e.child}"' in dot
    assert dot.count("->") == g.edge_count


def test_reparenting_a_camera_keeps_its_projection():
    g = FrameGraph()
    g.set_transform("image", "cam", Transform.from_intrinsics(500, 500, 320, 240))
    g.set_transform("robot", "cam", Transform.from_translation([0, 0, 1]), reparent=True)
    g.set_transform("table", "cam", Transform.from_translation([0, 0, 2]), reparent=True)
    assert g.frame("cam").parents == ("image", "table")
    assert g.lookup("image", "table").path == ("image", "cam", "table")
