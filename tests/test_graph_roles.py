"""Tree and redundant edges, conflicts, and explicit paths (the library).

A frame has one tree parent and tree edges never close a cycle, so every lookup path is
unique; a redundant edge never changes a lookup; ``path=`` walks exactly what it is
given; every change of kind or role needs ``replace``.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from framegraph import (
    CycleError,
    EdgeKindConflictError,
    EdgeNotFoundError,
    FrameGraph,
    NoPathError,
    NotInvertibleError,
    ParentConflictError,
    Transform,
)


def _rt(rng) -> Transform:
    return Transform.from_quaternion(Rotation.random(random_state=rng).as_quat(),
                                     rng.uniform(-1, 1, 3))


def _arm(g: FrameGraph, q: np.ndarray, stamp_ns: int) -> None:
    """world -> base -> j1 .. j6 -> tool -> camera; joints revolute about z."""
    g.set_transform("world", "base", Transform.from_translation([0.5, 0, 0]))
    parent = "base"
    for i, angle in enumerate(q, 1):
        g.set_transform(parent, f"j{i}", Transform.from_rpy([0, 0, angle], [0.1, 0, 0.1]),
                        stamp_ns=stamp_ns)
        parent = f"j{i}"
    g.set_transform("j6", "tool", Transform.from_translation([0, 0, 0.05]))
    g.set_transform("tool", "camera", Transform.from_rpy([0, 0.1, 0], [0.02, 0, 0.03]))


def test_the_hand_eye_scenario_keeps_the_tree_path_and_follows_the_arm():
    """The issue's scenario: a redundant table -> camera calibration never re-routes the
    camera's lookup; the arm moves, the camera follows; the loop report shows the
    calibration's residual."""
    g = FrameGraph()
    g.set_transform("world", "table", Transform.from_translation([1.0, 0.0, 0.0]))
    q0 = np.array([0.1, -0.2, 0.3, 0.0, 0.2, -0.1])
    _arm(g, q0, stamp_ns=1_000_000_000)
    before = g.lookup("world", "camera")
    # the hand-eye calibration, measured with the arm at q0, 2 mm off
    T_table_camera = (g.lookup("table", "camera").transform
                      @ Transform.from_translation([0.002, 0, 0]))
    g.set_transform("table", "camera", T_table_camera, role="redundant")
    assert g.lookup("world", "camera").path == before.path  # the tree path, not the shortcut
    assert "table" not in before.path
    # the first joint turns: the camera follows the arm, the calibration stays put
    q1 = q0.copy()
    q1[0] += 0.3
    _arm(g, q1, stamp_ns=2_000_000_000)
    after = g.lookup("world", "camera")
    assert after.time_ns == 2_000_000_000
    moved = np.linalg.norm(after.matrix[:3, 3] - before.matrix[:3, 3])
    assert moved > 0.01
    by_calibration = g.lookup("world", "camera", path=["world", "table", "camera"])
    assert by_calibration.path == ("world", "table", "camera")
    assert np.allclose(by_calibration.matrix, before.matrix @ _shift(0.002), atol=1e-12)
    (report,) = g.check_consistency()
    assert report.edge == ("table", "camera")
    assert report.tree_path == ("table", "world", "base", "j1", "j2", "j3", "j4", "j5",
                                "j6", "tool", "camera")
    assert report.time_ns == 2_000_000_000
    T_res = after.transform.inverse() @ by_calibration.transform
    assert report.translation_error == pytest.approx(np.linalg.norm(T_res.translation),
                                                     abs=1e-12)
    assert report.translation_error > moved / 2  # the arm moved away from the calibration
    # at the calibration's time the loop closes to the 2 mm measurement error
    (at_q0,) = g.check_consistency(time=1.0)
    assert at_q0.translation_error == pytest.approx(0.002, abs=1e-9)
    assert at_q0.rotation_error_deg == pytest.approx(0.0, abs=1e-6)


def _shift(x: float) -> np.ndarray:
    m = np.eye(4)
    m[0, 3] = x
    return m


def test_a_second_tree_parent_is_a_conflict_naming_both_ways_out():
    g = FrameGraph()
    g.set_transform("robot", "camera", Transform.identity())
    with pytest.raises(ParentConflictError) as info:
        g.set_transform("table", "camera", Transform.from_translation([1, 0, 0]))
    err = info.value
    assert err.code == "parent_conflict"
    assert err.details["child"] == "camera" and err.details["current_parent"] == "robot"
    assert "reparent" in err.message and "redundant" in err.message
    assert g.frame("camera").parent == "robot" and "table" not in g  # nothing changed
    g.set_transform("table", "camera", Transform.from_translation([1, 0, 0]), reparent=True)
    assert g.frame("camera").parents == ("table",) and g.frame("camera").parent == "table"


def test_a_tree_edge_closing_a_cycle_is_refused_with_its_frames():
    g = FrameGraph()
    g.set_transforms([("a", "b", np.eye(4)), ("b", "c", np.eye(4)), ("c", "d", np.eye(4))])
    with pytest.raises(CycleError) as info:
        g.set_transform("d", "a", Transform.identity())
    assert info.value.code == "cycle"
    assert info.value.details["frames"] == ["a", "b", "c", "d"]
    assert "a -> b -> c -> d -> a" in info.value.message
    with pytest.raises(CycleError):  # reparent does not allow a cycle either
        g.set_transform("c", "b", Transform.identity(), reparent=True)
    assert g.edge_count == 3
    g.set_transform("d", "a", Transform.identity(), role="redundant")
    assert g.edge("d", "a").role == "redundant" and g.lookup("a", "d").path == (
        "a", "b", "c", "d")


def test_redundant_edges_never_change_a_lookup():
    rng = np.random.default_rng(4)
    g = FrameGraph()
    g.set_transforms([("w", "r", _rt(rng)), ("r", "cam", _rt(rng)), ("w", "t", _rt(rng))])
    before = {(a, b): g.lookup(a, b) for a in ("w", "r", "cam", "t") for b in ("w", "cam", "t")}
    g.set_transform("t", "cam", _rt(rng), role="redundant")
    g.set_transform("cam", "w", _rt(rng), role="redundant")
    for (a, b), res in before.items():
        now = g.lookup(a, b)
        assert now.path == res.path and np.array_equal(now.matrix, res.matrix)


def test_an_explicit_path_walks_exactly_the_frames_given():
    g = FrameGraph()
    g.set_transform("w", "a", Transform.from_translation([1, 0, 0]))
    g.set_transform("a", "b", Transform.from_translation([0, 1, 0]))
    g.set_transform("w", "b", Transform.from_translation([1, 1.01, 0]), role="redundant")
    assert g.lookup("w", "b").matrix[1, 3] == pytest.approx(1.0)
    assert g.lookup("w", "b", path=["w", "b"]).matrix[1, 3] == pytest.approx(1.01)
    assert g.lookup("b", "w", path=["b", "w"]).matrix[1, 3] == pytest.approx(-1.01)
    with pytest.raises(EdgeNotFoundError, match="no edge between 'a' and 'x'") as info:
        g.add_frame("x")
        g.lookup("w", "x", path=["w", "a", "x"])
    assert info.value.code == "edge_not_found"
    with pytest.raises(Exception, match="must start at the target"):
        g.lookup("w", "b", path=["a", "b"])


def test_static_and_dynamic_never_turn_into_each_other_without_replace():
    g = FrameGraph()
    g.set_transform("a", "b", Transform.identity())
    with pytest.raises(EdgeKindConflictError) as info:
        g.set_transform("a", "b", Transform.identity(), stamp=1.0)
    assert info.value.code == "edge_kind_conflict"
    assert info.value.details["edge"] == "static tree" and "replace" in info.value.message
    assert info.value.details["sent"] == "dynamic tree"
    assert g.edge("a", "b").static
    g.set_transform("a", "b", Transform.identity(), stamp=1.0, replace=True)
    g.set_transform("a", "b", Transform.identity(), stamp=2.0)
    assert not g.edge("a", "b").static and g.edge("a", "b").samples == 2
    with pytest.raises(EdgeKindConflictError, match="dynamic"):
        g.set_transform("a", "b", Transform.identity())
    g.set_transform("a", "b", Transform.from_translation([3, 0, 0]), replace=True)
    e = g.edge("a", "b")
    assert e.static and e.samples == 0 and e.transform.translation[0] == 3.0


def test_a_role_is_changed_only_by_replace():
    g = FrameGraph()
    g.set_transform("w", "a", Transform.identity())
    g.set_transform("v", "a", Transform.identity(), role="redundant")
    g.set_transform("v", "a", Transform.from_translation([1, 0, 0]))  # keeps its role
    assert g.edge("v", "a").role == "redundant"
    with pytest.raises(EdgeKindConflictError, match="redundant edge"):
        g.set_transform("v", "a", Transform.identity(), role="tree")
    with pytest.raises(ParentConflictError):  # replacing it as tree: 'a' has a tree parent
        g.set_transform("v", "a", Transform.identity(), role="tree", replace=True)
    g.set_transform("v", "a", Transform.identity(), role="tree", replace=True, reparent=True)
    assert g.frame("a").parent == "v" and g.frame("a").parents == ("v",)


def test_frames_in_trees_linked_only_by_a_redundant_edge_have_no_path():
    g = FrameGraph()
    g.set_transform("a", "b", Transform.identity())
    g.set_transform("c", "d", Transform.identity())
    g.set_transform("b", "d", Transform.identity(), role="redundant")
    with pytest.raises(NoPathError, match="separate trees") as info:
        g.lookup("a", "c")
    assert "redundant edge b -> d" in info.value.message and "path=" in info.value.message
    assert g.lookup("a", "c", path=["a", "b", "d", "c"]).path == ("a", "b", "d", "c")


def test_a_camera_projection_is_not_a_parent_and_an_image_has_one_camera():
    g = FrameGraph()
    g.set_transform("world", "cam", Transform.from_translation([0, 0, 1]))
    g.set_transform("image", "cam", Transform.from_intrinsics(500, 500, 320, 240))
    assert g.frame("cam").parent == "world"
    assert g.lookup("image", "world").path == ("image", "cam", "world")
    with pytest.raises(ParentConflictError, match="one camera"):
        g.set_transform("image", "other", Transform.from_intrinsics(400, 400, 320, 240))
    with pytest.raises(NotInvertibleError):
        g.lookup("world", "image")


@settings(max_examples=40)
@given(seed=st.integers(0, 2**32 - 1), n=st.integers(3, 40))
def test_random_writes_keep_a_forest_and_unique_paths(seed, n):
    """Any sequence of tree writes (refused ones change nothing) leaves a forest; each
    lookup walks the tree path, whose product matches the edges composed by hand."""
    rng = np.random.default_rng(seed)
    g = FrameGraph()
    values = {}
    for _ in range(n):
        a, b = (f"f{i}" for i in rng.integers(0, 8, 2))
        if a == b:
            continue
        T = _rt(rng)
        try:
            g.set_transform(a, b, T, reparent=bool(rng.random() < 0.3))
        except (ParentConflictError, CycleError):
            continue
        values[(a, b)] = T.matrix
        values = {k: v for k, v in values.items() if k in {(e.parent, e.child)
                                                          for e in g.edges()}}
    parents = {}
    for e in g.edges():
        assert e.child not in parents  # one tree parent each
        parents[e.child] = e.parent
    for f in parents:  # no cycles: every climb ends at a root
        seen, x = set(), f
        while x in parents:
            assert x not in seen
            seen.add(x)
            x = parents[x]
    names = sorted(f.name for f in g.frames())
    for a in names:
        for b in names:
            try:
                res = g.lookup(a, b)
            except NoPathError:
                continue
            m = np.eye(4)
            for x, y in zip(res.path, res.path[1:], strict=False):
                m = m @ (values[(x, y)] if (x, y) in values
                         else np.linalg.inv(values[(y, x)]))
            assert np.allclose(res.matrix, m, atol=1e-9)
